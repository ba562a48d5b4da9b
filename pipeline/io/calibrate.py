"""What a calibrated geometry file says of its calibration (:func:`geometry_provenance`), and
the calibration method of ``ucr3 calibrate`` and of calibration campaigns. The checks of the
measurements and the calibration itself are the calibration kind's (:mod:`pipeline.kinds.calibration`)."""

from typing import Any

import numpy as np

from ..options import DEFAULT_METHOD  # noqa: F401  the solver of ucr3 calibrate and of calibration campaigns, declared with the option lists
from .files import PathLike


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
