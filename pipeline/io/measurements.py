"""Measurement files and geometry files (the boundary of a real calibration).

Measurement file: CSV or Parquet, one row per measured pose, columns

=========================  ====================================================
``r1, r2, r3``             commanded limb lengths, mm
``x_E, y_E, z_E``          measured end-effector position, mm, base frame
``q0, q1, q2, q3``         measured orientation, unit quaternion (scalar first),
                           platform frame to base frame
=========================  ====================================================

Other columns are kept but not used. Quaternions must be unit within 1e-6
(they are renormalised to machine precision after the check).

Tracker file (``[calibration] frame = "tracker"``): CSV or Parquet in long format, one row per
target observation, as a laser tracker gives it (:func:`read_tracker_measurements`):

=========================  ====================================================
``pose``                   an id that groups the rows of one robot pose
``r1, r2, r3``             commanded limb lengths, mm (the same on every row of a pose)
``target``                 the target's name (a retro-reflector on the platform)
``x, y, z``                measured target position, mm, tracker frame
``q0, q1, q2, q3``         optional: a 6-DOF probe's measured orientation, unit
                           quaternion (scalar first), probe frame to tracker
                           frame; on every row of a probe, empty on the rows
                           of a target that reads positions only
``time``                   optional: the measurement's time stamp, s
=========================  ====================================================

Geometry file: JSON, ``Geometry.to_dict()`` plus provenance under ``"calibration"``.
"""

import functools
import hashlib
import json
import pathlib
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from ucr3core import UNIT_ATOL, Geometry, canonical_quaternion

from ..options import MAX_POSES
from .files import MAX_DEPTH, PathLike, atomic_path, is_regular, quoted, read_bounded, too_deep, write_text
from .jsonio import to_builtin

LENGTH_COLUMNS = ("r1", "r2", "r3")
POSE_COLUMNS = ("x_E", "y_E", "z_E", "q0", "q1", "q2", "q3")
COLUMNS = LENGTH_COLUMNS + POSE_COLUMNS


class MeasurementError(ValueError):
    """A measurement or geometry file that cannot be used; the message names the file."""


def read_table(
    path: PathLike, columns: tuple, what: str, required: tuple = (), note: str = "lengths in mm, unit quaternion q0..q3"
) -> tuple[dict, pd.DataFrame]:
    """The finite numeric ``columns`` of a CSV or Parquet file: ``({column: (N,)}, frame)``;
    MeasurementError naming the file, the column and the row otherwise (a missing column of
    ``columns`` or ``required`` named with the file's expected columns and ``note``)."""
    path = pathlib.Path(path)
    if not path.exists():
        raise MeasurementError(f"{path}: no such {what} file")
    if not is_regular(path):  # told before opening: a FIFO would block, /dev/zero never end
        raise MeasurementError(f"{path}: not a regular file (a FIFO, a device or a folder); expected a {what} file (.csv or .parquet)")
    size = path.stat().st_size
    if size > MAX_MEASUREMENT_BYTES:
        limit = MAX_MEASUREMENT_BYTES / 1024**3
        raise MeasurementError(
            f"{path}: {size / 1024**3:.1f} GiB, more than the {limit:.0f} GiB a {what} file may hold (MAX_MEASUREMENT_BYTES): refused unread"
        )
    suffix = path.suffix.lower()
    try:
        if suffix == ".csv":
            frame = pd.read_csv(path)
        elif suffix in (".parquet", ".pq"):
            frame = pd.read_parquet(path)
        else:
            raise MeasurementError(f"{path}: unknown {what} format {suffix!r}; expected .csv or .parquet")
    except MeasurementError:
        raise
    except Exception as exc:  # pandas / pyarrow parse errors
        raise MeasurementError(f"{path}: cannot be read as {suffix[1:]}: {exc}") from exc
    _check_header(path, _header(path, suffix, frame))
    expected = list(required or columns)
    missing = [c for c in expected if c not in frame.columns]
    if missing:
        raise MeasurementError(f"{path}: missing column(s) {missing}; expected {expected} ({note})")
    if len(frame) == 0:
        raise MeasurementError(f"{path}: holds no {what} rows")
    data = {}
    for c in columns:
        values = pd.to_numeric(frame[c], errors="coerce").to_numpy(dtype=float)
        bad = ~np.isfinite(values)
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raw = frame[c].iloc[row]
            raw = raw.item() if isinstance(raw, np.generic) else raw
            raise MeasurementError(f"{path}: column {c!r} row {row + 1} must be a finite number; got {quoted(raw)}")
        data[c] = values
    return data, frame


def _header(path: pathlib.Path, suffix: str, frame: pd.DataFrame) -> list[str]:
    """The column names as the file has them (pandas renames a repeated CSV name ``x.1``)."""
    if suffix != ".csv":
        import pyarrow.parquet as pq

        return list(pq.read_schema(path).names) if suffix in (".parquet", ".pq") else list(frame.columns)
    import csv

    with open(path, newline="", encoding="utf-8-sig", errors="replace") as f:
        return next(csv.reader(f), [])


#: The columns that make a measurement file a tracker file (long format, one row per target observation).
TRACKER_KEY_COLUMNS = ("pose", "target", "x", "y", "z")


def measurement_frame(path: PathLike) -> str:
    """``"tracker"`` when the measurement file's header has the tracker columns
    (:data:`TRACKER_KEY_COLUMNS`), else ``"base"``: read from the header alone (a regular
    ``.csv`` or ``.parquet`` file; anything else is ``"base"``, whose reader then says why)."""
    path = pathlib.Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".parquet", ".pq") or not is_regular(path):
        return "base"
    try:
        names = set(_header(path, suffix, pd.DataFrame()))
    except Exception:  # unreadable: the reader of either frame says why
        return "base"
    return "tracker" if set(TRACKER_KEY_COLUMNS) <= names else "base"


def _check_header(path: pathlib.Path, names: list[str]) -> None:
    """MeasurementError for a column named twice (which one would be used?) or a column with
    no name (an index written by ``to_csv`` without ``index=False``: values of unknown meaning)."""
    seen: set = set()
    for i, name in enumerate(names):
        if name in seen:
            raise MeasurementError(f"{path}: the column {quoted(name)} appears twice (columns {names.index(name) + 1} and {i + 1}); give each column one name")
        seen.add(name)
        if not str(name).strip() or str(name).startswith("__index_level_"):
            raise MeasurementError(f"{path}: column {i + 1} has no name (an index written with the data? write the file with index=False, or name the column)")


def _unit_quaternions(path: PathLike, q: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
    """Quaternions (M, 4) of a file checked unit within :data:`UNIT_ATOL`, renormalised and made
    canonical; ``rows`` (M,) are their rows in the file (0-based; default 0..M-1), for the message."""
    with np.errstate(over="ignore", invalid="ignore"):  # huge components: |q| is inf, refused below
        norm = np.linalg.norm(q, axis=-1)
    bad = np.flatnonzero(np.abs(norm - 1) > UNIT_ATOL)
    if len(bad):
        row = int(bad[0] if rows is None else rows[bad[0]])
        raise MeasurementError(f"{path}: row {row + 1} has a non-unit quaternion (|q| = {norm[bad[0]]:.9g}); columns q0..q3 must be a unit quaternion")
    return canonical_quaternion(q / norm[:, None])


def _poses(path: PathLike, data: dict) -> np.ndarray:
    """The poses (N, 7) of the pose columns, quaternions checked unit and made canonical."""
    poses = np.stack([data[c] for c in POSE_COLUMNS], axis=-1)
    poses[:, 3:] = _unit_quaternions(path, poses[:, 3:])
    return poses


def read_measurements(path: PathLike) -> tuple[np.ndarray, np.ndarray, pd.DataFrame]:
    """Read a measurement file; returns ``(lengths (N, 3), poses (N, 7), frame)``.

    Raises
    ------
    MeasurementError
        Unknown extension, unreadable file, missing columns, non-numeric or
        non-finite values, non-positive lengths, non-unit quaternions; the
        message names the file, the column and the row.
    """
    note = (
        "lengths in mm, unit quaternion q0..q3; a laser tracker's file (pose, r1..r3, target, x, y, z) calibrates with "
        "[calibration] frame = 'tracker' and its targets: ucr3 run a config like experiments/tracker_calibration.toml"
    )
    data, frame = read_table(path, COLUMNS, "measurement", note=note)
    lengths = np.stack([data[c] for c in LENGTH_COLUMNS], axis=-1)
    if np.any(lengths <= 0):
        row, col = np.argwhere(lengths <= 0)[0]
        raise MeasurementError(f"{path}: column {LENGTH_COLUMNS[col]!r} row {row + 1} must be a positive length in mm; got {lengths[row, col]}")
    return lengths, _poses(path, data), frame


def _write_table(path: PathLike, frame: pd.DataFrame, extra: dict[str, ArrayLike] | None) -> pathlib.Path:
    """``frame`` with the ``extra`` columns, as CSV (every digit) or Parquet by extension, atomically."""
    for k, v in (extra or {}).items():
        frame[k] = v
    path = pathlib.Path(path)
    with atomic_path(path) as tmp:
        if path.suffix.lower() in (".parquet", ".pq"):
            frame.to_parquet(tmp, index=False)
        else:
            frame.to_csv(tmp, index=False, float_format="%.17g")
    return path


TRACKER_COLUMNS = ("pose", *LENGTH_COLUMNS, "target", "x", "y", "z")
#: The longest pose id or target name of a tracker file, characters.
MAX_ID_CHARS = 100


@dataclass(frozen=True)
class TrackerData:
    """A tracker file's observations: ``lengths`` (N, 3) mm of the N poses (``poses``: their ids,
    in the order first seen), and per row (R) ``pose_index``, ``target_index`` (into ``targets``,
    sorted names) and ``points`` (R, 3) mm, tracker frame; ``probes``: the targets that read
    their orientation too, and ``orientations`` (R, 4): unit quaternions on their rows, nan on
    the others (None without probes)."""

    lengths: np.ndarray
    poses: tuple
    targets: tuple
    pose_index: np.ndarray
    target_index: np.ndarray
    points: np.ndarray
    probes: tuple = ()
    orientations: np.ndarray | None = None


def read_tracker_measurements(path: PathLike) -> TrackerData:
    """Read a tracker file (module docstring, long format).

    Raises
    ------
    MeasurementError
        What :func:`read_measurements` refuses, and: a row without a pose id or a target name,
        a pose whose rows disagree on its commanded lengths, the same target twice at one pose,
        fewer than 4 distinct poses; the message names the file, the row and the column.
    """
    path = pathlib.Path(path)
    note = "one row per target observation, lengths and x, y, z in mm, tracker frame; a file of x_E .. q3 is a base-frame file: calibration.frame = 'base'"
    data, frame = read_table(path, (*LENGTH_COLUMNS, "x", "y", "z"), "tracker measurement", TRACKER_COLUMNS, note)
    for c in ("pose", "target"):
        names = frame[c].astype(str).str.strip()
        empty = frame[c].isna().to_numpy() | (names == "").to_numpy()
        if empty.any():
            raise MeasurementError(f"{path}: column {c!r} row {int(np.flatnonzero(empty)[0]) + 1} is empty; every row names its {c}")
        long = (names.str.len() > MAX_ID_CHARS).to_numpy()
        if long.any():
            row = int(np.flatnonzero(long)[0])
            raise MeasurementError(f"{path}: column {c!r} row {row + 1} is a name of {len(names.iloc[row])} characters; a {c} name has at most {MAX_ID_CHARS}")
    if "time" in frame.columns:  # a joined file's time stamps (s): numbers, or the join went wrong
        times = pd.to_numeric(frame["time"], errors="coerce").to_numpy(dtype=float)
        if not np.isfinite(times).all():
            row = int(np.flatnonzero(~np.isfinite(times))[0])
            raise MeasurementError(f"{path}: column 'time' row {row + 1} must be a finite number of seconds; got {quoted(frame['time'].iloc[row])}")
    lengths_rows = np.stack([data[c] for c in LENGTH_COLUMNS], axis=-1)
    if np.any(lengths_rows <= 0):
        row, col = np.argwhere(lengths_rows <= 0)[0]
        raise MeasurementError(f"{path}: column {LENGTH_COLUMNS[col]!r} row {row + 1} must be a positive length in mm; got {lengths_rows[row, col]}")
    pose_ids = frame["pose"].astype(str).str.strip().to_numpy()  # as the target names: ' P1' is P1
    poses, first, pose_index = np.unique(pose_ids, return_index=True, return_inverse=True)
    order = np.argsort(first)  # the poses in the order the file first gives them
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    pose_index = rank[pose_index]
    lengths = lengths_rows[first[order]]
    off = np.any(lengths_rows != lengths[pose_index], axis=1)
    if off.any():
        row = int(np.flatnonzero(off)[0])
        col = LENGTH_COLUMNS[int(np.flatnonzero(lengths_rows[row] != lengths[pose_index[row]])[0])]
        raise MeasurementError(
            f"{path}: column {col!r} row {row + 1} gives pose {quoted(pose_ids[row])} the length {lengths_rows[row][LENGTH_COLUMNS.index(col)]}, "
            f"another row of that pose {lengths[pose_index[row]][LENGTH_COLUMNS.index(col)]}; a pose has one set of commanded lengths"
        )
    target_names = frame["target"].astype(str).str.strip().to_numpy()
    targets, target_index = np.unique(target_names, return_inverse=True)
    pair = pose_index * len(targets) + target_index
    _, first_pair, counts = np.unique(pair, return_index=True, return_counts=True)
    if np.any(counts > 1):
        twice = pair == pair[first_pair[np.flatnonzero(counts > 1)[0]]]
        rows = np.flatnonzero(twice)[:2] + 1
        raise MeasurementError(
            f"{path}: rows {rows[0]} and {rows[1]} both measure target {quoted(target_names[rows[0] - 1])} at pose {quoted(pose_ids[rows[0] - 1])}"
        )
    if len(poses) < 4:
        raise MeasurementError(f"{path}: holds {len(poses)} distinct pose(s) (column 'pose'); a calibration needs at least 4")
    points = np.stack([data[c] for c in ("x", "y", "z")], axis=-1)
    probes, orientations = _probe_orientations(path, frame, tuple(targets), target_index)
    return TrackerData(lengths, tuple(poses[order]), tuple(targets), pose_index.astype(np.int64), target_index.astype(np.int64), points, probes, orientations)


def _probe_orientations(path: pathlib.Path, frame: pd.DataFrame, targets: tuple, target_index: np.ndarray) -> tuple[tuple, np.ndarray | None]:
    """The 6-DOF probes of a tracker file (the targets whose rows give q0..q3) and their
    orientations (R, 4), checked: all four or none on a row, every row of a probe, unit."""
    given = [c for c in POSE_COLUMNS[3:] if c in frame.columns]
    if not given:
        return (), None
    if len(given) < 4:
        absent = [c for c in POSE_COLUMNS[3:] if c not in given]
        raise MeasurementError(f"{path}: has column(s) {given} of a 6-DOF probe's orientation but not {absent}; give all of q0..q3")
    q = np.stack([pd.to_numeric(frame[c], errors="coerce").to_numpy(dtype=float) for c in POSE_COLUMNS[3:]], axis=-1)
    blank = np.stack([frame[c].isna().to_numpy() | (frame[c].astype(str).str.strip() == "").to_numpy() for c in POSE_COLUMNS[3:]], axis=-1)
    bad = ~np.isfinite(q) & ~blank
    if bad.any():
        row, col = np.argwhere(bad)[0]
        name = POSE_COLUMNS[3 + col]
        raise MeasurementError(f"{path}: column {name!r} row {row + 1} must be a finite number or empty; got {quoted(frame[name].iloc[row])}")
    some = blank.any(axis=1) & ~blank.all(axis=1)
    if some.any():
        row = int(np.flatnonzero(some)[0])
        gives, lacks = [c for c, b in zip(POSE_COLUMNS[3:], blank[row]) if not b], [c for c, b in zip(POSE_COLUMNS[3:], blank[row]) if b]
        raise MeasurementError(f"{path}: row {row + 1} gives {gives} but not {lacks}; a 6-DOF probe's row gives all of q0..q3, a position-only row none")
    has = ~blank[:, 0]
    probe = np.zeros(len(targets), bool)
    probe[np.unique(target_index[has])] = True
    missing = probe[target_index] & ~has
    if missing.any():
        row = int(np.flatnonzero(missing)[0])
        first = int(np.flatnonzero(has & (target_index == target_index[row]))[0])
        raise MeasurementError(
            f"{path}: row {row + 1} gives target {quoted(targets[target_index[row]])} no orientation (columns q0..q3 empty), row {first + 1} does; "
            "a 6-DOF probe gives its orientation on every row"
        )
    if not has.any():
        return (), None
    q[has] = _unit_quaternions(path, q[has], np.flatnonzero(has))
    q[~has] = np.nan
    return tuple(t for t, p in zip(targets, probe) if p), q


def write_tracker_measurements(path: PathLike, data: TrackerData, extra: dict[str, ArrayLike] | None = None) -> pathlib.Path:
    """Write a tracker file (CSV or Parquet by extension), atomically: one row per observation."""
    frame = pd.DataFrame(
        {
            "pose": np.asarray(data.poses)[data.pose_index],
            **{c: data.lengths[data.pose_index, i] for i, c in enumerate(LENGTH_COLUMNS)},
            "target": np.asarray(data.targets)[data.target_index],
            **{c: data.points[:, i] for i, c in enumerate("xyz")},
            **({c: data.orientations[:, i] for i, c in enumerate(POSE_COLUMNS[3:])} if data.orientations is not None else {}),
        }
    )
    return _write_table(path, frame, extra)


def read_task_poses(path: PathLike) -> np.ndarray:
    """Read a task pose file (CSV or Parquet, columns ``x_E, y_E, z_E, q0, q1, q2, q3``: mm,
    base frame, and the unit quaternion of the platform, the convention of the measurement
    file; other columns are ignored); returns the poses (M, 7).

    Raises
    ------
    MeasurementError
        As :func:`read_measurements`, naming the file, the column and the row.
    """
    data, _ = read_table(path, POSE_COLUMNS, "task pose")
    if len(data["x_E"]) > MAX_POSES:
        raise MeasurementError(f"{path}: {len(data['x_E'])} task poses, more than the {MAX_POSES} a workspace may hold (as workspace.n_poses)")
    return _poses(path, data)


#: The largest files a config may reference, bytes (a measurement file of 520,000 poses is about 100 MB).
MAX_MEASUREMENT_BYTES = 2 * 1024**3
MAX_GEOMETRY_BYTES = 16 * 1024**2


@functools.lru_cache(maxsize=64)
def _digest(path: str, size: int, mtime_ns: int, kind: str) -> str:
    # checked: a file that cannot be used is refused when the config is loaded
    readers = {"measurement": read_measurements, "tracker measurement": read_tracker_measurements, "geometry": load_geometry, "task pose": read_task_poses}
    readers[kind](path)
    return hashlib.sha256(pathlib.Path(path).read_bytes()).hexdigest()


def _checked_digest(path: PathLike, kind: str, limit: int) -> str:
    path = pathlib.Path(path)
    try:
        st = path.stat()
    except OSError:
        raise MeasurementError(f"{path}: no such {kind} file") from None
    if not path.is_file():
        raise MeasurementError(f"{path}: not a regular file (a {kind} file is expected)")
    if st.st_size > limit:
        raise MeasurementError(f"{path}: {st.st_size} bytes, more than the {limit} a {kind} file may have")
    return _digest(str(path), st.st_size, st.st_mtime_ns, kind)


def measurement_digest(path: PathLike) -> str:
    """The SHA-256 of a measurement file that :func:`read_measurements` accepts (a regular
    file of at most MAX_MEASUREMENT_BYTES; checked once per file version: cached by size
    and modification time); MeasurementError otherwise."""
    return _checked_digest(path, "measurement", MAX_MEASUREMENT_BYTES)


def tracker_digest(path: PathLike) -> str:
    """The SHA-256 of a tracker file that :func:`read_tracker_measurements` accepts (a regular
    file of at most MAX_MEASUREMENT_BYTES); MeasurementError otherwise."""
    return _checked_digest(path, "tracker measurement", MAX_MEASUREMENT_BYTES)


def pose_file_digest(path: PathLike) -> str:
    """The SHA-256 of a task pose file that :func:`read_task_poses` accepts (a regular file of
    at most MAX_MEASUREMENT_BYTES); MeasurementError otherwise."""
    return _checked_digest(path, "task pose", MAX_MEASUREMENT_BYTES)


def geometry_digest(path: PathLike) -> str:
    """The SHA-256 of a geometry file that :func:`load_geometry` accepts (a regular file of
    at most MAX_GEOMETRY_BYTES); MeasurementError otherwise."""
    return _checked_digest(path, "geometry", MAX_GEOMETRY_BYTES)


def write_measurements(path: PathLike, lengths: ArrayLike, poses: ArrayLike, extra: dict[str, ArrayLike] | None = None) -> pathlib.Path:
    """Write a measurement file (CSV or Parquet by extension), atomically."""
    frame = pd.DataFrame(np.c_[lengths, poses], columns=list(COLUMNS))
    return _write_table(path, frame, extra)


def write_geometry(path: PathLike, geometry: Geometry, provenance: dict | None = None) -> pathlib.Path:
    """Write a geometry file (JSON) that :func:`load_geometry` reads back exactly."""
    data = geometry.to_dict()
    if provenance:
        data["calibration"] = provenance
    write_text(path, json.dumps(data, indent=2, sort_keys=False, default=to_builtin) + "\n")
    return pathlib.Path(path)


def is_written_geometry(path: PathLike) -> bool:
    """Whether ``path`` is a geometry file that ``ucr3 calibrate`` wrote (a JSON object of at most
    MAX_GEOMETRY_BYTES with its ``"calibration"`` provenance): one that it may replace."""
    path = pathlib.Path(path)
    try:
        if not path.is_file() or path.stat().st_size > MAX_GEOMETRY_BYTES:
            return False
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        return False
    return isinstance(data, dict) and isinstance(data.get("calibration"), dict)


def load_geometry(path: PathLike) -> Geometry:
    """Read a geometry file written by :func:`write_geometry` (or a calibration)."""
    path = pathlib.Path(path)
    try:
        raw = read_bounded(path, MAX_GEOMETRY_BYTES)
        if raw is None:
            raise MeasurementError(f"{path}: more than the {MAX_GEOMETRY_BYTES} bytes a geometry file may have")
        data = json.loads(raw.decode("utf-8"))
    except FileNotFoundError:
        raise MeasurementError(f"{path}: no such geometry file") from None
    except json.JSONDecodeError as exc:
        raise MeasurementError(f"{path}: not a JSON geometry file: {exc}") from None
    except RecursionError:
        raise MeasurementError(f"{path}: not a geometry file: objects or arrays nested more than {MAX_DEPTH} deep") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MeasurementError(f"{path}: cannot be read as a JSON geometry file: {exc}") from None
    deep = too_deep(data)
    if deep:
        raise MeasurementError(f"{path}: not a geometry file: {quoted(deep)} nests objects or arrays more than {MAX_DEPTH} deep")
    if not isinstance(data, dict):
        raise MeasurementError(f'{path}: not a JSON geometry file: expected an object {{"eta": ..., "errors": ...}}, got {type(data).__name__}')
    data.pop("calibration", None)
    try:
        geometry = Geometry.from_dict(data)
    except (TypeError, ValueError, KeyError, AttributeError) as exc:
        raise MeasurementError(f"{path}: not a valid geometry: {exc}") from None
    values = np.array([geometry.eta, geometry.platform_radius, geometry.end_effector_length, *geometry.errors], dtype=float)
    if not np.all(np.isfinite(values)):
        raise MeasurementError(f"{path}: not a valid geometry: non-finite values (eta, radii, lengths and errors must be finite)")
    return geometry
