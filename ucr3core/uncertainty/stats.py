"""Streaming statistics of Monte-Carlo samples: moments up to the fourth and
fixed-bin quantiles, merged batch by batch so memory does not grow with the
number of samples and the result does not depend on the batch size.

* :class:`Moments`: count, mean and central moments 2-4 per element, merged
  with the pairwise formulas of Chan et al. and Pebay (2008);
* :class:`Quantiles`: per-pose histograms with fixed bins over ``[0, upper)``,
  ``upper`` per pose (the caller sets it from each pose's linear standard
  deviation), values beyond kept exactly;
* :func:`error_summary`: them and the workspace statistics with their intervals
  (:mod:`~ucr3core.uncertainty.intervals`) as an :class:`ErrorSummary`.
"""

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

PERCENTILES = (50, 95, 99)
N_BINS = 4096


def batch_kernels() -> Any:
    """The compiled batch updates, or None without numba."""
    try:
        from . import _stats_numba
    except ImportError:
        return None
    return _stats_numba


def _batch_moments(x: np.ndarray, mask: np.ndarray) -> tuple:
    """Count, mean and central sums of powers 2-4 over the batch axis of ``x`` (B, ...)
    where ``mask``: five arrays of the trailing shape."""
    x = np.asarray(x, dtype=float)
    shape = x.shape[1:]
    kernels = batch_kernels()
    if kernels is not None and x.ndim >= 1 and x.size:
        flat = np.ascontiguousarray(x.reshape(len(x), -1))
        m = np.ascontiguousarray(np.broadcast_to(mask, x.shape).reshape(len(x), -1), dtype=np.bool_)
        return tuple(a.reshape(shape) for a in kernels.batch_moments(flat, m))
    nb = mask.sum(axis=0).astype(float)
    xs = np.where(mask, x, 0.0)
    mb = np.divide(xs.sum(axis=0), nb, out=np.zeros_like(nb), where=nb > 0)
    d = xs - mb
    d *= mask
    d2 = d * d
    return nb, mb, d2.sum(axis=0), (d2 * d).sum(axis=0), (d2 * d2).sum(axis=0)


class Moments:
    """Streaming count, mean and central moments 2-4 of arrays, with masks.

    :meth:`add` takes a batch ``(B, ...)`` and a mask ``(B, ...)``; batches are
    merged with the pairwise formulas of Chan et al. and Pebay (2008).
    """

    def __init__(self, shape: int | tuple) -> None:
        self.n = np.zeros(shape)
        self.mean = np.zeros(shape)
        self.m2 = np.zeros(shape)
        self.m3 = np.zeros(shape)
        self.m4 = np.zeros(shape)

    def add(self, x: np.ndarray, mask: np.ndarray) -> None:
        nb, mb, m2b, m3b, m4b = _batch_moments(x, mask)
        na, n = self.n, self.n + nb
        safe = np.where(n > 0, n, 1.0)
        delta = mb - self.mean
        self.m4 = (
            self.m4
            + m4b
            + delta**4 * na * nb * (na**2 - na * nb + nb**2) / safe**3
            + 6 * delta**2 * (na**2 * m2b + nb**2 * self.m2) / safe**2
            + 4 * delta * (na * m3b - nb * self.m3) / safe
        )
        self.m3 = self.m3 + m3b + delta**3 * na * nb * (na - nb) / safe**2 + 3 * delta * (na * m2b - nb * self.m2) / safe
        self.m2 = self.m2 + m2b + delta**2 * na * nb / safe
        self.mean = self.mean + delta * nb / safe
        self.n = n

    @property
    def var(self) -> np.ndarray:
        return np.divide(self.m2, self.n - 1, out=np.full_like(self.m2, np.nan), where=self.n > 1)

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(self.var)

    @property
    def std_se(self) -> np.ndarray:
        """Standard error of the standard deviation (delta method with the sample kurtosis)."""
        n = np.where(self.n > 3, self.n, np.nan)
        var = self.m2 / n
        mu4 = self.m4 / n
        var_of_var = np.maximum(mu4 - var**2 * (n - 3) / (n - 1), 0.0) / n
        return np.sqrt(var_of_var) / (2.0 * np.sqrt(np.where(var > 0, var, np.nan)))


def histogram_percentiles(counts: np.ndarray, total: np.ndarray, rows: np.ndarray, values: np.ndarray, qs: tuple, upper: np.ndarray) -> dict:
    """Percentiles ``qs`` of each row of ``counts`` (K, n_bins) of range ``upper`` (K,) (bins
    ``upper / n_bins`` wide, linear interpolation inside a bin), ``total`` (K,) its row sums,
    plus exact values above the range: ``values`` with the row ``rows`` each belongs to.
    Returns ``{q: (K,)}`` (NaN for a row without values)."""
    counts = np.asarray(counts)
    n_bins = counts.shape[1]
    width = np.asarray(upper, dtype=float) / n_bins
    n_over = np.bincount(rows, minlength=len(counts)) if len(rows) else np.zeros(len(counts), dtype=np.int64)
    n = total + n_over
    ranks = np.stack([q / 100.0 * n for q in qs], axis=1)  # (K, Q)
    kernels = batch_kernels()
    if kernels is not None:
        first, before, here = kernels.histogram_ranks(np.ascontiguousarray(counts), np.ascontiguousarray(ranks))
    else:
        cum = np.cumsum(counts, axis=1)
        first = np.argmax(cum[:, None, :] >= ranks[:, :, None], axis=2)
        before = np.where(first > 0, np.take_along_axis(cum, np.maximum(first - 1, 0), axis=1), 0)
        here = np.take_along_axis(counts, first, axis=1)
    out = {}
    in_overflow: np.ndarray | list = np.flatnonzero(ranks.max(axis=1, initial=0) > total) if len(counts) else []
    by_row = {int(r): np.sort(values[rows == r]) for r in in_overflow}
    for j, q in enumerate(qs):
        rank, k = ranks[:, j], first[:, j]
        frac = np.divide(rank - before[:, j], here[:, j], out=np.zeros(len(counts)), where=here[:, j] > 0)
        v = (k + frac) * width
        for row in np.flatnonzero(rank > total):  # in the overflow: exact values
            over = by_row[int(row)]
            v[row] = over[min(int(np.ceil(rank[row] - total[row])) - 1, len(over) - 1)]
        v[n == 0] = np.nan
        out[q] = v
    return out


class Quantiles:
    """Fixed-bin histograms per pose, with the values above their range kept exactly.

    ``upper`` is the range of each pose's histogram, a float or (M,); pose ``m``'s
    bins are ``upper[m] / n_bins`` wide, so a percentile is resolved to that width
    (linear interpolation inside a bin); values above a range are kept exactly and
    enter the percentiles as they are. (The workspace's histograms, by group, are
    :class:`~ucr3core.uncertainty.error_rows.WorkspaceErrors`.)
    """

    def __init__(self, n_poses: int, upper: ArrayLike, n_bins: int = N_BINS) -> None:
        self.edges_hi = np.array(np.broadcast_to(np.asarray(upper, dtype=float), (n_poses,)))
        if not np.all(self.edges_hi > 0):
            raise ValueError(f"The 'upper' argument must be positive; got {upper!r}")
        self.n_bins = n_bins
        self.counts = np.zeros((n_poses, n_bins), dtype=np.int64)
        self.inside = np.zeros(n_poses, dtype=np.int64)  # the sum of each row of counts
        self.over_pose: list[np.ndarray] = []
        self.over_value: list[np.ndarray] = []
        self.max = np.full(n_poses, -np.inf)

    def add(self, x: np.ndarray, mask: np.ndarray) -> None:
        """``x``, ``mask``: (B, M)."""
        kernels = batch_kernels()
        if kernels is not None:
            x = np.ascontiguousarray(x, dtype=float)
            over = kernels.histogram_add(x, np.ascontiguousarray(mask, dtype=np.bool_), self.edges_hi, self.n_bins, self.counts, self.max, self.inside)
            pose, value = np.nonzero(over)[1], x[over]
        else:
            m = x.shape[1]
            pose = np.broadcast_to(np.arange(m), x.shape)[mask]
            v = x[mask]
            self.max = np.maximum(self.max, np.max(np.where(mask, x, -np.inf), axis=0))
            k = np.floor(v / self.edges_hi[pose] * self.n_bins).astype(np.int64)
            inside = k < self.n_bins
            k = np.maximum(k[inside], 0)
            self.counts += np.bincount(pose[inside] * self.n_bins + k, minlength=self.counts.size).reshape(self.counts.shape)
            self.inside += np.bincount(pose[inside], minlength=m)
            pose, value = pose[~inside], v[~inside]
        if len(pose):
            self.over_pose.append(pose)
            self.over_value.append(value)

    def _overflow(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.over_value:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        return np.concatenate(self.over_pose), np.concatenate(self.over_value)

    def percentiles(self, qs: tuple = PERCENTILES) -> dict:
        """``{q: (M,)}``: each pose's percentiles."""
        pose, value = self._overflow()
        return histogram_percentiles(self.counts, self.inside, pose, value, qs, self.edges_hi)


@dataclass(frozen=True)
class ErrorSummary:
    """Statistics of an error magnitude (position mm, or orientation deg).

    ``per_pose`` maps ``"mean", "std", "p50", "p95", "p99", "max"`` to (M,)
    arrays; ``workspace`` maps them and ``"rms"`` to floats, over all poses and
    samples together; ``workspace_ci`` maps each workspace statistic but the max to
    its 95 % interval ``(low, high)`` (:mod:`~ucr3core.uncertainty.intervals`).
    """

    per_pose: dict
    workspace: dict
    workspace_ci: dict


def error_summary(
    moments: Moments, quantiles: Quantiles, workspace: Any, per_pose: bool = True, pose_variance: bool = True, level: float = 0.95
) -> "ErrorSummary":
    """An :class:`ErrorSummary` of an error magnitude from its per-pose moments and
    quantiles and its workspace accumulator (:class:`~ucr3core.uncertainty.error_rows.WorkspaceErrors`:
    the statistics over all values, with their intervals; ``pose_variance``: whether the
    poses are a sample whose sampling counts in them; ``level``: the intervals' confidence level)."""
    ws, ci = workspace.summary(pose_variance=pose_variance, level=level)
    pp = {"mean": moments.mean, "std": moments.std, **{f"p{q}": v for q, v in quantiles.percentiles().items()}, "max": quantiles.max} if per_pose else {}
    return ErrorSummary(pp, ws, ci)
