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
def _solve6(J, b, x):
    """Solve J x = b by Gaussian elimination with partial pivoting (J, b are
    overwritten); return the Hadamard ratio |det J| / prod |rows|."""
    hadamard = 1.0
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += J[i, j] * J[i, j]
        hadamard *= np.sqrt(s)
    det = 1.0
    for c in range(6):
        piv = c
        big = abs(J[c, c])
        for r in range(c + 1, 6):
            if abs(J[r, c]) > big:
                big = abs(J[r, c])
                piv = r
        if big == 0.0 or not np.isfinite(big):
            return 0.0
        if piv != c:
            for j in range(6):
                J[c, j], J[piv, j] = J[piv, j], J[c, j]
            b[c], b[piv] = b[piv], b[c]
            det = -det
        det *= J[c, c]
        inv = 1.0 / J[c, c]
        for r in range(c + 1, 6):
            m = J[r, c] * inv
            if m != 0.0:
                for j in range(c, 6):
                    J[r, j] -= m * J[c, j]
                b[r] -= m * b[c]
    for r in range(5, -1, -1):
        s = b[r]
        for j in range(r + 1, 6):
            s -= J[r, j] * x[j]
        x[r] = s / J[r, r]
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


@njit(cache=True, parallel=True)
def newton(A, a, u, target, p_in, q_in, tol, max_iter, singular_ratio, home_only):
    """Per-pose damped Newton; arrays as in ``_newton_numpy`` (A, a, u: (n, 3, 3))."""
    n = target.shape[0]
    p_out = np.empty((n, 3))
    q_out = np.empty((n, 4))
    status = np.empty(n, dtype=np.int64)
    residual = np.empty(n)
    iters = np.zeros(n, dtype=np.int64)
    tol2 = tol  # compared with max |f|
    for k in prange(n):
        Ak, ak, uk, tk = A[k], a[k], u[k], target[k]
        p = p_in[k].copy()
        q = q_in[k].copy()
        R = np.empty((3, 3))
        w = np.empty((3, 3))
        d = np.empty((3, 3))
        f = np.empty(6)
        J = np.empty((6, 6))
        b = np.empty(6)
        step = np.empty(6)
        pt = np.empty(3)
        qt = np.empty(4)
        ft = np.empty(6)
        wt = np.empty((3, 3))
        dt = np.empty((3, 3))
        norm0 = _residual(p, q, Ak, ak, uk, tk, R, w, d, f)
        st = _MAX_ITER
        fmax = 0.0
        for j in range(6):
            fmax = max(fmax, abs(f[j]))
        if not np.isfinite(fmax):
            st = _MAX_ITER
        elif fmax < tol2:
            st = _CONVERGED
        else:
            for it in range(1, max_iter + 1):
                _jacobian(w, d, uk, J)
                for j in range(6):
                    b[j] = -f[j]
                ratio = _solve6(J, b, step)
                iters[k] = it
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
                fmax = 0.0
                for j in range(6):
                    fmax = max(fmax, abs(f[j]))
                if not np.isfinite(fmax):
                    break
                if fmax < tol2:
                    st = _CONVERGED
                    break
        fmax = 0.0
        for j in range(6):
            fmax = max(fmax, abs(f[j]))
        residual[k] = fmax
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
        status[k] = st
        p_out[k] = p
        q_out[k] = q
    return p_out, q_out, status, residual, iters
