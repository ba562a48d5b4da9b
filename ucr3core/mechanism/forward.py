"""Forward kinematics of the 3-UCR manipulator (paper eq. 4, 8-10), the solver:
the pose on the home aspect from commanded limb lengths, for any geometry.

:func:`forward_kinematics` and its diagnostics (:class:`FKInfo`), the home
pose (:func:`home_pose`, :func:`home_guess`), the damped Newton iteration
(:func:`newton`: the compiled kernel of :mod:`._fk_newton`, or its batched
NumPy reference), the certificate of a root on the home aspect
(:func:`steady_newton`, :func:`signed_ratio`, :func:`certified_root`) and the
compiled kernels (:func:`compiled_kernels`). The continuation, taken where
Newton from the guess is not certified, is compiled only
(:mod:`._fk_home` on :mod:`._fk_continuation`, for both backends). The constants and status codes
are :mod:`.fk_constants`; the constraints and poses :mod:`.kinematics`.
"""

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, overload

import numpy as np
from numpy.typing import ArrayLike

from ..options import BACKENDS, BRANCHES, Backend, Branch
from ..validation import check_choice
from .fk_constants import (
    CONTRACTION,
    FK_CONVERGED,
    FK_MAX_ITER,
    FK_SINGULAR,
    FK_STATUS,
    FK_TOL,
    FK_WRONG_BRANCH,
    FOLD_FRACTION,
    HOME_LENGTH,
    MAX_CORRECTOR,
    NOMINAL_GUESS_TOL,
    POLISH_RATIO,
    RATIO_CHANGE,
    SINGULAR_RATIO,
    STEP0,
    STEP_MIN,
)
from .kinematics import check_lengths, check_poses, check_stroke, constraint_jacobian, jacobian_at, limb_vectors, loop_state, origin_from_pose, pose_from_origin
from .quaternions import canonical_quaternion, matrix_from_quaternion, quaternion_from_rotation_vector, quaternion_product

if TYPE_CHECKING:
    from .geometry import Geometry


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
    perturbed one, nearly level), solved by Newton from the level guess.

    Parameters
    ----------
    geometry : Geometry
        Nominal or perturbed.

    Returns
    -------
    ndarray, shape (7,)
        ``[x_E, y_E, z_E, q0, q1, q2, q3]``, mm, base frame.

    Raises
    ------
    ValueError
        When Newton does not converge there (a geometry without a home pose).
    """
    lengths = np.full(3, HOME_LENGTH)
    p, q = origin_from_pose(home_guess(geometry, lengths), geometry.L_OE)
    p, q, status, _, _ = newton(
        geometry.base_joints, geometry.platform_joints, geometry.axes, (lengths + geometry.length_offsets)[None], p[None], q[None], FK_TOL, 50, "auto", True
    )
    if status[0] != FK_CONVERGED:
        raise ValueError(f"The geometry has no home pose at the home lengths {HOME_LENGTH} mm: {FK_STATUS[status[0]]}")
    return pose_from_origin(p[0], q[0], geometry.L_OE)


def home_guess(geometry: "Geometry", lengths: ArrayLike) -> np.ndarray:
    """A starting pose for forward kinematics: level platform at the mean limb length.

    ``q = 1`` and ``O' = (0, 0, z)`` with ``z = sqrt(rbar^2 - (R_B - R_m)^2)``,
    ``rbar`` the mean true limb length; shape (..., 7).

    Parameters
    ----------
    geometry : Geometry
        Nominal or perturbed (its length offsets ``dr_i`` count).
    lengths : array-like, shape (..., 3)
        Commanded limb lengths, mm.

    Returns
    -------
    ndarray, shape (..., 7)
        The level poses, ``[0, 0, z + L_OE, 1, 0, 0, 0]``.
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
    geometry: "Geometry",
    lengths: ArrayLike,
    guess: ArrayLike | None = ...,
    *,
    stroke: tuple[float, float] | None = ...,
    branch: Branch = ...,
    tol: float = ...,
    max_iter: int = ...,
    return_info: Literal[False] = ...,
    backend: Backend = ...,
) -> tuple[np.ndarray, np.ndarray]: ...


@overload
def forward_kinematics(
    geometry: "Geometry",
    lengths: ArrayLike,
    guess: ArrayLike | None = ...,
    *,
    stroke: tuple[float, float] | None = ...,
    branch: Branch = ...,
    tol: float = ...,
    max_iter: int = ...,
    return_info: Literal[True],
    backend: Backend = ...,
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
            geometry.base_joints,
            geometry.platform_joints,
            geometry.axes,
            flat_len + geometry.length_offsets,
            *origin_from_pose(flat_guess, geometry.L_OE),
            tol,
            max_iter,
            backend,
            False,
        )
    poses = pose_from_origin(p, q, geometry.L_OE)
    ok = status == FK_CONVERGED
    poses[~ok] = np.nan
    poses = poses.reshape(batch + (7,))
    converged = ok.reshape(batch)
    if return_info:
        return poses, converged, FKInfo(status.reshape(batch), residual.reshape(batch), iters.reshape(batch), s_fold.reshape(batch), path.reshape(batch))
    return poses, converged


def _home_aspect(geometry: "Geometry", lengths: np.ndarray, guess: np.ndarray, given: bool, tol: float, max_iter: int, backend: Backend) -> tuple:
    """``(p, q, status, residual, s, path)`` of flat batches on the home aspect: a Newton root
    from the guess where certified (:data:`CONTRACTION`, :data:`RATIO_CHANGE`),
    else the continuation from the home pose (:func:`forward_kinematics`)."""
    from . import _fk_home  # the continuation is compiled (both backends)

    nominal = geometry.nominal()
    p_home, q_home = nominal_home(nominal.base_radius, nominal.platform_radius)
    n = len(lengths)
    home = np.full(3, HOME_LENGTH)
    args = (nominal.base_joints, nominal.platform_joints, nominal.length_offsets, nominal.L_OE, home, p_home, q_home, tol, max_iter)
    continuation = (RATIO_CHANGE, STEP0, STEP_MIN, MAX_CORRECTOR, FOLD_FRACTION, NOMINAL_GUESS_TOL)
    A, a, dr, L = geometry.base_joints, geometry.platform_joints, geometry.length_offsets, geometry.L_OE
    if compiled_kernels(backend) is not None:
        return _fk_home.home_branch(
            A, a, geometry.axes, dr, L, np.ascontiguousarray(lengths), np.ascontiguousarray(guess), bool(given), *args, CONTRACTION, *continuation
        )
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
        p[rest], q[rest], status[rest], _res, s[rest], how[rest] = _fk_home.home_branch(
            A, a, geometry.axes, dr, L, np.ascontiguousarray(lengths[rest]), np.ascontiguousarray(guess[rest]), bool(given), *args, 0.0, *continuation
        )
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


def steady_newton(
    A: np.ndarray, a: np.ndarray, u: np.ndarray, target: np.ndarray, p: np.ndarray, q: np.ndarray, tol: float, max_iter: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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


def _residual(p: np.ndarray, q: np.ndarray, A: np.ndarray, a: np.ndarray, u: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    D = matrix_from_quaternion(q)
    w, d = limb_vectors(p, D, A, a)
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


def newton(
    A: np.ndarray,
    a: np.ndarray,
    u: np.ndarray,
    target: np.ndarray,
    p: np.ndarray,
    q: np.ndarray,
    tol: float,
    max_iter: int,
    backend: Backend = "auto",
    home_only: bool = True,
) -> tuple:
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
            np.ascontiguousarray(target),
            np.ascontiguousarray(p),
            np.ascontiguousarray(q),
            float(tol),
            int(max_iter),
            SINGULAR_RATIO,
            bool(home_only),
        )
    return _newton_numpy(A, a, u, target, p, q, tol, max_iter, home_only)


def _hadamard_ratio(J: np.ndarray) -> np.ndarray:
    """``|det J| / prod(row norms)`` in [0, 1]: 0 at a singularity, scale-free."""
    with np.errstate(all="ignore"):
        ratio = np.abs(np.linalg.det(J)) / np.prod(np.linalg.norm(J, axis=-1), axis=-1)
    return np.where(np.isfinite(ratio), ratio, 0.0)


def _newton_numpy(
    A: np.ndarray, a: np.ndarray, u: np.ndarray, target: np.ndarray, p: np.ndarray, q: np.ndarray, tol: float, max_iter: int, home_only: bool = True
) -> tuple:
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
