"""What :func:`~ucr3core.calibration.least_squares.calibrate` returns (:class:`CalibrationResult`)."""

from dataclasses import dataclass, field

import numpy as np

from ..mechanism.geometry import Geometry
from .measurement import AccuracyReport


@dataclass
class CalibrationResult:
    """Result of :func:`calibrate`.

    Attributes
    ----------
    geometry : Geometry
        The calibrated geometry (start geometry plus the identified errors).
    dE : ndarray, shape (23,)
        Identified parameter errors relative to the nominal design, mm.
    history : list of dict
        One record per iteration: ``iteration``, ``dE`` (estimate, (23,)),
        ``residual_norm`` (weighted ``|dE_S|``), ``position_rms`` (mm),
        ``orientation_rms`` (quaternion units), ``step`` ((23,)), ``step_norm``,
        ``rank``.
    converged : bool
    method : str
    rank : int
        Numerical rank of the column-normalised identification Jacobian at
        the solution (21 at most: see :mod:`ucr3core.calibration.conditioning`).
    standard_errors : ndarray, shape (23,)
        Standard error of each identified error (mm), from the residual
        covariance; ``inf`` for parameters not identifiable from these poses.
    fit : AccuracyReport
        Accuracy on the poses used for fitting.
    validation : dict or None
        ``{"before": AccuracyReport, "after": AccuracyReport}`` on held-out
        poses, when given.
    message : str
    covariance : ndarray, shape (23, 23)
        Covariance of the identified errors, mm^2 (none along what these poses cannot
        determine; MAP: the posterior): what :func:`~ucr3core.predict_accuracy` carries to the
        workspace.
    """

    geometry: Geometry
    dE: np.ndarray
    history: list
    converged: bool
    method: str
    rank: int
    standard_errors: np.ndarray
    fit: AccuracyReport
    validation: dict | None = None
    message: str = ""
    n_poses: int = 0
    notes: list = field(default_factory=list)
    covariance: np.ndarray | None = None  # (23, 23) mm^2 of the identified errors (reduced_covariance), for predictions

    @property
    def n_iterations(self) -> int:
        """The steps taken (the history holds one record more: the start or the final state), as the message counts them."""
        return max(len(self.history) - 1, 0)

    def summary(self) -> dict:
        """Flat ``{metric: value}`` of the result (for tables)."""
        out = {
            "method": self.method,
            "converged": self.converged,
            "iterations": self.n_iterations,
            "rank": self.rank,
            "n_poses": self.n_poses,
            **self.fit.as_dict("fit_"),
        }
        if self.validation:
            out.update(self.validation["before"].as_dict("before_"))
            out.update(self.validation["after"].as_dict("after_"))
        return out
