"""The measurement model of the calibration (paper Section 2, eq. 22, 24-27, 29):
what a measured pose says about the 23 parameter errors.

The pose error ``dE_W = E_W^-1 (E_WS - E_W)`` of eq. (25) between the model
pose and the measured one (:func:`pose_error_matrix`) and its 6-vector in the
coordinates of ``T_R`` (:func:`pose_error`, eq. 22); the identification
Jacobian ``J_R``, the ``T_R`` of each pose stacked (:func:`identification_jacobian`,
eq. 27, 29); the two exact symmetries no pose set identifies
(:func:`structural_null_space`); simulated measurements and the accuracy of a
geometry on measured poses. The solvers are :mod:`ucr3core.calibration.least_squares`.
"""

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..mechanism.constants import N_PARAMS, PARAM_NAMES
from ..mechanism.error_model import error_jacobian
from ..mechanism.forward import forward_kinematics
from ..mechanism.geometry import Geometry
from ..mechanism.quaternions import (
    canonical_quaternion,
    matrix_from_quaternion,
    quaternion_conjugate,
    quaternion_from_matrix,
    quaternion_product,
    rotation_angle,
)
from ..options import Branch

#: Default measurement noise ``(position mm, quaternion component)`` used to
#: weight the ``"lm"`` and ``"map"`` residuals.
DEFAULT_NOISE = (0.01, 1e-5)


def structural_null_space() -> np.ndarray:
    """The two exact symmetries of the 23 parameters, orthonormal columns, (23, 2).

    Moving the three platform joints by ``d`` along ``Z'`` and lengthening the
    end effector by ``d`` leaves every pose unchanged, exactly; so does
    lengthening the platform side by ``d`` and moving each platform joint by
    ``-d / sqrt(3)`` along its radius. No pose set can identify these
    combinations (see :mod:`ucr3core.calibration.conditioning`).

    Returns
    -------
    ndarray, shape (23, 2)
        Orthonormal columns in eq. (13) order (:data:`PARAM_NAMES`).
    """
    from ..mechanism.geometry import RADIAL, SQRT3

    index = {n: i for i, n in enumerate(PARAM_NAMES)}
    v1 = np.zeros(N_PARAMS)
    v1[index["L_OE"]] = 1.0
    v2 = np.zeros(N_PARAMS)
    v2[index["L_m"]] = 1.0
    for i in range(3):
        v1[index[f"a{i + 1}_z"]] = 1.0
        v2[index[f"a{i + 1}_x"]] = -RADIAL[i, 0] / SQRT3
        v2[index[f"a{i + 1}_y"]] = -RADIAL[i, 1] / SQRT3
    return np.linalg.qr(np.stack([v1, v2], axis=1))[0]


def homogeneous_from_pose(poses: ArrayLike) -> np.ndarray:
    """``E_W`` of eq. (24): ``[[D_E, E_xyz], [0, 1]]``, shape (..., 4, 4)."""
    poses = np.asarray(poses, dtype=float)
    E = np.zeros(poses.shape[:-1] + (4, 4))
    E[..., :3, :3] = matrix_from_quaternion(poses[..., 3:])
    E[..., :3, 3] = poses[..., :3]
    E[..., 3, 3] = 1.0
    return E


def pose_error_matrix(model_poses: ArrayLike, measured_poses: ArrayLike) -> np.ndarray:
    """``dE_W = E_W^-1 (E_WS - E_W)`` of eq. (25), shape (..., 4, 4).

    Parameters
    ----------
    model_poses, measured_poses : array-like, shape (..., 7)
        ``E_W`` and ``E_WS`` as poses, mm, base frame.

    Returns
    -------
    ndarray, shape (..., 4, 4)
        ``[[dD_E, dE_xyz], [0, 0]]``: the orientation error and the position error in the
        end-effector frame, mm.
    """
    E = homogeneous_from_pose(model_poses)
    ES = homogeneous_from_pose(measured_poses)
    return np.linalg.solve(E, ES - E)


def pose_error(model_poses: ArrayLike, measured_poses: ArrayLike) -> np.ndarray:
    """Pose error ``[dx_E, dy_E, dz_E, dq1, dq2, dq3]`` of eq. (22), from eq. (25).

    Parameters
    ----------
    model_poses, measured_poses : array-like, shape (..., 7)

    Returns
    -------
    dE_S : ndarray, shape (..., 6)
        Position error in the base frame (mm) and quaternion-component error,
        the coordinates of :func:`~ucr3core.error_jacobian`.
    """
    model_poses, measured_poses = np.broadcast_arrays(np.asarray(model_poses, dtype=float), np.asarray(measured_poses, dtype=float))
    model, measured = model_poses.reshape(-1, 7), measured_poses.reshape(-1, 7)
    out = np.empty((len(model), 6))
    for lo in range(0, len(model), JACOBIAN_CHUNK):  # in chunks: the (4, 4) matrices of eq. (25) stay small
        out[lo : lo + JACOBIAN_CHUNK] = _pose_error(model[lo : lo + JACOBIAN_CHUNK], measured[lo : lo + JACOBIAN_CHUNK])
    return out.reshape(model_poses.shape[:-1] + (6,))


def _pose_error(model_poses: np.ndarray, measured_poses: np.ndarray) -> np.ndarray:
    dEW = pose_error_matrix(model_poses, measured_poses)
    D = matrix_from_quaternion(model_poses[..., 3:])
    dp = np.einsum("...ij,...j->...i", D, dEW[..., :3, 3])
    DS = D @ (np.eye(3) + dEW[..., :3, :3])
    qS = quaternion_from_matrix(DS)
    q = canonical_quaternion(model_poses[..., 3:])
    return np.concatenate([dp, (qS - q)[..., 1:]], axis=-1)


def pose_error_magnitudes(model_poses: ArrayLike, measured_poses: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Position error norm (mm) and orientation error angle (deg), each (...).

    Parameters
    ----------
    model_poses, measured_poses : array-like, shape (..., 7)
        Poses ``[x_E, y_E, z_E, q0, q1, q2, q3]``, mm, base frame.

    Returns
    -------
    position : ndarray, shape (...)
        ``|p_S - p|``, mm.
    angle : ndarray, shape (...)
        The angle of the rotation from the model orientation to the measured one, deg.
    """
    model_poses = np.asarray(model_poses, dtype=float)
    measured_poses = np.asarray(measured_poses, dtype=float)
    pos = np.linalg.norm(measured_poses[..., :3] - model_poses[..., :3], axis=-1)
    rel = quaternion_product(quaternion_conjugate(model_poses[..., 3:]), measured_poses[..., 3:])
    return pos, np.degrees(rotation_angle(rel))


def identification_jacobian(geometry: Geometry, poses: ArrayLike, scale: ArrayLike | None = None) -> np.ndarray:
    """``J_R`` of eq. (22, 27, 29): the ``T_R`` of each pose stacked, ``(6 N, 23)``.

    Parameters
    ----------
    geometry : Geometry
        The current estimate.
    poses : array-like, shape (N, 7)
        Model poses of that geometry at the commanded lengths.
    scale : array-like, shape (23,), optional
        Column factors: the sensitivity percentages ``tau_bar`` for the
        offsets of eq. (28) (``J_R`` w.r.t. ``de_R = de_E / tau_bar``).

    Returns
    -------
    ndarray, shape (6 N, 23)
        Rows ``6 k .. 6 k + 5`` are ``T_R`` (eq. 14) at pose ``k``, columns scaled by ``scale``.
    """
    poses = np.asarray(poses, dtype=float)
    J = np.empty((6 * len(poses), N_PARAMS))
    for lo in range(0, len(poses), JACOBIAN_CHUNK):  # in chunks: the temporaries of eq. (12)-(14) stay small
        hi = min(len(poses), lo + JACOBIAN_CHUNK)
        J[6 * lo : 6 * hi] = error_jacobian(geometry, poses[lo:hi]).reshape(-1, N_PARAMS)
    if scale is not None:
        J *= np.asarray(scale, dtype=float)
    return J


#: Poses per block of :func:`identification_jacobian` (memory of its temporaries: about 30 KB a pose).
JACOBIAN_CHUNK = 8192


def simulate_measurements(
    geometry: Geometry,
    lengths: ArrayLike,
    position_noise: float = 0.0,
    orientation_noise: float = 0.0,
    rng: np.random.Generator | int | None = None,
    guess: ArrayLike | None = None,
    branch: Branch = "home",
) -> tuple[np.ndarray, np.ndarray]:
    """Measured poses of a (true) geometry at commanded lengths, with noise.

    Forward kinematics of ``geometry``, then independent normal noise of
    standard deviation ``position_noise`` (mm) on ``x_E, y_E, z_E`` and
    ``orientation_noise`` on each quaternion component, renormalised.

    Returns
    -------
    poses : ndarray, shape (N, 7)
    converged : ndarray of bool, shape (N,)

    Parameters
    ----------
    geometry : Geometry
        The true robot.
    lengths : array-like, shape (N, 3)
        Commanded limb lengths, mm.
    position_noise : float
        Standard deviation of the position noise, mm.
    orientation_noise : float
        Standard deviation of the noise on each quaternion component.
    rng : numpy.random.Generator or int or None
        The noise's random stream.
    guess : array-like, shape (N, 7), optional
        Starting poses of forward kinematics.
    branch : {"home", "any"}
        The assembly mode (:func:`~ucr3core.forward_kinematics`).
    """
    rng = np.random.default_rng(rng)
    poses, ok = forward_kinematics(geometry, lengths, guess, branch=branch)
    noisy = poses.copy()
    noisy[..., :3] += position_noise * rng.standard_normal(poses[..., :3].shape)
    q = poses[..., 3:] + orientation_noise * rng.standard_normal(poses[..., 3:].shape)
    noisy[..., 3:] = canonical_quaternion(q / np.linalg.norm(q, axis=-1, keepdims=True))
    return noisy, ok


@dataclass(frozen=True)
class AccuracyReport:
    """Pose accuracy of a model against measurements.

    Attributes are in mm (position error norm) and degrees (orientation angle),
    over the ``n_poses - n_failed`` poses whose model assembles; ``n_failed``
    poses where forward kinematics of the model does not converge are counted,
    never averaged in (all statistics are NaN when every pose fails).
    """

    rms_position: float
    max_position: float
    rms_orientation: float
    max_orientation: float
    n_poses: int
    n_failed: int = 0

    def as_dict(self, prefix: str = "") -> dict[str, float]:
        return {f"{prefix}{k}": getattr(self, k) for k in ("rms_position", "max_position", "rms_orientation", "max_orientation", "n_failed")}


def accuracy(geometry: Geometry, lengths: ArrayLike, measured_poses: ArrayLike, branch: Branch = "any") -> "AccuracyReport":
    """How well ``geometry`` predicts measured poses: an :class:`AccuracyReport`.

    Model poses are forward kinematics of ``geometry`` at the commanded
    ``(N, 3)`` lengths, with the measured ``(N, 7)`` poses as guesses.

    Parameters
    ----------
    geometry : Geometry
        The geometry whose model poses are compared.
    lengths : array-like, shape (N, 3)
        Commanded limb lengths, mm.
    measured_poses : array-like, shape (N, 7)
        Measured poses ``[x_E, y_E, z_E, q0, q1, q2, q3]`` (mm, base frame), also the guesses.
    branch : {"any", "home"}
        The assembly mode accepted (:func:`~ucr3core.forward_kinematics`).

    Returns
    -------
    AccuracyReport
        RMS and largest position (mm) and orientation (deg) errors over the poses where the
        model assembles, and how many do not.
    """
    measured_poses = np.asarray(measured_poses, dtype=float)
    model, ok = forward_kinematics(geometry, lengths, measured_poses, branch=branch)
    pos, ang = pose_error_magnitudes(model[ok], measured_poses[ok])
    n, n_failed = len(ok), int(np.count_nonzero(~ok))
    if n_failed == n:
        return AccuracyReport(np.nan, np.nan, np.nan, np.nan, n, n_failed)
    rms = lambda v: float(np.sqrt(np.mean(v**2)))
    return AccuracyReport(rms(pos), float(np.max(pos)), rms(ang), float(np.max(ang)), n, n_failed)
