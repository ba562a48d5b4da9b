"""Kinematics of the 3-UCR manipulator (paper Section 1.2-1.3, eq. 4 and 8-10).

A pose is the 7-vector ``[x_E, y_E, z_E, q0, q1, q2, q3]`` of the end-effector
point ``E`` (mm, base frame) and the platform orientation (unit quaternion,
``q0 >= 0``); commanded limb lengths are ``(..., 3)`` arrays ``[r1, r2, r3]``
(mm). Every function is vectorized over leading axes.

Limb ``i`` closes the loop of eq. (4):

.. math:: \\overrightarrow{A_i a_i} = \\overrightarrow{OO'} + D\\, a_i - A_i,
          \\qquad \\overrightarrow{OO'} = \\overrightarrow{OE} - D\\,[0, 0, L_{O'E}]^T

and the six constraints that fix the pose are

.. math:: |\\overrightarrow{A_i a_i}| = r_i + \\delta r_i, \\qquad
          \\overrightarrow{A_i a_i} \\cdot u_i = 0 \\qquad (i = 1, 2, 3)

(the limb stays in the plane normal to its R-joint axis ``u_i``).

This module holds the conventions and the closed forms: the checks of poses and
lengths, the loop state of poses (:class:`LoopState`), the conversions between
poses, platform centres and tilts, inverse kinematics, the constraints and their
Jacobian. Forward kinematics, the solver, is :mod:`ucr3core.mechanism.forward`.
"""

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from .quaternions import (
    canonical_quaternion,
    check_quaternion,
    matrix_from_quaternion,
)

if TYPE_CHECKING:
    from .geometry import Geometry


def check_poses(poses: ArrayLike, name: str = "poses") -> np.ndarray:
    """Validate poses ``(..., 7)`` with unit quaternions; returns a float array."""
    poses = np.asarray(poses, dtype=float)
    if poses.ndim < 1 or poses.shape[-1] != 7:
        raise ValueError(f"The '{name}' argument must have shape (..., 7) [x_E, y_E, z_E, q0, q1, q2, q3]; got {poses.shape}")
    if not np.all(np.isfinite(poses)):
        raise ValueError(f"The '{name}' argument must be finite; got non-finite values")
    check_quaternion(poses[..., 3:], name=f"{name}[..., 3:7]")
    return poses


def check_lengths(lengths: ArrayLike, name: str = "lengths") -> np.ndarray:
    """Validate limb lengths ``(..., 3)``: finite and positive (mm)."""
    lengths = np.asarray(lengths, dtype=float)
    if lengths.ndim < 1 or lengths.shape[-1] != 3:
        raise ValueError(f"The '{name}' argument must have shape (..., 3) [r1, r2, r3] in mm; got {lengths.shape}")
    if not np.all(np.isfinite(lengths)):
        raise ValueError(f"The '{name}' argument must be finite; got non-finite values")
    if np.any(lengths <= 0):
        raise ValueError(f"The '{name}' argument must be positive lengths in mm; got {float(lengths[lengths <= 0].flat[0])!r}")
    return lengths


def check_stroke(lengths: np.ndarray, stroke: tuple[float, float], name: str = "lengths") -> np.ndarray:
    """Raise ``ValueError`` when a commanded length is outside ``stroke = (min, max)`` mm."""
    lo, hi = stroke
    bad = (lengths < lo) | (lengths > hi)
    if np.any(bad):
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"The '{name}' argument must be within the stroke [{lo:g}, {hi:g}] mm; got {float(lengths[index])!r} at index {index}")
    return lengths


def limb_vectors(p: np.ndarray, D: np.ndarray, A: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``w_i = D a_i`` and ``d_i = p + w_i - A_i``, each (..., 3 limbs, 3)."""
    w = np.einsum("...jk,...ik->...ij", D, a)
    return w, p[..., None, :] + w - A


@dataclass(frozen=True)
class LoopState:
    """The three closed loops of eq. (4) at poses of a geometry.

    Attributes
    ----------
    origin : ndarray, shape (..., 3)
        Platform centre ``O'``, mm, base frame.
    rotation : ndarray, shape (..., 3, 3)
        Orientation matrix ``D`` (platform frame to base frame).
    w : ndarray, shape (..., 3, 3)
        ``D a_i``: the platform joints relative to ``O'`` in the base frame,
        one row a limb, mm.
    d : ndarray, shape (..., 3, 3)
        Limb vectors ``A_i a_i = O' + D a_i - A_i``, one row a limb, mm.
    axes : ndarray, shape (3, 3)
        R-joint axes ``u_i``, one row a limb.
    """

    origin: np.ndarray
    rotation: np.ndarray
    w: np.ndarray
    d: np.ndarray
    axes: np.ndarray

    @cached_property
    def lengths(self) -> np.ndarray:
        """True limb lengths ``|d_i|``, shape (..., 3), mm."""
        return np.linalg.norm(self.d, axis=-1)

    @cached_property
    def planes(self) -> np.ndarray:
        """Plane constraints ``d_i . u_i``, shape (..., 3), mm (zero on a valid pose)."""
        return np.einsum("...ik,ik->...i", self.d, self.axes)

    @cached_property
    def unit(self) -> np.ndarray:
        """Unit limb vectors ``e_i = d_i / |d_i|``, shape (..., 3, 3)."""
        return constraint_jacobian(self.w, self.d, self.axes)[1]

    @cached_property
    def jacobian(self) -> np.ndarray:
        """The constraint Jacobian of :func:`constraint_jacobian`, shape (..., 6, 6)."""
        return constraint_jacobian(self.w, self.d, self.axes)[0]


def loop_state(geometry: "Geometry", poses: ArrayLike) -> LoopState:
    """The :class:`LoopState` of ``geometry`` at poses ``(..., 7)`` (checked).

    One place assembles the chain pose -> ``O'``, ``D`` -> ``D a_i`` -> limb
    vectors -> constraint Jacobian; inverse kinematics, the error model, the
    workspace limits and the Monte Carlo share it.

    Parameters
    ----------
    geometry : Geometry
        Nominal or perturbed.
    poses : array-like, shape (..., 7)
        ``[x_E, y_E, z_E, q0, q1, q2, q3]``, mm, base frame (unit quaternions).

    Returns
    -------
    LoopState
        Platform centres, rotations, limb vectors and constraint Jacobians, each over the leading axes.
    """
    poses = check_poses(poses)
    D = matrix_from_quaternion(poses[..., 3:])
    origin = poses[..., :3] - D[..., :, 2] * np.asarray(geometry.L_OE)[..., None]
    w, d = limb_vectors(origin, D, geometry.base_joints, geometry.platform_joints)
    return LoopState(origin, D, w, d, geometry.axes)


def origin_from_pose(poses: ArrayLike, L_OE: float) -> tuple[np.ndarray, np.ndarray]:
    """Platform centre ``O'`` (..., 3) and the unit quaternion (..., 4) of poses.

    The quaternion is normalised and made canonical (``q0 >= 0``); ``L_OE`` is
    the true end-effector length, mm.
    """
    poses = np.asarray(poses, dtype=float)
    q = canonical_quaternion(poses[..., 3:] / np.linalg.norm(poses[..., 3:], axis=-1, keepdims=True))
    D = matrix_from_quaternion(q)
    return poses[..., :3] - D[..., :, 2] * L_OE, q


def pose_from_origin(origin: ArrayLike, q: ArrayLike, L_OE: ArrayLike) -> np.ndarray:
    """Poses ``(..., 7)`` from the platform centre ``O'`` (..., 3), the unit
    quaternion (..., 4) and the true end-effector length ``L_OE`` (mm, scalar or (...))."""
    q = np.asarray(q, dtype=float)
    D = matrix_from_quaternion(q)
    return np.concatenate([np.asarray(origin, dtype=float) + D[..., :, 2] * np.asarray(L_OE)[..., None], q], axis=-1)


def pose_from_tilt(geometry: "Geometry", z_E: ArrayLike, q1: ArrayLike, q2: ArrayLike) -> np.ndarray:
    """The constrained pose of the nominal geometry from its 3 DOF (eq. 8-10 re-derived).

    With ``q3 = 0`` (eq. 10) and ``q0 = sqrt(1 - q1^2 - q2^2)``, the three plane
    constraints ``(O' + D a_i - A_i) . u_i = 0`` fix the horizontal position
    of the platform centre; since ``A_i . u_i = 0`` this is independent of eta:

    .. math:: x_{O'} = -2 R_m q_1 q_2, \\qquad y_{O'} = R_m (q_2^2 - q_1^2)

    and ``E = O' + D [0, 0, L_O'E]`` gives

    .. math:: x_E = 2 q_2 (q_0 L_{O'E} - R_m q_1), \\qquad
              y_E = R_m (q_2^2 - q_1^2) - 2 q_0 q_1 L_{O'E}

    Eq. (8) as printed agrees (``2 L_m / sqrt(3) = 2 R_m``); eq. (9) as printed,
    ``L_m / (2 sqrt 3) (-1 - 2 q1^2 + 4 q2^2) - 2 q0 q1 L_O'E``, does not (it
    gives ``y_E = -R_m / 2`` at the home pose, which breaks the symmetry of the
    mechanism). The platform joints of ``geometry`` are used as given, so a
    geometry with platform errors gets its own (least-squares) solution.

    Parameters
    ----------
    geometry : Geometry
    z_E : array-like, shape (...)
        Height of the end-effector point, mm.
    q1, q2 : array-like, shape (...)
        Quaternion components (``q1^2 + q2^2 < 1``).

    Returns
    -------
    poses : ndarray, shape (..., 7)
    """
    z_E, q1, q2 = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (z_E, q1, q2)))
    if not (np.all(np.isfinite(z_E)) and np.all(np.isfinite(q1)) and np.all(np.isfinite(q2))):
        raise ValueError("The 'z_E', 'q1' and 'q2' arguments must be finite")
    s = q1 * q1 + q2 * q2
    if np.any(s >= 1):
        raise ValueError(f"The 'q1' and 'q2' arguments must satisfy q1^2 + q2^2 < 1; got {float(s[s >= 1].flat[0])!r}")
    q = np.stack([np.sqrt(1 - s), q1, q2, np.zeros_like(q1)], axis=-1)
    D = matrix_from_quaternion(q)
    u = geometry.axes
    w = np.einsum("...jk,ik->...ij", D, geometry.platform_joints)
    # (p + w_i - A_i) . u_i = 0 for i = 1..3, linear in (p_x, p_y): least squares
    rhs = np.einsum("ik,ik->i", geometry.base_joints, u) - np.einsum("...ik,ik->...i", w, u)
    pinv = np.linalg.pinv(u[:, :2])
    pxy = rhs @ pinv.T
    e_z = D[..., :, 2] * geometry.L_OE
    xy = pxy + e_z[..., :2]
    return np.concatenate([xy, z_E[..., None], q], axis=-1)


def tilt_from_pose(poses: ArrayLike) -> np.ndarray:
    """``(z_E, q1, q2)`` of poses, shape (..., 3); inverse of :func:`pose_from_tilt`.

    Parameters
    ----------
    poses : array-like, shape (..., 7)
        ``[x_E, y_E, z_E, q0, q1, q2, q3]``, mm, base frame.

    Returns
    -------
    ndarray, shape (..., 3)
        ``[z_E, q1, q2]`` (mm, and the quaternion's first two vector components).
    """
    poses = np.asarray(poses, dtype=float)
    q = canonical_quaternion(poses[..., 3:])
    return np.stack([poses[..., 2], q[..., 1], q[..., 2]], axis=-1)


def inverse_kinematics(geometry: "Geometry", poses: ArrayLike) -> np.ndarray:
    """Commanded limb lengths of poses (eq. 4), closed form.

    ``r_i = |O' + D a_i - A_i| - dr_i`` with the (possibly perturbed) joints of
    ``geometry``. The pose is assumed to satisfy the plane constraints of
    ``geometry`` (see :func:`constraint_residuals`); for the nominal geometry
    every pose from :func:`pose_from_tilt` does.

    Parameters
    ----------
    geometry : Geometry
    poses : array-like, shape (..., 7)

    Returns
    -------
    lengths : ndarray, shape (..., 3)
        Commanded ``[r1, r2, r3]``, mm.
    """
    return loop_state(geometry, poses).lengths - geometry.length_offsets


def constraint_residuals(geometry: "Geometry", poses: ArrayLike, lengths: ArrayLike) -> np.ndarray:
    """The six constraint residuals of poses at commanded lengths, shape (..., 6).

    ``[|d_1| - r_1 - dr_1, ..., d_1 . u_1, ...]`` in mm, with
    ``d_i = O' + D a_i - A_i``; all zero at an exact solution.

    Parameters
    ----------
    geometry : Geometry
        Nominal or perturbed.
    poses : array-like, shape (..., 7)
        ``[x_E, y_E, z_E, q0, q1, q2, q3]``, mm, base frame.
    lengths : array-like, shape (..., 3)
        Commanded limb lengths, mm.

    Returns
    -------
    ndarray, shape (..., 6)
        The three length residuals (mm), then the three plane residuals ``d_i . u_i`` (mm).
    """
    state = loop_state(geometry, poses)
    lengths = check_lengths(lengths)
    return np.concatenate([state.lengths - lengths - geometry.length_offsets, state.planes], axis=-1)


def constraint_jacobian(w: np.ndarray, d: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Jacobian of the six constraints w.r.t. ``(dO', dtheta)``, and the unit limb vectors.

    The platform moves by ``dO'`` (mm, base frame) and rotates by a small
    base-frame rotation vector ``dtheta`` (rad): ``d_i`` changes by
    ``dO' + dtheta x w_i``. Rows: ``[e_i, w_i x e_i]`` for the lengths
    (``e_i = d_i / |d_i|``), ``[u_i, w_i x u_i]`` for the planes.

    Parameters
    ----------
    w, d : ndarray, shape (..., 3, 3)
        ``D a_i`` and ``d_i`` per limb (rows).
    u : ndarray, shape (..., 3, 3)
        R-joint axes per limb (rows).

    Returns
    -------
    J : ndarray, shape (..., 6, 6)
        Rows 0-2 the limb lengths, rows 3-5 the planes; columns ``dO'`` (mm)
        then ``dtheta`` (rad). ``det J > 0`` on the home assembly mode.
    e : ndarray, shape (..., 3, 3)
        Unit limb vectors ``e_i = d_i / |d_i|`` (rows).
    """
    e = d / np.linalg.norm(d, axis=-1, keepdims=True)
    u = np.broadcast_to(u, w.shape)
    top = np.concatenate([e, np.cross(w, e)], axis=-1)
    bottom = np.concatenate([u, np.cross(w, u)], axis=-1)
    return np.concatenate([top, bottom], axis=-2), e


def jacobian_at(A: np.ndarray, a: np.ndarray, u: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Constraint Jacobians (n, 6, 6) of flat batches: joints ``A, a`` (n, 3, 3),
    axes ``u``, platform centres ``p`` (n, 3) and quaternions ``q`` (n, 4)."""
    w, d = limb_vectors(p, matrix_from_quaternion(q), A, a)
    return constraint_jacobian(w, d, np.broadcast_to(u, w.shape))[0]
