"""Compiled forward kinematics on the home aspect (numba), pose by pose: :func:`home_branch`
serves :func:`ucr3core.forward_kinematics` (``branch="home"``): full Newton from the guess when
it is certified, else the continuation of :mod:`._fk_continuation` (the deformation of the
geometry from the nominal pose, then the motion from home). Built on :mod:`._fk_newton` and
:mod:`._fk_continuation`.
"""

import numpy as np
from numba import njit

from ..threads import run_ranges
from ._fk_continuation import continue_pair, track_work
from ._fk_newton import constraint_residual, jacobian, matrix, max_abs6, newton_work, polish, ratio_at, solve6, steady_newton
from .fk_constants import FK_CONVERGED, POLISH_RATIO


@njit(cache=True, error_model="numpy")
def _start_from_guess(g: np.ndarray, L: float, L0: float, R: np.ndarray, p: np.ndarray, p_nom: np.ndarray, q: np.ndarray, q_nom: np.ndarray) -> None:
    """A guess ``g`` (7,) as :func:`home_branch`'s start: its quaternion made unit with q0 >= 0
    into ``q`` and ``q_nom``, its matrix into ``R``, and the platform centre for the
    end-effector length ``L`` into ``p``, for the nominal ``L0`` into ``p_nom``."""
    for j in range(4):
        q[j] = g[3 + j]
    nq = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    sign = -1.0 if q[0] < 0 else 1.0
    for j in range(4):
        q[j] = sign * q[j] / nq
    matrix(q, R)
    for j in range(3):
        p[j] = g[j] - R[j, 2] * L
        p_nom[j] = g[j] - R[j, 2] * L0
    for j in range(4):
        q_nom[j] = q[j]


@njit(cache=True, error_model="numpy")
def _steady_root(
    A: np.ndarray,
    a: np.ndarray,
    u: np.ndarray,
    target: np.ndarray,
    p: np.ndarray,
    q: np.ndarray,
    tol: float,
    max_iter: int,
    contraction: float,
    ratio_change: float,
    work: tuple,
) -> tuple[bool, float]:
    """Full Newton from the nominal pose ``(p, q)`` (updated in place), as :func:`home_branch`
    accepts it: ``(certified, ratio at the root)``, certified when it converged steadily and
    the root's Hadamard ratio is positive, within a factor ``ratio_change`` of the first
    step's, with the platform above the base and upright."""
    R, w, d, J, b, step = work[0], work[1], work[2], work[4], work[5], work[6]
    steady, first = steady_newton(A, a, u, target, p, q, tol, max_iter, contraction, work)
    if not steady:
        return False, 0.0
    jacobian(w, d, u, J)  # (w, d and R are those of the root)
    for j in range(6):
        b[j] = 0.0
    ratio = solve6(J, b, step)
    if first == 0.0:  # the guess was already a root: its own ratio
        first = ratio
    change = ratio / first
    return bool(ratio > 0 and change > 1.0 / ratio_change and change < ratio_change and p[2] > 0 and R[2, 2] > 0), ratio


def home_branch(
    A: np.ndarray,
    a: np.ndarray,
    u: np.ndarray,
    dr: np.ndarray,
    L: float,
    commanded: np.ndarray,
    guess: np.ndarray,
    given: bool,
    A0: np.ndarray,
    a0: np.ndarray,
    dr0: np.ndarray,
    L0: float,
    home: np.ndarray,
    p_home: np.ndarray,
    q_home: np.ndarray,
    tol: float,
    max_iter: int,
    contraction: float,
    ratio_change: float,
    h0: float,
    h_min: float,
    max_corrector: int,
    fold_fraction: float,
    nominal_tol: float,
) -> tuple:
    """Forward kinematics on the home aspect, pose by pose (``forward_kinematics(branch="home")``).

    One geometry (joints ``A, a`` (3, 3), length offsets ``dr``, end-effector
    length ``L``) at ``n`` commanded lengths (n, 3), from guesses (n, 7); the
    nominal geometry ``A0, a0, dr0, L0``. A guess ``given`` counts as the
    nominal pose of its lengths when the nominal constraints hold there to
    ``nominal_tol``. Full Newton from the guess is accepted when it converges
    steadily (every step at most ``contraction`` times the one before), the
    guess is the nominal pose, and the Hadamard ratio of ``J`` at the root is
    positive and within a factor ``ratio_change`` of the one at the guess (the
    first Newton step's, for this geometry); otherwise
    the continuation of :func:`study_grid` (the deformation from the guess when
    it is the nominal pose, then the motion from home).

    Returns p (n, 3), q (n, 4), status (n,), residual (n,) (the largest
    constraint residual at p, q, mm), s (n,) and how (n,).
    """
    n = commanded.shape[0]
    p_out = np.empty((n, 3))
    q_out = np.empty((n, 4))
    status = np.empty(n, dtype=np.int64)
    s_out = np.ones(n)
    how = np.zeros(n, dtype=np.int64)
    residual = np.empty(n)
    run_ranges(
        _home_branch_range,
        n,
        A,
        a,
        u,
        dr,
        L,
        commanded,
        guess,
        given,
        A0,
        a0,
        dr0,
        L0,
        home,
        p_home,
        q_home,
        tol,
        max_iter,
        contraction,
        ratio_change,
        h0,
        h_min,
        max_corrector,
        fold_fraction,
        nominal_tol,
        p_out,
        q_out,
        status,
        residual,
        s_out,
        how,
    )
    return p_out, q_out, status, residual, s_out, how


@njit(cache=True, nogil=True, error_model="numpy")
def _home_branch_range(
    start: int,
    stop: int,
    A: np.ndarray,
    a: np.ndarray,
    u: np.ndarray,
    dr: np.ndarray,
    L: float,
    commanded: np.ndarray,
    guess: np.ndarray,
    given: bool,
    A0: np.ndarray,
    a0: np.ndarray,
    dr0: np.ndarray,
    L0: float,
    home: np.ndarray,
    p_home: np.ndarray,
    q_home: np.ndarray,
    tol: float,
    max_iter: int,
    contraction: float,
    ratio_change: float,
    h0: float,
    h_min: float,
    max_corrector: int,
    fold_fraction: float,
    nominal_tol: float,
    p_out: np.ndarray,
    q_out: np.ndarray,
    status: np.ndarray,
    residual: np.ndarray,
    s_out: np.ndarray,
    how: np.ndarray,
) -> None:
    """:func:`home_branch` for the poses ``[start, stop)``, into the output arrays."""
    zeros = np.zeros((3, 3))
    for k in range(start, stop):
        work = newton_work()
        R, w, d, f = work[0], work[1], work[2], work[3]
        scratch = np.empty(17)  # one allocation: target, p, p_nom, q, q_nom
        target, p, p_nom, q, q_nom = scratch[0:3], scratch[3:6], scratch[6:9], scratch[9:13], scratch[13:17]
        for j in range(3):
            target[j] = commanded[k, j] + dr[j]
        _start_from_guess(guess[k], L, L0, R, p, p_nom, q, q_nom)
        nominal = False
        if given:
            for j in range(3):
                target[j] = commanded[k, j] + dr0[j]
            constraint_residual(p_nom, q_nom, A0, a0, u, target, R, w, d, f)
            nominal = max_abs6(f) < nominal_tol
            for j in range(3):
                target[j] = commanded[k, j] + dr[j]
        certified, ratio = False, 0.0
        if nominal:
            certified, ratio = _steady_root(A, a, u, target, p, q, tol, max_iter, contraction, ratio_change, work)
        st = FK_CONVERGED
        if certified:
            if abs(ratio) < POLISH_RATIO:
                polish(A, a, u, target, p, q, ratio, work)
                constraint_residual(p, q, A, a, u, target, R, w, d, f)
            residual[k] = max_abs6(f)
        else:
            twork = track_work()
            st, s, hw = continue_pair(
                A0, a0, dr0, A, a, dr, u, commanded[k], p_nom, q_nom, home, p_home, q_home, tol, h0, h_min,
                max_corrector, ratio_change, fold_fraction, p, q, work, twork, zeros, nominal,
            )  # fmt: skip
            s_out[k] = s
            how[k] = hw
            if st == FK_CONVERGED:
                polish(A, a, u, target, p, q, ratio_at(A, a, u, target, p, q, work), work)
            constraint_residual(p, q, A, a, u, target, R, w, d, f)
            residual[k] = max_abs6(f)
        if q[0] < 0:
            for j in range(4):
                q[j] = -q[j]
        for j in range(3):  # element by element: see _fk_newton._solve_one
            p_out[k, j] = p[j]
        for j in range(4):
            q_out[k, j] = q[j]
        status[k] = st
