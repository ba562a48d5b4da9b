"""Comparison of runs: ``ucr3 compare``.

A table of runs side by side, PNG plots against a swept key, and one merged
recording (rerun's own reader and writer) that puts each run's chunks under
``/runs/<run id>/...`` so the viewer overlays their series.
"""

import pathlib
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ucr3core import PARAM_NAMES
from ucr3core.constants import parameter_limb, parameter_part

from ..io.files import PathLike, atomic_path, write_frame_csv
from ..io.jsonio import read_json
from ..tracking.rerun_sink import RRD_NAME, rrd_verify
from ..tracking.store import RESULT_NAME, load_table
from . import figures
from .queries import find_run

DEFAULT_METRIC = {"tolerance": "position_p95", "sensitivity": "mean_eq19_std", "calibration": "after_rms_position"}


def _slug(text):
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text)


def merge_recordings(run_dirs, out_path, recording_id):
    """One ``.rrd`` with each run's chunks under ``/runs/<run id>/...`` (rerun's own reader and writer)."""
    import rerun as rr
    import rerun.chunk as rc

    out_path = pathlib.Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out_path) as tmp:
        rec = rr.RecordingStream("ucr3", recording_id=recording_id, send_properties=False)
        rec.set_log_time_enabled(False)
        rec.set_log_tick_enabled(False)
        rec.save(str(tmp))
        try:
            rec.send_recording_name(f"comparison of {len(run_dirs)} runs")
            for run_id, run_dir in run_dirs:
                chunks = [c.with_entity_path(f"/runs/{run_id}{c.entity_path}") for c in rc.RrdReader(str(pathlib.Path(run_dir) / RRD_NAME)).store().stream()]
                rec.send_chunks(chunks)
            rec.flush()
        finally:
            rec.disconnect()
    if not rrd_verify(out_path):
        raise RuntimeError(f"the merged recording {out_path} does not pass 'rerun rrd verify'")
    return out_path


@dataclass(frozen=True)
class Comparison:
    """What :func:`compare` made.

    Attributes
    ----------
    table : pandas.DataFrame
        The runs side by side: run id, swept parameters, seed, metrics.
    files : list of pathlib.Path
        The table (CSV), the merged recording and the PNG plots, as written.
    key : str or None
        The ``param_`` column compared against.
    """

    table: pd.DataFrame
    files: list[pathlib.Path]
    key: str | None


def compare(
    logs_root: PathLike,
    runs: Sequence[str] | None = None,
    campaign: str | None = None,
    by: str | None = None,
    metric: str | None = None,
    out: PathLike | None = None,
) -> Comparison:
    """``ucr3 compare``: a table of runs side by side, a merged recording and PNG plots.

    Either ``runs`` (run ids) or ``campaign`` (all its complete runs); ``by`` is
    the dotted key (or ``param_`` column) to compare against.
    """
    logs_root = pathlib.Path(logs_root)
    if campaign:
        table = load_table(logs_root, campaign)
        table = table[table["status"] == "complete"].copy()
        if table.empty:
            raise ValueError(f"campaign {campaign!r} has no complete run to compare")
        rows = [(r, logs_root / campaign / r) for r in table["run_id"]]
        out = pathlib.Path(out) if out else logs_root / campaign / "compare"
        label = campaign
    elif runs:
        found = [find_run(logs_root, r) for r in runs]
        data = []
        for row in found:
            result = read_json(pathlib.Path(row["path"]) / RESULT_NAME) or {}
            data.append({"run_id": row["run_id"], "campaign": row["campaign"], "kind": row["kind"],
                         **{f"param_{k}": v for k, v in row["params"].items()}, "seed": row["seed"], **result.get("metrics", {})})
        table = pd.DataFrame(data)
        rows = [(row["run_id"], pathlib.Path(row["path"])) for row in found]
        out = pathlib.Path(out) if out else logs_root / "compare"
        label = "runs"
    else:
        raise ValueError("give run ids or --campaign NAME")
    key = None
    if by:
        key = by if by.startswith("param_") else f"param_{by}"
        if key not in table.columns:
            if by != "seed":
                params = [c[len("param_"):] for c in table.columns if c.startswith("param_")]
                raise ValueError(f"The '--by' option must be one of the swept keys {params} (or 'seed'); got {by!r}")
            key = "seed"
    files = []
    name = _slug(f"{label}_by_{by}" if by else label)
    cols = [c for c in table.columns if c.startswith("param_")] + ["seed"]
    metric_cols = [c for c in table.columns if c not in cols and c not in ("run_id", "status", "campaign", "kind")]
    side = table[["run_id", *cols, *metric_cols]]
    if key:
        side = side.sort_values([key, "seed"], kind="stable")
    csv = out / f"{name}.csv"
    write_frame_csv(csv, side, index=False)
    files.append(csv)
    merged = merge_recordings(rows, out / f"{name}.rrd", recording_id=f"compare-{name}")
    files.append(merged)
    plots = []
    if key:
        plots = _plots(table, key, metric, out, name)
        files.extend(plots)
    return Comparison(side, files, key)


def _numeric(table, col):
    return pd.to_numeric(table[col], errors="coerce")


def _plots(table, key, metric, out, name):
    """PNG plots against ``key``: the chosen metric; for sensitivity runs the 23
    shares (Fig. 4) and the workspace volume; for tolerance runs the percentiles."""
    paths = []
    x_label = key[len("param_"):]
    if "kind" in table.columns:
        kinds = table["kind"]
    else:
        kinds = pd.Series([None] * len(table), index=table.index)
    kind_of = {k: table[kinds == k] if k is not None else table for k in kinds.unique()}
    for kind, sub in kind_of.items():
        sub = sub.dropna(axis=1, how="all").copy()  # columns of the other kind of run
        sub["_x"] = _numeric(sub, key)
        if sub["_x"].isna().all():
            continue
        grouped = sub.groupby("_x")
        x = np.array(sorted(grouped.groups))
        tag = f"_{kind}" if kind else ""
        chosen = metric or DEFAULT_METRIC.get(kind) or next((m for m in DEFAULT_METRIC.values() if m in sub.columns), None)
        if chosen and chosen in sub.columns and _numeric(sub, chosen).notna().any():
            series = {chosen: grouped[chosen].mean().reindex(x).to_numpy(dtype=float)}
            path = out / f"{name}{tag}_{_slug(chosen)}.png"
            figures.line_chart(path, x, series, x_label, chosen, f"{chosen} against {x_label} (mean over seeds)")
            paths.append(path)
        shares = [f"share_{n}" for n in PARAM_NAMES if f"share_{n}" in sub.columns]
        if len(shares) == len(PARAM_NAMES):
            series = {c[len("share_"):]: 100 * grouped[c].mean().reindex(x).to_numpy(dtype=float) for c in shares}
            path = out / f"{name}{tag}_shares.png"
            figures.line_chart(path, x, series, x_label, "share / %", f"sensitivity shares against {x_label} ({kind or 'runs'})",
                               group_of=parameter_part, style_of=parameter_limb)
            paths.append(path)
        if "volume" in sub.columns and kind != "tolerance":
            path = out / f"{name}{tag}_volume.png"
            figures.line_chart(path, x, {"workspace volume / mm": grouped["volume"].mean().reindex(x).to_numpy(dtype=float)}, x_label, "volume in (z_E, q1, q2) / mm", f"workspace volume against {x_label}")
            paths.append(path)
        if "p_no_assembly" in sub.columns and _numeric(sub, "p_no_assembly").notna().any():
            path = out / f"{name}{tag}_p_no_assembly.png"
            figures.line_chart(path, x, {"does not assemble / %": 100 * grouped["p_no_assembly"].mean().reindex(x).to_numpy(dtype=float)}, x_label,
                               "robots that cannot reach the pose / %", f"fraction of (robot, pose) pairs that do not assemble against {x_label}")
            paths.append(path)
        pct = [c for c in ("position_p50", "position_p95", "position_p99") if c in sub.columns]
        if pct:
            path = out / f"{name}{tag}_percentiles.png"
            figures.line_chart(path, x, {c: grouped[c].mean().reindex(x).to_numpy(dtype=float) for c in pct}, x_label, "position error / mm", f"Monte Carlo position error percentiles against {x_label}")
            paths.append(path)
    return paths
