"""The batched perturbed solver of the Monte Carlo: the poses of ``B`` perturbed
geometries at the ``M`` commanded poses of a study, on their home aspect (as
:func:`~ucr3core.forward_kinematics` defines it), each (sample, pose) pair
solved in the cheapest certified way (``docs/kinematics.md``, "The study
kernel"): Newton from the linear prediction ``nominal + T_R dE`` (eq. 19),
certified, else the deformation of the geometry from the nominal pose, else
the motion from the home pose, which may meet a fold (does not assemble).

:class:`StudyGrid` holds what the samples share (the nominal poses, ``T_R``,
the nominal constraint Jacobians, their pivots, the home pose);
:func:`solve_perturbed` solves a batch of parameter errors on it. The fast
path is the compiled lanes (:mod:`._fk_lanes`) or its NumPy reference
(``backend="numpy"``); the pairs it leaves uncertified go to the compiled
continuation (:mod:`._fk_continuation`) on both backends.
"""

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from ..options import Backend
from .fk_constants import (
    CONTRACTION,
    FK_CONVERGED,
    FK_TOL,
    FOLD_FRACTION,
    HOME_LENGTH,
    MAX_CORRECTOR,
    RATIO_CHANGE,
    STEP0,
    STEP_MIN,
    UNCERTIFIED,
)
from .forward import certified_root, compiled_kernels, home_pose, signed_ratio, steady_newton
from .kinematics import jacobian_at, loop_state, origin_from_pose, pose_from_origin
from .quaternions import canonical_quaternion, matrix_from_quaternion

if TYPE_CHECKING:
    from .geometry import Geometry


class StudyGrid:
    """What the samples of a study share, at its ``M`` commanded poses.

    Parameters
    ----------
    geometry : Geometry
        The nominal geometry (its ``errors`` are the base the samples' errors add to).
    lengths : ndarray, shape (M, 3)
        Commanded limb lengths, mm.
    nominal : ndarray, shape (M, 7)
        The nominal robot's poses at ``lengths`` (on its home aspect).
    T_R : ndarray, shape (M, 6, 23)
        The error Jacobian at ``nominal`` (:func:`~ucr3core.error_jacobian`, eq. 14).
    home : ndarray, shape (7,), optional
        The home pose of ``geometry`` (default :func:`~ucr3core.mechanism.forward.home_pose`).

    Attributes
    ----------
    J : ndarray, shape (M, 6, 6)
        The nominal constraint Jacobians (:func:`~ucr3core.mechanism.kinematics.constraint_jacobian`).
    ratio : ndarray, shape (M,)
        Their signed Hadamard ratios (:func:`~ucr3core.mechanism.forward.signed_ratio`): the
        reference of the certificate.
    p_home, q_home : ndarray, shapes (3,) and (4,)
        The platform centre (mm) and quaternion of the home pose.
    """

    def __init__(self, geometry: "Geometry", lengths: np.ndarray, nominal: np.ndarray, T_R: np.ndarray, home: np.ndarray | None = None) -> None:
        self.geometry, self.lengths, self.nominal, self.T_R = geometry, lengths, nominal, T_R
        self.J = np.ascontiguousarray(loop_state(geometry, nominal).jacobian)
        self.ratio = signed_ratio(self.J)
        self.home = home_pose(geometry) if home is None else home
        self.p_home, self.q_home = origin_from_pose(self.home, geometry.L_OE)
        self._pivots: np.ndarray | None = None

    def pivots(self) -> np.ndarray:
        """The row pivots (M, 6) of partial pivoting on the nominal Jacobians (the study kernel factors
        every sample's Jacobian of a pose with them)."""
        if self._pivots is None:
            self._pivots = compiled_kernels("numba").factor_jacobians(self.J)[1]
        return self._pivots

    def subset(self, rows: np.ndarray) -> "StudyGrid":
        """The grid of the poses ``rows`` only (the home pose kept)."""
        return StudyGrid(self.geometry, self.lengths[rows], self.nominal[rows], self.T_R[rows], self.home)


class PerturbedPoses(NamedTuple):
    """What :func:`solve_perturbed` found, per (sample, pose): ``poses`` (B, M, 7);
    ``status`` (B, M), an index into :data:`~ucr3core.FK_STATUS`; ``s`` (B, M), where
    the motion from home met a fold (1 elsewhere); ``how`` (B, M): 0 the certified
    Newton iteration from the linear prediction, 1 the deformation path, 2 the
    motion from home."""

    poses: np.ndarray
    status: np.ndarray
    s: np.ndarray
    how: np.ndarray


def solve_perturbed(grid: StudyGrid, dE: np.ndarray, *, backend: Backend = "auto") -> PerturbedPoses:
    """The poses of ``B`` perturbed geometries at the ``M`` poses of ``grid`` on their
    home aspect (:func:`~ucr3core.forward_kinematics`).

    Parameters
    ----------
    grid : StudyGrid
        The commanded poses and what the samples share.
    dE : ndarray, shape (B, 23)
        The samples' parameter errors (mm), added to ``grid.geometry.errors``.
    backend : {"auto", "numba", "numpy"}
        The compiled lanes or the NumPy fast path (same certificate); the
        continuation is compiled on both.

    Returns
    -------
    PerturbedPoses
        ``(poses, status, s, how)``, each (B, M, ...).
    """
    geometry = grid.geometry
    A, a, dr, L = (np.ascontiguousarray(v) for v in geometry.joints_of(geometry.errors + dE))
    kernels = compiled_kernels(backend)
    if kernels is not None:
        poses, status = kernels.study_grid(
            A=A,
            a=a,
            u=geometry.axes,
            L=L,
            dr=dr,
            lengths=grid.lengths,
            nominal=grid.nominal,
            nominal_ratio=grid.ratio,
            T_R=np.ascontiguousarray(grid.T_R),
            dE=np.ascontiguousarray(dE),
            piv=grid.pivots(),
            tol=FK_TOL,
            contraction=CONTRACTION,
            ratio_change=RATIO_CHANGE,
        )
    else:
        poses, status = _fast_path_numpy(grid, dE, A, a, dr, L)
    return PerturbedPoses(*_continue_uncertified(grid, poses, status, A, a, dr, L))


def _fast_path_numpy(grid: StudyGrid, dE: np.ndarray, A: np.ndarray, a: np.ndarray, dr: np.ndarray, L: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The NumPy fast path of :func:`solve_perturbed`: Newton from the linear prediction,
    certified as in the kernel; poses (B, M, 7) and status (B, M), UNCERTIFIED where not."""
    geometry, lengths, nominal, T_R = grid.geometry, grid.lengths, grid.nominal, grid.T_R
    lin = np.einsum("mjk,bk->bmj", T_R, dE)
    guess = np.broadcast_to(nominal, lin.shape[:2] + (7,)).copy()
    guess[..., :3] += lin[..., :3]
    qv = guess[..., 4:] + lin[..., 3:]
    guess[..., 3] = np.sqrt(np.maximum(1.0 - np.sum(qv * qv, axis=-1), 0.0))
    guess[..., 4:] = qv
    D = matrix_from_quaternion(guess[..., 3:])
    p0 = guess[..., :3] - D[..., :, 2] * L[:, None, None]
    target = (lengths[None] + dr[:, None, :]).reshape(-1, 3)
    B, M = lin.shape[:2]
    shape = (B, M, 3, 3)
    Af, af = np.broadcast_to(A[:, None], shape).reshape(-1, 3, 3), np.broadcast_to(a[:, None], shape).reshape(-1, 3, 3)
    p, q, certified = steady_newton(Af, af, geometry.axes, target, p0.reshape(-1, 3), guess[..., 3:].reshape(-1, 4), FK_TOL, 50)
    certified &= certified_root(signed_ratio(jacobian_at(Af, af, geometry.axes, p, q)), np.tile(grid.ratio, B), p, q)
    q = canonical_quaternion(q)
    poses = pose_from_origin(p, q, np.repeat(L, M)).reshape(B, M, 7)
    status = np.where(certified, FK_CONVERGED, UNCERTIFIED).reshape(B, M)
    return poses, status


def _continue_uncertified(
    grid: StudyGrid, poses: np.ndarray, status: np.ndarray, A: np.ndarray, a: np.ndarray, dr: np.ndarray, L: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Steps 2-3 of the study kernel (``continue_grid``) for the pairs the fast path
    did not certify; returns poses, status, s and how, all (B, M)."""
    from . import _fk_continuation

    geometry = grid.geometry
    s, how = np.ones(status.shape), np.zeros(status.shape, dtype=np.int64)
    rest = np.ascontiguousarray(np.argwhere(status < 0))  # C order whatever argwhere returns: one compiled signature
    if len(rest):
        i, j = rest[:, 0], rest[:, 1]
        poses[i, j], status[i, j], s[i, j], how[i, j] = _fk_continuation.continue_grid(
            pairs=rest,
            deform=status[i, j] == UNCERTIFIED,
            A=A,
            a=a,
            u=geometry.axes,
            L=L,
            dr=dr,
            lengths=grid.lengths,
            nominal=grid.nominal,
            A0=geometry.base_joints,
            a0=geometry.platform_joints,
            dr0=geometry.length_offsets,
            L0=geometry.L_OE,
            home=np.full(3, HOME_LENGTH),
            p_home=grid.p_home,
            q_home=grid.q_home,
            tol=FK_TOL,
            h0=STEP0,
            h_min=STEP_MIN,
            max_corrector=MAX_CORRECTOR,
            ratio_change=RATIO_CHANGE,
            fold_fraction=FOLD_FRACTION,
        )
    return poses, status, s, how
