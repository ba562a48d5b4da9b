"""Pose-error model: the error transmission matrix ``T_R`` (paper eq. 5-14).

The paper differentiates the loop equation (4) completely (eq. 5), projects it
on the limb directions (eq. 6-7) and adds the differentials of eq. (8)-(10) to
get six equations ``T dE_S = T2 dE_R`` (eq. 11-12), so that
``dE_S = T_R dE_R`` with ``T_R = T^-1 T2`` (eq. 14).

Here the same first-order model is re-derived from the six constraints of
:mod:`ucr3core.mechanism.kinematics`, which hold for perturbed geometries too (eq. 8-10
are their nominal-geometry consequences and eq. 9 is misprinted). With the
platform displacement ``dO'`` and small base-frame rotation ``dtheta`` as
unknowns ``x``, differentiating the constraints ``F(x, E) = 0`` at fixed
commanded lengths gives

.. math:: F_x\\, \\delta x + F_E\\, \\delta E_R = 0, \\qquad
          \\delta x = -F_x^{-1} F_E\\, \\delta E_R

with, per limb (``e_i`` the unit limb vector, ``w_i = D a_i``):

==============  =========================  ============================
parameter       length row (eq. 6)         plane row
==============  =========================  ============================
``dO'``         ``e_i``                    ``u_i``
``dtheta``      ``w_i x e_i``              ``w_i x u_i``
``dL_m``        ``e_i . D radial_i / sqrt3``  ``u_i . D radial_i / sqrt3``
``dr_i``        ``-1``                     ``0``
``da_i``        ``e_i^T D``                ``u_i^T D``
``dA_i``        ``-e_i^T``                 ``-u_i^T``
==============  =========================  ============================

and the outputs ``dE_S = [dx_E, dy_E, dz_E, dq1, dq2, dq3]`` (eq. 22) follow
from ``dE = dO' + dtheta x (D e_z L_O'E) + D e_z dL_OE`` and
``dq = 1/2 (0, dtheta) o q``.
"""

import numpy as np
from numpy.typing import ArrayLike

from .constants import LIMB_OFFSET, LIMB_STRIDE, N_PARAMS
from .geometry import RADIAL, SQRT3, Geometry
from .kinematics import check_poses, loop_state


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``[v]x``, shape (..., 3, 3)."""
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], -2)


def parameter_jacobian(geometry: "Geometry", D: np.ndarray, w: np.ndarray, e: np.ndarray) -> np.ndarray:
    """``F_E``: derivative of the six constraints w.r.t. the 23 errors, (..., 6, 23).

    Parameters
    ----------
    geometry : Geometry
    D : ndarray, shape (..., 3, 3)
        Platform orientation.
    w, e : ndarray, shape (..., 3, 3)
        ``D a_i`` and the unit limb vectors ``e_i``, one row a limb.
    """
    batch = D.shape[:-2]
    u = geometry.axes
    FE = np.zeros(batch + (6, N_PARAMS))
    Drad = np.einsum("...jk,ik->...ij", D, RADIAL) / SQRT3  # (..., limb, 3)
    FE[..., 0:3, 1] = np.sum(e * Drad, axis=-1)
    FE[..., 3:6, 1] = np.einsum("...ik,ik->...i", Drad, u)
    eD = np.einsum("...ij,...jk->...ik", e, D)  # rows e_i^T D
    uD = np.einsum("ij,...jk->...ik", u, D)
    for i in range(3):
        c = LIMB_OFFSET + LIMB_STRIDE * i
        FE[..., i, c] = -1.0
        FE[..., i, c + 1 : c + 4] = eD[..., i, :]
        FE[..., 3 + i, c + 1 : c + 4] = uD[..., i, :]
        FE[..., i, c + 4 : c + 7] = -e[..., i, :]
        FE[..., 3 + i, c + 4 : c + 7] = -u[i]
    return FE


def output_jacobian(poses: np.ndarray, D: np.ndarray, L_OE: float) -> np.ndarray:
    """Map from ``(dO', dtheta)`` to ``dE_S = [dx_E, dy_E, dz_E, dq1, dq2, dq3]``, (..., 6, 6)."""
    batch = D.shape[:-2]
    M = np.zeros(batch + (6, 6))
    M[..., :3, :3] = np.eye(3)
    M[..., :3, 3:] = -skew(D[..., :, 2] * L_OE)
    q = poses[..., 3:]
    M[..., 3:, 3:] = 0.5 * (q[..., 0, None, None] * np.eye(3) - skew(q[..., 1:]))
    return M


def error_jacobian(geometry: "Geometry", poses: ArrayLike) -> np.ndarray:
    """Error transmission matrix ``T_R`` of eq. (12)-(14), analytic.

    ``dE_S = T_R dE_R``: the first-order pose error of the end effector
    ``[dx_E, dy_E, dz_E, dq1, dq2, dq3]`` (mm, mm, mm, 1, 1, 1; base frame)
    per parameter error (mm, eq. 13 order) at fixed commanded lengths.

    Parameters
    ----------
    geometry : Geometry
        The geometry the poses belong to (nominal or perturbed).
    poses : array-like, shape (..., 7)
        Poses satisfying the constraints of ``geometry`` (for instance from
        :func:`~ucr3core.forward_kinematics` or, nominally,
        :func:`~ucr3core.pose_from_tilt`).

    Returns
    -------
    T_R : ndarray, shape (..., 6, 23)
    """
    poses = check_poses(poses)
    state = loop_state(geometry, poses)
    D = state.rotation
    FE = parameter_jacobian(geometry, D, state.w, state.unit)
    dx = -np.linalg.solve(state.jacobian, FE)
    TR = output_jacobian(poses, D, geometry.L_OE) @ dx
    TR[..., :3, 0] += D[..., :, 2]
    return TR
