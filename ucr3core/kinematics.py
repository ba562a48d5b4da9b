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
"""

import functools
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any, Literal, overload

import numpy as np
from numpy.typing import ArrayLike

from .options import BACKENDS, BRANCHES, Backend, Branch
from .quaternions import (
    canonical_quaternion,
    check_quaternion,
    matrix_from_quaternion,
    quaternion_from_rotation_vector,
    quaternion_product,
)
from .validation import check_choice

if TYPE_CHECKING:
    from .geometry import Geometry


#: Status codes of :func:`forward_kinematics`, indexed by ``FKInfo.status``.
FK_STATUS = (
    "converged",
    "no convergence (lengths unreachable, or the guess is on another branch)",
    "singular constraint Jacobian",
    "converged to another assembly mode (platform below the base, upside down, "
    "or beyond a forward singularity from the home pose)",
    "does not assemble: the motion from the home pose meets a singularity (a fold) before these lengths",
    "beyond the actuator stroke",
)
FK_CONVERGED, FK_MAX_ITER, FK_SINGULAR, FK_WRONG_BRANCH, FK_NO_ASSEMBLY, FK_STROKE = range(6)

#: The home pose: the level platform with every commanded length at
#: ``HOME_LENGTH`` mm, the middle of the default actuator stroke [250, 400] of
#: :class:`~ucr3core.Workspace` (a home inside the stroke, so that the motion from
#: it to any commanded lengths within the stroke stays within it).
HOME_LENGTH = 325.0

# Continuation (the pose of a perturbed robot, see forward_kinematics):
#: a Newton or chord iteration certifies its root when every step is at most
#: this fraction of the one before;
CONTRACTION = 0.5
#: and the signed Hadamard ratio of the constraint Jacobian keeps its sign and
#: changes by less than this factor (either way) from the nominal pose; the same
#: bound holds each continuation step.
RATIO_CHANGE = 3.0
#: First and smallest continuation step (in the path parameter s in [0, 1]: a
#: fold is located to STEP_MIN), corrector iterations per step. The deformation
#: of the geometry starts with the whole way (its tangent is the linear
#: prediction), the motion from home with a quarter.
STEP0, STEP_MIN, MAX_CORRECTOR = 1.0, 1e-5, 8
MOTION_STEP0 = 0.25
#: The steps fell below STEP_MIN at a fold when the last two accepted points put a
#: quadratic fold (the squared Hadamard ratio linear in s) within FOLD_GAP ahead,
#: or the ratio is below FOLD_FRACTION of its value at the start; otherwise it is
#: a solver failure.
FOLD_GAP = 1e-3
FOLD_FRACTION = 0.05

#: Below this Hadamard ratio ``|det J| / prod(|row|)`` the constraint Jacobian
#: counts as singular.
SINGULAR_RATIO = 1e-12

#: Default tolerance on the constraint residuals of forward kinematics, mm.
FK_TOL = 1e-11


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
        raise ValueError(
            f"The '{name}' argument must be within the stroke [{lo:g}, {hi:g}] mm; got {float(lengths[index])!r} at index {index}"
        )
    return lengths


def _limb_vectors(p, D, A, a):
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
    """
    poses = check_poses(poses)
    D = matrix_from_quaternion(poses[..., 3:])
    origin = poses[..., :3] - D[..., :, 2] * np.asarray(geometry.L_OE)[..., None]
    w, d = _limb_vectors(origin, D, geometry.base_joints, geometry.platform_joints)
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
    """``(z_E, q1, q2)`` of poses, shape (..., 3); inverse of :func:`pose_from_tilt`."""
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


@dataclass(frozen=True)
class FKInfo:
    """Per-pose diagnostics of :func:`forward_kinematics`.

    Attributes
    ----------
    status : ndarray of int, shape (...)
        Index into :data:`FK_STATUS` (0: converged).
    residual : ndarray, shape (...)
        Largest absolute constraint residual at the returned pose, mm.
    iterations : ndarray of int, shape (...)
        Newton iterations used (0 on the home branch, where the count is the continuation's).
    s : ndarray, shape (...)
        Where the motion from home met a fold, as the fraction of the way in
        length space (``status`` 4); 1 elsewhere.
    path : ndarray of int, shape (...)
        How the home branch was solved: 0 a certified Newton root from the
        guess, 1 the deformation of the geometry from the nominal pose, 2 the
        motion from home (``docs/kinematics.md``).
    """

    status: np.ndarray
    residual: np.ndarray
    iterations: np.ndarray
    s: np.ndarray | None = None
    path: np.ndarray | None = None

    @property
    def reason(self) -> np.ndarray:
        """Status as text, array of str, shape (...)."""
        return np.asarray(FK_STATUS, dtype=object)[self.status]


def home_pose(geometry: "Geometry") -> np.ndarray:
    """The home pose of ``geometry`` (7,): the pose at the home lengths
    ``HOME_LENGTH`` mm with the platform level for the nominal geometry (for a
    perturbed one, nearly level), solved by Newton from the level guess."""
    lengths = np.full(3, HOME_LENGTH)
    p, q = origin_from_pose(home_guess(geometry, lengths), geometry.L_OE)
    p, q, status, _, _ = newton(geometry.base_joints, geometry.platform_joints, geometry.axes, (lengths + geometry.length_offsets)[None],
                                p[None], q[None], FK_TOL, 50, "auto", True)
    if status[0] != FK_CONVERGED:
        raise ValueError(f"The geometry has no home pose at the home lengths {HOME_LENGTH} mm: {FK_STATUS[status[0]]}")
    return pose_from_origin(p[0], q[0], geometry.L_OE)


def home_guess(geometry: "Geometry", lengths: ArrayLike) -> np.ndarray:
    """A starting pose for forward kinematics: level platform at the mean limb length.

    ``q = 1`` and ``O' = (0, 0, z)`` with ``z = sqrt(rbar^2 - (R_B - R_m)^2)``,
    ``rbar`` the mean true limb length; shape (..., 7).
    """
    lengths = np.asarray(lengths, dtype=float)
    rbar = np.mean(lengths + geometry.length_offsets, axis=-1)
    dr = geometry.base_radius - geometry.platform_radius
    z = np.sqrt(np.maximum(rbar**2 - dr**2, (0.1 * rbar) ** 2))
    batch = lengths.shape[:-1]
    poses = np.zeros(batch + (7,))
    poses[..., 2] = z + geometry.L_OE
    poses[..., 3] = 1.0
    return poses


@overload
def forward_kinematics(
    geometry: "Geometry", lengths: ArrayLike, guess: ArrayLike | None = ..., *, stroke: tuple[float, float] | None = ..., branch: Branch = ...,
    tol: float = ..., max_iter: int = ..., return_info: Literal[False] = ..., backend: Backend = ...,
) -> tuple[np.ndarray, np.ndarray]: ...


@overload
def forward_kinematics(
    geometry: "Geometry", lengths: ArrayLike, guess: ArrayLike | None = ..., *, stroke: tuple[float, float] | None = ..., branch: Branch = ...,
    tol: float = ..., max_iter: int = ..., return_info: Literal[True], backend: Backend = ...,
) -> tuple[np.ndarray, np.ndarray, "FKInfo"]: ...


def forward_kinematics(
    geometry: "Geometry",
    lengths: ArrayLike,
    guess: ArrayLike | None = None,
    *,
    stroke: tuple[float, float] | None = None,
    branch: Branch = "home",
    tol: float = FK_TOL,
    max_iter: int = 50,
    return_info: bool = False,
    backend: Backend = "auto",
) -> tuple[np.ndarray, np.ndarray] | tuple[np.ndarray, np.ndarray, "FKInfo"]:
    """Pose of the end effector from commanded limb lengths, for any geometry.

    Solves the six constraints (module docstring) by Newton's method on the
    platform centre and a multiplicative rotation update
    ``q <- exp(dtheta) o q``, with a backtracking line search on the residual
    norm. The accepted solution is the assembly mode of the home pose: the
    platform above the base (``z_O' > 0``, ``Z'`` pointing up) and on the home
    side of the forward singularity (``det`` of :func:`constraint_jacobian`
    positive, as at the level home pose); a solution on another mode is
    flagged, not returned.

    Parameters
    ----------
    geometry : Geometry
        Nominal or perturbed.
    lengths : array-like, shape (..., 3)
        Commanded limb lengths, mm (finite, positive).
    guess : array-like, shape (..., 7), optional
        Starting poses (broadcast against ``lengths``); the nominal pose of the
        same commanded lengths is the natural guess for a perturbed geometry.
        By default :func:`home_guess` (level platform).
    stroke : (float, float), optional
        Actuator limits (mm); commanded lengths outside raise ``ValueError``
        (for instance ``Workspace().stroke``).
    branch : {"home", "any"}
        ``"home"`` accepts only the home assembly mode (above); ``"any"``
        accepts any converged solution with the platform above the base and
        ``Z'`` up, on whichever side of the forward singularity ``guess`` led
        to (for the paper's poses beyond it, and for model poses computed
        from measured poses as guesses).
    tol : float
        Convergence when every constraint residual is below ``tol`` mm.
    max_iter : int
        Newton iterations at most.
    return_info : bool
        Also return an :class:`FKInfo`.
    backend : {"auto", "numba", "numpy"}
        The compiled per-pose kernel (``"numba"``, the default when numba is
        installed) or the batched NumPy reference implementation; both run
        the same iteration and agree to rounding.

    Returns
    -------
    poses : ndarray, shape (..., 7)
        ``[x_E, y_E, z_E, q0, q1, q2, q3]``; NaN where not converged.
    converged : ndarray of bool, shape (...)
        False for unreachable lengths, singular configurations, no
        convergence or another assembly mode; ``info.reason`` says which.
    info : FKInfo
        Only with ``return_info=True``.
    """
    lengths = check_lengths(lengths)
    if stroke is not None:
        check_stroke(lengths, stroke)
    check_choice(branch, BRANCHES, "branch")
    given = guess is not None
    guess = home_guess(geometry, lengths) if guess is None else check_poses(guess, "guess")
    batch = np.broadcast_shapes(lengths.shape[:-1], guess.shape[:-1])
    flat_len = np.broadcast_to(lengths, batch + (3,)).reshape(-1, 3)
    flat_guess = np.broadcast_to(guess, batch + (7,)).reshape(-1, 7)
    s_fold = np.ones(len(flat_len))
    path = np.zeros(len(flat_len), dtype=int)
    if branch == "home":
        p, q, status, residual, s_fold, path = _home_aspect(geometry, flat_len, flat_guess, given, tol, max_iter, backend)
        iters = np.zeros(len(flat_len), dtype=int)
    else:
        p, q, status, residual, iters = newton(
            geometry.base_joints, geometry.platform_joints, geometry.axes, flat_len + geometry.length_offsets,
            *origin_from_pose(flat_guess, geometry.L_OE), tol, max_iter, backend, False,
        )
    poses = pose_from_origin(p, q, geometry.L_OE)
    ok = status == FK_CONVERGED
    poses[~ok] = np.nan
    poses = poses.reshape(batch + (7,))
    converged = ok.reshape(batch)
    if return_info:
        return poses, converged, FKInfo(status.reshape(batch), residual.reshape(batch), iters.reshape(batch), s_fold.reshape(batch), path.reshape(batch))
    return poses, converged


def _home_aspect(geometry, lengths, guess, given, tol, max_iter, backend):
    """``(p, q, status, residual, s, path)`` of flat batches on the home aspect: a Newton root
    from the guess where certified (:data:`CONTRACTION`, :data:`RATIO_CHANGE`),
    else the continuation from the home pose (:func:`forward_kinematics`)."""
    from . import _fk_numba  # the continuation is compiled (both backends)

    nominal = geometry.nominal()
    p_home, q_home = nominal_home(nominal.base_radius, nominal.platform_radius)
    n = len(lengths)
    home = np.full(3, HOME_LENGTH)
    args = (nominal.base_joints, nominal.platform_joints, nominal.length_offsets, nominal.L_OE, home, p_home, q_home, tol, max_iter)
    continuation = (RATIO_CHANGE, STEP0, STEP_MIN, MAX_CORRECTOR, FOLD_FRACTION, NOMINAL_GUESS_TOL)
    A, a, dr, L = geometry.base_joints, geometry.platform_joints, geometry.length_offsets, geometry.L_OE
    if compiled_kernels(backend) is not None:
        return _fk_numba.home_branch(A, a, geometry.axes, dr, L, np.ascontiguousarray(lengths), np.ascontiguousarray(guess), bool(given),
                                     *args, CONTRACTION, *continuation)
    # the NumPy path: the certified Newton here, the rest by the compiled continuation
    p0, q0 = origin_from_pose(guess, L)
    state = loop_state(nominal, guess)
    nominal_residual = np.max(np.abs(np.concatenate([state.lengths - lengths - nominal.length_offsets, state.planes], axis=-1)), axis=-1)
    nominal_ratio = signed_ratio(state.jacobian)
    shape = (n, 3, 3)
    An, an = np.broadcast_to(A, shape), np.broadcast_to(a, shape)
    p, q, certified = steady_newton(An, an, geometry.axes, lengths + dr, p0, q0, tol, max_iter)
    ratio = signed_ratio(jacobian_at(An, an, geometry.axes, p, q)) if n else np.zeros(0)
    certified &= given & (nominal_residual < NOMINAL_GUESS_TOL) & certified_root(ratio, nominal_ratio, p, q)
    status, s, how = np.full(n, FK_CONVERGED), np.ones(n), np.zeros(n, dtype=np.int64)
    rest = np.flatnonzero(~certified)
    if rest.size:
        p[rest], q[rest], status[rest], _res, s[rest], how[rest] = _fk_numba.home_branch(
            A, a, geometry.axes, dr, L, lengths[rest], guess[rest], bool(given), *args, 0.0, *continuation)
    ratio = signed_ratio(jacobian_at(An, an, geometry.axes, p, q)) if n else np.zeros(0)
    near = np.flatnonzero((status == FK_CONVERGED) & (np.abs(ratio) < POLISH_RATIO))
    if near.size:  # polish as the kernel does
        pp, qq, _st, _r, _it = _newton_numpy(An[near], an[near], geometry.axes, (lengths + dr)[near], p[near], q[near], 1e-14, 3, False)
        p[near], q[near] = pp, qq
    f, _w, _d = _residual(p, q, An, an, geometry.axes, lengths + dr)
    return p, canonical_quaternion(q), status, np.max(np.abs(f), axis=-1), s, how


@functools.lru_cache(maxsize=64)
def nominal_home(base_radius: float, platform_radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Platform centre (3,) and quaternion (4,) of the home pose of a nominal
    geometry: level, with every limb at ``HOME_LENGTH`` (closed form)."""
    z = np.sqrt(HOME_LENGTH**2 - (base_radius - platform_radius) ** 2)
    p, q = np.array([0.0, 0.0, z]), np.array([1.0, 0.0, 0.0, 0.0])
    p.setflags(write=False)
    q.setflags(write=False)
    return p, q


#: Below this Hadamard ratio of J at a root (typical workspace poses: 1e-5 to 1e-4)
#: a residual at the tolerance still leaves the pose uncertain by about
#: residual / ratio: up to three more Newton steps polish it.
POLISH_RATIO = 1e-6

#: A guess is the nominal pose of its lengths when the nominal constraints hold there to this, mm.
NOMINAL_GUESS_TOL = 1e-6


def signed_ratio(J: np.ndarray) -> np.ndarray:
    """The signed Hadamard ratio ``det J / prod(row norms)`` of constraint Jacobians
    (..., 6, 6): in [-1, 1], positive on the home assembly mode, 0 at a singularity
    (and where not finite)."""
    with np.errstate(all="ignore"):
        ratio = np.linalg.det(J) / np.prod(np.linalg.norm(J, axis=-1), axis=-1)
    return np.where(np.isfinite(ratio), ratio, 0.0)


def certified_root(ratio: np.ndarray, reference: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The certificate of a root on the home aspect, on flat batches: its Hadamard
    ``ratio`` is positive and within a factor :data:`RATIO_CHANGE` of the
    ``reference`` ratio (at the nominal pose), the platform centre ``p`` is above
    the base and ``Z'`` (of the quaternion ``q``) points up. (The kernels apply the
    same test, with the contraction of the iteration, pose by pose.)"""
    with np.errstate(all="ignore"):
        change = ratio / reference
    return (ratio > 0) & (change > 1 / RATIO_CHANGE) & (change < RATIO_CHANGE) & (p[:, 2] > 0) & (matrix_from_quaternion(q)[:, 2, 2] > 0)


def jacobian_at(A: np.ndarray, a: np.ndarray, u: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Constraint Jacobians (n, 6, 6) of flat batches: joints ``A, a`` (n, 3, 3),
    axes ``u``, platform centres ``p`` (n, 3) and quaternions ``q`` (n, 4)."""
    w, d = _limb_vectors(p, matrix_from_quaternion(q), A, a)
    return constraint_jacobian(w, d, np.broadcast_to(u, w.shape))[0]


def steady_newton(A, a, u, target, p, q, tol, max_iter):
    """Full Newton steps on flat batches; ``(p, q, certified)`` with ``certified``
    where every step is at most :data:`CONTRACTION` times the one before."""
    p, q = np.array(p, dtype=float), np.array(q, dtype=float)
    n = len(target)
    steady = np.ones(n, dtype=bool)
    done = np.zeros(n, dtype=bool)
    previous = np.full(n, np.inf)
    u = np.broadcast_to(u, A.shape)
    for _ in range(max_iter + 1):
        f, w, d = _residual(p, q, A, a, u, target)
        fmax = np.max(np.abs(f), axis=-1)
        done |= fmax < tol
        active = np.flatnonzero(~done & steady & np.isfinite(fmax))
        if not active.size:
            break
        J, _ = constraint_jacobian(w[active], d[active], u[active])
        ratio = _hadamard_ratio(J)
        good = ratio > SINGULAR_RATIO
        J[~good] = np.eye(6)
        step = -np.linalg.solve(J, f[active][..., None])[..., 0]
        size = np.max(np.abs(step), axis=-1)
        steady[active[~good | (size > CONTRACTION * previous[active])]] = False
        previous[active] = size
        move = active[steady[active]]
        keep = steady[active]
        p[move] += step[keep, :3]
        q[move] = quaternion_product(quaternion_from_rotation_vector(step[keep, 3:]), q[move])
        q[move] /= np.linalg.norm(q[move], axis=-1, keepdims=True)
    return p, q, done & steady


def _residual(p, q, A, a, u, target):
    D = matrix_from_quaternion(q)
    w, d = _limb_vectors(p, D, A, a)
    f = np.concatenate([np.linalg.norm(d, axis=-1) - target, np.einsum("...ik,...ik->...i", d, u)], axis=-1)
    return f, w, d


def compiled_kernels(backend: Backend) -> Any:
    """The numba kernels module for ``backend`` ("auto", "numba"), or None for
    the NumPy path ("numpy", or "auto" without numba)."""
    check_choice(backend, BACKENDS, "backend")
    if backend == "numpy":
        return None
    try:
        from . import _fk_numba
    except ImportError:
        if backend == "numba":
            raise
        return None
    return _fk_numba


def newton(A, a, u, target, p, q, tol, max_iter, backend="auto", home_only=True):
    """The damped Newton iteration of :func:`forward_kinematics` on a flat batch.

    Unchecked, for callers that prepared their arrays (the Monte Carlo).

    Parameters
    ----------
    A, a, u : ndarray, shape (3, 3) or (n, 3, 3)
        Base joints, platform joints (platform frame) and R-joint axes.
    target : ndarray, shape (n, 3)
        True limb lengths (commanded plus ``dr_i``), mm.
    p, q : ndarray, shapes (n, 3) and (n, 4)
        Starting platform centres (mm) and unit quaternions.
    tol, max_iter, backend, home_only
        As in :func:`forward_kinematics` (``home_only``: ``branch="home"``).

    Returns
    -------
    p, q, status, residual, iterations : ndarray
        Shapes (n, 3), (n, 4), (n,), (n,), (n,); ``status`` indexes :data:`FK_STATUS`.
    """
    kernels = compiled_kernels(backend)
    if kernels is not None:
        shape = (target.shape[0], 3, 3)
        # writable C-ordered (n, 3, 3) arrays whatever the caller's layout or broadcast: one compiled signature
        return kernels.newton(
            *(np.require(np.broadcast_to(x, shape), requirements=["C", "W"]) for x in (A, a, u)),
            np.ascontiguousarray(target), np.ascontiguousarray(p), np.ascontiguousarray(q),
            float(tol), int(max_iter), SINGULAR_RATIO, bool(home_only),
        )
    return _newton_numpy(A, a, u, target, p, q, tol, max_iter, home_only)


def _hadamard_ratio(J):
    """``|det J| / prod(row norms)`` in [0, 1]: 0 at a singularity, scale-free."""
    with np.errstate(all="ignore"):
        ratio = np.abs(np.linalg.det(J)) / np.prod(np.linalg.norm(J, axis=-1), axis=-1)
    return np.where(np.isfinite(ratio), ratio, 0.0)


def _newton_numpy(A, a, u, target, p, q, tol, max_iter, home_only=True):
    """Damped Newton iteration on flat batches; see :func:`forward_kinematics`.

    ``A, a, u`` broadcast against the batch (``(3, 3)`` or ``(n, 3, 3)``),
    ``target`` are true limb lengths ``(n, 3)``, ``p, q`` the starting centre
    and quaternion. Only unconverged poses are iterated.
    """
    n = target.shape[0]
    u = np.broadcast_to(u, (n, 3, 3))
    A = np.broadcast_to(A, (n, 3, 3))
    a = np.broadcast_to(a, (n, 3, 3))
    p = np.array(p, dtype=float)
    q = np.array(q, dtype=float)
    status = np.full(n, FK_MAX_ITER)
    iters = np.zeros(n, dtype=int)
    f, w, d = _residual(p, q, A, a, u, target)
    fmax = np.max(np.abs(f), axis=-1)
    active = np.flatnonzero(np.isfinite(fmax) & (fmax >= tol))
    status[fmax < tol] = FK_CONVERGED
    for it in range(1, max_iter + 1):
        if active.size == 0:
            break
        fa, wa, da = f[active], w[active], d[active]
        J, _ = constraint_jacobian(wa, da, u[active])
        singular = ~(_hadamard_ratio(J) > SINGULAR_RATIO)
        J[singular] = np.eye(6)
        step = -np.linalg.solve(J, fa[..., None])[..., 0]
        step[singular] = 0.0  # singular poses stop where they are
        norm0 = np.sum(fa * fa, axis=-1)
        t = np.ones(active.size)
        # Backtracking: halve the step where the residual norm grows (at most 6 times).
        for _ in range(7):
            pt = p[active] + t[:, None] * step[:, :3]
            qt = quaternion_product(quaternion_from_rotation_vector(t[:, None] * step[:, 3:]), q[active])
            qt /= np.linalg.norm(qt, axis=-1, keepdims=True)
            ft, wt, dt = _residual(pt, qt, A[active], a[active], u[active], target[active])
            worse = ~(np.sum(ft * ft, axis=-1) < norm0)
            worse &= t > 1.0 / 64.0
            if not np.any(worse):
                break
            t = np.where(worse, 0.5 * t, t)
        p[active], q[active] = pt, qt
        f[active], w[active], d[active] = ft, wt, dt
        iters[active] = it
        fmax = np.max(np.abs(ft), axis=-1)
        done = fmax < tol
        status[active[singular]] = FK_SINGULAR
        status[active[done]] = FK_CONVERGED
        active = active[~done & ~singular & np.isfinite(fmax)]
    residual = np.max(np.abs(f), axis=-1)
    D = matrix_from_quaternion(q)
    J, _ = constraint_jacobian(w, d, u)
    above = (p[:, 2] > 0) & (D[:, 2, 2] > 0)
    if home_only:
        above &= np.linalg.det(J) > 0
    status[(status == FK_CONVERGED) & ~above] = FK_WRONG_BRANCH
    return p, canonical_quaternion(q), status, residual, iters
