"""Compiled study kernel (numba): the samples of one pose solved 32 at a time in
structure-of-arrays lanes (:func:`study_grid`), Newton from the linear
prediction with the nominal pose's row pivots, certified as the NumPy fast path
of :func:`ucr3core.mechanism.perturbed.solve_perturbed` does (its reference); pairs the
lanes cannot take are solved alone (:func:`study_grid_alone`, ``_study_pair``).

Built on :mod:`._fk_newton`; the pairs it leaves uncertified go to the
continuation (:mod:`._fk_continuation`), called by the caller.
"""

import numpy as np
from numba import njit

from ..threads import run_ranges
from ._fk_newton import constraint_residual, jacobian, matrix, newton_work, polish, rotate, solve6, steady_newton
from .fk_constants import DIVERGED, FK_CONVERGED, POLISH_RATIO, UNCERTIFIED

# The lanes of study_grid: samples solved together, and the rows of their state S (rows, LANES).
LANES = 32
LANE_ITERATIONS = 6
PIVOT_GROWTH = 4.0  # largest multiplier accepted with the nominal pivots (partial pivoting keeps them at most 1)
_P, _Q, _T, _R, _W, _D, _F, _J, _B = 0, 3, 7, 10, 19, 28, 37, 43, 79
_FMAX, _PREV, _HAD, _BAD, _QT = 85, 86, 87, 88, 89
_ROWS = 93
# Lane states: still iterating, converged (to certify), failed (steps not contracting), to be solved alone.
_LANE_ACTIVE, _LANE_CONVERGED, _LANE_FAILED, _LANE_ALONE = 100, 101, 102, 103


def study_grid(
    A: np.ndarray,
    a: np.ndarray,
    u: np.ndarray,
    L: np.ndarray,
    dr: np.ndarray,
    lengths: np.ndarray,
    nominal: np.ndarray,
    nominal_ratio: np.ndarray,
    T_R: np.ndarray,
    dE: np.ndarray,
    piv: np.ndarray,
    tol: float,
    contraction: float,
    ratio_change: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The pose of B perturbed geometries at M commanded poses, for a tolerance study.

    The pose of a perturbed robot is the solution on the home aspect: the one
    reached by driving it from its home pose along a straight path in length
    space without meeting a singularity (:mod:`ucr3core.mechanism.kinematics`). Each (sample, pose) is solved in the cheapest
    way that is certified to give that solution:

    1. Newton's iteration from the linear prediction ``nominal + T_R dE``
       (eq. 19), accepted when every step is at most ``contraction`` times the
       one before (so the root is the one within ``|first step| / (1 -
       contraction)`` of the prediction, unique there) and the signed Hadamard
       ratio of ``J`` at the root has the sign of the nominal one (``nominal_ratio``
       (M,)) and is within a factor ``ratio_change`` of it;
    2. otherwise, continuation of the geometry from nominal to perturbed at
       fixed commanded lengths, from the nominal pose;
    3. where that meets a fold, the motion itself: the geometry deformed at the
       home lengths, then the lengths from home to the commanded ones. A fold
       met there is a result: the robot does not assemble at these lengths
       (status 4, with the ``s`` at which it was met).

    This kernel is the first step, over every pair: it returns poses (B, M, 7)
    and status (B, M): 0 where certified, -1 where the iteration converged
    uncertified, -2 where it did not converge; :func:`continue_grid` takes the
    others through steps 2-3 (straight to 3 for -2).

    The samples of one pose are solved together, ``LANES`` at a time, in
    structure-of-arrays (one row per quantity, one column per sample) so that
    the compiler vectorizes across samples. Their 6 x 6 systems are factored
    with the row pivots of the nominal Jacobian of the pose (``piv`` (M, 6), from
    :func:`factor_jacobians`); a sample whose multipliers would exceed
    ``PIVOT_GROWTH`` with them, whose iteration is not over after
    ``LANE_ITERATIONS`` steps, or that needs polishing is solved alone by the
    same iteration with partial pivoting (:func:`_study_pair`).
    """
    nb, m = dE.shape[0], lengths.shape[0]
    out = np.empty((nb, m, 7))
    status = np.empty((nb, m), dtype=np.int64)
    soa = tuple(np.ascontiguousarray(v.reshape(nb, -1).T) for v in (A, a, dr, dE))
    run_ranges(_study_grid_range, m, A, a, u, L, dr, lengths, nominal, nominal_ratio, T_R, dE, piv, tol, contraction, ratio_change, soa, out, status)
    return out, status


@njit(cache=True, nogil=True, error_model="numpy")
def _study_grid_range(
    start: int,
    stop: int,
    A: np.ndarray,
    a: np.ndarray,
    u: np.ndarray,
    L: np.ndarray,
    dr: np.ndarray,
    lengths: np.ndarray,
    nominal: np.ndarray,
    nominal_ratio: np.ndarray,
    T_R: np.ndarray,
    dE: np.ndarray,
    piv: np.ndarray,
    tol: float,
    contraction: float,
    ratio_change: float,
    soa: tuple,
    out: np.ndarray,
    status: np.ndarray,
) -> None:
    """:func:`study_grid` for the poses ``[start, stop)``, into ``out`` and ``status``; ``soa`` the
    samples' joints ``A``, ``a`` (9, B), offsets ``dr`` (3, B) and errors ``dE`` (K, B), transposed."""
    nb = dE.shape[0]
    AT, aT, drT, dET = soa  # the samples' joints and errors, one row per scalar (structure of arrays)
    for mi in range(start, stop):
        S = np.empty((_ROWS, LANES))
        state = np.empty(LANES, dtype=np.int64)
        work = newton_work()
        scratch = np.empty(10)
        ipiv = np.empty(6, dtype=np.int64)
        for b0 in range(0, nb, LANES):
            n = min(LANES, nb - b0)
            _lanes_solve(S, state, n, b0, AT, aT, drT, dET, L, u, lengths[mi], nominal[mi], nominal_ratio[mi], T_R[mi], piv[mi], tol, contraction, ratio_change)
            for l in range(n):
                bi = b0 + l
                st = state[l]
                if st == _LANE_ALONE:
                    st = _study_pair(
                        A[bi],
                        a[bi],
                        u,
                        L[bi],
                        dr[bi],
                        lengths[mi],
                        nominal[mi],
                        nominal_ratio[mi],
                        T_R[mi],
                        dE[bi],
                        tol,
                        contraction,
                        ratio_change,
                        work,
                        scratch,
                        ipiv,
                        out[bi, mi],
                    )
                else:
                    _lane_pose(S, l, L[bi], out[bi, mi])
                status[bi, mi] = st


@njit(cache=True, error_model="numpy")
def _lanes_solve(
    S: np.ndarray,
    state: np.ndarray,
    n: int,
    b0: int,
    AT: np.ndarray,
    aT: np.ndarray,
    drT: np.ndarray,
    dET: np.ndarray,
    L: np.ndarray,
    u: np.ndarray,
    lengths: np.ndarray,
    nominal: np.ndarray,
    nominal_ratio: float,
    T_R: np.ndarray,
    piv: np.ndarray,
    tol: float,
    contraction: float,
    ratio_change: float,
) -> None:
    """Steps of :func:`_study_pair` for samples ``b0 .. b0 + n`` of one pose, in lanes: on return
    ``state[:n]`` holds each sample's status (0, -1, -2) or ``_LANE_ALONE``, and ``S`` its p, q."""
    _lanes_predict(S, state, n, b0, drT, dET, L, lengths, nominal, T_R)
    # Newton steps, held to the contraction (as steady_newton; the quaternion is updated to first
    # order, q + (0, phi / 2) o q normalised, which converges to the same root without a sine)
    for it in range(LANE_ITERATIONS + 1):
        _lanes_residual(S, n, b0, AT, aT, u)
        active = 0
        for l in range(n):
            if state[l] == _LANE_ACTIVE:
                fm = S[_FMAX, l]
                if not np.isfinite(fm):
                    state[l] = _LANE_ALONE
                elif fm < tol:
                    state[l] = _LANE_CONVERGED
                else:
                    active += 1
        if active == 0 or it == LANE_ITERATIONS:
            break
        _lanes_jacobian(S, n, u)
        _lanes_lu(S, n, piv)
        for l in range(n):
            for j in range(6):
                S[_B + j, l] = -S[_F + j, l]
        _lanes_lu_solve(S, n, piv)
        for l in range(n):
            if state[l] == _LANE_ACTIVE:
                size = 0.0
                for j in range(6):
                    size = max(size, abs(S[_B + j, l]))
                if S[_BAD, l] > 0.0 or not np.isfinite(size):
                    state[l] = _LANE_ALONE
                elif size > contraction * S[_PREV, l]:
                    state[l] = _LANE_FAILED
                else:
                    S[_PREV, l] = size
                    _lane_step(S, l)
    for l in range(n):
        if state[l] == _LANE_ACTIVE:  # not done in LANE_ITERATIONS steps
            state[l] = _LANE_ALONE
    _lanes_certify(S, state, n, u, piv, nominal_ratio, ratio_change)


@njit(cache=True, error_model="numpy")
def _lanes_predict(
    S: np.ndarray,
    state: np.ndarray,
    n: int,
    b0: int,
    drT: np.ndarray,
    dET: np.ndarray,
    L: np.ndarray,
    lengths: np.ndarray,
    nominal: np.ndarray,
    T_R: np.ndarray,
) -> None:
    """:func:`_lanes_solve`'s start: each lane's p, q from the linear prediction of its
    sample's errors (eq. 19), its target lengths, and its state active."""
    # the linear prediction (eq. 19): b = T_R dE, q from its vector part, p = E - R e3 L
    for j in range(6):
        for l in range(n):
            S[_B + j, l] = 0.0
        for k in range(T_R.shape[1]):
            t = T_R[j, k]
            for l in range(n):
                S[_B + j, l] += t * dET[k, b0 + l]
    for l in range(n):
        q1 = nominal[4] + S[_B + 3, l]
        q2 = nominal[5] + S[_B + 4, l]
        q3 = nominal[6] + S[_B + 5, l]
        q0 = np.sqrt(max(1.0 - q1 * q1 - q2 * q2 - q3 * q3, 0.0))
        S[_Q, l], S[_Q + 1, l], S[_Q + 2, l], S[_Q + 3, l] = q0, q1, q2, q3
        Lb = L[b0 + l]
        S[_P, l] = nominal[0] + S[_B, l] - 2 * (q1 * q3 + q0 * q2) * Lb
        S[_P + 1, l] = nominal[1] + S[_B + 1, l] - 2 * (q2 * q3 - q0 * q1) * Lb
        S[_P + 2, l] = nominal[2] + S[_B + 2, l] - (2 * (q0 * q0 + q3 * q3) - 1) * Lb
        for j in range(3):
            S[_T + j, l] = lengths[j] + drT[j, b0 + l]
        S[_PREV, l] = np.inf
        state[l] = _LANE_ACTIVE


@njit(cache=True, error_model="numpy")
def _lanes_certify(S: np.ndarray, state: np.ndarray, n: int, u: np.ndarray, piv: np.ndarray, nominal_ratio: float, ratio_change: float) -> None:
    """:func:`_lanes_solve`'s end: each converged lane's root certified by the signed Hadamard
    ratio of J (positive, within a factor ``ratio_change`` of the nominal pose's, the platform
    above the base and upright) and given one more Newton step, or left to be solved alone
    (near a singularity, or a bad factor); a failed lane diverged."""
    # the certificate: the signed Hadamard ratio of J at the root (W, D, R are those of the last residual)
    _lanes_jacobian(S, n, u)
    for l in range(n):
        h = 1.0
        for i in range(6):
            s = 0.0
            for j in range(6):
                s += S[_J + 6 * i + j, l] ** 2
            h *= np.sqrt(s)
        S[_HAD, l] = h
    _lanes_lu(S, n, piv)
    for l in range(n):  # and one more Newton step with these factors, kept where certified
        for j in range(6):
            S[_B + j, l] = -S[_F + j, l]
    _lanes_lu_solve(S, n, piv)
    flip = 1.0
    for c in range(6):
        if piv[c] != c:
            flip = -flip
    for l in range(n):
        if state[l] == _LANE_FAILED:
            state[l] = DIVERGED
        elif state[l] == _LANE_CONVERGED:
            if S[_BAD, l] > 0.0:
                state[l] = _LANE_ALONE
                continue
            det = flip
            for c in range(6):
                det *= S[_J + 7 * c, l]
            ratio = det / S[_HAD, l]
            if not np.isfinite(ratio):
                ratio = 0.0
            change = ratio / nominal_ratio
            R22 = 2 * (S[_Q, l] ** 2 + S[_Q + 3, l] ** 2) - 1
            ok = ratio > 0 and change > 1.0 / ratio_change and change < ratio_change and S[_P + 2, l] > 0 and R22 > 0
            if ok and ratio < POLISH_RATIO:
                state[l] = _LANE_ALONE
            elif ok:
                state[l] = FK_CONVERGED
                _lane_step(S, l)
            else:
                state[l] = UNCERTIFIED


@njit(cache=True, error_model="numpy")
def _lanes_residual(S: np.ndarray, n: int, b0: int, AT: np.ndarray, aT: np.ndarray, u: np.ndarray) -> None:
    """:func:`constraint_residual` in lanes: R, w, d, f and max |f| of each lane from its p, q, target."""
    for l in range(n):
        q0, q1, q2, q3 = S[_Q, l], S[_Q + 1, l], S[_Q + 2, l], S[_Q + 3, l]
        R00 = 2 * (q0 * q0 + q1 * q1) - 1
        R01 = 2 * (q1 * q2 - q0 * q3)
        R02 = 2 * (q1 * q3 + q0 * q2)
        R10 = 2 * (q1 * q2 + q0 * q3)
        R11 = 2 * (q0 * q0 + q2 * q2) - 1
        R12 = 2 * (q2 * q3 - q0 * q1)
        R20 = 2 * (q1 * q3 - q0 * q2)
        R21 = 2 * (q0 * q1 + q2 * q3)
        R22 = 2 * (q0 * q0 + q3 * q3) - 1
        S[_R, l], S[_R + 1, l], S[_R + 2, l] = R00, R01, R02
        S[_R + 3, l], S[_R + 4, l], S[_R + 5, l] = R10, R11, R12
        S[_R + 6, l], S[_R + 7, l], S[_R + 8, l] = R20, R21, R22
        fm = 0.0
        for i in range(3):
            a0, a1, a2 = aT[3 * i, b0 + l], aT[3 * i + 1, b0 + l], aT[3 * i + 2, b0 + l]
            w0 = R00 * a0 + R01 * a1 + R02 * a2
            w1 = R10 * a0 + R11 * a1 + R12 * a2
            w2 = R20 * a0 + R21 * a1 + R22 * a2
            d0 = S[_P, l] + w0 - AT[3 * i, b0 + l]
            d1 = S[_P + 1, l] + w1 - AT[3 * i + 1, b0 + l]
            d2 = S[_P + 2, l] + w2 - AT[3 * i + 2, b0 + l]
            S[_W + 3 * i, l], S[_W + 3 * i + 1, l], S[_W + 3 * i + 2, l] = w0, w1, w2
            S[_D + 3 * i, l], S[_D + 3 * i + 1, l], S[_D + 3 * i + 2, l] = d0, d1, d2
            f0 = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) - S[_T + i, l]
            f1 = d0 * u[i, 0] + d1 * u[i, 1] + d2 * u[i, 2]
            S[_F + i, l] = f0
            S[_F + 3 + i, l] = f1
            fm = max(fm, max(abs(f0), abs(f1)))
        S[_FMAX, l] = fm if np.isfinite(S[_F, l] + S[_F + 1, l] + S[_F + 2, l] + S[_F + 3, l] + S[_F + 4, l] + S[_F + 5, l]) else np.nan


@njit(cache=True, error_model="numpy")
def _lanes_jacobian(S: np.ndarray, n: int, u: np.ndarray) -> None:
    """:func:`jacobian` in lanes, into the J rows."""
    for l in range(n):
        for i in range(3):
            d0, d1, d2 = S[_D + 3 * i, l], S[_D + 3 * i + 1, l], S[_D + 3 * i + 2, l]
            r = 1.0 / np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            e0, e1, e2 = d0 * r, d1 * r, d2 * r
            w0, w1, w2 = S[_W + 3 * i, l], S[_W + 3 * i + 1, l], S[_W + 3 * i + 2, l]
            u0, u1, u2 = u[i, 0], u[i, 1], u[i, 2]
            k = _J + 6 * i
            S[k, l], S[k + 1, l], S[k + 2, l] = e0, e1, e2
            S[k + 3, l] = w1 * e2 - w2 * e1
            S[k + 4, l] = w2 * e0 - w0 * e2
            S[k + 5, l] = w0 * e1 - w1 * e0
            k = _J + 6 * (3 + i)
            S[k, l], S[k + 1, l], S[k + 2, l] = u0, u1, u2
            S[k + 3, l] = w1 * u2 - w2 * u1
            S[k + 4, l] = w2 * u0 - w0 * u2
            S[k + 5, l] = w0 * u1 - w1 * u0


@njit(cache=True, error_model="numpy")
def _lanes_lu(S: np.ndarray, n: int, piv: np.ndarray) -> None:
    """LU factors of the J rows in place with the given row pivots (those of partial
    pivoting on the nominal Jacobian); the _BAD row is 1 where a multiplier exceeds PIVOT_GROWTH."""
    for l in range(n):
        S[_BAD, l] = 0.0
    for c in range(6):
        p = piv[c]
        if p != c:
            for j in range(6):
                for l in range(n):
                    t = S[_J + 6 * c + j, l]
                    S[_J + 6 * c + j, l] = S[_J + 6 * p + j, l]
                    S[_J + 6 * p + j, l] = t
        for r in range(c + 1, 6):
            for l in range(n):
                mult = S[_J + 6 * r + c, l] / S[_J + 7 * c, l]
                S[_J + 6 * r + c, l] = mult
                if not abs(mult) <= PIVOT_GROWTH:
                    S[_BAD, l] = 1.0
            for j in range(c + 1, 6):
                for l in range(n):
                    S[_J + 6 * r + j, l] -= S[_J + 6 * r + c, l] * S[_J + 6 * c + j, l]


@njit(cache=True, error_model="numpy")
def _lanes_lu_solve(S: np.ndarray, n: int, piv: np.ndarray) -> None:
    """:func:`lu_solve6` in lanes: the B rows become J^-1 B."""
    for c in range(6):
        p = piv[c]
        if p != c:
            for l in range(n):
                t = S[_B + c, l]
                S[_B + c, l] = S[_B + p, l]
                S[_B + p, l] = t
    for r in range(6):
        for j in range(r):
            for l in range(n):
                S[_B + r, l] -= S[_J + 6 * r + j, l] * S[_B + j, l]
    for r in range(5, -1, -1):
        for j in range(r + 1, 6):
            for l in range(n):
                S[_B + r, l] -= S[_J + 6 * r + j, l] * S[_B + j, l]
        for l in range(n):
            S[_B + r, l] /= S[_J + 7 * r, l]


@njit(cache=True, error_model="numpy")
def _lane_step(S: np.ndarray, l: int) -> None:
    """p += B[:3], q <- q + (0, B[3:] / 2) o q normalised (the rotation to first order) in lane ``l``."""
    for j in range(3):
        S[_P + j, l] += S[_B + j, l]
    x, y, z = 0.5 * S[_B + 3, l], 0.5 * S[_B + 4, l], 0.5 * S[_B + 5, l]
    q0, q1, q2, q3 = S[_Q, l], S[_Q + 1, l], S[_Q + 2, l], S[_Q + 3, l]
    o0 = q0 - x * q1 - y * q2 - z * q3
    o1 = q1 + x * q0 + y * q3 - z * q2
    o2 = q2 - x * q3 + y * q0 + z * q1
    o3 = q3 + x * q2 - y * q1 + z * q0
    r = 1.0 / np.sqrt(o0 * o0 + o1 * o1 + o2 * o2 + o3 * o3)
    S[_Q, l], S[_Q + 1, l], S[_Q + 2, l], S[_Q + 3, l] = o0 * r, o1 * r, o2 * r, o3 * r


@njit(cache=True, error_model="numpy")
def _lane_pose(S: np.ndarray, l: int, Lb: np.ndarray, out: np.ndarray) -> None:
    """The pose (E, q) (7,) of lane ``l``, q with q0 >= 0."""
    sign = -1.0 if S[_Q, l] < 0 else 1.0
    q0, q1, q2, q3 = sign * S[_Q, l], sign * S[_Q + 1, l], sign * S[_Q + 2, l], sign * S[_Q + 3, l]
    out[0] = S[_P, l] + 2 * (q1 * q3 + q0 * q2) * Lb
    out[1] = S[_P + 1, l] + 2 * (q2 * q3 - q0 * q1) * Lb
    out[2] = S[_P + 2, l] + (2 * (q0 * q0 + q3 * q3) - 1) * Lb
    out[3], out[4], out[5], out[6] = q0, q1, q2, q3


def study_grid_alone(
    A: np.ndarray,
    a: np.ndarray,
    u: np.ndarray,
    L: np.ndarray,
    dr: np.ndarray,
    lengths: np.ndarray,
    nominal: np.ndarray,
    nominal_ratio: np.ndarray,
    T_R: np.ndarray,
    dE: np.ndarray,
    tol: float,
    contraction: float,
    ratio_change: float,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`study_grid` with every pair solved alone (:func:`_study_pair`, partial
    pivoting): the reference of its lanes. Same arguments but the pivots; same returns."""
    nb, m = dE.shape[0], lengths.shape[0]
    out = np.empty((nb, m, 7))
    status = np.empty((nb, m), dtype=np.int64)
    run_ranges(_study_grid_alone_range, m, A, a, u, L, dr, lengths, nominal, nominal_ratio, T_R, dE, tol, contraction, ratio_change, out, status)
    return out, status


@njit(cache=True, nogil=True, error_model="numpy")
def _study_grid_alone_range(
    start: int,
    stop: int,
    A: np.ndarray,
    a: np.ndarray,
    u: np.ndarray,
    L: np.ndarray,
    dr: np.ndarray,
    lengths: np.ndarray,
    nominal: np.ndarray,
    nominal_ratio: np.ndarray,
    T_R: np.ndarray,
    dE: np.ndarray,
    tol: float,
    contraction: float,
    ratio_change: float,
    out: np.ndarray,
    status: np.ndarray,
) -> None:
    """:func:`study_grid_alone` for the poses ``[start, stop)``, into ``out`` and ``status``."""
    nb = dE.shape[0]
    for mi in range(start, stop):
        work = newton_work()
        scratch = np.empty(10)
        ipiv = np.empty(6, dtype=np.int64)
        for bi in range(nb):
            status[bi, mi] = _study_pair(
                A[bi],
                a[bi],
                u,
                L[bi],
                dr[bi],
                lengths[mi],
                nominal[mi],
                nominal_ratio[mi],
                T_R[mi],
                dE[bi],
                tol,
                contraction,
                ratio_change,
                work,
                scratch,
                ipiv,
                out[bi, mi],
            )


@njit(cache=True, error_model="numpy")
def _study_pair(
    Ab: np.ndarray,
    ab: np.ndarray,
    u: np.ndarray,
    Lb: np.ndarray,
    drb: np.ndarray,
    lengths: np.ndarray,
    nominal: np.ndarray,
    nominal_ratio: np.ndarray,
    T_R: np.ndarray,
    dE: np.ndarray,
    tol: float,
    contraction: float,
    ratio_change: float,
    work: tuple,
    scratch: np.ndarray,
    ipiv: np.ndarray,
    out: np.ndarray,
) -> int:
    """One (sample, pose) of :func:`study_grid`, alone (partial pivoting): writes its pose (7,)
    into ``out``, returns its status."""
    R, w, d, f, J, b, step = work[0], work[1], work[2], work[3], work[4], work[5], work[6]
    p, q, target = scratch[0:3], scratch[3:7], scratch[7:10]
    # the linear prediction
    for j in range(6):
        s = 0.0
        for k in range(dE.shape[0]):
            s += T_R[j, k] * dE[k]
        b[j] = s
    q[1] = nominal[4] + b[3]
    q[2] = nominal[5] + b[4]
    q[3] = nominal[6] + b[5]
    q[0] = np.sqrt(max(1.0 - q[1] * q[1] - q[2] * q[2] - q[3] * q[3], 0.0))
    matrix(q, R)
    for j in range(3):
        p[j] = nominal[j] + b[j] - R[j, 2] * Lb
        target[j] = lengths[j] + drb[j]
    certified = False
    if np.isfinite(p[0] + p[1] + p[2] + q[0]):
        # int(): an int64 as at every other call; a literal 50 is a type of its own, which compiles steady_newton again
        certified, _first = steady_newton(Ab, ab, u, target, p, q, tol, int(50), contraction, work)  # noqa: UP018
    converged = certified
    if certified:
        constraint_residual(p, q, Ab, ab, u, target, R, w, d, f)
        jacobian(w, d, u, J)
        for j in range(6):
            b[j] = -f[j]
        ratio = solve6(J, b, step)
        change = ratio / nominal_ratio
        certified = ratio > 0 and change > 1.0 / ratio_change and change < ratio_change and p[2] > 0 and R[2, 2] > 0
        if certified and ratio < POLISH_RATIO:
            polish(Ab, ab, u, target, p, q, ratio, work)
        elif certified:  # the certificate's factors give one more Newton step
            for j in range(3):
                p[j] += step[j]
            rotate(q, step[3:], 1.0, b[:4])
            for j in range(4):  # element by element: see _fk_newton._solve_one
                q[j] = b[j]
    st = FK_CONVERGED if certified else (UNCERTIFIED if converged else DIVERGED)
    if q[0] < 0:
        for j in range(4):
            q[j] = -q[j]
    matrix(q, R)
    for j in range(3):
        out[j] = p[j] + R[j, 2] * Lb
    for j in range(4):
        out[3 + j] = q[j]
    return st
