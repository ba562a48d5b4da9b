"""Replay of one run: ``ucr3 replay`` sends its rerun recording to a viewer ucr3 started (a
web viewer without a display, whose page is printed once it serves), or prints its iterations
read back from the MCAP file with mcap's own reader."""

import os
import struct
import sys

import pandas as pd
from mcap.exceptions import McapError

from ..io.files import PathLike, quoted
from ..kinds import registry
from ..tracking.mcap_sink import MCAP_NAME, read_mcap
from ..tracking.rerun_sink import RRD_NAME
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
    """``ucr3 replay``: send the recording to a rerun viewer ucr3 started (:mod:`~pipeline.tracking.viewers`:
    the running one, else a new one, native with a display and web without, in a process group of
    its own on free ports, its page answering before its URL is printed); with ``mcap`` return the
    iteration table from the MCAP file; with ``open_viewer`` False only where the recording is."""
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
    if not open_viewer:
        return f"the recording of run {row.run_id} is {rrd} (rerun {rrd.name} opens it; ucr3 replay {row.run_id} starts a viewer and sends it)"
    from ..tracking import viewers

    known = {v.pid for v in viewers.running()}
    viewer = viewers.start(has_display())  # one ucr3 started that still runs, else a new one on free ports
    viewers.send(rrd, row.run_id, viewer)
    which = "the viewer ucr3 started before" if viewer.pid in known else "a new rerun viewer"
    where = (
        f"open {viewer.web_url} in a browser (from another machine through an SSH tunnel of ports {viewer.web_port} and {viewer.port})"
        if viewer.web_url
        else "its window"
    )
    return f"sent {rrd} to {which} (pid {viewer.pid}): {where}; stop it with {viewer.stop_command()}"
