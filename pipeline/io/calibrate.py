"""``ucr3 calibrate``: calibration of a real robot from a measurement file
(:mod:`.measurements`), written as a geometry file with its provenance."""

import pathlib
from typing import TYPE_CHECKING, Any

import numpy as np

from ucr3core.options import Method

from .files import PathLike

if TYPE_CHECKING:
    from ucr3core import CalibrationResult

#: The solver of ``ucr3 calibrate`` and of calibration campaigns (Levenberg-Marquardt).
DEFAULT_METHOD: Method = "lm"
#: Below this many measured poses nothing is held out for validation.
MIN_POSES_FOR_HOLDOUT = 10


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
    method: Method = DEFAULT_METHOD,
    holdout: float = 0.2,
    seed: int = 0,
    geometry: PathLike | None = None,
    eta: float | None = None,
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
    **options
        Passed to :func:`ucr3core.calibrate`.

    Returns
    -------
    (CalibrationResult, pathlib.Path)
    """
    from ucr3core import Geometry, calibrate

    from .measurements import load_geometry, read_measurements, write_geometry

    path = pathlib.Path(path)
    lengths, poses, _ = read_measurements(path)
    start = load_geometry(geometry) if geometry else Geometry.paper(eta)
    fit, held = split_holdout(len(lengths), holdout, seed)
    validation = (lengths[held], poses[held]) if len(held) else None
    result = calibrate(start, lengths[fit], poses[fit], method=method, validation=validation, **options)
    out = pathlib.Path(out) if out else path.with_name(path.stem + ".geometry.json")
    provenance = {
        "measurements": str(path),
        "method": method,
        "n_fit": len(fit),
        "n_held_out": len(held),
        "converged": bool(result.converged),
        "message": result.message,
        "rank": result.rank,
        "standard_errors": dict(zip(start.errors_by_name(), [float(v) if np.isfinite(v) else None for v in result.standard_errors])),
        "summary": {k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in result.summary().items()},
    }
    write_geometry(out, result.geometry, provenance)
    return result, out
