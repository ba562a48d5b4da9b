"""Workspace statistics of a study's errors with each group left out: the streaming histograms of
:class:`WorkspaceErrors` (with the control variate of :class:`ControlledMean`) and the kept
per-pair errors of :class:`ErrorRows`, exact to NumPy's percentiles. The groups and the
intervals built on these rows are :mod:`.intervals`'s (its docstring gives the method).
"""

import warnings

import numpy as np
from numpy.typing import ArrayLike

from .intervals import LEVEL, STATISTICS, Layout, jackknife_interval
from .stats import N_BINS, PERCENTILES, batch_kernels, histogram_percentiles


class WorkspaceErrors:
    """An error magnitude over all (sample, pose) pairs of a study, kept by sample group
    and by pose group (module docstring), with the values above the range kept exactly;
    with a :attr:`control` (:class:`ControlledMean` of the squares), the RMS is the root of
    its controlled mean square.

    Parameters
    ----------
    upper : float
        Range of the histograms ``[0, upper)``: ``N_BINS`` bins.
    pose_group : array-like of int, shape (M,)
        Each pose's group, in ``[0, POSE_GROUPS)``.
    """

    def __init__(self, upper: float, pose_group: ArrayLike, n_bins: int = N_BINS, layout: Layout = Layout()) -> None:
        self.upper = float(upper)
        if not self.upper > 0:
            raise ValueError(f"The 'upper' argument must be positive; got {upper!r}")
        self.layout = layout
        self.pose_group = np.ascontiguousarray(pose_group, dtype=np.int64)
        if self.pose_group.size and not (0 <= self.pose_group.min() and self.pose_group.max() < layout.n_pose_groups):
            raise ValueError(f"The 'pose_group' argument must hold groups in [0, {layout.n_pose_groups}); got {self.pose_group!r}")
        self.n_bins = n_bins
        G, H = layout.n_sample_groups, layout.n_pose_groups
        self.counts_s = np.zeros((G, n_bins), dtype=np.int64)
        self.counts_p = np.zeros((H, n_bins), dtype=np.int64)
        self.sums_s = np.zeros((G, 3))  # count, sum, sum of squares
        self.sums_p = np.zeros((H, 3))
        self.over: list[np.ndarray] = []  # (sample group, pose group, value) of the values above the range
        self.max = -np.inf
        self.control: ControlledMean | None = None  # the mean square with a control variate (the RMS's), if any

    def add(self, x: np.ndarray, mask: np.ndarray, first_sample: int) -> None:
        """``x``, ``mask``: (B, M), the errors of samples ``first_sample ..`` at the poses."""
        x = np.ascontiguousarray(x, dtype=float)
        mask = np.ascontiguousarray(mask, dtype=np.bool_)
        g = (first_sample + np.arange(len(x))) % self.layout.n_sample_groups
        kernels = batch_kernels()
        if kernels is not None:
            over, largest = kernels.grouped_add(x, mask, g, self.pose_group, self.upper, self.n_bins, self.counts_s, self.counts_p, self.sums_s, self.sums_p)
        else:
            gs = np.broadcast_to(g[:, None], x.shape)[mask]
            hs = np.broadcast_to(self.pose_group[None, :], x.shape)[mask]
            v = x[mask]
            largest = float(v.max(initial=-np.inf))
            for sums, grp in ((self.sums_s, gs), (self.sums_p, hs)):
                n = len(sums)
                sums += np.stack([np.bincount(grp, minlength=n), np.bincount(grp, v, minlength=n), np.bincount(grp, v * v, minlength=n)], axis=1)
            k = np.floor(v / self.upper * self.n_bins).astype(np.int64)
            inside = k < self.n_bins
            k = np.maximum(k[inside], 0)
            for counts, grp in ((self.counts_s, gs), (self.counts_p, hs)):
                counts += np.bincount(grp[inside] * self.n_bins + k, minlength=counts.size).reshape(counts.shape)
            over = np.zeros(x.shape, dtype=bool)
            over[mask] = ~inside
        self.max = max(self.max, float(largest))
        if over.any():
            b, m = np.nonzero(over)
            self.over.append(np.stack([g[b], self.pose_group[m], x[over]], axis=1))

    def replicates(self, qs: tuple = PERCENTILES) -> dict:
        """``{statistic: (1 + G + H,)}``: each of :data:`STATISTICS` (and ``"n"``, the count)
        over all values (row 0) and with each group left out (:class:`Layout`)."""
        lay = self.layout
        sums = lay.leave_one_out(self.sums_s, self.sums_p)
        n, s1, s2 = sums[:, 0], sums[:, 1], sums[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            mean = s1 / n
            var = np.maximum(s2 - n * mean * mean, 0.0) / (n - 1)
            out = {"n": n, "mean": mean, "std": np.sqrt(np.where(n > 1, var, np.nan)), "rms": np.sqrt(s2 / n)}
        counts = lay.leave_one_out(self.counts_s, self.counts_p)
        over = np.concatenate(self.over) if self.over else np.zeros((0, 3))
        G = lay.n_sample_groups
        rows, values = [np.zeros(len(over), dtype=np.int64)], [over[:, 2]]  # every value above the range is in row 0
        for j in range(lay.n_rows - 1):  # and in each leave-one-out row but its own group's
            keep = over[:, 0] != j if j < G else over[:, 1] != j - G
            rows.append(np.full(int(keep.sum()), j + 1, dtype=np.int64))
            values.append(over[keep, 2])
        total = counts.sum(axis=1)
        pct = histogram_percentiles(counts, total, np.concatenate(rows), np.concatenate(values), qs, np.full(lay.n_rows, self.upper))
        for q, v in pct.items():
            out[f"p{q}"] = v
        if self.control is not None:
            out["rms"] = np.sqrt(np.maximum(self.control.rows(), 0.0))
        return out

    def summary(self, pose_variance: bool = True, level: float = LEVEL) -> tuple[dict, dict]:
        """``({statistic: value}, {statistic: (low, high)})`` over the workspace: the
        :data:`STATISTICS` and the max, and the ``level`` intervals of all but the max (an error
        magnitude's statistics are not negative: a lower bound below 0 is 0)."""
        rep = self.replicates()
        theta = np.stack([rep[s] for s in STATISTICS], axis=1)
        low, high, _ = jackknife_interval(theta, self.layout, pose_variance, level)
        values = {s: float(rep[s][0]) for s in STATISTICS}
        values["max"] = float(self.max) if self.max > -np.inf else np.nan
        return values, {s: (float(max(lo, 0.0)), float(hi)) for s, lo, hi in zip(STATISTICS, low, high)}  # magnitudes: never below 0


class ControlledMean:
    """The mean of an error's square over the (sample, pose) pairs with the linear model's
    prediction as control variate, kept by (sample group, pose group).

    The unit is the cell of one error sample and one pose group: ``y`` the sum of the squared
    errors of its poses that assemble, ``c = dE^T Q_h dE`` the sum of the squared linear
    predictions at all its poses (``Q_h = sum T^T T`` over the group's poses: a 23 x 23
    quadratic form per group, so the control costs a few hundred flops per sample, not per
    solve), whose mean ``mu_h`` is known (the sum of the poses' linear variances, eq. 19). The
    estimate is ``sum(y) / n - beta (sum(c) / (N M) - sum(mu) / M)``, ``beta`` the regression
    of ``y`` on ``c`` over the cells; every left-out group's estimate (its own ``beta`` too)
    comes from the same sums less that group's row or column.

    The control removes the part of the error samples' noise that the linear model follows (a
    fraction ``rho^2`` of it, ``rho`` the correlation of ``y`` and ``c``); the poses' part stays,
    since ``mu`` follows the poses as ``c`` does.
    """

    def __init__(self, quadratic: np.ndarray, mu: np.ndarray, pose_counts: np.ndarray, layout: Layout = Layout()) -> None:
        self.layout = layout
        self.quadratic = np.ascontiguousarray(quadratic, dtype=float)  # (H, 23, 23)
        self.mu = np.asarray(mu, dtype=float)  # (H,)
        self.pose_counts = np.asarray(pose_counts, dtype=float)  # (H,)
        G, H = layout.n_sample_groups, layout.n_pose_groups
        self.cells = np.zeros((G, H, 5))  # pairs that assemble, sum y, sum c, sum y c, sum c c
        self.samples = np.zeros(G)

    def add(self, y: np.ndarray, n_ok: np.ndarray, dE: np.ndarray, first_sample: int) -> None:
        """One batch: ``y`` (B, H) the sums of the squared errors of each sample's assembled
        poses of each pose group, ``n_ok`` (B, H) their counts, ``dE`` (B, 23) the errors."""
        kernels = batch_kernels()
        if kernels is not None:
            c = kernels.quadratic_forms(np.ascontiguousarray(dE, dtype=float), self.quadratic)
        else:
            c = np.einsum("bi,hij,bj->bh", dE, self.quadratic, dE)
        g = (first_sample + np.arange(len(y))) % self.layout.n_sample_groups
        np.add.at(self.cells, g, np.stack([n_ok, y, c, y * c, c * c], axis=-1))  # (B, H, 5) into (G, H, 5)
        np.add.at(self.samples, g, 1.0)

    def rows(self) -> np.ndarray:
        """The controlled mean over all pairs and with each group left out, ``(1 + G + H,)``:
        ``(sum(y) - beta (sum(c) - N sum(mu))) / n``, the sums over the row's cells, ``N`` its
        samples, ``n`` its pairs that assemble, ``beta`` the slope of ``y`` on ``c`` over its
        cells (those of the non-empty pose groups)."""
        lay = self.layout
        cells = self.cells
        sums = lay.leave_one_out(cells.sum(axis=1), cells.sum(axis=0))  # (K, 5)
        n = self.samples.sum()
        samples = np.r_[n, n - self.samples, np.full(lay.n_pose_groups, n)]
        live = self.pose_counts > 0
        groups = np.r_[np.full(1 + lay.n_sample_groups, live.sum()), live.sum() - live]
        mu = np.r_[np.full(1 + lay.n_sample_groups, self.mu.sum()), self.mu.sum() - self.mu]
        n_ok, sy, sc, syc, scc = sums.T
        n_cells = samples * groups
        with np.errstate(divide="ignore", invalid="ignore"):
            y_cell, c_cell = sy / n_cells, sc / n_cells
            var = scc / n_cells - c_cell * c_cell
            beta = np.where(var > 0, (syc / n_cells - y_cell * c_cell) / var, 0.0)
            est = (sy - beta * (sc - samples * mu)) / n_ok
        return np.where(n_ok > 0, est, np.nan)


def _lerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """NumPy's linear interpolation of its ``"linear"`` percentiles (the same floating-point steps)."""
    diff = b - a
    return np.where(t >= 0.5, b - diff * (1 - t), a + diff * t)


class ErrorRows:
    """Per-(sample, pose) errors of a study, sorted once, so that each of :data:`STATISTICS` over
    all pairs and with each group left out costs a few vectorized passes (``ucr3 compare``
    recomputes every statistic of every run over the poses a line of designs shares).

    A leave-one-group-out percentile is an order statistic of the kept values: the value at
    position ``p`` of the sorted array with ``p - c_j(p) = r`` (``c_j(p)`` the values of group
    ``j`` at positions up to ``p``), the least such ``p``, found for every group at once by the
    monotone iteration ``p <- r + c_j(p)`` from ``p = r``; the statistic is then NumPy's
    ``"linear"`` percentile of the kept values to the last bit. ``c_j(p)`` is a running count of
    each group at every :data:`BLOCK`-th position plus a count within ``p``'s block. The mean, std
    and RMS come from per-group sums.

    Parameters
    ----------
    errors : ndarray, shape (N, M)
        An error magnitude of sample ``i`` at pose ``k`` (NaN where the pair is left out: it
        does not assemble), in sample order (sample ``i`` is in group ``i mod G``).
    pose_ids : ndarray of int, shape (M,)
        The poses' candidate indices (their groups are ``pose_ids mod POSE_GROUPS``).
    layout : Layout
    """

    #: Positions between two running counts of each group (:meth:`_kth` counts within one block).
    BLOCK = 32

    def __init__(self, errors: np.ndarray, pose_ids: np.ndarray, layout: Layout = Layout()):
        errors = np.asarray(errors)
        errors = errors if errors.dtype in (np.float32, np.float64) else errors.astype(float)  # float32 kept errors: sorted as they are
        pose_ids = np.asarray(pose_ids)
        if errors.ndim != 2 or pose_ids.shape != errors.shape[1:]:
            raise ValueError(f"The 'errors' (N, M) and 'pose_ids' (M,) arguments must agree; got {errors.shape} and {pose_ids.shape}")
        if max(layout.n_sample_groups, layout.n_pose_groups) > 255:
            raise ValueError(f"The 'layout' argument must have at most 255 groups of each source; got {layout}")
        self.layout = layout
        G, H = layout.n_sample_groups, layout.n_pose_groups
        sample_group, pose_group = np.arange(len(errors)) % G, pose_ids % H
        finite = np.isfinite(errors)
        self.present = np.r_[np.bincount(sample_group, minlength=G) > 0, np.bincount(pose_group, minlength=H) > 0]  # (G + H,)
        self.sorted, sorted_labels = _sorted_with_labels(errors, finite, sample_group, pose_group)
        n = self.n = len(self.sorted)
        # per-group sums from each sample's and each pose's sums (the left-out pairs count 0)
        v = np.where(finite, errors, 0.0).astype(float)
        v2 = v * v
        by = [(sample_group, G, 1), (pose_group, H, 0)]
        self.sums = np.concatenate(
            [np.stack([np.bincount(g, w.sum(axis=axis), minlength=k) for w in (finite, v, v2)], axis=1) for g, k, axis in by]
        )  # (G + H, 3): count, sum, sum of squares
        self.total = np.array([n, v.sum(), v2.sum()], dtype=float)
        # the label of every sorted position by row (a sample group's row reads the sample labels) and running counts
        self.labels = np.stack(sorted_labels) if n else np.zeros((2, 1), np.uint8)
        self.source = np.r_[np.zeros(G, np.intp), np.ones(H, np.intp)]
        self.group_of = np.r_[np.arange(G), np.arange(H)]
        n_blocks = -(-n // self.BLOCK)
        block = np.arange(n, dtype=np.intp) // self.BLOCK
        self.running = np.zeros((G + H, 1 + n_blocks), np.int64)  # (G + H, 1 + blocks): each group's values before each block
        for lab, rows in zip(sorted_labels, (slice(0, G), slice(G, G + H))):
            k = rows.stop - rows.start
            counts = np.bincount(lab.astype(np.intp) * n_blocks + block, minlength=k * n_blocks).reshape(k, n_blocks)
            np.cumsum(counts, axis=1, out=self.running[rows, 1:])

    def _left_out(self, rows: np.ndarray) -> np.ndarray:
        """Row 0 the statistic over all pairs, then each group's (NaN for an empty group)."""
        return np.where(np.r_[True, self.present], rows, np.nan)

    def _count(self, p: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """``c_j(p)``: the values of group ``j = rows[i]`` (an index into the G + H groups) at sorted positions up to ``p[i]``."""
        last = np.minimum(p, self.n - 1)
        block = (last + 1) // self.BLOCK
        positions = np.minimum(block[:, None] * self.BLOCK + np.arange(self.BLOCK), self.n - 1)  # (len(p), BLOCK): the block that holds ``last``
        inside = (self.labels[self.source[rows][:, None], positions] == self.group_of[rows][:, None]) & (positions <= last[:, None])
        return self.running[rows, block] + np.count_nonzero(inside, axis=1)

    def _kth(self, r: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """The value of rank ``r[i]`` among the values kept with group ``rows[i]`` left out."""
        p = r.copy()
        for _ in range(64):  # each step adds the group's values below p: converges in a few steps
            step = r + self._count(p, rows)
            if np.array_equal(step, p):
                break
            p = step
        return self.sorted[np.minimum(p, self.n - 1)]

    def rows(self, statistic: str) -> np.ndarray:
        """A statistic of :data:`STATISTICS` (percentiles as NumPy's ``"linear"`` ones) over all
        pairs and with each group left out: ``(layout.n_rows,)``, as :func:`jackknife_interval`
        takes."""
        if statistic not in STATISTICS:
            raise ValueError(f"The 'statistic' argument must be one of {STATISTICS}; got {statistic!r}")
        sums = np.concatenate([self.total[None], self.total - self.sums])  # (1 + G + H, 3)
        n, s1, s2 = sums.T
        with np.errstate(divide="ignore", invalid="ignore"):
            if statistic == "mean":
                out = s1 / n
            elif statistic == "rms":
                out = np.sqrt(s2 / n)
            elif statistic == "std":
                mean = s1 / n
                out = np.where(n > 1, np.sqrt(np.maximum(s2 - n * mean * mean, 0.0) / (n - 1)), np.nan)
            else:
                q = float(statistic[1:]) / 100.0
                kept = n.astype(np.int64)
                h = (kept - 1) * q
                lo = np.floor(h).astype(np.int64)
                hi = np.minimum(lo + 1, kept - 1)
                ranks_lo, ranks_hi = np.maximum(lo, 0), np.maximum(hi, 0)
                if self.n:
                    k = len(n) - 1
                    both = self._kth(np.r_[ranks_lo[1:], ranks_hi[1:]], np.r_[np.arange(k), np.arange(k)])  # the two ranks of each group at once
                    a, b = np.r_[self.sorted[ranks_lo[0]], both[:k]], np.r_[self.sorted[ranks_hi[0]], both[k:]]
                    out = _lerp(a, b, h - lo)
                else:
                    out = np.full(len(n), np.nan)
        return self._left_out(np.where(n > 0, out, np.nan))


def _sorted_with_labels(errors: np.ndarray, finite: np.ndarray, sample_group: np.ndarray, pose_group: np.ndarray) -> tuple[np.ndarray, list]:
    """The finite ``errors`` (N, M) sorted, as float64, and the sample and pose groups of each
    (uint8 arrays beside them, in the same order; ties in any order: it changes no order statistic).

    Non-negative float32 values (the kept errors) sort as their bits: each value and its two
    labels are packed into one uint64 key and the keys sorted, half the time of an argsort and
    its gathers; anything else is argsorted."""
    kept = errors[finite]
    if errors.dtype == np.float32 and not np.signbit(kept).any():
        key = np.empty(errors.shape, np.uint64)
        np.left_shift(errors.view(np.uint32), np.uint64(16), out=key, dtype=np.uint64)
        key |= (sample_group.astype(np.uint32)[:, None] << np.uint32(8)) | pose_group.astype(np.uint32)[None, :]  # (N, M) labels
        key = key[finite]
        key.sort()
        out = (key >> np.uint64(16)).astype(np.uint32).view(np.float32).astype(float)
        return out, [((key >> np.uint64(8)) & np.uint64(255)).astype(np.uint8), (key & np.uint64(255)).astype(np.uint8)]
    order = np.argsort(kept)
    beside = [np.broadcast_to(g.astype(np.uint8), errors.shape)[finite] for g in (sample_group[:, None], pose_group[None, :])]
    return kept[order].astype(float), [lab[order] for lab in beside]


def statistic_rows(errors: np.ndarray, pose_ids: np.ndarray, statistic: str, layout: Layout = Layout()) -> np.ndarray:
    """A workspace statistic of per-(sample, pose) errors and its leave-one-group-out values.

    Parameters
    ----------
    errors : ndarray, shape (N, M)
        An error magnitude of sample ``i`` at pose ``k`` (NaN where the pair is left out: it
        does not assemble), in sample order.
    pose_ids : ndarray of int, shape (M,)
        The poses' candidate indices (their groups are ``pose_ids mod POSE_GROUPS``).
    statistic : str
        One of :data:`STATISTICS` (percentiles with NumPy's linear interpolation).

    Returns
    -------
    ndarray, shape (layout.n_rows,)
        Row 0 the statistic over all pairs, then with each sample group left out, then with
        each pose group left out (NaN for an empty group), as :func:`jackknife_interval` takes;
        several statistics of one set of errors: :class:`ErrorRows` (sorted once).
    """
    if statistic not in STATISTICS:
        raise ValueError(f"The 'statistic' argument must be one of {STATISTICS}; got {statistic!r}")
    return ErrorRows(errors, pose_ids, layout).rows(statistic)


def max_percentile_rows(errors: np.ndarray, q: float = 95.0, layout: Layout = Layout()) -> np.ndarray:
    """The largest over the poses of each pose's ``q``-th percentile of an error magnitude, and
    its leave-one-sample-group-out values.

    The poses are taken as given (a task, or the workspace sample as it is): the maximum over
    a sample of poses has no jackknife, so the pose groups' rows are NaN and the interval
    (:func:`jackknife_interval` with ``pose_variance=False``) covers the Monte Carlo dice only.

    Parameters
    ----------
    errors : ndarray, shape (N, M)
        The error of sample ``i`` at pose ``k`` (NaN where the pair does not assemble), in
        sample order (sample ``i`` is in group ``i mod G``).
    q : float
        The per-pose percentile (NumPy's linear interpolation).

    Returns
    -------
    ndarray, shape (layout.n_rows,)
    """
    errors = np.asarray(errors, dtype=float)
    if errors.ndim != 2:
        raise ValueError(f"The 'errors' argument must be (N, M); got shape {errors.shape}")
    sample_group = np.arange(len(errors)) % layout.n_sample_groups

    def worst(e: np.ndarray) -> float:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a pose with no assembled sample: left out
            return float(np.nanmax(np.nanpercentile(e, q, axis=0))) if len(e) else np.nan

    rows = [worst(errors)] + [worst(errors[sample_group != g]) if (sample_group == g).any() else np.nan for g in range(layout.n_sample_groups)]
    return np.array(rows + [np.nan] * layout.n_pose_groups)
