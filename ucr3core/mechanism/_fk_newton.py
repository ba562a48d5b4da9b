"""Compiled forward kinematics, per pose (numba): the damped Newton iteration of
:func:`ucr3core.mechanism.forward.newton` with its 6 x 6 LU, one pose at a time, poses in
parallel, and the steps the other kernels build on (residual, Jacobian, LU,
rotation update, the steady Newton iteration that certifies a root, polishing).

The batched NumPy iteration (:func:`ucr3core.mechanism.forward.newton` with
``backend="numpy"``) is its reference; the tests hold the two to each other.
The lanes (:mod:`._fk_lanes`) and the continuation (:mod:`._fk_continuation`)
import from here; this module imports only :mod:`.fk_constants`.
"""

import numpy as np
from numba import njit, prange

from .fk_constants import FK_CONVERGED, FK_MAX_ITER, FK_SINGULAR, FK_WRONG_BRANCH, POLISH_RATIO


@njit(cache=True, error_model="numpy")
def matrix(q: np.ndarray, R: np.ndarray) -> None:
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
def constraint_residual(
    p: np.ndarray, q: np.ndarray, A: np.ndarray, a: np.ndarray, u: np.ndarray, target: np.ndarray, R: np.ndarray, w: np.ndarray, d: np.ndarray, f: np.ndarray
) -> float:
    """Fill R, w_i = R a_i, d_i, and the six residuals f; return sum f^2."""
    matrix(q, R)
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
def jacobian(w: np.ndarray, d: np.ndarray, u: np.ndarray, J: np.ndarray) -> None:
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
def lu6(J: np.ndarray, piv: np.ndarray) -> bool:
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


@njit(cache=True, error_model="numpy")
def lu_solve6(LU: np.ndarray, piv: np.ndarray, b: np.ndarray) -> None:
    """Solve in place with the factors of :func:`lu6` (b becomes x)."""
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
def solve6(J: np.ndarray, b: np.ndarray, x: np.ndarray) -> float:
    """Solve J x = b with the LU factors of :func:`lu6` (J, b are overwritten);
    return the signed Hadamard ratio det J / prod |rows| (0 when singular)."""
    hadamard = 1.0
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += J[i, j] * J[i, j]
        hadamard *= np.sqrt(s)
    piv = np.empty(6, dtype=np.int64)
    if not lu6(J, piv):
        return 0.0
    det = 1.0
    for c in range(6):
        det *= J[c, c] if piv[c] == c else -J[c, c]
    lu_solve6(J, piv, b)
    for j in range(6):
        x[j] = b[j]
    ratio = det / hadamard
    return ratio if np.isfinite(ratio) else 0.0


@njit(cache=True, error_model="numpy")
def rotate(q: np.ndarray, phi: np.ndarray, t: float, out: np.ndarray) -> None:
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


@njit(cache=True, error_model="numpy")
def max_abs6(f: np.ndarray) -> float:
    m = 0.0
    for j in range(6):
        m = max(m, abs(f[j]))
    return m


@njit(cache=True, error_model="numpy")
def newton_work() -> tuple:
    """Scratch arrays of one solve: R, w, d, f, J, b, step, pt, qt, ft, wt, dt."""
    return (
        np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty(6), np.empty((6, 6)), np.empty(6),
        np.empty(6), np.empty(3), np.empty(4), np.empty(6), np.empty((3, 3)), np.empty((3, 3)),
    )  # fmt: skip


@njit(cache=True, error_model="numpy")
def _solve_one(
    Ak: np.ndarray,
    ak: np.ndarray,
    uk: np.ndarray,
    tk: np.ndarray,
    p: np.ndarray,
    q: np.ndarray,
    tol: float,
    max_iter: int,
    singular_ratio: float,
    home_only: bool,
    work: tuple,
) -> tuple[int, int, float]:
    """Damped Newton for one pose; p, q are updated in place.
    Returns (status, iterations, max |residual|)."""
    R, w, d, f, J, b, step, pt, qt, ft, wt, dt = work
    norm0 = constraint_residual(p, q, Ak, ak, uk, tk, R, w, d, f)
    st = FK_MAX_ITER
    iters = 0
    fmax = max_abs6(f)
    if np.isfinite(fmax) and fmax < tol:
        st = FK_CONVERGED
    elif np.isfinite(fmax):
        for it in range(1, max_iter + 1):
            jacobian(w, d, uk, J)
            for j in range(6):
                b[j] = -f[j]
            ratio = solve6(J, b, step)
            iters = it
            if not (abs(ratio) > singular_ratio):
                st = FK_SINGULAR
                break
            t = 1.0
            normt = 0.0
            for _ in range(7):
                for j in range(3):
                    pt[j] = p[j] + t * step[j]
                rotate(q, step[3:], t, qt)
                normt = constraint_residual(pt, qt, Ak, ak, uk, tk, R, wt, dt, ft)
                if normt < norm0 or t <= 1.0 / 64.0:
                    break
                t *= 0.5
            # element by element: an array-to-slice assignment compiles numba's shape-error message (string formatting, seconds)
            for j in range(3):
                p[j] = pt[j]
                for i in range(3):
                    w[j, i] = wt[j, i]
                    d[j, i] = dt[j, i]
            for j in range(4):
                q[j] = qt[j]
            for j in range(6):
                f[j] = ft[j]
            norm0 = normt
            fmax = max_abs6(f)
            if not np.isfinite(fmax):
                break
            if fmax < tol:
                st = FK_CONVERGED
                break
    fmax = max_abs6(f)
    if st == FK_CONVERGED:
        matrix(q, R)
        jacobian(w, d, uk, J)
        for j in range(6):
            b[j] = 0.0
        ratio = solve6(J, b, step)
        if not (p[2] > 0 and R[2, 2] > 0 and (ratio > 0 or not home_only)):
            st = FK_WRONG_BRANCH
    if q[0] < 0:
        for j in range(4):
            q[j] = -q[j]
    return st, iters, fmax


@njit(cache=True, parallel=True, error_model="numpy")
def newton(
    A: np.ndarray,
    a: np.ndarray,
    u: np.ndarray,
    target: np.ndarray,
    p_in: np.ndarray,
    q_in: np.ndarray,
    tol: float,
    max_iter: int,
    singular_ratio: float,
    home_only: bool,
) -> tuple:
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
        st, it, fmax = _solve_one(A[k], a[k], u[k], target[k], p, q, tol, max_iter, singular_ratio, home_only, newton_work())
        status[k] = st
        iters[k] = it
        residual[k] = fmax
        for j in range(3):
            p_out[k, j] = p[j]
        for j in range(4):
            q_out[k, j] = q[j]
    return p_out, q_out, status, residual, iters


@njit(cache=True, error_model="numpy")
def factor_jacobians(J: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """LU factors (M, 6, 6) and pivots (M, 6) of constraint Jacobians (M, 6, 6)."""
    m = J.shape[0]
    LU = J.copy()
    piv = np.zeros((m, 6), dtype=np.int64)
    ok = np.zeros(m, dtype=np.bool_)
    for k in range(m):
        ok[k] = lu6(LU[k], piv[k])
    return LU, piv, ok


@njit(cache=True, error_model="numpy")
def steady_newton(
    Ak: np.ndarray, ak: np.ndarray, uk: np.ndarray, tk: np.ndarray, p: np.ndarray, q: np.ndarray, tol: float, max_iter: int, contraction: float, work: tuple
) -> tuple[bool, float]:
    """Full Newton steps from ``(p, q)`` (updated in place); ``(converged steadily,
    Hadamard ratio at the start)``: True when it converged with every step at most
    ``contraction`` times the one before (the ratio is 0 when it started converged)."""
    R, w, d, f, J, b, step = work[0], work[1], work[2], work[3], work[4], work[5], work[6]
    qt = work[8]
    previous = np.inf
    first = 0.0
    for it in range(max_iter):
        constraint_residual(p, q, Ak, ak, uk, tk, R, w, d, f)
        fm = max_abs6(f)
        if not np.isfinite(fm):
            return False, first
        if fm < tol:
            return True, first
        jacobian(w, d, uk, J)
        for j in range(6):
            b[j] = -f[j]
        ratio = solve6(J, b, step)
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
        rotate(q, step[3:], 1.0, qt)
        for j in range(4):
            q[j] = qt[j]
    return False, first


@njit(cache=True, error_model="numpy")
def polish(Ak: np.ndarray, ak: np.ndarray, uk: np.ndarray, tk: np.ndarray, p: np.ndarray, q: np.ndarray, ratio: float, work: tuple) -> None:
    """Near a singularity (``|ratio| < POLISH_RATIO``) a residual at the tolerance
    still leaves the pose uncertain by ``residual / ratio``: up to three more Newton
    steps, each kept only when the residual falls (p, q updated in place)."""
    if abs(ratio) >= POLISH_RATIO:
        return
    R, w, d, f, J, b, step, pt, qt, ft, wt, dt = work
    fm = np.inf
    for _ in range(3):
        constraint_residual(p, q, Ak, ak, uk, tk, R, w, d, f)
        fm = max_abs6(f)
        if fm < 1e-14:
            return
        jacobian(w, d, uk, J)
        for j in range(6):
            b[j] = -f[j]
        if solve6(J, b, step) == 0.0:
            return
        for j in range(3):
            pt[j] = p[j] + step[j]
        rotate(q, step[3:], 1.0, qt)
        constraint_residual(pt, qt, Ak, ak, uk, tk, R, wt, dt, ft)
        if not max_abs6(ft) < fm:
            return
        for j in range(3):
            p[j] = pt[j]
        for j in range(4):
            q[j] = qt[j]


@njit(cache=True, error_model="numpy")
def ratio_at(Ak: np.ndarray, ak: np.ndarray, uk: np.ndarray, tk: np.ndarray, p: np.ndarray, q: np.ndarray, work: tuple) -> float:
    """The signed Hadamard ratio of J at (p, q)."""
    R, w, d, f, J, b, step = work[0], work[1], work[2], work[3], work[4], work[5], work[6]
    constraint_residual(p, q, Ak, ak, uk, tk, R, w, d, f)
    jacobian(w, d, uk, J)
    for j in range(6):
        b[j] = 0.0
    return solve6(J, b, step)
