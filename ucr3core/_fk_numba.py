"""Compiled forward-kinematics kernel (numba): the same damped Newton iteration as
:func:`ucr3core.kinematics._newton_numpy`, one pose at a time, poses in parallel.

It exists for speed only (issue 2's benchmark: NumPy's batched 6 x 6 solves
spend most of their time in per-call overhead); the NumPy path stays the
reference and the tests hold the two to each other.
"""

import numpy as np
from numba import njit, prange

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


@njit(cache=True, parallel=True)
def newton_grid(A, a, u, target, p_in, q_in, tol, max_iter, singular_ratio):
    """Forward kinematics of B geometries at M commanded poses each.

    A, a : (B, 3, 3) joints of each geometry; u : (3, 3) axes;
    target : (B, M, 3) true limb lengths; p_in, q_in : (B, M, 3), (B, M, 4)
    starting centres and quaternions. Home assembly mode only.
    Returns p (B, M, 3), q (B, M, 4), status (B, M).
    """
    nb, m = target.shape[0], target.shape[1]
    p_out = np.empty((nb, m, 3))
    q_out = np.empty((nb, m, 4))
    status = np.empty((nb, m), dtype=np.int64)
    for kk in prange(nb * m):
        bi = kk // m
        mi = kk - bi * m
        p = p_in[bi, mi].copy()
        q = q_in[bi, mi].copy()
        st, _it, _fmax = _solve_one(A[bi], a[bi], u, target[bi, mi], p, q, tol, max_iter, singular_ratio, True, _work())
        status[bi, mi] = st
        p_out[bi, mi] = p
        q_out[bi, mi] = q
    return p_out, q_out, status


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


@njit(cache=True, parallel=True)
def study_grid(A, a, u, L, dr, lengths, nominal, T_R, dE, LU, piv, tol, max_iter, singular_ratio, n_chord):
    """Forward kinematics of B perturbed geometries at M commanded poses, for a tolerance study.

    Each (sample, pose) starts from the linear prediction ``nominal + T_R dE``
    and iterates with the nominal constraint Jacobian of that pose, factored
    once and shared by all samples (a chord method: each step costs a residual
    and a back substitution); what has not converged after ``n_chord`` steps
    continues with the full damped Newton of :func:`_solve_one`. The home
    assembly mode is checked at the end.

    Returns poses (B, M, 7) and status (B, M).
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
        # linear prediction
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
        st = _MAX_ITER
        for _ in range(n_chord):
            _residual(p, q, Ab, ab, u, target, R, w, d, f)
            fmax = _max_abs6(f)
            if not np.isfinite(fmax):
                break
            if fmax < tol:
                st = _CONVERGED
                break
            for j in range(6):
                b[j] = -f[j]
            _lu_solve6(LU[mi], piv[mi], b)
            for j in range(3):
                p[j] += b[j]
            _rotate(q, b[3:], 1.0, step[:4])
            q[:] = step[:4]
        if st == _CONVERGED:
            _jacobian(w, d, u, J)
            for j in range(6):
                b[j] = 0.0
            ratio = _solve6(J, b, step)
            if not (p[2] > 0 and R[2, 2] > 0 and ratio > 0):
                st = _WRONG_BRANCH
            if q[0] < 0:
                for j in range(4):
                    q[j] = -q[j]
        else:
            _matrix(q, R)
            if not np.isfinite(p[0] + p[1] + p[2] + q[0] + q[1] + q[2] + q[3]):
                for j in range(3):
                    p[j] = nominal[mi, j] - R[j, 2] * Lb
            st, _it2, fmax = _solve_one(Ab, ab, u, target, p, q, tol, max_iter, singular_ratio, True, work)
        _matrix(q, R)
        for j in range(3):
            out[bi, mi, j] = p[j] + R[j, 2] * Lb
        for j in range(4):
            out[bi, mi, 3 + j] = q[j]
        status[bi, mi] = st
    return out, status
