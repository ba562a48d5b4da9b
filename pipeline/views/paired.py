"""Paired differences of designs for ``ucr3 compare``: each design minus a baseline design,
with the 95 % interval of the difference.

A comparison line holds the runs of one combination of the other swept keys and one seed,
one run per value of the x key. Each run's statistic is recomputed over the poses **every
design of the line reaches** (its kept (sample, pose) errors restricted to the common
candidate indices, :class:`ucr3core.ErrorRows`), with its leave-one-group-out values;
the difference from the baseline's gets

* when the two runs share their random streams (common random numbers, the same seed:
  the same error samples and candidates, so the same groups), the interval of the paired
  difference, the jackknife of the row-wise differences (:func:`ucr3core.paired_interval`);
* otherwise (independent streams) the interval of a difference of independent estimates,
  ``sqrt(se_a^2 + se_b^2)``.

A run that kept no errors (a study above ``KEEP_ERRORS_UP_TO`` solves) is paired over its
own poses from its stored leave-one-group-out values, and the frame says so (``over``).
Over several seeds the differences are averaged and their standard errors combined as
independent (the seeds are independent replicates).
"""

import pathlib
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ucr3core import STATISTICS, ErrorRows, Layout, jackknife_se, t_half_width

from ..io.jsonio import read_json
from ..tracking.store import ARRAYS_NAME, CONFIG_NAME

#: The columns :func:`paired_differences` adds to a comparison's plotted values.
COLUMNS = ("diff", "diff_ci_low", "diff_ci_high", "distinguishable", "paired", "over", "n_common_poses", "n_common_poses_max", "n_seeds_paired", "n_poses_lost")


@dataclass(frozen=True)
class RunData:
    """What a paired difference needs of a run: its stream, its poses and its errors."""

    stream: tuple  # (common random numbers, seed entropy, spawn key)
    pose_index: np.ndarray
    task: str | None  # the SHA-256 of the task pose file it was scored on (the poses are the population), or None
    errors: dict  # {"position": (N, M), "orientation": (N, M)} float32, NaN left out; may be empty
    replicates: dict  # {statistic name: (1 + G + H,)} over its own poses
    sorted_errors: dict = field(default_factory=dict, compare=False, repr=False)  # {(magnitude, common poses): ErrorRows}, made once

    @classmethod
    def load(cls, folder: pathlib.Path) -> "RunData | None":
        """The run's data, or None when it kept none (another kind, an older run)."""
        try:
            cfg = read_json(folder / CONFIG_NAME)
            if not isinstance(cfg, dict):
                return None
            with np.load(folder / ARRAYS_NAME) as f:
                if "pose_index" not in f.files or "replicates" not in f.files:
                    return None
                errors = {k[: -len("_errors")]: f[k] for k in f.files if k.endswith("_errors")}
                replicates = dict(zip(f["replicate_names"].tolist(), f["replicates"].T))
                pose_index = f["pose_index"]
        except (OSError, ValueError, KeyError):
            return None
        stream = (bool(cfg.get("common_random_numbers")), tuple(cfg.get("seed_entropy") or ()), tuple(cfg.get("spawn_key") or ()))
        task = ((cfg.get("config") or {}).get("workspace") or {}).get("poses_sha256")
        return cls(stream, pose_index, task, errors, replicates)


def _split(metric):
    """``("position", "p95")`` for ``position_p95``; None for a metric without per-pair errors."""
    magnitude, _, statistic = metric.partition("_")
    return (magnitude, statistic) if magnitude in ("position", "orientation") and statistic in STATISTICS else None


class _Line:
    """The runs of one comparison line (one seed) with their baseline and common candidates, and
    each run's statistics over those candidates, computed once (each run's kept errors sorted
    once per magnitude: :class:`ucr3core.ErrorRows`) however many differences read them."""

    def __init__(self, runs: dict, base: RunData, common: np.ndarray | None):
        self.runs, self.base, self.common = runs, base, common
        self._rows: dict = {}

    def rows(self, run: RunData, metric: str):
        """The statistic's rows of one run over the common candidates (or its own poses), and which."""
        key = (id(run), metric)
        if key not in self._rows:
            self._rows[key] = self._compute(run, metric)
        return self._rows[key]

    def _compute(self, run, metric):
        split = _split(metric)
        if self.common is not None and split and split[0] in run.errors:
            key = (split[0], self.common.tobytes())
            if key not in run.sorted_errors:  # kept on the run: every plot of a comparison reads the same
                keep = np.isin(run.pose_index, self.common)
                run.sorted_errors[key] = ErrorRows(run.errors[split[0]][:, keep], run.pose_index[keep])
            return run.sorted_errors[key].rows(split[1]), "common poses"
        rows = run.replicates.get(metric)
        return (None, "") if rows is None else (np.asarray(rows, dtype=float), "own poses")

    def difference(self, a: RunData, metric: str):
        """``(difference, se, df, paired, over)`` of ``a`` minus the baseline."""
        b = self.base
        (ra, over_a), (rb, over_b) = self.rows(a, metric), self.rows(b, metric)
        if ra is None or rb is None:
            return None
        layout = Layout()
        pose_variance = not (a.task and b.task)
        paired = a.stream == b.stream and a.stream[0]
        if paired:
            se, df = jackknife_se(ra - rb, layout, pose_variance)
        else:  # independent estimates
            (se_a, df_a), (se_b, df_b) = jackknife_se(ra, layout, pose_variance), jackknife_se(rb, layout, pose_variance)
            se, df = _combined(np.array([se_a[0], se_b[0]]), np.array([df_a[0], df_b[0]]))
            se, df = np.array([se]), np.array([df])
        return float(ra[0] - rb[0]), float(se[0]), float(df[0]), bool(paired), over_a if over_a == over_b else "own poses"


def _combined(se, df):
    """The standard error of a sum of independent estimates with standard errors ``se`` and
    its Welch-Satterthwaite degrees of freedom."""
    var = np.sum(se**2)
    welch = np.sum(np.divide(se**4, df, out=np.zeros_like(se), where=np.isfinite(df) & (df > 0)))
    return float(np.sqrt(var)), float(var * var / welch) if welch > 0 else float("inf")


def load_runs(table: pd.DataFrame, folders: dict) -> dict:
    """``{run id: RunData or None}`` of the table's runs (``folders``: run id to run folder), to
    load once for every :func:`paired_differences` of a comparison."""
    return {r: RunData.load(pathlib.Path(folders[r])) for r in table["run_id"] if r in folders}


def paired_differences(table: pd.DataFrame, key: str, columns, baseline, folders: dict, data: dict | None = None) -> pd.DataFrame:
    """The difference of each design from the ``baseline`` value of ``key``, per series
    (``columns``) and combination of the other swept keys, averaged over seeds, with its
    95 % interval: one row per (x, other keys, series) with :data:`COLUMNS` (module docstring).

    ``folders`` maps run ids to run folders; runs without data are left out. ``data``: the runs
    as :func:`load_runs` gives them (loaded here when None), which keep their sorted errors for
    the next call.
    """
    others = [c for c in table.columns if c.startswith("param_") and c != key and table[c].nunique(dropna=False) > 1]
    data = load_runs(table, folders) if data is None else data
    out = []
    for combo, sub in table.groupby(others, dropna=False, sort=True) if others else [((), table)]:
        combo = combo if isinstance(combo, tuple) else (combo,)
        per_seed = []
        for _, line in sub.groupby("seed", sort=True):
            found = {x: data.get(r) for x, r in zip(line[key], line["run_id"])}
            runs = {x: v for x, v in found.items() if v is not None}
            base = next((v for x, v in runs.items() if same_value(x, baseline)), None)
            if base is None or len(runs) < len(found):
                continue
            per_seed.append(_Line(runs, base, _common(list(runs.values()))))
        for col in columns:
            for x in sorted({x for line in per_seed for x in line.runs}, key=order_key):
                diffs = [line.difference(line.runs[x], col) for line in per_seed if x in line.runs]
                diffs = [d for d in diffs if d is not None]
                if not diffs:
                    continue
                d = np.mean([v[0] for v in diffs])
                se, df = _combined(np.array([v[1] for v in diffs]), np.array([v[2] for v in diffs]))
                se /= len(diffs)  # the mean over the seeds
                half = float(t_half_width(se, df)) if se > 0 else 0.0
                counts = [len(line.common) for line in per_seed if line.common is not None and x in line.runs]
                n_common, n_common_max = min(counts, default=0), max(counts, default=0)
                lost = max((len(line.runs[x].pose_index) - len(line.common) for line in per_seed if x in line.runs and line.common is not None), default=0)
                out.append(
                    {
                        key: x,
                        **dict(zip(others, combo)),
                        "series": col,
                        "diff": d,
                        "diff_ci_low": d - half,
                        "diff_ci_high": d + half,
                        "distinguishable": bool(np.isfinite(half) and abs(d) > half),
                        "paired": all(v[3] for v in diffs),
                        "over": diffs[0][4],
                        "n_common_poses": n_common,
                        "n_common_poses_max": n_common_max,
                        "n_seeds_paired": len(diffs),
                        "n_poses_lost": lost,
                    }
                )
    return pd.DataFrame(out, columns=[key, *others, "series", *COLUMNS])


def _common(runs: list) -> np.ndarray | None:
    """The candidate indices every run reaches, when the indices name the same poses in every
    run: all on one task file, or all on one shared stream (common random numbers, one seed);
    None otherwise (independent candidates: each run is paired over its own poses)."""
    if (runs[0].task and all(r.task == runs[0].task for r in runs)) or (all(r.stream == runs[0].stream for r in runs) and runs[0].stream[0]):
        common = runs[0].pose_index
        for r in runs[1:]:
            common = np.intersect1d(common, r.pose_index)
        return common
    return None


def common_poses_text(d: pd.DataFrame) -> str:
    """How many common poses rows of :func:`paired_differences` were scored on: ``136 poses`` (one
    seed), ``136 poses in each of 2 seeds``, or ``125-140 poses over 12 seeds`` (each seed its own
    candidates)."""
    lo, hi, seeds = int(d["n_common_poses"].min()), int(d["n_common_poses_max"].max()), int(d["n_seeds_paired"].max())
    if lo == hi:
        return f"{lo} poses" + (f" in each of {seeds} seeds" if seeds > 1 else "")
    return f"{lo}-{hi} poses over {seeds} seeds"


def same_value(x, baseline) -> bool:
    """Whether a swept value is ``baseline`` (numbers compared as numbers: ``"1.0"`` is 1)."""
    try:
        return bool(np.isclose(float(x), float(baseline), rtol=1e-12, atol=0.0))
    except (TypeError, ValueError):
        return str(x) == str(baseline)


def order_key(x):
    """The sort key of swept values: numbers by value, then the others as text."""
    try:
        return (0, float(x), "")
    except (TypeError, ValueError):
        return (1, 0.0, str(x))
