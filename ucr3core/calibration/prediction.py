"""How accurate a calibrated robot is predicted to be where it will work: the covariance of the
identified parameters carried to the end effector's pose over a sample of the workspace, to
first order (the error transmission matrix ``T_R`` of eq. 12-14), not over the measured poses.

A calibration from poses that cover a small region fits them to the noise floor and still leaves
the parameters that those poses cannot tell apart free: its held-out error (poses from the same
region) looks perfect, while over the workspace the robot can be millimetres off. The
parameters' covariance says so: its large directions, carried to the workspace, give a large
predicted error (:func:`predict_accuracy`), and a verdict can be judged by it
(:data:`PREDICTION_NOISE_MULTIPLE`).

The covariance is that of the data's least-squares solution (or MAP's posterior) in the
identifiable subspace: exact symmetries (:func:`~ucr3core.structural_null_space`) move no pose,
so they add nothing to a prediction, however they are resolved.
"""

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..mechanism.error_model import error_jacobian
from ..mechanism.geometry import Geometry

if TYPE_CHECKING:
    from .tracker_model import TrackerSetup

#: A calibration is trusted when its predicted RMS position error over the workspace is at most
#: this many times the position noise of one measurement (the noise floor, mm): beyond it, what
#: the poses left undetermined matters more, over the workspace, than the noise of a single
#: measurement.
PREDICTION_NOISE_MULTIPLE = 1.0
#: Draws of the parameter error that give the quantiles of :attr:`WorkspacePrediction.rms_position_ci`.
INTERVAL_DRAWS = 20000


@dataclass(frozen=True)
class WorkspacePrediction:
    """The predicted pose error of a calibrated robot over a workspace sample.

    Attributes
    ----------
    n_poses : int
        The workspace poses it is predicted over.
    rms_position : float
        ``sqrt(mean_k trace(Sigma_k))`` over the poses, mm: the RMS, over the workspace and the
        parameters' uncertainty, of the position error of the end effector.
    rms_position_ci : (float, float)
        The 95 % interval of the RMS position error over these poses that this calibration
        has: its parameter error ``d ~ N(0, C)`` gives ``RMS^2 = d^T A d`` with ``A`` the mean
        of ``T_k^T T_k`` over the poses, a weighted sum of chi-squares whose 2.5 and 97.5 %
        quantiles are drawn (:data:`INTERVAL_DRAWS`, a fixed seed).
    p95_position : float
        The 95th percentile over the poses of each pose's RMS position error, mm (the worst 5 %).
    rms_orientation : float
        The same for the rotation angle of the orientation error, deg.
    per_pose_position : ndarray, shape (M,)
        Each pose's predicted RMS position error, mm.
    correction_rms_position : float
        The RMS, over the poses, of the position change the calibration makes (its identified
        errors from the start's, carried by ``T_R``), mm: a prediction above it says the
        calibrated robot is no surer to be better than the uncalibrated one.
    """

    n_poses: int
    rms_position: float
    rms_position_ci: tuple[float, float]
    p95_position: float
    rms_orientation: float
    per_pose_position: np.ndarray
    correction_rms_position: float

    def summary(self) -> dict:
        """The metrics of a calibration run (mm, deg)."""
        return {
            "predicted_rms_position": self.rms_position,
            "predicted_rms_position_ci_low": self.rms_position_ci[0],
            "predicted_rms_position_ci_high": self.rms_position_ci[1],
            "predicted_p95_position": self.p95_position,
            "predicted_rms_orientation": self.rms_orientation,
            "correction_rms_position": self.correction_rms_position,
            "n_prediction_poses": self.n_poses,
        }


def predict_target_accuracy(
    geometry: Geometry, setup: "TrackerSetup", covariance: ArrayLike, poses: ArrayLike, correction: ArrayLike | None = None
) -> WorkspacePrediction:
    """:func:`predict_accuracy` of a tracker calibration: the predicted error of the target points
    over ``poses``, in the tracker frame (what the tracker measures: the registration's and the
    structure's uncertainties, which trade off in the base frame, cancel there), from the
    ``covariance`` (P, P) of all the extended parameters (:attr:`TrackerCalibration.covariance`).
    Each pose's error is the RMS over its targets. The orientation is not predicted (0).

    Parameters
    ----------
    geometry : Geometry
        The calibrated structure.
    setup : TrackerSetup
        Its registration and target offsets.
    covariance : array-like, shape (P, P)
        Covariance of all its identified parameters (:func:`~ucr3core.tracker_parameter_names` order), mm^2 and rad^2.
    poses : array-like, shape (M, 7)
        Poses of ``geometry`` over the workspace, base frame.
    correction : array-like, shape (23,), optional
        The structure's identified errors minus the start's, mm.

    Returns
    -------
    WorkspacePrediction
    """
    from .tracker_model import tracker_jacobian

    C = np.asarray(covariance, dtype=float)
    poses = np.asarray(poses, dtype=float)
    J = tracker_jacobian(geometry, poses, setup)  # (M, K, 3, P)
    if C.shape != (J.shape[-1], J.shape[-1]) or len(poses) < 2:
        raise ValueError(f"The 'covariance' ({J.shape[-1]}, {J.shape[-1]}) and 'poses' (M >= 2, 7) arguments; got {C.shape} and {poses.shape}")
    var = np.maximum(np.einsum("mkip,pq,mkiq->mk", J, C, J), 0.0).mean(axis=1)  # per pose, the mean over its targets, mm^2
    d = np.einsum("mkip,p->mki", J[..., : len(geometry.errors)], np.asarray(correction, dtype=float)) if correction is not None else None
    A = np.einsum("mkip,mkiq->pq", J, J) / (J.shape[0] * J.shape[1])
    return _prediction(var, np.zeros(len(var)), None if d is None else float(np.sqrt(np.mean(np.sum(d * d, axis=-1)))), _rms_interval(C, A))


def _rms_interval(C: np.ndarray, A: np.ndarray) -> tuple[float, float]:
    """The 2.5 and 97.5 % quantiles of ``sqrt(d^T A d)`` with ``d ~ N(0, C)``: ``d^T A d`` is
    ``sum_i l_i z_i^2`` with ``l`` the eigenvalues of ``L^T A L`` (``C = L L^T``) and ``z`` standard normal."""
    w, V = np.linalg.eigh((C + C.T) / 2)
    L = V * np.sqrt(np.clip(w, 0.0, None))  # C = L L^T, also where C is singular (what the data do not determine)
    lam = np.clip(np.linalg.eigvalsh(L.T @ A @ L), 0.0, None)
    z = np.random.default_rng(0).standard_normal((INTERVAL_DRAWS, len(lam)))
    low, high = np.percentile(np.sqrt((z * z) @ lam), [2.5, 97.5])
    return float(low), float(high)


def _prediction(var_p: np.ndarray, var_q: np.ndarray, shift: float | None, interval: tuple[float, float]) -> WorkspacePrediction:
    """The :class:`WorkspacePrediction` of per-pose position variances ``var_p`` (mm^2), quaternion
    vector-part variances ``var_q`` and the RMS's ``interval``."""
    m = len(var_p)
    mean = float(np.mean(var_p))
    per_pose = np.sqrt(var_p)
    return WorkspacePrediction(
        n_poses=m,
        rms_position=float(np.sqrt(mean)),
        rms_position_ci=interval,
        p95_position=float(np.percentile(per_pose, 95)),
        rms_orientation=float(np.degrees(2.0 * np.sqrt(np.mean(var_q)))),
        per_pose_position=per_pose,
        correction_rms_position=0.0 if shift is None else shift,
    )


def predict_accuracy(geometry: Geometry, covariance: ArrayLike, poses: ArrayLike, correction: ArrayLike | None = None) -> WorkspacePrediction:
    """The predicted pose error of ``geometry`` over ``poses`` from the ``covariance`` of its
    identified structure errors.

    Parameters
    ----------
    geometry : Geometry
        The calibrated geometry.
    covariance : array-like, shape (23, 23)
        Covariance of its identified errors (eq. 13 order), mm^2 (:attr:`CalibrationResult.covariance`).
    poses : array-like, shape (M, 7)
        Poses of ``geometry`` over the workspace (its forward kinematics at a workspace sample's
        commanded lengths), mm and unit quaternions, base frame.
    correction : array-like, shape (23,), optional
        The identified errors minus the start's, mm (for :attr:`WorkspacePrediction.correction_rms_position`).

    Returns
    -------
    WorkspacePrediction
    """
    C = np.asarray(covariance, dtype=float)
    poses = np.asarray(poses, dtype=float)
    if C.shape != (23, 23) or poses.ndim != 2 or poses.shape[1] != 7 or len(poses) < 2:
        raise ValueError(f"The 'covariance' (23, 23) and 'poses' (M >= 2, 7) arguments; got {C.shape} and {poses.shape}")
    T = error_jacobian(geometry, poses)  # (M, 6, 23): dx, dy, dz (mm), dq1..dq3 (1) per parameter error
    Tp, Tq = T[:, :3], T[:, 3:]
    var_p = np.einsum("kij,jl,kil->k", Tp, C, Tp)  # trace of each pose's position covariance, mm^2
    var_q = np.einsum("kij,jl,kil->k", Tq, C, Tq)  # of its quaternion vector part; the angle is 2 |dq|
    shift = None
    if correction is not None:
        d = np.einsum("kij,j->ki", Tp, np.asarray(correction, dtype=float))
        shift = float(np.sqrt(np.mean(np.sum(d * d, axis=1))))
    A = np.einsum("kip,kiq->pq", Tp, Tp) / len(poses)
    return _prediction(np.maximum(var_p, 0.0), np.maximum(var_q, 0.0), shift, _rms_interval(C, A))
