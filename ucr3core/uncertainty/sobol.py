"""Sobol sensitivity indices of a model with independent inputs.

Saltelli's design: matrices ``A`` and ``B`` of ``n`` input samples (from one
scrambled Sobol sequence of ``2 d`` dimensions, mapped through each input's
inverse CDF) and the ``d`` matrices ``AB_i`` (``A`` with column ``i`` from
``B``). :func:`scipy.stats.sobol_indices` computes the first- and total-order
indices of every output from the model evaluations; their confidence intervals
come from :func:`scipy.stats.bootstrap` over the ``n`` rows with a seeded
generator (``SobolResult.bootstrap`` draws from the global random state, so
reruns would differ).
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

#: Bootstrap resamples of the confidence intervals.
N_RESAMPLES = 199


@dataclass(frozen=True)
class SobolIndices:
    """First- and total-order Sobol indices, per input and output.

    Attributes
    ----------
    first, total : ndarray, shape (K, d)
        Indices of each of the ``d`` inputs for each of the ``K`` outputs
        (scipy's order); after :meth:`combined`, shape (d,).
    first_ci, total_ci : ndarray, shape (K, d, 2)
        Bootstrap percentile intervals ``(low, high)``; after :meth:`combined`, (d, 2).
    n : int
        Base sample size.
    """

    first: np.ndarray
    total: np.ndarray
    first_ci: np.ndarray
    total_ci: np.ndarray
    n: int

    def combined(self, weights: np.ndarray) -> "SobolIndices":
        """The indices of the summed output variance: each output's indices weighted
        by its variance ``weights`` (K,) (normalised here), summed over the outputs."""
        w = np.asarray(weights, dtype=float)
        w = w / w.sum()

        def interval(ci: np.ndarray) -> np.ndarray:
            return np.stack([w @ ci[..., 0], w @ ci[..., 1]], axis=-1)

        return SobolIndices(w @ self.first, w @ self.total, interval(self.first_ci), interval(self.total_ci), self.n)


def saltelli_design(distributions: Sequence, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Saltelli's ``A``, ``B`` (each (d, n)) and ``AB`` ((d, d, n)) for frozen
    ``scipy.stats`` distributions, from a scrambled Sobol sequence seeded by ``rng``."""
    from scipy.stats import qmc  # imported where used: scipy.stats costs about a second to import, paid by every command that loads the run kinds

    d = len(distributions)
    u = qmc.Sobol(d=2 * d, scramble=True, seed=rng).random(n)
    A = np.stack([dist.ppf(u[:, k]) for k, dist in enumerate(distributions)])
    B = np.stack([dist.ppf(u[:, d + k]) for k, dist in enumerate(distributions)])
    AB = np.repeat(A[None], d, axis=0)
    AB[np.arange(d), np.arange(d)] = B
    return A, B, AB


def sobol_indices(
    func: Callable[[np.ndarray], np.ndarray], distributions: Sequence, n: int, rng: np.random.Generator, *, n_resamples: int = N_RESAMPLES
) -> SobolIndices:
    """Sobol indices of ``func`` with bootstrap intervals (module docstring).

    Parameters
    ----------
    func : callable
        Maps inputs ``(d, N)`` to outputs ``(K, N)``.
    distributions : sequence of frozen ``scipy.stats`` distributions, length d
    n : int
        Base sample size (a power of 2).
    rng : numpy.random.Generator
        Seeds the Sobol scrambling, then the bootstrap.
    n_resamples : int

    Returns
    -------
    SobolIndices
    """
    from scipy import stats  # imported where used: scipy.stats costs about a second to import, paid by every command that loads the run kinds

    d = len(distributions)
    A, B, AB = saltelli_design(distributions, n, rng)
    f_A, f_B = func(A), func(B)
    f_AB = func(np.concatenate(AB, axis=1)).reshape(f_A.shape[0], d, n).transpose(1, 0, 2)
    res = stats.sobol_indices(func={"f_A": f_A, "f_B": f_B, "f_AB": f_AB}, n=n)

    def statistic(idx: np.ndarray, which: str) -> np.ndarray:
        idx = idx.astype(int)
        r = stats.sobol_indices(func={"f_A": f_A[:, idx], "f_B": f_B[:, idx], "f_AB": f_AB[..., idx]}, n=n)
        return getattr(r, which).ravel()

    def interval(which: str) -> np.ndarray:
        b = stats.bootstrap(
            (np.arange(n, dtype=float),),
            lambda idx: statistic(idx, which),
            vectorized=False,
            n_resamples=n_resamples,
            confidence_level=0.95,
            method="percentile",
            rng=rng,
        )
        shape = res.first_order.shape
        return np.stack([b.confidence_interval.low.reshape(shape), b.confidence_interval.high.reshape(shape)], axis=-1)

    first_ci = interval("first_order")
    total_ci = interval("total_order")
    return SobolIndices(np.asarray(res.first_order), np.asarray(res.total_order), first_ci, total_ci, int(n))
