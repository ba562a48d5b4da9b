"""Joining a laser tracker's log to the controller's: ``ucr3 measurements join``.

A tracker logs target points with time stamps (``time`` s, ``target``, ``x, y, z`` mm, tracker
frame; ``q0..q3`` for a 6-DOF probe's orientation, kept); the robot's controller logs the commanded limb lengths with its own (``time`` s, ``r1,
r2, r3`` mm, optionally a ``pose`` id). Each tracker row takes the controller row nearest in time
within a tolerance (:func:`pandas.merge_asof`), and the result is the tracker file of
:func:`~pipeline.io.measurements.read_tracker_measurements` (long format, with ``time``). A
tracker row with no controller row within the tolerance is left out and reported, never dropped
silently: the summary counts them and ``OUT.unmatched.csv`` holds them.
"""

import pathlib
import re
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .files import PathLike, atomic_path, check_output, quoted
from .measurements import LENGTH_COLUMNS, MeasurementError, TrackerData, read_table, read_tracker_measurements, write_tracker_measurements

TRACKER_LOG = ("time", "target", "x", "y", "z")
#: A 6-DOF probe's orientation columns in a tracker log (optional; empty on position-only rows).
QUATERNION = ("q0", "q1", "q2", "q3")
CONTROLLER_LOG = ("time", *LENGTH_COLUMNS)


#: The longest duration text :func:`parse_seconds` reads (a duration needs a few digits).
MAX_DURATION_CHARS = 40
#: The largest match tolerance, s (a tracker and a controller log of one session share a clock).
MAX_TOLERANCE_S = 3600.0
#: The file types of a joined tracker file.
JOINED_SUFFIXES = (".csv", ".parquet", ".pq")


def parse_seconds(text: str, argument: str = "--tolerance") -> float:
    """A duration such as ``0.05s``, ``50ms`` or ``0.05`` (s), in s, positive and at most
    :data:`MAX_TOLERANCE_S`; ValueError naming ``argument``."""
    text = str(text)
    match = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*(s|ms|us)?\s*", text) if len(text) <= MAX_DURATION_CHARS else None
    if not match:
        raise ValueError(f"The '{argument}' option must be a duration such as 0.05s or 50ms; got {quoted(text)}")
    value = float(match.group(1)) * {"s": 1.0, "ms": 1e-3, "us": 1e-6, None: 1.0}[match.group(2)]
    if not 0 < value <= MAX_TOLERANCE_S:
        raise ValueError(f"The '{argument}' option must be a positive duration of at most {MAX_TOLERANCE_S:g} s; got {quoted(text)}")
    return value


@dataclass(frozen=True)
class JoinReport:
    """What :func:`join_logs` wrote: the tracker file, the matched and unmatched rows, the poses."""

    out: pathlib.Path
    unmatched_file: pathlib.Path | None
    n_rows: int
    n_matched: int
    n_unmatched: int
    n_poses: int
    first_unmatched: tuple  # tracker file rows (1-based), at most 10


def _unmatched_list(path: pathlib.Path) -> bool:
    """Whether ``path`` is an ``OUT.unmatched.csv`` as :func:`join_logs` writes it (a tracker
    log's columns with the 1-based ``row`` last): what it may replace or remove."""
    try:
        columns = list(pd.read_csv(path, nrows=0).columns)
    except (ValueError, OSError, UnicodeDecodeError):
        return False
    return bool(columns) and columns[-1] == "row" and set(TRACKER_LOG) <= set(columns)


def _joined(path: pathlib.Path) -> bool:
    """Whether ``path`` is a tracker file with time stamps: what :func:`join_logs` writes (it may replace one)."""
    try:
        read_tracker_measurements(path)
        return "time" in pd.read_csv(path, nrows=0).columns if path.suffix.lower() == ".csv" else "time" in pd.read_parquet(path).columns
    except (MeasurementError, ValueError, OSError):
        return False


def join_logs(tracker: PathLike, controller: PathLike, out: PathLike, tolerance_s: float, force: bool = False) -> JoinReport:
    """Match each tracker row to the controller row nearest in time within ``tolerance_s`` s and
    write the tracker file ``out`` (module docstring); MeasurementError naming the file, row and
    column for a log that cannot be used, before anything is written. An existing ``out`` is
    replaced only when it is a joined tracker file (or ``force``)."""
    tracker, controller, out = pathlib.Path(tracker), pathlib.Path(controller), pathlib.Path(out)
    if out.suffix.lower() not in JOINED_SUFFIXES:
        raise ValueError(f"The '--out' option must name a .csv or .parquet file; got {quoted(str(out))}")
    out = check_output(out, [tracker, controller], "--out", replaceable=_joined, force=force)
    sidecar = check_output(
        out.with_name(out.stem + ".unmatched.csv"), [tracker, controller, out], "--out (its OUT.unmatched.csv)", replaceable=_unmatched_list, force=force
    )
    t_data, t_frame = read_table(tracker, ("time", "x", "y", "z"), "tracker log", TRACKER_LOG, "time in s, x, y, z in mm, tracker frame")
    c_data, c_frame = read_table(controller, CONTROLLER_LOG, "controller log", note="time in s, commanded lengths in mm")
    empty = t_frame["target"].isna().to_numpy() | (t_frame["target"].astype(str).str.strip() == "").to_numpy()
    if empty.any():
        raise MeasurementError(f"{tracker}: column 'target' row {int(np.flatnonzero(empty)[0]) + 1} is empty; every row names its target")
    if np.any(np.diff(np.sort(c_data["time"])) == 0):
        t = np.sort(c_data["time"])
        raise MeasurementError(f"{controller}: two rows at time {t[np.flatnonzero(np.diff(t) == 0)[0]]!r} s; each controller row is one pose")
    left = pd.DataFrame({"time": t_data["time"], "row": np.arange(1, len(t_frame) + 1), "target": t_frame["target"].astype(str).str.strip().to_numpy()})
    for c in "xyz":
        left[c] = t_data[c]
    probe = all(q in t_frame.columns for q in QUATERNION)  # a 6-DOF probe's orientation, carried as it is (checked on reading the result)
    for q in QUATERNION if probe else ():
        left[q] = pd.to_numeric(t_frame[q], errors="coerce").to_numpy(dtype=float)
    right = pd.DataFrame({"time": c_data["time"], "controller_row": np.arange(1, len(c_frame) + 1), **{c: c_data[c] for c in LENGTH_COLUMNS}})
    if "pose" in c_frame.columns:
        right["pose"] = c_frame["pose"].astype(str).to_numpy()
    else:
        right["pose"] = [f"C{i:06d}" for i in right["controller_row"]]
    joined = pd.merge_asof(left.sort_values("time"), right.sort_values("time"), on="time", direction="nearest", tolerance=tolerance_s)
    joined = joined.sort_values("row")
    matched = joined["controller_row"].notna().to_numpy()
    if not matched.any():
        span = lambda t: f"{np.min(t):.6g} to {np.max(t):.6g} s"  # noqa: E731
        raise MeasurementError(
            f"{tracker}: none of its {len(left)} rows has a controller row within {tolerance_s:g} s (tracker times {span(left['time'])}, "
            f"controller times {span(right['time'])}): check that both logs count seconds on one clock, or take a larger --tolerance"
        )
    rows = joined[matched]
    twice = rows.duplicated(["pose", "target"], keep=False).to_numpy()
    if twice.any():
        a, b = rows[twice].sort_values(["pose", "target", "row"])["row"].to_numpy()[:2]
        raise MeasurementError(
            f"{tracker}: rows {a} and {b} measure the same target at the same controller pose within {tolerance_s:g} s; "
            "take a smaller --tolerance, or log one point per target and pose"
        )
    poses, pose_index = np.unique(rows["pose"].to_numpy(), return_inverse=True)
    targets, target_index = np.unique(rows["target"].to_numpy(), return_inverse=True)
    lengths = np.zeros((len(poses), 3))
    lengths[pose_index] = rows[list(LENGTH_COLUMNS)].to_numpy()
    orientations = rows[list(QUATERNION)].to_numpy() if probe else None
    probes = tuple(targets[np.unique(target_index[np.isfinite(orientations[:, 0])])]) if orientations is not None else ()
    data = TrackerData(lengths, tuple(poses), tuple(targets), pose_index, target_index, rows[["x", "y", "z"]].to_numpy(), probes, orientations)
    unmatched_file, unmatched_rows = None, np.flatnonzero(~matched) + 1  # joined is in the tracker file's row order
    with atomic_path(out, suffix=f".tmp{out.suffix}") as tmp:  # out replaced only by a file a calibration takes
        write_tracker_measurements(tmp, data, extra={"time": rows["time"].to_numpy()})
        try:
            read_tracker_measurements(tmp)
        except MeasurementError as exc:  # named as the file it would have been
            raise MeasurementError(f"{str(exc).replace(str(tmp), str(out))} (the joined rows; nothing written)") from None
    if len(unmatched_rows):
        unmatched_file = sidecar
        with atomic_path(sidecar) as tmp:
            t_frame[~matched].assign(row=unmatched_rows).to_csv(tmp, index=False)
    elif sidecar.exists():  # an earlier join's list: this one left nothing out
        sidecar.unlink()
    return JoinReport(out, unmatched_file, len(left), int(matched.sum()), len(unmatched_rows), len(poses), tuple(int(r) for r in unmatched_rows[:10]))
