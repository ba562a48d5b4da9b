"""Replay of one run: ``ucr3 replay`` opens its rerun recording in the viewer
(or says how to view it without a display), or prints its iterations read back
from the MCAP file with mcap's own reader."""

import os
import struct
import subprocess
import sys

import pandas as pd
from mcap.exceptions import McapError

from ..io.files import PathLike, quoted
from ..kinds import registry
from ..tracking.mcap_sink import MCAP_NAME, read_mcap
from ..tracking.rerun_sink import RRD_NAME
from ..tracking.rrd import rerun_executable
from .queries import find_run


def iteration_table(mcap_path):
    """The iteration records of a run's MCAP file, one row per iteration (scalar fields)."""
    _, metadata, messages, _, _ = read_mcap(mcap_path)
    kind = metadata.get("run", {}).get("kind")
    known = registry.lookup(kind)
    records = messages.get(known.topic, []) if known else []
    rows = [{k: v for k, v in m.items() if not isinstance(v, (list, dict))} for m in records]
    return pd.DataFrame(rows), metadata.get("run", {})


def has_display():
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) or sys.platform in ("darwin", "win32")


def replay(logs_root: PathLike, run_id: str, mcap: bool = False, open_viewer: bool = True) -> str:
    """``ucr3 replay``: open the recording in the rerun viewer, or explain how to view
    it without a display; with ``mcap`` return the iteration table from the MCAP file."""
    row = find_run(logs_root, run_id)
    run_dir = row.path
    if mcap:
        try:
            table, meta = iteration_table(run_dir / MCAP_NAME)
        except FileNotFoundError:
            raise ValueError(f"run {row.run_id} has no MCAP file at {run_dir / MCAP_NAME} (status {row.status})") from None
        except (McapError, ValueError, EOFError, struct.error) as exc:
            raise ValueError(
                f"the MCAP file {run_dir / MCAP_NAME} cannot be read ({type(exc).__name__}: {quoted(str(exc))[1:-1]}): it is damaged or truncated; "
                "ucr3 verify marks the run for redoing"
            ) from None
        head = f"run {row.run_id} ({meta.get('kind')}), {len(table)} iterations from {run_dir / MCAP_NAME}"
        with pd.option_context("display.width", 200, "display.max_columns", 40, "display.float_format", "{:.6g}".format):
            return head + "\n" + table.to_string(index=False)
    rrd = run_dir / RRD_NAME
    if not rrd.exists():
        raise ValueError(f"run {row.run_id} has no recording at {rrd} (status {row.status})")
    exe = rerun_executable()
    if open_viewer and has_display() and exe:
        # the viewer's own servers listen on loopback only (rerun's default is every interface)
        subprocess.Popen([exe, "--bind", "127.0.0.1", str(rrd)], env={**os.environ, "CI": os.environ.get("CI", "1")})
        return f"opened {rrd} in the rerun viewer"
    return (
        f"no display here: the recording is {rrd}\n"
        f"  - in a browser: {exe or 'rerun'} --web-viewer --bind 127.0.0.1 {rrd}\n"
        "    then open the printed http://127.0.0.1:9090 URL (from another machine through an SSH tunnel:\n"
        "    ssh -L 9090:127.0.0.1:9090 -L 9876:127.0.0.1:9876 HOST)\n"
        f"  - or copy the file to a machine with a display and run: rerun {rrd.name}\n"
        f"  - the same iterations as a table: ucr3 replay {row.run_id} --mcap"
    )
