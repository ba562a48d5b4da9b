"""Compiled batch updates of the streaming statistics of :mod:`ucr3core.stats`:
one pass over a (B, K) batch instead of a chain of NumPy temporaries.

Same arithmetic as the NumPy expressions they replace, but for the order of
the sums (sequential here, pairwise in NumPy): moments agree to a few ulps,
histogram counts and overflow values exactly.
"""

import numpy as np
from numba import njit


@njit(cache=True)
def histogram_add(x, mask, hi, n_bins, counts, maxes):
    """Add the masked values of ``x`` (B, M) to the per-pose histograms ``counts``
    (M, n_bins) of bin width ``hi / n_bins`` and to the running ``maxes`` (M,),
    in place; returns the poses and values above the range, in row-major order."""
    B, M = x.shape
    over_pose = np.empty(B * M, dtype=np.int64)
    over_value = np.empty(B * M)
    n_over = 0
    for b in range(B):
        for m in range(M):
            if mask[b, m]:
                v = x[b, m]
                if v > maxes[m]:
                    maxes[m] = v
                k = np.int64(np.floor(v / hi * n_bins))
                if k < n_bins:
                    counts[m, max(k, 0)] += 1
                else:
                    over_pose[n_over] = m
                    over_value[n_over] = v
                    n_over += 1
    return over_pose[:n_over], over_value[:n_over]


@njit(cache=True)
def batch_moments(x, mask):
    """Count, mean and central sums of powers 2-4 of the masked values of each column
    of ``x`` (B, K): five (K,) arrays (mean 0 where the count is 0)."""
    B, K = x.shape
    nb = np.zeros(K)
    mb = np.zeros(K)
    for b in range(B):
        for k in range(K):
            if mask[b, k]:
                nb[k] += 1.0
                mb[k] += x[b, k]
    for k in range(K):
        if nb[k] > 0:
            mb[k] /= nb[k]
    m2 = np.zeros(K)
    m3 = np.zeros(K)
    m4 = np.zeros(K)
    for b in range(B):
        for k in range(K):
            if mask[b, k]:
                d = x[b, k] - mb[k]
                d2 = d * d
                m2[k] += d2
                m3[k] += d2 * d
                m4[k] += d2 * d2
    return nb, mb, m2, m3, m4
