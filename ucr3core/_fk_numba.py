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


@njit(cache=True, inline="always")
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True, inline="always")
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


@njit(cache=True)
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


@njit(cache=True, inline="always")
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


@njit(cache=True, inline="always")
def _max_abs6(f):
    m = 0.0
    for j in range(6):
        m = max(m, abs(f[j]))
    return m


@njit(cache=True)
def _work():
    """Scratch arrays of one solve: R, w, d, f, J, b, step, pt, qt, ft, wt, dt."""
    return (
        np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty(6), np.empty((6, 6)), np.empty(6),
        np.empty(6), np.empty(3), np.empty(4), np.empty(6), np.empty((3, 3)), np.empty((3, 3)),
    )  # fmt: skip


@njit(cache=True)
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


@njit(cache=True, parallel=True)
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


@njit(cache=True)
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
# How the study solved a (sample, pose): the certified chord step, the
# deformation path, the motion path from home.
_BY_CHORD, _BY_DEFORMATION, _BY_MOTION = 0, 1, 2


@njit(cache=True)
def _track_work():
    """Scratch of :func:`_track`: A, a (3, 3), t (3), g (6), v (6), pc (3), qc (4), Jc (6, 6), bc (6)."""
    return (np.empty((3, 3)), np.empty((3, 3)), np.empty(3), np.empty(6), np.empty(6), np.empty(3), np.empty(4),
            np.empty((6, 6)), np.empty(6))  # fmt: skip


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True, parallel=True)
def study_grid(A, a, u, L, dr, lengths, nominal, nominal_ratio, T_R, dE, LU, piv, tol, n_chord, contraction, ratio_change):
    """The pose of B perturbed geometries at M commanded poses, for a tolerance study.

    The pose of a perturbed robot is the solution on the home aspect: the one
    reached by driving it from its home pose along a straight path in length
    space without meeting a singularity (:mod:`ucr3core.kinematics`). Each (sample, pose) is solved in the cheapest
    way that is certified to give that solution:

    1. the chord iteration from the linear prediction ``nominal + T_R dE`` with
       the nominal Jacobian of the pose (factored once, shared by all
       samples), for ``n_chord`` steps, then full Newton steps; accepted when
       the residual (for the chord, whose steps are ``J0^-1 f``) or the step
       (for Newton) shrinks by at least ``contraction`` each time (so the root
       is the one within ``|first step| / (1 - contraction)`` of the
       prediction, unique there) and the signed Hadamard ratio of ``J`` at the
       root has the sign of the nominal one and is within a factor
       ``ratio_change`` of it;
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
    """
    nb, m = dE.shape[0], lengths.shape[0]
    out = np.empty((nb, m, 7))
    status = np.empty((nb, m), dtype=np.int64)
    for kk in prange(nb * m):
        bi = kk // m
        mi = kk - bi * m
        work = _work()
        R, w, d, f, J, b, step = work[0], work[1], work[2], work[3], work[4], work[5], work[6]
        p = np.empty(3)
        q = np.empty(4)
        target = np.empty(3)
        Ab, ab, Lb = A[bi], a[bi], L[bi]
        # 1. the chord iteration from the linear prediction
        for j in range(6):
            s = 0.0
            for k in range(dE.shape[1]):
                s += T_R[mi, j, k] * dE[bi, k]
            b[j] = s
        q[1] = nominal[mi, 4] + b[3]
        q[2] = nominal[mi, 5] + b[4]
        q[3] = nominal[mi, 6] + b[5]
        q[0] = np.sqrt(max(1.0 - q[1] * q[1] - q[2] * q[2] - q[3] * q[3], 0.0))
        _matrix(q, R)
        for j in range(3):
            p[j] = nominal[mi, j] + b[j] - R[j, 2] * Lb
            target[j] = lengths[mi, j] + dr[bi, j]
        certified = False
        converged = False
        previous = np.inf
        steady = True
        for _ in range(n_chord):
            _residual(p, q, Ab, ab, u, target, R, w, d, f)
            fmax = _max_abs6(f)
            if not np.isfinite(fmax):
                break
            if fmax < tol:
                certified = steady
                converged = True
                break
            # the chord step is J0^-1 f: the residual contracts as the steps do
            if fmax > contraction * previous:
                steady = False
            previous = fmax
            for j in range(6):
                b[j] = -f[j]
            _lu_solve6(LU[mi], piv[mi], b)
            for j in range(3):
                p[j] += b[j]
            _rotate(q, b[3:], 1.0, step[:4])
            q[:] = step[:4]
        if steady and not certified and np.isfinite(p[0] + p[1] + p[2] + q[0]):
            # still contracting: finish with full Newton steps, held to the same contraction
            certified, _first = _steady_newton(Ab, ab, u, target, p, q, tol, 50, contraction, work)
            converged = certified
            _residual(p, q, Ab, ab, u, target, R, w, d, f)
        if certified:
            _jacobian(w, d, u, J)
            for j in range(6):
                b[j] = 0.0
            ratio = _solve6(J, b, step)
            change = ratio / nominal_ratio[mi]
            certified = ratio > 0 and change > 1.0 / ratio_change and change < ratio_change and p[2] > 0 and R[2, 2] > 0
            if certified and ratio < POLISH_RATIO:
                _polish(Ab, ab, u, target, p, q, ratio, work)
        st = _CONVERGED if certified else (UNCERTIFIED if converged else DIVERGED)
        if q[0] < 0:
            for j in range(4):
                q[j] = -q[j]
        _matrix(q, R)
        for j in range(3):
            out[bi, mi, j] = p[j] + R[j, 2] * Lb
        for j in range(4):
            out[bi, mi, 3 + j] = q[j]
        status[bi, mi] = st
    return out, status


@njit(cache=True, parallel=True)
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
        if st == _CONVERGED:
            target = lengths[mi] + dr[bi]
            _polish(A[bi], a[bi], u, target, p, q, _ratio_at(A[bi], a[bi], u, target, p, q, work), work)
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
def _ratio_at(Ak, ak, uk, tk, p, q, work):
    """The signed Hadamard ratio of J at (p, q)."""
    R, w, d, f, J, b, step = work[0], work[1], work[2], work[3], work[4], work[5], work[6]
    _residual(p, q, Ak, ak, uk, tk, R, w, d, f)
    _jacobian(w, d, uk, J)
    for j in range(6):
        b[j] = 0.0
    return _solve6(J, b, step)


@njit(cache=True, parallel=True)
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
