"""Compiled batch updates of the streaming statistics of :mod:`ucr3core.uncertainty.stats`
and of the pose errors of a study batch: one pass over a (B, M) batch,
parallel over poses or columns, instead of a chain of NumPy temporaries. Each parallel one is
a serial ``nogil`` kernel over a range of its outer index (``_<name>_range``) that
:func:`ucr3core.threads.run_ranges` runs in chunks on the kernel threads, behind a function of
the kernel's name that allocates the outputs.

Same arithmetic as the NumPy expressions they replace, but for the order of
the sums (sequential here, pairwise in NumPy): moments agree to a few ulps,
histogram counts, overflow values and percentiles exactly.
"""

import numpy as np
from numba import njit

from ..threads import run_ranges

_CHUNK = 64  # columns of a batch per task


def histogram_add(x: np.ndarray, mask: np.ndarray, hi: np.ndarray, n_bins: int, counts: np.ndarray, maxes: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """Add the masked values of ``x`` (B, M) to the per-pose histograms ``counts``
    (M, n_bins) (pose m's bins of width ``hi[m] / n_bins``), to the row sums ``inside``
    (M,) and to the running ``maxes`` (M,), in place; returns the (B, M) mask of the
    values above their pose's range."""
    B, M = x.shape
    over = np.zeros((B, M), dtype=np.bool_)
    run_ranges(_histogram_add_range, (M + _CHUNK - 1) // _CHUNK, x, mask, hi, n_bins, counts, maxes, inside, over)
    return over


@njit(cache=True, nogil=True, error_model="numpy")
def _histogram_add_range(
    start: int,
    stop: int,
    x: np.ndarray,
    mask: np.ndarray,
    hi: np.ndarray,
    n_bins: int,
    counts: np.ndarray,
    maxes: np.ndarray,
    inside: np.ndarray,
    over: np.ndarray,
) -> None:
    """:func:`histogram_add` for the chunks ``[start, stop)`` of ``_CHUNK`` poses (a chunk's
    histograms are its own), samples in order."""
    B, M = x.shape
    for c in range(start, stop):
        for b in range(B):
            for m in range(c * _CHUNK, min(M, (c + 1) * _CHUNK)):
                if not mask[b, m]:
                    continue
                v = x[b, m]
                if v > maxes[m]:
                    maxes[m] = v
                k = np.int64(np.floor(v / hi[m] * n_bins))
                if k < n_bins:
                    counts[m, max(k, np.int64(0))] += 1
                    inside[m] += 1
                else:
                    over[b, m] = True


@njit(cache=True, error_model="numpy")
def grouped_add(
    x: np.ndarray,
    mask: np.ndarray,
    sample_group: np.ndarray,
    pose_group: np.ndarray,
    hi: float,
    n_bins: int,
    counts_s: np.ndarray,
    counts_p: np.ndarray,
    sums_s: np.ndarray,
    sums_p: np.ndarray,
) -> tuple[np.ndarray, float]:
    """Add the masked values of ``x`` (B, M) to the histograms of range ``[0, hi)`` of their
    sample's group (``counts_s`` (G, n_bins), row ``sample_group[b]``) and of their pose's
    group (``counts_p`` (H, n_bins), row ``pose_group[m]``), and their count, sum and sum of
    squares to ``sums_s`` (G, 3) and ``sums_p`` (H, 3), in place; returns the (B, M) mask of
    the values above the range and the largest value (-inf if none). One pass, serial: a
    few nanoseconds a value."""
    B, M = x.shape
    over = np.zeros((B, M), dtype=np.bool_)
    largest = -np.inf
    for b in range(B):
        g = sample_group[b]
        for m in range(M):
            if not mask[b, m]:
                continue
            v = x[b, m]
            h = pose_group[m]
            sums_s[g, 0] += 1.0
            sums_s[g, 1] += v
            sums_s[g, 2] += v * v
            sums_p[h, 0] += 1.0
            sums_p[h, 1] += v
            sums_p[h, 2] += v * v
            if v > largest:
                largest = v
            k = np.int64(np.floor(v / hi * n_bins))
            if k < n_bins:
                k = max(k, np.int64(0))
                counts_s[g, k] += 1
                counts_p[h, k] += 1
            else:
                over[b, m] = True
    return over, largest


def quadratic_forms(dE: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """``c[b, h] = dE[b] . Q[h] . dE[b]`` for errors ``dE`` (B, K) and forms ``Q`` (H, K, K):
    (B, H), parallel over samples (no BLAS threads to compete with the solver's)."""
    out = np.zeros((dE.shape[0], Q.shape[0]))
    run_ranges(_quadratic_forms_range, dE.shape[0], dE, Q, out)
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def _quadratic_forms_range(start: int, stop: int, dE: np.ndarray, Q: np.ndarray, out: np.ndarray) -> None:
    """:func:`quadratic_forms` for the samples ``[start, stop)``."""
    K = dE.shape[1]
    H = Q.shape[0]
    for b in range(start, stop):
        for h in range(H):
            acc = 0.0
            for i in range(K):
                row = 0.0
                for j in range(K):
                    row += Q[h, i, j] * dE[b, j]
                acc += dE[b, i] * row
            out[b, h] = acc


def group_squares(x: np.ndarray, mask: np.ndarray, pose_group: np.ndarray, n_groups: int) -> tuple[np.ndarray, np.ndarray]:
    """Per sample and pose group, the sum of the squares of the masked values of ``x`` (B, M)
    and their count: two (B, n_groups) arrays."""
    sums = np.zeros((x.shape[0], n_groups))
    counts = np.zeros((x.shape[0], n_groups))
    run_ranges(_group_squares_range, x.shape[0], x, mask, pose_group, sums, counts)
    return sums, counts


@njit(cache=True, nogil=True, error_model="numpy")
def _group_squares_range(start: int, stop: int, x: np.ndarray, mask: np.ndarray, pose_group: np.ndarray, sums: np.ndarray, counts: np.ndarray) -> None:
    """:func:`group_squares` for the samples ``[start, stop)``."""
    M = x.shape[1]
    for b in range(start, stop):
        for m in range(M):
            if mask[b, m]:
                h = pose_group[m]
                sums[b, h] += x[b, m] * x[b, m]
                counts[b, h] += 1.0


def histogram_ranks(counts: np.ndarray, ranks: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each row of ``counts`` (K, n_bins) and each rank of ``ranks`` (K, Q): the
    first bin whose cumulative count reaches the rank (0 if none, as NumPy's
    ``argmax`` of no True), the cumulative count before it and its own count:
    three (K, Q) int64 arrays."""
    K, Q = counts.shape[0], ranks.shape[1]
    first = np.full((K, Q), -1, dtype=np.int64)
    before = np.zeros((K, Q), dtype=np.int64)
    here = np.zeros((K, Q), dtype=np.int64)
    run_ranges(_histogram_ranks_range, K, counts, ranks, first, before, here)
    return first, before, here


@njit(cache=True, nogil=True, error_model="numpy")
def _histogram_ranks_range(start: int, stop: int, counts: np.ndarray, ranks: np.ndarray, first: np.ndarray, before: np.ndarray, here: np.ndarray) -> None:
    """:func:`histogram_ranks` for the rows ``[start, stop)``."""
    n_bins = counts.shape[1]
    Q = ranks.shape[1]
    for r in range(start, stop):
        cum = 0
        left = Q
        for k in range(n_bins):
            c = counts[r, k]
            nxt = cum + c
            for j in range(Q):
                if first[r, j] < 0 and nxt >= ranks[r, j]:
                    first[r, j], before[r, j], here[r, j] = k, cum, c
                    left -= 1
            if left == 0:
                break
            cum = nxt
        for j in range(Q):
            if first[r, j] < 0:
                first[r, j], before[r, j], here[r, j] = 0, 0, counts[r, 0]


def batch_moments(x: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Count, mean and central sums of powers 2-4 of the masked values of each column
    of ``x`` (B, K): five (K,) arrays (mean 0 where the count is 0)."""
    K = x.shape[1]
    nb, mb, m2, m3, m4 = np.zeros(K), np.zeros(K), np.zeros(K), np.zeros(K), np.zeros(K)
    run_ranges(_batch_moments_range, (K + _CHUNK - 1) // _CHUNK, x, mask, nb, mb, m2, m3, m4)
    return nb, mb, m2, m3, m4


@njit(cache=True, nogil=True, error_model="numpy")
def _batch_moments_range(
    start: int, stop: int, x: np.ndarray, mask: np.ndarray, nb: np.ndarray, mb: np.ndarray, m2: np.ndarray, m3: np.ndarray, m4: np.ndarray
) -> None:
    """:func:`batch_moments` for the chunks ``[start, stop)`` of ``_CHUNK`` columns."""
    B, K = x.shape
    for c in range(start, stop):
        lo, hi = c * _CHUNK, min(K, (c + 1) * _CHUNK)
        for b in range(B):
            for k in range(lo, hi):
                if mask[b, k]:
                    nb[k] += 1.0
                    mb[k] += x[b, k]
        for k in range(lo, hi):
            if nb[k] > 0:
                mb[k] /= nb[k]
        for b in range(B):
            for k in range(lo, hi):
                if mask[b, k]:
                    d = x[b, k] - mb[k]
                    d2 = d * d
                    m2[k] += d2
                    m3[k] += d2 * d
                    m4[k] += d2 * d2


def pose_errors(poses: np.ndarray, ok: np.ndarray, nominal: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The errors of the poses (B, M, 7) from the nominal ones (M, 7) where ``ok``
    (B, M) (zero elsewhere): components (B, M, 6) (dE_p, mm, and the vector part
    of dq), position norm (B, M), mm, and rotation angle of ``conj(q_nom) o q``
    (B, M), deg."""
    B, M = ok.shape
    comp, pos, ang = np.zeros((B, M, 6)), np.zeros((B, M)), np.zeros((B, M))
    run_ranges(_pose_errors_range, B, poses, ok, nominal, comp, pos, ang)
    return comp, pos, ang


@njit(cache=True, nogil=True, error_model="numpy")
def _pose_errors_range(
    start: int, stop: int, poses: np.ndarray, ok: np.ndarray, nominal: np.ndarray, comp: np.ndarray, pos: np.ndarray, ang: np.ndarray
) -> None:
    """:func:`pose_errors` for the samples ``[start, stop)``."""
    M = ok.shape[1]
    for b in range(start, stop):
        for m in range(M):
            if not ok[b, m]:
                continue
            n2 = 0.0
            for j in range(3):
                dpj = poses[b, m, j] - nominal[m, j]
                comp[b, m, j] = dpj
                n2 += dpj * dpj
                comp[b, m, 3 + j] = poses[b, m, 4 + j] - nominal[m, 4 + j]
            pos[b, m] = np.sqrt(n2)
            p0, p1, p2, p3 = nominal[m, 3], -nominal[m, 4], -nominal[m, 5], -nominal[m, 6]
            q0, q1, q2, q3 = poses[b, m, 3], poses[b, m, 4], poses[b, m, 5], poses[b, m, 6]
            r0 = p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3
            r1 = p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2
            r2 = p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1
            r3 = p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0
            ang[b, m] = np.degrees(2.0 * np.arctan2(np.sqrt(r1 * r1 + r2 * r2 + r3 * r3), abs(r0)))
