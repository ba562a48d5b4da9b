"""Compiled continuation (numba): the pose on the home aspect of a perturbed robot
when Newton from the guess is not certified, by predictor-corrector
continuation: the deformation of the geometry from the nominal pose, else the
motion from the home pose, stopping at a fold (``docs/kinematics.md``).
:func:`continue_grid` serves the Monte Carlo's uncertified pairs, and
:func:`~._fk_home.home_branch` (:func:`ucr3core.forward_kinematics`) builds on its
:func:`continue_pair`.

There is no NumPy version: both backends of :func:`ucr3core.forward_kinematics`
and of the study use this kernel, and the tests check its roots against the
constraints and against continuation in small steps. Built on
:mod:`._fk_newton`.
"""

import numpy as np
from numba import njit

from ..threads import run_ranges
from ._fk_newton import constraint_residual, jacobian, matrix, max_abs6, newton_work, polish, rotate, solve6
from .fk_constants import BY_DEFORMATION, BY_MOTION, FK_CONVERGED, FK_MAX_ITER, FK_NO_ASSEMBLY, FOLD_GAP, MOTION_STEP0


@njit(cache=True, error_model="numpy")
def track_work() -> tuple:
    """Scratch of :func:`_track`: A, a (3, 3), t (3), g (6), v (6), pc (3), qc (4), Jc (6, 6), bc (6)."""
    return (np.empty((3, 3)), np.empty((3, 3)), np.empty(3), np.empty(6), np.empty(6), np.empty(3), np.empty(4),
            np.empty((6, 6)), np.empty(6))  # fmt: skip


@njit(cache=True, error_model="numpy")
def _homotopy_at(
    s: float, A0: np.ndarray, a0: np.ndarray, t0: np.ndarray, dA: np.ndarray, da: np.ndarray, dt: np.ndarray, A: np.ndarray, a: np.ndarray, t: np.ndarray
) -> None:
    """The homotopy's joint centres and target at ``s`` (``A0 + s dA``, ...) into ``A``, ``a``, ``t``."""
    for i in range(3):
        for j in range(3):
            A[i, j] = A0[i, j] + s * dA[i, j]
            a[i, j] = a0[i, j] + s * da[i, j]
        t[i] = t0[i] + s * dt[i]


@njit(cache=True, error_model="numpy")
def _correct(
    pc: np.ndarray,
    qc: np.ndarray,
    A: np.ndarray,
    a: np.ndarray,
    u: np.ndarray,
    t: np.ndarray,
    tol: float,
    target_tol: float,
    max_corrector: int,
    work: tuple,
    Jc: np.ndarray,
    bc: np.ndarray,
) -> bool:
    """:func:`_track`'s corrector: Newton from the prediction ``(pc, qc)`` (updated in place) at
    most ``max_corrector`` times, the residual falling each time until rounding dominates it
    (``1e3 tol``); True when its largest component is below ``target_tol``. The last residual's
    ``R, w, d, f`` are left in ``work``."""
    R, w, d, f, b, step = work[0], work[1], work[2], work[3], work[5], work[6]
    prev = np.inf
    for _ in range(max_corrector):
        constraint_residual(pc, qc, A, a, u, t, R, w, d, f)
        fm = max_abs6(f)
        # the residual must fall, until rounding dominates it (near a singularity, at the last step)
        if not np.isfinite(fm) or (fm >= prev and fm > 1e3 * tol):
            return False
        if fm < target_tol:
            return True
        prev = fm
        jacobian(w, d, u, Jc)
        for j in range(6):
            bc[j] = -f[j]
        r = solve6(Jc, bc, step)
        if r == 0.0:
            return False
        for j in range(3):
            pc[j] += step[j]
        rotate(qc, step[3:], 1.0, b[:4])
        for j in range(4):
            qc[j] = b[j]
    return False


@njit(cache=True, error_model="numpy")
def _track(
    A0: np.ndarray,
    a0: np.ndarray,
    t0: np.ndarray,
    dA: np.ndarray,
    da: np.ndarray,
    dt: np.ndarray,
    u: np.ndarray,
    p: np.ndarray,
    q: np.ndarray,
    tol: float,
    h0: float,
    h_min: float,
    max_corrector: int,
    ratio_change: float,
    work: tuple,
    twork: tuple,
) -> tuple[bool, float, float, float, float]:
    """Follow the solution of the six constraints along ``s`` in [0, 1] for the
    linear homotopy ``A0 + s dA``, ``a0 + s da``, target ``t0 + s dt`` (true
    lengths), from the solution ``(p, q)`` at ``s = 0`` (updated in place).

    Predictor: the tangent ``J x' = -df/ds``; corrector: Newton at the new ``s``
    (at most ``max_corrector`` iterations, the residual falling each time).
    A step is accepted when the corrector converges and the signed Hadamard
    ratio of ``J`` keeps its sign and changes by less than ``ratio_change``
    (either way); otherwise the step is halved. Steps double after a success.

    Returns ``(reached, s, ratio at s, ratio at 0, s*)``: ``reached`` is False
    when the step fell below ``h_min`` before ``s = 1`` (a fold, or a solver
    failure: the caller tells them apart); ``s*`` is where the last two accepted
    points put a quadratic fold (the squared ratio is linear in ``s`` there),
    inf when the ratio was not falling.
    """
    R, w, d, f, J, b, step = work[0], work[1], work[2], work[3], work[4], work[5], work[6]
    A, a, t, g, v, pc, qc, Jc, bc = twork
    s = 0.0
    h = h0
    for i in range(3):
        for j in range(3):
            A[i, j] = A0[i, j]
            a[i, j] = a0[i, j]
        t[i] = t0[i]
    constraint_residual(p, q, A, a, u, t, R, w, d, f)
    jacobian(w, d, u, J)
    for j in range(6):
        b[j] = 0.0
    ratio0 = solve6(J, b, step)
    ratio = ratio0
    s_prev, ratio_prev = -1.0, ratio0
    while s < 1.0:
        if h > 1.0 - s:
            h = 1.0 - s
        # tangent at s: J v = -df/ds
        _homotopy_at(s, A0, a0, t0, dA, da, dt, A, a, t)
        constraint_residual(p, q, A, a, u, t, R, w, d, f)
        jacobian(w, d, u, J)
        for i in range(3):
            m0 = R[0, 0] * da[i, 0] + R[0, 1] * da[i, 1] + R[0, 2] * da[i, 2] - dA[i, 0]
            m1 = R[1, 0] * da[i, 0] + R[1, 1] * da[i, 1] + R[1, 2] * da[i, 2] - dA[i, 1]
            m2 = R[2, 0] * da[i, 0] + R[2, 1] * da[i, 1] + R[2, 2] * da[i, 2] - dA[i, 2]
            g[i] = -(J[i, 0] * m0 + J[i, 1] * m1 + J[i, 2] * m2 - dt[i])
            g[3 + i] = -(u[i, 0] * m0 + u[i, 1] * m1 + u[i, 2] * m2)
        ratio_here = solve6(J, g, v)
        if ratio_here == 0.0:
            return False, s, ratio, ratio0, s
        sn = s + h
        last = sn >= 1.0
        if last:
            sn = 1.0
        _homotopy_at(sn, A0, a0, t0, dA, da, dt, A, a, t)
        for j in range(3):
            pc[j] = p[j] + h * v[j]
        rotate(q, v[3:], h, qc)
        predicted0, predicted1, predicted2 = pc[0], pc[1], pc[2]
        ok = _correct(pc, qc, A, a, u, t, tol, tol if last else 1e3 * tol, max_corrector, work, Jc, bc)
        ratio_new = 0.0
        if ok:
            jacobian(w, d, u, Jc)
            for j in range(6):
                bc[j] = 0.0
            ratio_new = solve6(Jc, bc, step)
            q_ = ratio_new / ratio_here
            ok = q_ > 1.0 / ratio_change and q_ < ratio_change
            if not ok and last and q_ > 0:
                # the end of the path close to a fold beyond it: the ratio may fall faster, on the same
                # branch (sign kept, the corrector no farther from the prediction than the step itself)
                moved = np.sqrt((pc[0] - predicted0) ** 2 + (pc[1] - predicted1) ** 2 + (pc[2] - predicted2) ** 2)
                ok = moved <= h * np.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
        if ok:
            for j in range(3):
                p[j] = pc[j]
            for j in range(4):
                q[j] = qc[j]
            s_prev, ratio_prev = s, ratio
            s = sn
            ratio = ratio_new
            h = min(2.0 * h, 1.0)
        else:
            h *= 0.5
            if h < h_min:
                fall = ratio_prev * ratio_prev - ratio * ratio
                s_star = s + ratio * ratio * (s - s_prev) / fall if s_prev >= 0 and fall > 0 else np.inf
                return False, s, ratio, ratio0, s_star
    return True, 1.0, ratio, ratio0, 1.0


@njit(cache=True, error_model="numpy")
def continue_pair(
    A0: np.ndarray,
    a0: np.ndarray,
    dr0: np.ndarray,
    Ab: np.ndarray,
    ab: np.ndarray,
    drb: np.ndarray,
    u: np.ndarray,
    commanded: np.ndarray,
    p_nom: np.ndarray,
    q_nom: np.ndarray,
    home: np.ndarray,
    p_home: np.ndarray,
    q_home: np.ndarray,
    tol: float,
    h0: float,
    h_min: float,
    max_corrector: int,
    ratio_change: float,
    fold_fraction: float,
    p: np.ndarray,
    q: np.ndarray,
    work: tuple,
    twork: tuple,
    zeros: np.ndarray,
    deform: bool = True,
) -> tuple[int, float, int]:
    """The pose of the perturbed robot ``(Ab, ab, drb)`` at ``commanded`` lengths,
    by continuation (see :func:`study_grid`): the deformation path first when
    ``deform`` (worth it where a fast iteration converged but was not
    certified), then the motion. Fills ``p, q``; returns ``(status, s at the fold or 1, how)``."""
    if not deform:
        return _motion(
            A0, a0, dr0, Ab, ab, drb, u, commanded, home, p_home, q_home, tol, h0, h_min, max_corrector, ratio_change, fold_fraction, p, q, work, twork, zeros
        )
    if _deform(A0, a0, dr0, Ab, ab, drb, u, commanded, p_nom, q_nom, tol, h0, h_min, max_corrector, ratio_change, p, q, work, twork):
        return FK_CONVERGED, 1.0, BY_DEFORMATION
    return _motion(
        A0, a0, dr0, Ab, ab, drb, u, commanded, home, p_home, q_home, tol, h0, h_min, max_corrector, ratio_change, fold_fraction, p, q, work, twork, zeros
    )


@njit(cache=True, error_model="numpy")
def _deform(
    A0: np.ndarray,
    a0: np.ndarray,
    dr0: np.ndarray,
    Ab: np.ndarray,
    ab: np.ndarray,
    drb: np.ndarray,
    u: np.ndarray,
    commanded: np.ndarray,
    p_start: np.ndarray,
    q_start: np.ndarray,
    tol: float,
    h0: float,
    h_min: float,
    max_corrector: int,
    ratio_change: float,
    p: np.ndarray,
    q: np.ndarray,
    work: tuple,
    twork: tuple,
) -> bool:
    """The geometry deformed from nominal ``(A0, a0, dr0)`` to perturbed ``(Ab, ab, drb)``
    at fixed ``commanded`` lengths, from the nominal pose ``(p_start, q_start)``
    there; fills ``p, q``. True when it reached the perturbed geometry on the home side."""
    for j in range(3):
        p[j] = p_start[j]
    for j in range(4):
        q[j] = q_start[j]
    reached, _s, ratio, _ratio0, _s_star = _track(
        A0, a0, commanded + dr0, Ab - A0, ab - a0, drb - dr0, u, p, q, tol, h0, h_min, max_corrector, ratio_change, work, twork
    )
    return reached and ratio > 0


@njit(cache=True, error_model="numpy")
def _motion(
    A0: np.ndarray,
    a0: np.ndarray,
    dr0: np.ndarray,
    Ab: np.ndarray,
    ab: np.ndarray,
    drb: np.ndarray,
    u: np.ndarray,
    commanded: np.ndarray,
    home: np.ndarray,
    p_home: np.ndarray,
    q_home: np.ndarray,
    tol: float,
    h0: float,
    h_min: float,
    max_corrector: int,
    ratio_change: float,
    fold_fraction: float,
    p: np.ndarray,
    q: np.ndarray,
    work: tuple,
    twork: tuple,
    zeros: np.ndarray,
) -> tuple[int, float, int]:
    """The motion of the perturbed robot from its home pose to ``commanded``: the
    geometry deformed at the home lengths, from the nominal home pose
    ``(p_home, q_home)``, then the lengths from home to ``commanded`` at fixed
    geometry. Returns ``(status, s, how)``."""
    if not _deform(A0, a0, dr0, Ab, ab, drb, u, home, p_home, q_home, tol, h0, h_min, max_corrector, ratio_change, p, q, work, twork):
        return FK_MAX_ITER, 0.0, BY_MOTION
    reached, s, ratio, ratio0, s_star = _track(
        Ab, ab, home + drb, zeros, zeros, commanded - home, u, p, q, tol, MOTION_STEP0, h_min, max_corrector, ratio_change, work, twork
    )
    if reached:
        return FK_CONVERGED, 1.0, BY_MOTION
    if s_star - s < FOLD_GAP or abs(ratio) < fold_fraction * abs(ratio0):  # a fold just ahead (to the resolution of STEP_MIN)
        return FK_NO_ASSEMBLY, min(s_star, 1.0), BY_MOTION
    return FK_MAX_ITER, s, BY_MOTION


def continue_grid(
    pairs: np.ndarray,
    deform: np.ndarray,
    A: np.ndarray,
    a: np.ndarray,
    u: np.ndarray,
    L: np.ndarray,
    dr: np.ndarray,
    lengths: np.ndarray,
    nominal: np.ndarray,
    A0: np.ndarray,
    a0: np.ndarray,
    dr0: np.ndarray,
    L0: float,
    home: np.ndarray,
    p_home: np.ndarray,
    q_home: np.ndarray,
    tol: float,
    h0: float,
    h_min: float,
    max_corrector: int,
    ratio_change: float,
    fold_fraction: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Steps 2-3 of :func:`study_grid` for the ``pairs`` (K, 2) (sample, pose) it did
    not certify (``deform`` (K,): try the deformation path first): poses (K, 7),
    status (K,), s (K,) and how (K,)."""
    k_n = pairs.shape[0]
    out = np.empty((k_n, 7))
    status = np.empty(k_n, dtype=np.int64)
    s_out = np.ones(k_n)
    how = np.zeros(k_n, dtype=np.int64)
    run_ranges(
        _continue_grid_range,
        k_n,
        pairs,
        deform,
        A,
        a,
        u,
        L,
        dr,
        lengths,
        nominal,
        A0,
        a0,
        dr0,
        L0,
        home,
        p_home,
        q_home,
        tol,
        h0,
        h_min,
        max_corrector,
        ratio_change,
        fold_fraction,
        out,
        status,
        s_out,
        how,
    )
    return out, status, s_out, how


@njit(cache=True, nogil=True, error_model="numpy")
def _continue_grid_range(
    start: int,
    stop: int,
    pairs: np.ndarray,
    deform: np.ndarray,
    A: np.ndarray,
    a: np.ndarray,
    u: np.ndarray,
    L: np.ndarray,
    dr: np.ndarray,
    lengths: np.ndarray,
    nominal: np.ndarray,
    A0: np.ndarray,
    a0: np.ndarray,
    dr0: np.ndarray,
    L0: float,
    home: np.ndarray,
    p_home: np.ndarray,
    q_home: np.ndarray,
    tol: float,
    h0: float,
    h_min: float,
    max_corrector: int,
    ratio_change: float,
    fold_fraction: float,
    out: np.ndarray,
    status: np.ndarray,
    s_out: np.ndarray,
    how: np.ndarray,
) -> None:
    """:func:`continue_grid` for the pairs ``[start, stop)``, into ``out``, ``status``, ``s_out`` and ``how``."""
    zeros = np.zeros((3, 3))
    for k in range(start, stop):
        bi, mi = pairs[k, 0], pairs[k, 1]
        work = newton_work()
        twork = track_work()
        R = work[0]
        p = np.empty(3)
        q = np.empty(4)
        # from the nominal pose of this point (O' from E)
        p_nom = np.empty(3)
        q_nom = nominal[mi, 3:].copy()
        matrix(q_nom, R)
        for j in range(3):
            p_nom[j] = nominal[mi, j] - R[j, 2] * L0
        st, s_fold, hw = continue_pair(
            A0,
            a0,
            dr0,
            A[bi],
            a[bi],
            dr[bi],
            u,
            lengths[mi],
            p_nom,
            q_nom,
            home,
            p_home,
            q_home,
            tol,
            h0,
            h_min,
            max_corrector,
            ratio_change,
            fold_fraction,
            p,
            q,
            work,
            twork,
            zeros,
            deform[k],
        )
        if st == FK_CONVERGED:  # Newton steps to the floor of the residual, as the fast path's last step
            polish(A[bi], a[bi], u, lengths[mi] + dr[bi], p, q, 0.0, work)
        if q[0] < 0:
            for j in range(4):
                q[j] = -q[j]
        matrix(q, R)
        for j in range(3):
            out[k, j] = p[j] + R[j, 2] * L[bi]
        for j in range(4):
            out[k, 3 + j] = q[j]
        status[k] = st
        s_out[k] = s_fold
        how[k] = hw
