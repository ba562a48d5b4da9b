"""Compiled forward-kinematics kernel (numba): the same damped Newton iteration as
:func:`ucr3core.kinematics._newton_numpy`, one pose at a time, poses in parallel.

It exists for speed only (issue 2's benchmark: NumPy's batched 6 x 6 solves
spend most of their time in per-call overhead); the NumPy path stays the
reference and the tests hold the two to each other.
"""

import numpy as np
from numba import njit, prange

from .kinematics import FOLD_GAP as fold_gap  # compile-time constants of the kernels
from .kinematics import MOTION_STEP0, POLISH_RATIO

# Status codes, as in ucr3core.kinematics.
_CONVERGED, _MAX_ITER, _SINGULAR, _WRONG_BRANCH = 0, 1, 2, 3


@njit(cache=True, inline="always", error_model="numpy")
def _matrix(q, R):
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    R[0, 0] = 2 * (q0 * q0 + q1 * q1) - 1
    R[0, 1] = 2 * (q1 * q2 - q0 * q3)
    R[0, 2] = 2 * (q1 * q3 + q0 * q2)
    R[1, 0] = 2 * (q1 * q2 + q0 * q3)
    R[1, 1] = 2 * (q0 * q0 + q2 * q2) - 1
    R[1, 2] = 2 * (q2 * q3 - q0 * q1)
    R[2, 0] = 2 * (q1 * q3 - q0 * q2)
    R[2, 1] = 2 * (q0 * q1 + q2 * q3)
    R[2, 2] = 2 * (q0 * q0 + q3 * q3) - 1


@njit(cache=True, error_model="numpy")
def _residual(p, q, A, a, u, target, R, w, d, f):
    """Fill R, w_i = R a_i, d_i, and the six residuals f; return sum f^2."""
    _matrix(q, R)
    s = 0.0
    for i in range(3):
        n2 = 0.0
        dot = 0.0
        for j in range(3):
            wij = R[j, 0] * a[i, 0] + R[j, 1] * a[i, 1] + R[j, 2] * a[i, 2]
            w[i, j] = wij
            dij = p[j] + wij - A[i, j]
            d[i, j] = dij
            n2 += dij * dij
            dot += dij * u[i, j]
        f[i] = np.sqrt(n2) - target[i]
        f[3 + i] = dot
        s += f[i] * f[i] + dot * dot
    return s


@njit(cache=True, error_model="numpy")
def _jacobian(w, d, u, J):
    for i in range(3):
        n = np.sqrt(d[i, 0] ** 2 + d[i, 1] ** 2 + d[i, 2] ** 2)
        e0, e1, e2 = d[i, 0] / n, d[i, 1] / n, d[i, 2] / n
        w0, w1, w2 = w[i, 0], w[i, 1], w[i, 2]
        J[i, 0], J[i, 1], J[i, 2] = e0, e1, e2
        J[i, 3] = w1 * e2 - w2 * e1
        J[i, 4] = w2 * e0 - w0 * e2
        J[i, 5] = w0 * e1 - w1 * e0
        u0, u1, u2 = u[i, 0], u[i, 1], u[i, 2]
        J[3 + i, 0], J[3 + i, 1], J[3 + i, 2] = u0, u1, u2
        J[3 + i, 3] = w1 * u2 - w2 * u1
        J[3 + i, 4] = w2 * u0 - w0 * u2
        J[3 + i, 5] = w0 * u1 - w1 * u0


@njit(cache=True, error_model="numpy")
def _lu6(J, piv):
    """In-place LU factorisation with partial pivoting of a 6 x 6 matrix; False if singular."""
    for c in range(6):
        p = c
        big = abs(J[c, c])
        for r in range(c + 1, 6):
            if abs(J[r, c]) > big:
                big = abs(J[r, c])
                p = r
        piv[c] = p
        if big == 0.0 or not np.isfinite(big):
            return False
        if p != c:
            for j in range(6):
                J[c, j], J[p, j] = J[p, j], J[c, j]
        inv = 1.0 / J[c, c]
        for r in range(c + 1, 6):
            J[r, c] *= inv
            m = J[r, c]
            if m != 0.0:
                for j in range(c + 1, 6):
                    J[r, j] -= m * J[c, j]
    return True


@njit(cache=True, inline="always", error_model="numpy")
def _lu_solve6(LU, piv, b):
    """Solve in place with the factors of :func:`_lu6` (b becomes x)."""
    for c in range(6):
        p = piv[c]
        if p != c:
            b[c], b[p] = b[p], b[c]
    for r in range(6):
        s = b[r]
        for j in range(r):
            s -= LU[r, j] * b[j]
        b[r] = s
    for r in range(5, -1, -1):
        s = b[r]
        for j in range(r + 1, 6):
            s -= LU[r, j] * b[j]
        b[r] = s / LU[r, r]


@njit(cache=True, error_model="numpy")
def _solve6(J, b, x):
    """Solve J x = b with the LU factors of :func:`_lu6` (J, b are overwritten);
    return the signed Hadamard ratio det J / prod |rows| (0 when singular)."""
    hadamard = 1.0
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += J[i, j] * J[i, j]
        hadamard *= np.sqrt(s)
    piv = np.empty(6, dtype=np.int64)
    if not _lu6(J, piv):
        return 0.0
    det = 1.0
    for c in range(6):
        det *= J[c, c] if piv[c] == c else -J[c, c]
    _lu_solve6(J, piv, b)
    for j in range(6):
        x[j] = b[j]
    ratio = det / hadamard
    return ratio if np.isfinite(ratio) else 0.0


@njit(cache=True, inline="always", error_model="numpy")
def _rotate(q, phi, t, out):
    """out = exp(t phi) o q, normalised."""
    x, y, z = t * phi[0], t * phi[1], t * phi[2]
    ang = np.sqrt(x * x + y * y + z * z)
    half = 0.5 * ang
    k = np.sin(half) / ang if ang > 1e-8 else 0.5 - ang * ang / 48.0
    c = np.cos(half)
    x, y, z = k * x, k * y, k * z
    o0 = c * q[0] - x * q[1] - y * q[2] - z * q[3]
    o1 = c * q[1] + x * q[0] + y * q[3] - z * q[2]
    o2 = c * q[2] - x * q[3] + y * q[0] + z * q[1]
    o3 = c * q[3] + x * q[2] - y * q[1] + z * q[0]
    n = np.sqrt(o0 * o0 + o1 * o1 + o2 * o2 + o3 * o3)
    out[0], out[1], out[2], out[3] = o0 / n, o1 / n, o2 / n, o3 / n


@njit(cache=True, inline="always", error_model="numpy")
def _max_abs6(f):
    m = 0.0
    for j in range(6):
        m = max(m, abs(f[j]))
    return m


@njit(cache=True, error_model="numpy")
def _work():
    """Scratch arrays of one solve: R, w, d, f, J, b, step, pt, qt, ft, wt, dt."""
    return (
        np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty(6), np.empty((6, 6)), np.empty(6),
        np.empty(6), np.empty(3), np.empty(4), np.empty(6), np.empty((3, 3)), np.empty((3, 3)),
    )  # fmt: skip


@njit(cache=True, error_model="numpy")
def _solve_one(Ak, ak, uk, tk, p, q, tol, max_iter, singular_ratio, home_only, work):
    """Damped Newton for one pose; p, q are updated in place.
    Returns (status, iterations, max |residual|)."""
    R, w, d, f, J, b, step, pt, qt, ft, wt, dt = work
    norm0 = _residual(p, q, Ak, ak, uk, tk, R, w, d, f)
    st = _MAX_ITER
    iters = 0
    fmax = _max_abs6(f)
    if np.isfinite(fmax) and fmax < tol:
        st = _CONVERGED
    elif np.isfinite(fmax):
        for it in range(1, max_iter + 1):
            _jacobian(w, d, uk, J)
            for j in range(6):
                b[j] = -f[j]
            ratio = _solve6(J, b, step)
            iters = it
            if not (abs(ratio) > singular_ratio):
                st = _SINGULAR
                break
            t = 1.0
            normt = 0.0
            for _ in range(7):
                for j in range(3):
                    pt[j] = p[j] + t * step[j]
                _rotate(q, step[3:], t, qt)
                normt = _residual(pt, qt, Ak, ak, uk, tk, R, wt, dt, ft)
                if normt < norm0 or t <= 1.0 / 64.0:
                    break
                t *= 0.5
            p[:] = pt
            q[:] = qt
            f[:] = ft
            w[:, :] = wt
            d[:, :] = dt
            norm0 = normt
            fmax = _max_abs6(f)
            if not np.isfinite(fmax):
                break
            if fmax < tol:
                st = _CONVERGED
                break
    fmax = _max_abs6(f)
    if st == _CONVERGED:
        _matrix(q, R)
        _jacobian(w, d, uk, J)
        for j in range(6):
            b[j] = 0.0
        ratio = _solve6(J, b, step)
        if not (p[2] > 0 and R[2, 2] > 0 and (ratio > 0 or not home_only)):
            st = _WRONG_BRANCH
    if q[0] < 0:
        for j in range(4):
            q[j] = -q[j]
    return st, iters, fmax


@njit(cache=True, parallel=True, error_model="numpy")
def newton(A, a, u, target, p_in, q_in, tol, max_iter, singular_ratio, home_only):
    """Per-pose damped Newton; arrays as in ``_newton_numpy`` (A, a, u: (n, 3, 3))."""
    n = target.shape[0]
    p_out = np.empty((n, 3))
    q_out = np.empty((n, 4))
    status = np.empty(n, dtype=np.int64)
    residual = np.empty(n)
    iters = np.zeros(n, dtype=np.int64)
    for k in prange(n):
        p = p_in[k].copy()
        q = q_in[k].copy()
        st, it, fmax = _solve_one(A[k], a[k], u[k], target[k], p, q, tol, max_iter, singular_ratio, home_only, _work())
        status[k] = st
        iters[k] = it
        residual[k] = fmax
        p_out[k] = p
        q_out[k] = q
    return p_out, q_out, status, residual, iters


@njit(cache=True, error_model="numpy")
def factor_jacobians(J):
    """LU factors (M, 6, 6) and pivots (M, 6) of constraint Jacobians (M, 6, 6)."""
    m = J.shape[0]
    LU = J.copy()
    piv = np.zeros((m, 6), dtype=np.int64)
    ok = np.zeros(m, dtype=np.bool_)
    for k in range(m):
        ok[k] = _lu6(LU[k], piv[k])
    return LU, piv, ok


# --------------------------------------------------------------------------- continuation
# Status codes of the continuation, as in ucr3core.kinematics.
_NO_ASSEMBLY = 4
# A study pair the fast path did not certify (continue_grid takes it on): its
# iteration converged, or it did not (then the deformation path is skipped).
UNCERTIFIED, DIVERGED = -1, -2
# How the study solved a (sample, pose): the certified Newton iteration from the
# linear prediction, the deformation path, the motion path from home.
_BY_PREDICTION, _BY_DEFORMATION, _BY_MOTION = 0, 1, 2


@njit(cache=True, error_model="numpy")
def _track_work():
    """Scratch of :func:`_track`: A, a (3, 3), t (3), g (6), v (6), pc (3), qc (4), Jc (6, 6), bc (6)."""
    return (np.empty((3, 3)), np.empty((3, 3)), np.empty(3), np.empty(6), np.empty(6), np.empty(3), np.empty(4),
            np.empty((6, 6)), np.empty(6))  # fmt: skip


@njit(cache=True, error_model="numpy")
def _track(A0, a0, t0, dA, da, dt, u, p, q, tol, h0, h_min, max_corrector, ratio_change, work, twork):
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
    _residual(p, q, A, a, u, t, R, w, d, f)
    _jacobian(w, d, u, J)
    for j in range(6):
        b[j] = 0.0
    ratio0 = _solve6(J, b, step)
    ratio = ratio0
    s_prev, ratio_prev = -1.0, ratio0
    while s < 1.0:
        if h > 1.0 - s:
            h = 1.0 - s
        # tangent at s: J v = -df/ds
        for i in range(3):
            for j in range(3):
                A[i, j] = A0[i, j] + s * dA[i, j]
                a[i, j] = a0[i, j] + s * da[i, j]
            t[i] = t0[i] + s * dt[i]
        _residual(p, q, A, a, u, t, R, w, d, f)
        _jacobian(w, d, u, J)
        for i in range(3):
            m0 = R[0, 0] * da[i, 0] + R[0, 1] * da[i, 1] + R[0, 2] * da[i, 2] - dA[i, 0]
            m1 = R[1, 0] * da[i, 0] + R[1, 1] * da[i, 1] + R[1, 2] * da[i, 2] - dA[i, 1]
            m2 = R[2, 0] * da[i, 0] + R[2, 1] * da[i, 1] + R[2, 2] * da[i, 2] - dA[i, 2]
            g[i] = -(J[i, 0] * m0 + J[i, 1] * m1 + J[i, 2] * m2 - dt[i])
            g[3 + i] = -(u[i, 0] * m0 + u[i, 1] * m1 + u[i, 2] * m2)
        ratio_here = _solve6(J, g, v)
        if ratio_here == 0.0:
            return False, s, ratio, ratio0, s
        sn = s + h
        last = sn >= 1.0
        if last:
            sn = 1.0
        for i in range(3):
            for j in range(3):
                A[i, j] = A0[i, j] + sn * dA[i, j]
                a[i, j] = a0[i, j] + sn * da[i, j]
            t[i] = t0[i] + sn * dt[i]
        for j in range(3):
            pc[j] = p[j] + h * v[j]
        _rotate(q, v[3:], h, qc)
        predicted0, predicted1, predicted2 = pc[0], pc[1], pc[2]
        ok = False
        prev = np.inf
        target_tol = tol if last else 1e3 * tol
        for _ in range(max_corrector):
            _residual(pc, qc, A, a, u, t, R, w, d, f)
            fm = _max_abs6(f)
            # the residual must fall, until rounding dominates it (near a singularity, at the last step)
            if not np.isfinite(fm) or (fm >= prev and fm > 1e3 * tol):
                break
            if fm < target_tol:
                ok = True
                break
            prev = fm
            _jacobian(w, d, u, Jc)
            for j in range(6):
                bc[j] = -f[j]
            r = _solve6(Jc, bc, step)
            if r == 0.0:
                break
            for j in range(3):
                pc[j] += step[j]
            _rotate(qc, step[3:], 1.0, b[:4])
            for j in range(4):
                qc[j] = b[j]
        ratio_new = 0.0
        if ok:
            _jacobian(w, d, u, Jc)
            for j in range(6):
                bc[j] = 0.0
            ratio_new = _solve6(Jc, bc, step)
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
def _continue_pair(A0, a0, dr0, Ab, ab, drb, u, commanded, p_nom, q_nom, home, p_home, q_home, tol, h0, h_min, max_corrector,
                   ratio_change, fold_fraction, p, q, work, twork, zeros, deform=True):
    """The pose of the perturbed robot ``(Ab, ab, drb)`` at ``commanded`` lengths,
    by continuation (see :func:`study_grid`): the deformation path first when
    ``deform`` (worth it where a fast iteration converged but was not
    certified), then the motion. Fills ``p, q``; returns ``(status, s at the fold or 1, how)``."""
    if not deform:
        return _motion(A0, a0, dr0, Ab, ab, drb, u, commanded, home, p_home, q_home, tol, h0, h_min, max_corrector, ratio_change,
                       fold_fraction, p, q, work, twork, zeros)
    if _deform(A0, a0, dr0, Ab, ab, drb, u, commanded, p_nom, q_nom, tol, h0, h_min, max_corrector, ratio_change, p, q, work, twork):
        return _CONVERGED, 1.0, _BY_DEFORMATION
    return _motion(A0, a0, dr0, Ab, ab, drb, u, commanded, home, p_home, q_home, tol, h0, h_min, max_corrector, ratio_change,
                   fold_fraction, p, q, work, twork, zeros)


@njit(cache=True, error_model="numpy")
def _deform(A0, a0, dr0, Ab, ab, drb, u, commanded, p_start, q_start, tol, h0, h_min, max_corrector, ratio_change, p, q, work, twork):
    """The geometry deformed from nominal ``(A0, a0, dr0)`` to perturbed ``(Ab, ab, drb)``
    at fixed ``commanded`` lengths, from the nominal pose ``(p_start, q_start)``
    there; fills ``p, q``. True when it reached the perturbed geometry on the home side."""
    for j in range(3):
        p[j] = p_start[j]
    for j in range(4):
        q[j] = q_start[j]
    reached, _s, ratio, _ratio0, _s_star = _track(A0, a0, commanded + dr0, Ab - A0, ab - a0, drb - dr0, u, p, q, tol, h0, h_min,
                                                  max_corrector, ratio_change, work, twork)
    return reached and ratio > 0


@njit(cache=True, error_model="numpy")
def _motion(A0, a0, dr0, Ab, ab, drb, u, commanded, home, p_home, q_home, tol, h0, h_min, max_corrector, ratio_change,
            fold_fraction, p, q, work, twork, zeros):
    """The motion of the perturbed robot from its home pose to ``commanded``: the
    geometry deformed at the home lengths, from the nominal home pose
    ``(p_home, q_home)``, then the lengths from home to ``commanded`` at fixed
    geometry. Returns ``(status, s, how)``."""
    if not _deform(A0, a0, dr0, Ab, ab, drb, u, home, p_home, q_home, tol, h0, h_min, max_corrector, ratio_change, p, q, work, twork):
        return _MAX_ITER, 0.0, _BY_MOTION
    reached, s, ratio, ratio0, s_star = _track(Ab, ab, home + drb, zeros, zeros, commanded - home, u, p, q, tol, MOTION_STEP0, h_min,
                                               max_corrector, ratio_change, work, twork)
    if reached:
        return _CONVERGED, 1.0, _BY_MOTION
    if s_star - s < fold_gap or abs(ratio) < fold_fraction * abs(ratio0):  # a fold just ahead (to the resolution of STEP_MIN)
        return _NO_ASSEMBLY, min(s_star, 1.0), _BY_MOTION
    return _MAX_ITER, s, _BY_MOTION


@njit(cache=True, parallel=True, error_model="numpy")
def study_grid(A, a, u, L, dr, lengths, nominal, nominal_ratio, T_R, dE, piv, tol, contraction, ratio_change):
    """The pose of B perturbed geometries at M commanded poses, for a tolerance study.

    The pose of a perturbed robot is the solution on the home aspect: the one
    reached by driving it from its home pose along a straight path in length
    space without meeting a singularity (:mod:`ucr3core.kinematics`). Each (sample, pose) is solved in the cheapest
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
    # the samples' joints and errors, one row per scalar (structure of arrays)
    AT, aT, drT, dET = np.empty((9, nb)), np.empty((9, nb)), np.empty((3, nb)), np.empty((dE.shape[1], nb))
    for bi in range(nb):
        for i in range(3):
            drT[i, bi] = dr[bi, i]
            for j in range(3):
                AT[3 * i + j, bi] = A[bi, i, j]
                aT[3 * i + j, bi] = a[bi, i, j]
        for k in range(dE.shape[1]):
            dET[k, bi] = dE[bi, k]
    out = np.empty((nb, m, 7))
    status = np.empty((nb, m), dtype=np.int64)
    for mi in prange(m):
        S = np.empty((_ROWS, LANES))
        state = np.empty(LANES, dtype=np.int64)
        work = _work()
        scratch = np.empty(10)
        ipiv = np.empty(6, dtype=np.int64)
        for b0 in range(0, nb, LANES):
            n = min(LANES, nb - b0)
            _lanes_solve(S, state, n, b0, AT, aT, drT, dET, L, u, lengths[mi], nominal[mi], nominal_ratio[mi], T_R[mi], piv[mi], tol,
                         contraction, ratio_change)
            for l in range(n):
                bi = b0 + l
                st = state[l]
                if st == _LANE_ALONE:
                    st = _study_pair(A[bi], a[bi], u, L[bi], dr[bi], lengths[mi], nominal[mi], nominal_ratio[mi], T_R[mi], dE[bi], tol,
                                     contraction, ratio_change, work, scratch, ipiv, out[bi, mi])
                else:
                    _lane_pose(S, l, L[bi], out[bi, mi])
                status[bi, mi] = st
    return out, status


# The lanes of study_grid: samples solved together, and the rows of their state S (rows, LANES).
LANES = 32
LANE_ITERATIONS = 6
PIVOT_GROWTH = 4.0  # largest multiplier accepted with the nominal pivots (partial pivoting keeps them at most 1)
_P, _Q, _T, _R, _W, _D, _F, _J, _B = 0, 3, 7, 10, 19, 28, 37, 43, 79
_FMAX, _PREV, _HAD, _BAD, _QT = 85, 86, 87, 88, 89
_ROWS = 93
# Lane states: still iterating, converged (to certify), failed (steps not contracting), to be solved alone.
_LANE_ACTIVE, _LANE_CONVERGED, _LANE_FAILED, _LANE_ALONE = 100, 101, 102, 103


@njit(cache=True, error_model="numpy")
def _lanes_solve(S, state, n, b0, AT, aT, drT, dET, L, u, lengths, nominal, nominal_ratio, T_R, piv, tol, contraction, ratio_change):
    """Steps of :func:`_study_pair` for samples ``b0 .. b0 + n`` of one pose, in lanes: on return
    ``state[:n]`` holds each sample's status (0, -1, -2) or ``_LANE_ALONE``, and ``S`` its p, q."""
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
    # Newton steps, held to the contraction (as _steady_newton; the quaternion is updated to first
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
                state[l] = _CONVERGED
                _lane_step(S, l)
            else:
                state[l] = UNCERTIFIED


@njit(cache=True, error_model="numpy")
def _lanes_residual(S, n, b0, AT, aT, u):
    """:func:`_residual` in lanes: R, w, d, f and max |f| of each lane from its p, q, target."""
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
def _lanes_jacobian(S, n, u):
    """:func:`_jacobian` in lanes, into the J rows."""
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
def _lanes_lu(S, n, piv):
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
def _lanes_lu_solve(S, n, piv):
    """:func:`_lu_solve6` in lanes: the B rows become J^-1 B."""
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
def _lane_step(S, l):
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
def _lane_pose(S, l, Lb, out):
    """The pose (E, q) (7,) of lane ``l``, q with q0 >= 0."""
    sign = -1.0 if S[_Q, l] < 0 else 1.0
    q0, q1, q2, q3 = sign * S[_Q, l], sign * S[_Q + 1, l], sign * S[_Q + 2, l], sign * S[_Q + 3, l]
    out[0] = S[_P, l] + 2 * (q1 * q3 + q0 * q2) * Lb
    out[1] = S[_P + 1, l] + 2 * (q2 * q3 - q0 * q1) * Lb
    out[2] = S[_P + 2, l] + (2 * (q0 * q0 + q3 * q3) - 1) * Lb
    out[3], out[4], out[5], out[6] = q0, q1, q2, q3


@njit(cache=True, parallel=True, error_model="numpy")
def study_grid_alone(A, a, u, L, dr, lengths, nominal, nominal_ratio, T_R, dE, tol, contraction, ratio_change):
    """:func:`study_grid` with every pair solved alone (:func:`_study_pair`, partial
    pivoting): the reference of its lanes. Same arguments but the pivots; same returns."""
    nb, m = dE.shape[0], lengths.shape[0]
    out = np.empty((nb, m, 7))
    status = np.empty((nb, m), dtype=np.int64)
    for mi in prange(m):
        work = _work()
        scratch = np.empty(10)
        ipiv = np.empty(6, dtype=np.int64)
        for bi in range(nb):
            status[bi, mi] = _study_pair(A[bi], a[bi], u, L[bi], dr[bi], lengths[mi], nominal[mi], nominal_ratio[mi], T_R[mi], dE[bi], tol,
                                         contraction, ratio_change, work, scratch, ipiv, out[bi, mi])
    return out, status


@njit(cache=True, error_model="numpy")
def _study_pair(Ab, ab, u, Lb, drb, lengths, nominal, nominal_ratio, T_R, dE, tol, contraction, ratio_change, work, scratch, ipiv, out):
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
    _matrix(q, R)
    for j in range(3):
        p[j] = nominal[j] + b[j] - R[j, 2] * Lb
        target[j] = lengths[j] + drb[j]
    certified = False
    if np.isfinite(p[0] + p[1] + p[2] + q[0]):
        certified, _first = _steady_newton(Ab, ab, u, target, p, q, tol, 50, contraction, work)
    converged = certified
    if certified:
        _residual(p, q, Ab, ab, u, target, R, w, d, f)
        _jacobian(w, d, u, J)
        for j in range(6):
            b[j] = -f[j]
        ratio = _solve6(J, b, step)
        change = ratio / nominal_ratio
        certified = ratio > 0 and change > 1.0 / ratio_change and change < ratio_change and p[2] > 0 and R[2, 2] > 0
        if certified and ratio < POLISH_RATIO:
            _polish(Ab, ab, u, target, p, q, ratio, work)
        elif certified:  # the certificate's factors give one more Newton step
            for j in range(3):
                p[j] += step[j]
            _rotate(q, step[3:], 1.0, b[:4])
            q[:] = b[:4]
    st = _CONVERGED if certified else (UNCERTIFIED if converged else DIVERGED)
    if q[0] < 0:
        for j in range(4):
            q[j] = -q[j]
    _matrix(q, R)
    for j in range(3):
        out[j] = p[j] + R[j, 2] * Lb
    for j in range(4):
        out[3 + j] = q[j]
    return st


@njit(cache=True, parallel=True, error_model="numpy")
def continue_grid(pairs, deform, A, a, u, L, dr, lengths, nominal, A0, a0, dr0, L0, home, p_home, q_home, tol, h0, h_min,
                  max_corrector, ratio_change, fold_fraction):
    """Steps 2-3 of :func:`study_grid` for the ``pairs`` (K, 2) (sample, pose) it did
    not certify (``deform`` (K,): try the deformation path first): poses (K, 7),
    status (K,), s (K,) and how (K,)."""
    k_n = pairs.shape[0]
    out = np.empty((k_n, 7))
    status = np.empty(k_n, dtype=np.int64)
    s_out = np.ones(k_n)
    how = np.zeros(k_n, dtype=np.int64)
    zeros = np.zeros((3, 3))
    for k in prange(k_n):
        bi, mi = pairs[k, 0], pairs[k, 1]
        work = _work()
        twork = _track_work()
        R = work[0]
        p = np.empty(3)
        q = np.empty(4)
        # from the nominal pose of this point (O' from E)
        p_nom = np.empty(3)
        q_nom = nominal[mi, 3:].copy()
        _matrix(q_nom, R)
        for j in range(3):
            p_nom[j] = nominal[mi, j] - R[j, 2] * L0
        st, s_fold, hw = _continue_pair(A0, a0, dr0, A[bi], a[bi], dr[bi], u, lengths[mi], p_nom, q_nom, home, p_home, q_home, tol, h0,
                                        h_min, max_corrector, ratio_change, fold_fraction, p, q, work, twork, zeros, deform[k])
        if st == _CONVERGED:  # Newton steps to the floor of the residual, as the fast path's last step
            _polish(A[bi], a[bi], u, lengths[mi] + dr[bi], p, q, 0.0, work)
        if q[0] < 0:
            for j in range(4):
                q[j] = -q[j]
        _matrix(q, R)
        for j in range(3):
            out[k, j] = p[j] + R[j, 2] * L[bi]
        for j in range(4):
            out[k, 3 + j] = q[j]
        status[k] = st
        s_out[k] = s_fold
        how[k] = hw
    return out, status, s_out, how


@njit(cache=True, error_model="numpy")
def _steady_newton(Ak, ak, uk, tk, p, q, tol, max_iter, contraction, work):
    """Full Newton steps from ``(p, q)`` (updated in place); ``(converged steadily,
    Hadamard ratio at the start)``: True when it converged with every step at most
    ``contraction`` times the one before (the ratio is 0 when it started converged)."""
    R, w, d, f, J, b, step = work[0], work[1], work[2], work[3], work[4], work[5], work[6]
    qt = work[8]
    previous = np.inf
    first = 0.0
    for it in range(max_iter):
        _residual(p, q, Ak, ak, uk, tk, R, w, d, f)
        fm = _max_abs6(f)
        if not np.isfinite(fm):
            return False, first
        if fm < tol:
            return True, first
        _jacobian(w, d, uk, J)
        for j in range(6):
            b[j] = -f[j]
        ratio = _solve6(J, b, step)
        if it == 0:
            first = ratio
        if ratio == 0.0:
            return False, first
        size = 0.0
        for j in range(6):
            size = max(size, abs(step[j]))
        if size > contraction * previous:
            return False, first
        previous = size
        for j in range(3):
            p[j] += step[j]
        _rotate(q, step[3:], 1.0, qt)
        for j in range(4):
            q[j] = qt[j]
    return False, first


@njit(cache=True, error_model="numpy")
def _polish(Ak, ak, uk, tk, p, q, ratio, work):
    """Near a singularity (``|ratio| < POLISH_RATIO``) a residual at the tolerance
    still leaves the pose uncertain by ``residual / ratio``: up to three more Newton
    steps, each kept only when the residual falls (p, q updated in place)."""
    if abs(ratio) >= POLISH_RATIO:
        return
    R, w, d, f, J, b, step, pt, qt, ft, wt, dt = work
    fm = np.inf
    for _ in range(3):
        _residual(p, q, Ak, ak, uk, tk, R, w, d, f)
        fm = _max_abs6(f)
        if fm < 1e-14:
            return
        _jacobian(w, d, uk, J)
        for j in range(6):
            b[j] = -f[j]
        if _solve6(J, b, step) == 0.0:
            return
        for j in range(3):
            pt[j] = p[j] + step[j]
        _rotate(q, step[3:], 1.0, qt)
        _residual(pt, qt, Ak, ak, uk, tk, R, wt, dt, ft)
        if not _max_abs6(ft) < fm:
            return
        for j in range(3):
            p[j] = pt[j]
        for j in range(4):
            q[j] = qt[j]


@njit(cache=True, error_model="numpy")
def _ratio_at(Ak, ak, uk, tk, p, q, work):
    """The signed Hadamard ratio of J at (p, q)."""
    R, w, d, f, J, b, step = work[0], work[1], work[2], work[3], work[4], work[5], work[6]
    _residual(p, q, Ak, ak, uk, tk, R, w, d, f)
    _jacobian(w, d, uk, J)
    for j in range(6):
        b[j] = 0.0
    return _solve6(J, b, step)


@njit(cache=True, parallel=True, error_model="numpy")
def home_branch(A, a, u, dr, L, commanded, guess, given, A0, a0, dr0, L0, home, p_home, q_home, tol, max_iter, contraction,
                ratio_change, h0, h_min, max_corrector, fold_fraction, nominal_tol):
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
    zeros = np.zeros((3, 3))
    for k in prange(n):
        work = _work()
        R, w, d, f, J, b, step = work[0], work[1], work[2], work[3], work[4], work[5], work[6]
        scratch = np.empty(17)  # one allocation: target, p, p_nom, q, q_nom
        target, p, p_nom, q, q_nom = scratch[0:3], scratch[3:6], scratch[6:9], scratch[9:13], scratch[13:17]
        for j in range(3):
            target[j] = commanded[k, j] + dr[j]
        # the guess: its quaternion (unit, q0 >= 0) and platform centre for this and for the nominal geometry
        for j in range(4):
            q[j] = guess[k, 3 + j]
        nq = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        sign = -1.0 if q[0] < 0 else 1.0
        for j in range(4):
            q[j] = sign * q[j] / nq
        _matrix(q, R)
        for j in range(3):
            p[j] = guess[k, j] - R[j, 2] * L
            p_nom[j] = guess[k, j] - R[j, 2] * L0
        for j in range(4):
            q_nom[j] = q[j]
        nominal = False
        if given:
            for j in range(3):
                target[j] = commanded[k, j] + dr0[j]
            _residual(p_nom, q_nom, A0, a0, u, target, R, w, d, f)
            nominal = _max_abs6(f) < nominal_tol
            for j in range(3):
                target[j] = commanded[k, j] + dr[j]
        certified = False
        if nominal:
            steady, first = _steady_newton(A, a, u, target, p, q, tol, max_iter, contraction, work)
            if steady:  # (w, d and R are those of the root)
                _jacobian(w, d, u, J)
                for j in range(6):
                    b[j] = 0.0
                ratio = _solve6(J, b, step)
                if first == 0.0:  # the guess was already a root: its own ratio
                    first = ratio
                change = ratio / first
                certified = ratio > 0 and change > 1.0 / ratio_change and change < ratio_change and p[2] > 0 and R[2, 2] > 0
        st = _CONVERGED
        if certified:
            if abs(ratio) < POLISH_RATIO:
                _polish(A, a, u, target, p, q, ratio, work)
                _residual(p, q, A, a, u, target, R, w, d, f)
            residual[k] = _max_abs6(f)
        else:
            twork = _track_work()
            st, s, hw = _continue_pair(A0, a0, dr0, A, a, dr, u, commanded[k], p_nom, q_nom, home, p_home, q_home, tol, h0, h_min,
                                       max_corrector, ratio_change, fold_fraction, p, q, work, twork, zeros, nominal)
            s_out[k] = s
            how[k] = hw
            if st == _CONVERGED:
                _polish(A, a, u, target, p, q, _ratio_at(A, a, u, target, p, q, work), work)
            _residual(p, q, A, a, u, target, R, w, d, f)
            residual[k] = _max_abs6(f)
        if q[0] < 0:
            for j in range(4):
                q[j] = -q[j]
        p_out[k] = p
        q_out[k] = q
        status[k] = st
    return p_out, q_out, status, residual, s_out, how
