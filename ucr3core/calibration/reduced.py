"""Reduced least squares: a linear least-squares problem of many rows held in its
small triangular factor (:class:`ReducedSystem`, the R of the QR of ``[A | r]``,
accumulated over blocks of rows by :func:`reduce_rows`), and what the
calibration computes from it: the truncated-SVD minimum-norm step
(:func:`truncated_lstsq`, the paper's eq. 23 as a pseudo-inverse), the
numerical rank, the standard errors (:func:`standard_errors`) and MINPACK's
trust-region step of Levenberg-Marquardt (:func:`trust_region_step`). Pure
linear algebra: nothing here knows the manipulator.
"""

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

#: Relative singular-value cut-off of the truncated-SVD steps and of the
#: numerical rank (column-normalised Jacobian); as ``identifiability.RTOL``.
RCOND = 1e-10
#: The undamped Gauss-Newton steps (the paper's method, MAP's) are halved at most this many times
#: while the model does not assemble at every pose after one.
MAX_HALVINGS = 10


def column_norms(J: np.ndarray) -> np.ndarray:
    c = np.sqrt(np.einsum("ij,ij->j", J, J))  # no squared copy of J
    return np.where(c > 0, c, 1.0)


def truncated_lstsq(J: np.ndarray, r: np.ndarray, rcond: float = RCOND, normalize: bool = True) -> tuple[np.ndarray, int]:
    """Minimum-norm least-squares solution of ``J x = r`` by truncated SVD.

    Singular values below ``rcond`` times the largest are dropped. With
    ``normalize`` the SVD is of the column-normalised ``J`` (the minimum norm
    is then taken in those units); without, of ``J`` itself (the paper's
    ``(J^T J)^-1 J^T`` as a pseudo-inverse, so that a column scaling such as
    eq. (28) decides which minimum-norm step is taken). ``J, r`` may be the
    ``R, qtr`` of a :class:`ReducedSystem` (the same solution). Returns ``(x, rank)``.

    Parameters
    ----------
    J : ndarray, shape (m, n)
        The matrix (or the ``R`` of a :class:`ReducedSystem`).
    r : ndarray, shape (m,)
        The right-hand side (or its ``qtr``).
    rcond : float
        Relative singular-value cut-off.
    normalize : bool
        Whether the SVD is of the column-normalised ``J``.

    Returns
    -------
    x : ndarray, shape (n,)
        The minimum-norm solution.
    rank : int
        The singular values kept.
    """
    c = column_norms(J) if normalize else np.ones(J.shape[1])
    U, s, Vt = np.linalg.svd(J / c, full_matrices=False)
    keep = s > rcond * s[0] if s.size and s[0] > 0 else np.zeros_like(s, dtype=bool)
    x = Vt[keep].T @ ((U[:, keep].T @ r) / s[keep])
    return x / c, int(np.count_nonzero(keep))


@dataclass(frozen=True)
class ReducedSystem:
    """A linear least-squares problem ``min |A x - r|`` of many rows, held small.

    ``R`` (k, n) and ``qtr`` (k,), k <= n + 1 (n = 23 here), are the triangular
    factor of the QR of ``[A | r]`` split into its first n columns and its last: for every
    ``x``, ``|A x - r| = |R x - qtr|`` exactly, so the least-squares solutions,
    the singular values and right singular vectors of ``A`` (its column norms
    too) are those of ``R``. ``rows`` is the number of rows of ``A`` (for the
    degrees of freedom) and ``rss = |r|^2``. ``cost`` is the objective the rows stand for when
    they are a robust fit's reweighted ones (:mod:`.robust`: ``sum rho(z)``); None when it is
    ``rss`` itself (:attr:`objective` gives either).
    """

    R: np.ndarray
    qtr: np.ndarray
    rows: int
    cost: float | None = None

    @property
    def rss(self) -> float:
        return float(self.qtr @ self.qtr)

    @property
    def objective(self) -> float:
        """What a fit of these rows minimises: ``cost``, or ``rss`` without a robust loss."""
        return self.rss if self.cost is None else self.cost


def reduce_rows(blocks: Iterable[tuple[np.ndarray, np.ndarray]]) -> ReducedSystem:
    """The :class:`ReducedSystem` of the rows ``(A, r)`` of ``blocks`` (A: (m_i, n), r: (m_i,)),
    stacked: the QR of each block on top of the R so far, so memory is that of one block.

    Parameters
    ----------
    blocks : iterable of (ndarray, ndarray)
        ``(A_i, r_i)``, shapes (m_i, n) and (m_i,); at least one.

    Returns
    -------
    ReducedSystem
        ``R`` (k, n), ``qtr`` (k,) with ``|A x - r| = |R x - qtr|`` for every ``x``.
    """
    Rr: np.ndarray | None = None
    rows = 0
    for A, r in blocks:
        Ar = np.column_stack([A, r])
        Rr = np.asarray(np.linalg.qr(Ar if Rr is None else np.vstack([Rr, Ar]), mode="r"))
        rows += len(r)
    if Rr is None:
        raise ValueError("The 'blocks' argument must hold at least one block of rows; got none")
    return ReducedSystem(Rr[:, :-1], Rr[:, -1], rows)


def thin_svd(J: np.ndarray, column_scale: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Singular values and right singular vectors of ``J / column_scale`` (rows, 23) without its
    (rows, rows) left factor: the SVD of the 23 x 23 R of its QR, computed over blocks of
    QR_BLOCK rows (R of the stacked R's of the blocks), so no copy of ``J`` is made.

    Parameters
    ----------
    J : ndarray, shape (rows, n)
        The matrix.
    column_scale : array-like, shape (n,), optional
        Divides the columns of ``J`` (default 1).

    Returns
    -------
    s : ndarray, shape (min(rows, n),)
        Singular values, descending.
    Vt : ndarray, shape (min(rows, n), n)
        Right singular vectors, as rows.
    """
    c = np.ones(J.shape[1]) if column_scale is None else np.asarray(column_scale, dtype=float)
    if J.shape[0] > 4 * J.shape[1]:
        R = reduce_rows((J[lo : lo + QR_BLOCK] / c, np.zeros(len(J[lo : lo + QR_BLOCK]))) for lo in range(0, J.shape[0], QR_BLOCK)).R
    else:
        R = J / c
    _U, s, Vt = np.linalg.svd(R, full_matrices=False)
    return s, Vt


#: Rows per block of :func:`thin_svd`.
QR_BLOCK = 65536


def numerical_rank(J: np.ndarray, rcond: float = RCOND) -> int:
    s = thin_svd(J, column_norms(J))[0]
    return int(np.count_nonzero(s > rcond * s[0])) if s.size and s[0] > 0 else 0


def standard_errors(J: np.ndarray, residual: np.ndarray, rcond: float = RCOND, prior_sigma: ArrayLike | None = None) -> np.ndarray:
    """Standard errors (23,) of least-squares estimates from the weighted Jacobian.

    Without a prior: ``s^2 pinv(J^T J)`` with ``s^2 = |r|^2 / (m - rank)``;
    parameters with a component in the null space of ``J`` get ``inf``.
    With a prior (MAP, whitened residuals): the posterior covariance
    ``(J^T J + diag(1 / prior_sigma^2))^-1``.

    Parameters
    ----------
    J : ndarray, shape (m, 23)
        The weighted Jacobian at the estimate.
    residual : ndarray, shape (m,)
        The weighted residuals there.
    rcond : float
        Relative singular-value cut-off of the rank.
    prior_sigma : array-like, shape (23,), optional
        Prior standard deviations (MAP), in the units of the estimates.

    Returns
    -------
    ndarray, shape (23,)
        In the units of the estimates (mm); ``inf`` where not identifiable.
    """
    system = reduce_rows((J[lo : lo + QR_BLOCK], residual[lo : lo + QR_BLOCK]) for lo in range(0, max(len(J), 1), QR_BLOCK))
    return reduced_standard_errors(system, rcond, prior_sigma)


def reduced_standard_errors(system: ReducedSystem, rcond: float = RCOND, prior_sigma: ArrayLike | None = None) -> np.ndarray:
    """:func:`standard_errors` from the :class:`ReducedSystem` of ``(J, residual)``."""
    import scipy.linalg  # imported where used: scipy.linalg costs a tenth of a second or more to import, paid by every command that loads the run kinds

    R = system.R
    if prior_sigma is not None:
        A = R.T @ R + np.diag(1.0 / np.asarray(prior_sigma) ** 2)
        return np.sqrt(np.diag(np.linalg.inv(A)))
    c = column_norms(R)
    s, Vt = thin_svd(R, c)
    keep = s > rcond * s[0]
    rank = int(np.count_nonzero(keep))
    dof = system.rows - rank
    s2 = system.rss / dof if dof > 0 else np.nan
    V = Vt[:rank].T
    cov = (V / s[:rank] ** 2) @ V.T
    se = np.sqrt(s2 * np.diag(cov)) / c
    null = scipy.linalg.null_space(Vt[:rank]) if rank < R.shape[1] else np.zeros((R.shape[1], 0))  # all of it, also with fewer rows than 23
    in_null = np.linalg.norm(null, axis=1) > 1e-6
    return np.where(in_null, np.inf, se)


def reduced_covariance(system: ReducedSystem, rcond: float = RCOND, prior_sigma: ArrayLike | None = None) -> np.ndarray:
    """The covariance (P, P) of the estimates, in their units, from the :class:`ReducedSystem` of
    ``(J, residual)``: ``s^2 pinv(J^T J)`` (``s^2 = |r|^2 / (m - rank)``) on the directions the
    data determine, none along those they do not; with a prior (MAP, whitened residuals), the
    posterior ``(J^T J + diag(1 / prior_sigma^2))^-1``. The diagonal's roots are
    :func:`reduced_standard_errors` where finite."""
    R = system.R
    if prior_sigma is not None:
        return np.linalg.inv(R.T @ R + np.diag(1.0 / np.asarray(prior_sigma) ** 2))
    c = column_norms(R)
    s, Vt = thin_svd(R, c)
    rank = int(np.count_nonzero(s > rcond * s[0])) if s.size and s[0] > 0 else 0
    dof = system.rows - rank
    s2 = system.rss / dof if dof > 0 else np.nan
    V = Vt[:rank].T
    return s2 * ((V / s[:rank] ** 2) @ V.T) / np.outer(c, c)


def trust_region_step(B: np.ndarray, b: np.ndarray, delta: float, rcond: float = RCOND) -> np.ndarray:
    """The minimiser of ``|B z - b|`` with ``|z| <= delta``: the minimum-norm Gauss-Newton step
    (singular values below ``rcond`` of the largest dropped) when it fits, else
    ``z(lam) = V diag(s / (s^2 + lam)) U^T b`` with ``|z(lam)| = delta``."""
    import scipy.optimize  # imported where used: scipy.optimize costs a tenth of a second or more to import, paid by every command that loads the run kinds

    U, s, Vt = np.linalg.svd(B, full_matrices=False)
    beta = U.T @ b
    keep = s > rcond * s[0] if s.size and s[0] > 0 else np.zeros(s.shape, dtype=bool)
    gauss_newton = Vt[keep].T @ (beta[keep] / s[keep])
    if np.linalg.norm(gauss_newton) <= delta:
        return gauss_newton
    size = lambda lam: np.linalg.norm(s * beta / (s**2 + lam)) - delta
    lam = scipy.optimize.brentq(size, 0.0, np.linalg.norm(s * beta) / delta, xtol=1e-14, rtol=1e-12)
    return Vt.T @ (s * beta / (s**2 + lam))
