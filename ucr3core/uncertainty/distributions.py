"""Error distributions of the 23 parameters: tolerances to standard deviations,
and samples by inverse CDF.

With ``t`` a parameter's tolerance (mm): ``"normal"`` has standard deviation
``t`` (as the paper reads Table 1), ``"uniform"`` lies within ``+-t``
(standard deviation ``t / sqrt 3``), ``"truncnorm"`` has standard deviation
parameter ``t`` and is truncated at ``+-3 t``. Samples are drawn by inverse CDF
from uniforms, so one stream of uniforms in sample order gives the same
samples whatever the batch size.
"""

import functools
import warnings
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..mechanism.constants import N_PARAMS, PARAM_NAMES
from ..mechanism.geometry import Geometry, check_errors, vector_from_names
from ..options import DISTRIBUTIONS, SCALE_RANGE

#: Truncation of ``"truncnorm"``, in standard deviations.
TRUNCATION = 3.0


#: Standard deviation of the standard normal truncated at +-TRUNCATION: sqrt(1 - 2 a phi(a) / (Phi(a) - Phi(-a))),
#: as ``scipy.stats.truncnorm(-a, a).std()`` to the last bit.
@functools.cache
def _trunc_std() -> float:
    """The standard deviation of a standard normal truncated at +/- TRUNCATION (computed on first
    use: a command that only reads runs loads this module, not scipy)."""
    from scipy import special

    return float(np.sqrt(1.0 - 2.0 * TRUNCATION * np.exp(-(TRUNCATION**2) / 2) / np.sqrt(2 * np.pi) / (special.ndtr(TRUNCATION) - special.ndtr(-TRUNCATION))))


def resolve_tolerances(geometry: Geometry, tolerances: ArrayLike | None = None, scale: float = 1.0, overrides: dict[str, float] | None = None) -> np.ndarray:
    """The 23 tolerances of a study (mm): base (default Table 1), times ``scale``,
    then per-parameter ``overrides`` ``{name: tolerance}`` (not scaled).

    Parameters
    ----------
    geometry : Geometry
        Its ``tolerances`` are the base when ``tolerances`` is None.
    tolerances : array-like, shape (23,), optional
        The base tolerances, mm.
    scale : float
        Factor on the base (not on the overrides).
    overrides : dict, optional
        ``{parameter name: tolerance in mm}``.

    Returns
    -------
    ndarray, shape (23,)
        The tolerances, mm, in eq. (13) order.
    """
    base = geometry.tolerances if tolerances is None else check_errors(tolerances, "tolerances")
    if scale not in SCALE_RANGE:
        raise ValueError(f"The 'scale' parameter must be a non-negative number; got {scale!r}")
    scale = float(scale)
    tol = base * scale
    if overrides:
        tol = vector_from_names(overrides, "overrides", default=tol)
    if np.any(tol < 0) or not np.all(np.isfinite(tol)):
        raise ValueError(f"The tolerances must be finite and non-negative; got {tol}")
    return tol


def resolve_distributions(distribution: Any) -> tuple[str, ...]:
    """Per-parameter distribution names (23,) from a name or ``{name: distribution}``
    (unnamed parameters ``"normal"``)."""
    if isinstance(distribution, str):
        names = [distribution] * N_PARAMS
    elif isinstance(distribution, dict):
        unknown = sorted(set(distribution) - set(PARAM_NAMES))
        if unknown:
            raise ValueError(f"The 'distribution' argument has unknown parameter names {unknown}")
        names = [distribution.get(n, "normal") for n in PARAM_NAMES]
    else:
        raise ValueError(f"The 'distribution' argument must be one of {DISTRIBUTIONS} or a dict of them; got {distribution!r}")
    bad = sorted({n for n in names if n not in DISTRIBUTIONS})
    if bad:
        raise ValueError(f"The 'distribution' argument must be one of {DISTRIBUTIONS}; got {bad}")
    return tuple(names)


def error_std(distributions: tuple[str, ...], tolerances: np.ndarray) -> np.ndarray:
    """Standard deviation of each parameter error (23,), mm."""
    factor = {"normal": 1.0, "uniform": 1.0 / np.sqrt(3.0), "truncnorm": _trunc_std() if "truncnorm" in distributions else 1.0}
    return np.array([factor[d] for d in distributions]) * tolerances


def errors_from_uniform(u: np.ndarray, distributions: tuple[str, ...], tolerances: np.ndarray) -> np.ndarray:
    """Parameter errors ``(..., 23)`` from uniforms in (0, 1) by inverse CDF."""
    from scipy import special  # imported where used: a command that only reads runs loads this module, not scipy

    u = np.asarray(u, dtype=float)
    out = np.empty_like(u)
    kinds = np.array(distributions)
    for kind in DISTRIBUTIONS:
        cols = np.flatnonzero(kinds == kind)
        if not cols.size:
            continue
        x = u[..., cols]
        if kind == "normal":
            z = special.ndtri(x)
        elif kind == "uniform":
            z = 2.0 * x - 1.0
        else:
            lo = special.ndtr(-TRUNCATION)
            z = special.ndtri(lo + x * (1.0 - 2.0 * lo))
        out[..., cols] = z * tolerances[cols]
    return out


def scipy_distribution(kind: str, tolerance: float) -> Any:
    """The frozen ``scipy.stats`` distribution of one parameter error."""
    from scipy import stats  # imported where used: scipy.stats costs about a second to import, paid by every command that loads the run kinds

    if kind == "normal":
        return stats.norm(0.0, tolerance)
    if kind == "uniform":
        return stats.uniform(-tolerance, 2 * tolerance)
    return stats.truncnorm(-TRUNCATION, TRUNCATION, scale=tolerance)


class UniformStream:
    """The uniforms of the error samples, in sample order, so that a seed gives the same
    samples whatever the batch sizes.

    ``"random"``: ``rng.random((b, 23))``, one stream. ``"sobol"``: randomized quasi-Monte
    Carlo: ``groups`` independently scrambled Sobol sequences (``scipy.stats.qmc.Sobol``,
    Owen scrambling, each seeded by a child of ``rng``), sample ``i`` the next point of
    sequence ``i mod groups``; the samples of one group are one randomized QMC estimate, and
    the groups are independent replicates (the sample groups of the intervals,
    :mod:`~ucr3core.uncertainty.intervals`, which are ``i mod SAMPLE_GROUPS`` too).
    """

    def __init__(self, rng: np.random.Generator, method: str = "random", groups: int = 16, dim: int = 23):
        from scipy.stats import qmc  # imported where used: scipy.stats costs about a second to import, paid by every command that loads the run kinds

        self.rng, self.method, self.groups, self.dim = rng, method, groups, dim
        self.engines = [qmc.Sobol(d=dim, scramble=True, seed=child) for child in rng.spawn(groups)] if method == "sobol" else []
        self.buffers = [np.zeros((0, dim)) for _ in self.engines]  # each scramble's points drawn ahead, in order
        self.done = 0

    def _next(self, g: int, n: int) -> np.ndarray:
        """The next ``n`` points of scramble ``g`` (drawn from it in blocks of a power of 2, so
        that its balance holds at every block's end and a batch costs one call per scramble
        at most)."""
        buf = self.buffers[g]
        if len(buf) < n:
            block = 1 << int(np.ceil(np.log2(max(n - len(buf), 64))))
            buf = np.concatenate([buf, self.engines[g].random(block)])
        self.buffers[g] = buf[n:]
        return buf[:n]

    def draw(self, b: int) -> np.ndarray:
        """The uniforms ``(b, dim)`` of the next ``b`` samples."""
        if self.method != "sobol":
            return self.rng.random((b, self.dim))
        group = (self.done + np.arange(b)) % self.groups
        out = np.empty((b, self.dim))
        with warnings.catch_warnings():  # the balance of a scramble holds at powers of 2 of its own draws, whatever the batch
            warnings.filterwarnings("ignore", message="The balance properties of Sobol", category=UserWarning)
            for g in np.unique(group):
                rows = group == g
                out[rows] = self._next(int(g), int(rows.sum()))
        self.done += b
        return out
