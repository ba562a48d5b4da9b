"""``ucr3 calibrate``: calibration of a real robot from a measurement file
(:mod:`.measurements`), written as a geometry file with its provenance."""

import pathlib
from typing import TYPE_CHECKING, Any

import numpy as np

from ucr3core import Method

from .files import PathLike, check_output

if TYPE_CHECKING:
    from ucr3core import CalibrationResult

#: The solver of ``ucr3 calibrate`` and of calibration campaigns (Levenberg-Marquardt).
DEFAULT_METHOD: Method = "lm"
#: Below this many measured poses nothing is held out for validation.
MIN_POSES_FOR_HOLDOUT = 10


#: Fewest measured poses a calibration takes: 6 equations each for 21 identifiable parameters.
MIN_CALIBRATION_POSES = 4


def _rows(indices, limit=8):
    """``rows 3, 17 and 40`` (data rows of the file, counted from 1 as read_measurements does)."""
    rows = [str(int(i) + 1) for i in indices]
    shown = ", ".join(rows[:limit]) + (f" and {len(rows) - limit} more" if len(rows) > limit else "")
    return f"row{'s' if len(rows) > 1 else ''} {shown}"


def check_measurements(path, start, lengths, poses, fit=None, held=None) -> list[str]:
    """Refuse (MeasurementError) what cannot calibrate and return notes on what looks wrong,
    every row named by its row in the file ``path``:

    * fewer than MIN_CALIBRATION_POSES poses;
    * rows where the start geometry does not assemble at the commanded lengths (from the
      measured pose as the guess), with a hint when the positions look like metres or the
      quaternions scalar-last;
    * notes: identical rows; held-out rows equal to fitted rows (``fit``, ``held``: the
      split); a systematic offset (the mean position error of the start model in one axis
      above 1 mm and 3 standard deviations).
    """
    from ucr3core import forward_kinematics

    from .measurements import MeasurementError

    n = len(lengths)
    distinct = len(np.unique(lengths, axis=0))  # a pose is its commanded lengths: a pose measured again adds no equation of another kind
    if distinct < MIN_CALIBRATION_POSES:
        of = f" rows of {distinct} distinct pose{'s' if distinct != 1 else ''} (r1, r2, r3)" if distinct < n else f" pose{'s' if n != 1 else ''}"
        counted = f"{n} measured{of}"
        raise MeasurementError(
            f"{path}: {counted}; a calibration needs at least {MIN_CALIBRATION_POSES} distinct poses (6 equations each for the 21 identifiable parameters)"
        )
    model, ok = forward_kinematics(start, lengths, poses, branch="any")
    if not ok.all():
        hints = []
        if np.median(np.linalg.norm(poses[:, :3], axis=1)) < 10:
            hints.append("the positions look like metres: x_E, y_E, z_E are mm")
        if np.median(np.abs(poses[:, 3])) < np.median(np.abs(poses[:, 6])):
            hints.append("the quaternions look scalar-last: q0 is the scalar part")
        hint = "; ".join(hints) or "check r1..r3 (mm, commanded lengths) and the poses (mm; unit quaternion, scalar first; base frame)"
        raise MeasurementError(f"{path}: the start geometry does not assemble at {_rows(np.flatnonzero(~ok))} ({hint})")
    notes = []
    table = np.column_stack([lengths, poses])
    _, inverse, counts = np.unique(table, axis=0, return_inverse=True, return_counts=True)
    if (counts > 1).any():
        dup = np.flatnonzero(counts[inverse] > 1)
        notes.append(f"{path}: {_rows(dup)} repeat other rows exactly ({int((counts - 1).sum())} duplicates): they add no information")
        if fit is not None and held is not None and len(held):
            shared = np.intersect1d(inverse[fit], inverse[held])
            if len(shared):
                rows = np.flatnonzero(np.isin(inverse, shared) & np.isin(np.arange(n), held))
                notes.append(f"{path}: held-out {_rows(rows)} equal fitted rows: the held-out error is not independent of the fit")
    offset = poses[:, :3] - model[:, :3]
    mean, sd = offset.mean(axis=0), offset.std(axis=0)
    for axis, m, s in zip(("x_E", "y_E", "z_E"), mean, sd):
        if abs(m) > 1.0 and abs(m) > 3 * s:
            notes.append(
                f"{path}: the measured {axis} is {m:+.3g} mm from the start model on average (spread {s:.3g} mm): a systematic "
                "offset (a tracker frame or target offset?) that the calibration would absorb into the joint positions"
            )
    return notes


def split_holdout(n, fraction, rng):
    """Row indices ``(fit, held_out)`` with ``round(fraction n)`` rows held out."""
    if not (0 <= fraction < 1):
        raise ValueError(f"The '--holdout' option must be in [0, 1); got {fraction!r}")
    n_out = round(fraction * n) if n >= MIN_POSES_FOR_HOLDOUT else 0
    order = np.random.default_rng(rng).permutation(n)
    return np.sort(order[n_out:]), np.sort(order[:n_out])


def calibrate_file(
    path: PathLike,
    out: PathLike | None = None,
    *,
    method: Method = DEFAULT_METHOD,
    holdout: float = 0.2,
    seed: int = 0,
    geometry: PathLike | None = None,
    eta: float | None = None,
    force: bool = False,
    **options: Any,
) -> tuple["CalibrationResult", pathlib.Path]:
    """Calibrate from a measurement file and write the calibrated geometry.

    Parameters
    ----------
    path : path-like
        Measurement file (see :mod:`pipeline.io.measurements`).
    out : path-like, optional
        Geometry file to write (JSON); default ``<path stem>.geometry.json``
        beside the measurements.
    method : {"paper", "lm", "map"}
    holdout : float
        Fraction of the poses held out for validation (none below 10 poses).
    seed : int
        Seed of the hold-out split.
    geometry : path-like, optional
        Start geometry file (default: the nominal design at ``eta``).
    eta : float, optional
        Structure scale of the nominal start (default 1.36).
    force : bool
        Replace ``out`` even when it exists and is not a geometry file ucr3 wrote (never when
        it is one of the inputs: :func:`~pipeline.io.files.check_output`).
    **options
        Passed to :func:`ucr3core.calibrate`.

    Returns
    -------
    (CalibrationResult, pathlib.Path)
    """
    from ucr3core import Geometry, calibrate

    from .measurements import is_written_geometry, load_geometry, read_measurements, write_geometry

    path = pathlib.Path(path)
    out = check_output(out if out else path.with_name(path.stem + ".geometry.json"), [path, geometry], replaceable=is_written_geometry, force=force)
    lengths, poses, _ = read_measurements(path)
    start = load_geometry(geometry) if geometry else Geometry.paper(eta)
    fit, held = split_holdout(len(lengths), holdout, seed)
    validation = (lengths[held], poses[held]) if len(held) else None
    result = calibrate(start, lengths[fit], poses[fit], method=method, validation=validation, **options)
    provenance = geometry_provenance(path, method, result.summary(), result.standard_errors, result.message, len(held))
    write_geometry(out, result.geometry, provenance)
    return result, out


def geometry_provenance(path: PathLike, method: str, summary: dict, standard_errors, message: str, n_held_out: int, **extra: Any) -> dict:
    """The ``"calibration"`` block of a calibrated geometry file, from the measurement file
    ``path``, the ``summary`` (``CalibrationResult.summary()``, or a calibration run's metrics:
    the same keys) and the standard errors (23,) (``None`` where not identifiable); ``extra``
    (the run id, its logs, the parameters not identifiable) is added as given."""
    from ucr3core import PARAM_NAMES

    from .jsonio import plain

    return {
        "measurements": str(path),
        "method": method,
        **extra,
        "n_fit": int(summary["n_poses"]),
        "n_held_out": int(n_held_out),
        "converged": bool(summary["converged"]),
        "message": message,
        "rank": int(summary["rank"]),
        "standard_errors": {n: (float(v) if np.isfinite(v) else None) for n, v in zip(PARAM_NAMES, standard_errors)},
        "summary": plain(summary),
    }
