"""Compensation: limb commands corrected with a calibrated geometry.

The manipulator has 3 DOF, so a target pose (6 components) is in general not
reachable exactly by the real machine ("complete errors compensation of the
pose can not be achieved", paper Section 0). The corrected commands are the
lengths whose pose under the calibrated geometry is closest to the target in
the weighted sense

.. math:: \\min_r \\; |p(r) - p^*|^2 + \\ell^2 |\\theta(r)|^2

with ``theta`` the small rotation from the target to the reached orientation
(rad) and ``ell`` the ``orientation_length`` (mm). With
``match="position"`` only the end-effector position is matched, which three
actuators can do exactly. Solved by Gauss-Newton on the three commands per
pose, with the ``dr_i`` columns of ``T_R`` as the Jacobian (a true length is
the commanded one plus ``dr_i``, so both have the same effect).
"""

import numpy as np
from numpy.typing import ArrayLike

from ..mechanism.constants import LIMB_OFFSET, LIMB_STRIDE
from ..mechanism.error_model import error_jacobian
from ..mechanism.forward import forward_kinematics
from ..mechanism.geometry import Geometry
from ..mechanism.kinematics import check_poses, inverse_kinematics
from ..mechanism.quaternions import angle_jacobian_from_quaternion_error
from ..options import MATCHES, Match
from ..validation import check_choice
from .measurement import pose_error

_R_COLUMNS = [LIMB_OFFSET + LIMB_STRIDE * i for i in range(3)]


def compensate(
    geometry: Geometry,
    target_poses: ArrayLike,
    *,
    match: Match = "pose",
    orientation_length: float | None = None,
    tol: float = 1e-10,
    max_iter: int = 30,
) -> np.ndarray:
    """Corrected limb commands for target poses, with a (calibrated) geometry.

    Parameters
    ----------
    geometry : Geometry
        The calibrated geometry (``CalibrationResult.geometry``).
    target_poses : array-like, shape (..., 7)
        Wanted end-effector poses.
    match : {"pose", "position"}
        Weighted least squares over position and orientation, or the
        position of ``E`` only.
    orientation_length : float, optional
        Weight ``ell`` of the orientation error, mm per rad (default the
        nominal end-effector length, 220 mm: a design constant, so that
        geometries that differ only along the exact symmetries of the
        parameters give the same commands).
    tol : float
        Stop when every command changes by less than ``tol`` mm.
    max_iter : int

    Returns
    -------
    lengths : ndarray, shape (..., 3)
        Commanded lengths, mm; NaN where the target cannot be approached
        (forward kinematics fails on the way).
    """
    check_choice(match, MATCHES, "match")
    targets = check_poses(target_poses, "target_poses")
    ell = geometry.end_effector_length if orientation_length is None else float(orientation_length)
    if not (np.isfinite(ell) and ell >= 0):
        raise ValueError(f"The 'orientation_length' parameter must be a non-negative length in mm; got {orientation_length!r}")
    batch = targets.shape[:-1]
    flat = targets.reshape(-1, 7)
    # start: the distances of the target pose, minus the offsets
    r = inverse_kinematics(geometry, flat)
    poses = flat.copy()
    ok = np.ones(len(flat), dtype=bool)
    w = np.array([1.0, 1.0, 1.0] + [0.0 if match == "position" else ell] * 3)
    for _ in range(max_iter):
        poses, ok = forward_kinematics(geometry, r, np.where(ok[:, None], poses, flat), branch="any")
        safe = np.where(ok[:, None], poses, flat)
        err = pose_error(safe, flat)  # target - reached
        G = angle_jacobian_from_quaternion_error(safe[:, 3:])
        e = np.concatenate([err[:, :3], np.einsum("nij,nj->ni", G, err[:, 3:])], axis=-1) * w
        T = error_jacobian(geometry, safe)[:, :, _R_COLUMNS]
        J = np.concatenate([T[:, :3], G @ T[:, 3:]], axis=1) * w[:, None]
        dr = np.linalg.solve(np.swapaxes(J, 1, 2) @ J, np.einsum("nji,nj->ni", J, e)[..., None])[..., 0]
        dr[~ok] = 0.0
        r = r + dr
        if np.all(np.abs(dr) < tol):
            break
    poses, ok = forward_kinematics(geometry, r, np.where(ok[:, None], poses, flat), branch="any")
    r = np.where(ok[:, None], r, np.nan)
    return r.reshape(batch + (3,))
