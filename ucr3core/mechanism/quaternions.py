"""Unit quaternions (paper Section 1.1, eq. 1-3).

A quaternion is ``q = (q0, q1, q2, q3)`` with the scalar first (eq. 1a), an
array of shape ``(..., 4)``. A rotation quaternion is a unit quaternion; ``q``
and ``-q`` are the same rotation and the project's canonical form has
``q0 >= 0``. The rotation maps a vector ``v'`` given in the platform frame to
``D v'`` in the base frame (eq. 2), with ``D`` the matrix of eq. (3).

Small rotations are rotation vectors ``theta`` (rad, base frame), composed on
the left: ``q_new = exp(theta) o q``.
"""

import numpy as np
from numpy.typing import ArrayLike

#: Tolerance on ``| |q| - 1 |`` accepted by :func:`check_quaternion`.
UNIT_ATOL = 1e-6


def check_quaternion(q: ArrayLike, name: str = "q", unit: bool = True, atol: float = UNIT_ATOL) -> np.ndarray:
    """Validate a quaternion array.

    Parameters
    ----------
    q : array-like, shape (..., 4)
        Quaternions ``(q0, q1, q2, q3)``.
    name : str
        Argument name used in the error message.
    unit : bool
        Require a unit norm within ``atol``.
    atol : float
        Tolerance on the norm.

    Returns
    -------
    q : ndarray, shape (..., 4)
        The input as a float array (not renormalised).

    Raises
    ------
    ValueError
        On a wrong last dimension, a non-finite value or a non-unit norm.
    """
    q = np.asarray(q, dtype=float)
    if q.ndim < 1 or q.shape[-1] != 4:
        raise ValueError(f"The '{name}' argument must have shape (..., 4); got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError(f"The '{name}' argument must be finite; got {q[~np.isfinite(q)][:3]} among its values")
    if unit:
        norm = np.linalg.norm(q, axis=-1)
        bad = np.abs(norm - 1.0) > atol
        if np.any(bad):
            at = tuple(int(i) for i in np.argwhere(bad)[0])
            where = at[0] if len(at) == 1 else at
            first = float(norm[bad].flat[0])
            raise ValueError(f"The '{name}' argument must hold unit quaternions (| |q| - 1 | <= {atol:g}); got norm {first!r} at index {where}")
    return q


def matrix_from_quaternion(q: ArrayLike) -> np.ndarray:
    """Rotation matrix of unit quaternions, eq. (3).

    Eq. (3) is printed with element (2, 3) as ``2 (q1 q3 - q0 q1)``; the correct
    element, used here, is ``2 (q2 q3 - q0 q1)``.

    .. math::

        D = \\begin{bmatrix}
        2q_0^2 + 2q_1^2 - 1 & 2(q_1 q_2 - q_0 q_3) & 2(q_1 q_3 + q_0 q_2) \\\\
        2(q_1 q_2 + q_0 q_3) & 2q_0^2 + 2q_2^2 - 1 & 2(q_2 q_3 - q_0 q_1) \\\\
        2(q_1 q_3 - q_0 q_2) & 2(q_0 q_1 + q_2 q_3) & 2q_0^2 + 2q_3^2 - 1
        \\end{bmatrix}

    Parameters
    ----------
    q : array-like, shape (..., 4)
        Unit quaternions (not checked; see :func:`check_quaternion`).

    Returns
    -------
    D : ndarray, shape (..., 3, 3)
        ``D @ v'`` maps platform-frame vectors to the base frame.
    """
    q = np.asarray(q, dtype=float)
    q0, q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    D = np.empty(q.shape[:-1] + (3, 3))
    D[..., 0, 0] = 2 * (q0 * q0 + q1 * q1) - 1
    D[..., 0, 1] = 2 * (q1 * q2 - q0 * q3)
    D[..., 0, 2] = 2 * (q1 * q3 + q0 * q2)
    D[..., 1, 0] = 2 * (q1 * q2 + q0 * q3)
    D[..., 1, 1] = 2 * (q0 * q0 + q2 * q2) - 1
    D[..., 1, 2] = 2 * (q2 * q3 - q0 * q1)
    D[..., 2, 0] = 2 * (q1 * q3 - q0 * q2)
    D[..., 2, 1] = 2 * (q0 * q1 + q2 * q3)
    D[..., 2, 2] = 2 * (q0 * q0 + q3 * q3) - 1
    return D


def quaternion_from_matrix(D: ArrayLike) -> np.ndarray:
    """Unit quaternion of rotation matrices (inverse of eq. 3), with ``q0 >= 0``.

    Uses the largest of the four squared components for numerical stability
    (Shepperd's method).

    Parameters
    ----------
    D : array-like, shape (..., 3, 3)
        Rotation matrices.

    Returns
    -------
    q : ndarray, shape (..., 4)
    """
    D = np.asarray(D, dtype=float)
    if D.shape[-2:] != (3, 3):
        raise ValueError(f"The 'D' argument must have shape (..., 3, 3); got {D.shape}")
    d00, d11, d22 = D[..., 0, 0], D[..., 1, 1], D[..., 2, 2]
    # 4 q_k^2 for k = 0..3
    sq = np.stack([1 + d00 + d11 + d22, 1 + d00 - d11 - d22, 1 - d00 + d11 - d22, 1 - d00 - d11 + d22], axis=-1)
    k = np.argmax(sq, axis=-1)
    s = np.sqrt(np.maximum(np.take_along_axis(sq, k[..., None], axis=-1)[..., 0], 0.0))
    # Off-diagonal combinations: 4 q0 q1, 4 q0 q2, 4 q0 q3, 4 q1 q2, 4 q1 q3, 4 q2 q3
    p01 = D[..., 2, 1] - D[..., 1, 2]
    p02 = D[..., 0, 2] - D[..., 2, 0]
    p03 = D[..., 1, 0] - D[..., 0, 1]
    p12 = D[..., 1, 0] + D[..., 0, 1]
    p13 = D[..., 0, 2] + D[..., 2, 0]
    p23 = D[..., 2, 1] + D[..., 1, 2]
    rows = np.stack(
        [
            np.stack([s * s, p01, p02, p03], axis=-1),
            np.stack([p01, s * s, p12, p13], axis=-1),
            np.stack([p02, p12, s * s, p23], axis=-1),
            np.stack([p03, p13, p23, s * s], axis=-1),
        ],
        axis=-2,
    )
    q = np.take_along_axis(rows, k[..., None, None], axis=-2)[..., 0, :] / (2.0 * s[..., None])
    return canonical_quaternion(q)


def canonical_quaternion(q: ArrayLike) -> np.ndarray:
    """The representative with ``q0 >= 0`` of each rotation, shape (..., 4).

    Parameters
    ----------
    q : array-like, shape (..., 4)
        Quaternions ``[q0, q1, q2, q3]`` (scalar first).

    Returns
    -------
    ndarray, shape (..., 4)
        ``q`` where ``q0 >= 0``, ``-q`` elsewhere (the same rotation).
    """
    q = np.asarray(q, dtype=float)
    return np.where(q[..., :1] < 0, -q, q)


def quaternion_product(p: ArrayLike, q: ArrayLike) -> np.ndarray:
    """Hamilton product ``p o q`` (eq. 2's operation), shape (..., 4).

    ``matrix_from_quaternion(p o q) == matrix_from_quaternion(p) @ matrix_from_quaternion(q)``.

    Parameters
    ----------
    p, q : array-like, shape (..., 4)
        Quaternions, scalar first; broadcast against each other.

    Returns
    -------
    ndarray, shape (..., 4)
    """
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    p0, p1, p2, p3 = np.moveaxis(p, -1, 0)
    q0, q1, q2, q3 = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3,
            p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2,
            p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1,
            p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0,
        ],
        axis=-1,
    )


def quaternion_conjugate(q: ArrayLike) -> np.ndarray:
    """Conjugate ``(q0, -q1, -q2, -q3)``, shape (..., 4)."""
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quaternion_inverse(q: ArrayLike) -> np.ndarray:
    """Inverse ``q^-1 = conj(q) / |q|^2`` (eq. 2: ``q^-1 o q = 1``), shape (..., 4).

    Parameters
    ----------
    q : array-like, shape (..., 4)
        Quaternions, scalar first (not necessarily unit).

    Returns
    -------
    ndarray, shape (..., 4)
    """
    q = np.asarray(q, dtype=float)
    return quaternion_conjugate(q) / np.sum(q * q, axis=-1, keepdims=True)


def quaternion_xyzw_from_wxyz(q: ArrayLike) -> np.ndarray:
    """The scalar-last order of rerun, Foxglove and scipy from this project's scalar-first one
    (pytransform3d's ``quaternion_xyzw_from_wxyz``).

    Parameters
    ----------
    q : array-like, shape (..., 4)
        ``[q0, q1, q2, q3]``, scalar first.

    Returns
    -------
    ndarray, shape (..., 4)
        ``[q1, q2, q3, q0]``.
    """
    return np.asarray(q, dtype=float)[..., [1, 2, 3, 0]]


def quaternion_from_rotation_vector(theta: ArrayLike) -> np.ndarray:
    """Exponential map: the unit quaternion of the rotation vector ``theta``.

    Parameters
    ----------
    theta : array-like, shape (..., 3)
        Rotation axis times angle, rad.

    Returns
    -------
    q : ndarray, shape (..., 4)
        ``(cos(|theta|/2), sin(|theta|/2) theta/|theta|)`` (eq. 1b with
        ``theta_u = |theta| / 2``).
    """
    theta = np.asarray(theta, dtype=float)
    angle = np.linalg.norm(theta, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(x/2)/x, with its series near 0
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(angle > 1e-8, np.sin(half) / np.where(angle > 0, angle, 1.0), 0.5 - angle**2 / 48.0)
    return np.concatenate([np.cos(half), k * theta], axis=-1)


def rotation_vector_from_quaternion(q: ArrayLike) -> np.ndarray:
    """Logarithmic map: the rotation vector (rad) of unit quaternions, shape (..., 3).

    The canonical form ``q0 >= 0`` is taken first, so the angle is in [0, pi].

    Parameters
    ----------
    q : array-like, shape (..., 4)
        Unit quaternions, scalar first.

    Returns
    -------
    ndarray, shape (..., 3)
        Axis times angle, rad.
    """
    q = canonical_quaternion(q)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(s > 1e-12, angle / np.where(s > 0, s, 1.0), 2.0 / np.maximum(q[..., :1], 1e-300))
    return k * v


def rotation_angle(q: ArrayLike) -> np.ndarray:
    """Rotation angle (rad) of unit quaternions, in [0, pi], shape (...).

    Parameters
    ----------
    q : array-like, shape (..., 4)
        Unit quaternions, scalar first.

    Returns
    -------
    ndarray, shape (...)
        ``2 atan2(|q_v|, |q0|)``, rad.
    """
    q = np.asarray(q, dtype=float)
    return 2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))


def quaternion_error_from_angle(q: ArrayLike, theta: ArrayLike) -> np.ndarray:
    """First-order quaternion change of a small rotation applied on the left.

    ``exp(theta) o q = q + dq + O(theta^2)`` with

    .. math:: \\delta q = \\tfrac12 (0, \\theta) \\circ q

    Parameters
    ----------
    q : array-like, shape (..., 4)
        Unit quaternions.
    theta : array-like, shape (..., 3)
        Small rotation vectors in the base frame, rad.

    Returns
    -------
    dq : ndarray, shape (..., 4)
        ``(dq0, dq1, dq2, dq3)``; the pose error of eq. (22) uses ``dq1..dq3``.
    """
    theta = np.asarray(theta, dtype=float)
    zero = np.zeros(theta.shape[:-1] + (1,))
    return 0.5 * quaternion_product(np.concatenate([zero, theta], axis=-1), q)


def angle_from_quaternion_error(q: ArrayLike, dq_vector: ArrayLike) -> np.ndarray:
    """Small rotation vector (rad, base frame) of a quaternion error, inverse of
    :func:`quaternion_error_from_angle`.

    Only ``dq1..dq3`` are given (as in eq. 22); ``dq0`` follows from the unit
    norm to first order, ``dq0 = -(q1 dq1 + q2 dq2 + q3 dq3) / q0``, so
    ``q0 > 0`` is required (rotations below 180 degrees). Then
    ``theta = 2 vec(dq o q^-1)``.

    Parameters
    ----------
    q : array-like, shape (..., 4)
        Unit quaternions with ``q0 > 0``.
    dq_vector : array-like, shape (..., 3)
        ``(dq1, dq2, dq3)``.

    Returns
    -------
    theta : ndarray, shape (..., 3)
    """
    q = np.asarray(q, dtype=float)
    dv = np.asarray(dq_vector, dtype=float)
    batch = np.broadcast_shapes(q.shape[:-1], dv.shape[:-1])
    q = np.broadcast_to(q, batch + (4,))
    dv = np.broadcast_to(dv, batch + (3,))
    dq0 = -np.sum(q[..., 1:] * dv, axis=-1, keepdims=True) / q[..., :1]
    dq = np.concatenate([dq0, dv], axis=-1)
    return 2.0 * quaternion_product(dq, quaternion_conjugate(q))[..., 1:]


def angle_jacobian_from_quaternion_error(q: ArrayLike) -> np.ndarray:
    """Linear map from ``(dq1, dq2, dq3)`` to the small rotation vector, shape (..., 3, 3).

    ``angle_from_quaternion_error(q, dv) == angle_jacobian_from_quaternion_error(q) @ dv``.
    """
    q = np.asarray(q, dtype=float)
    eye = np.broadcast_to(np.eye(3), q.shape[:-1] + (3, 3))
    return np.moveaxis(angle_from_quaternion_error(q[..., None, :], eye), -2, -1)
