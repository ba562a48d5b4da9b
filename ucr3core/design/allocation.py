"""Tolerance allocation: the cheapest tolerances that meet an accuracy target.

The paper's conclusion asks which tolerances to tighten or loosen. Given a
target on the end-effector position error over the workspace and a cost per
parameter ``cost_i(t_i) = k_i / t_i`` (by default ``k_i`` is the Table 1
tolerance, so every parameter at its Table 1 value costs 1), minimise
``sum_i k_i / t_i`` subject to the target.

With the linear model the mean squared position error over the workspace is
``sum_i A_i f_i^2 t_i^2`` (``A_i`` the workspace mean of the squared position
rows of ``T_R`` in column ``i``, ``f_i`` the standard deviation of the
distribution per unit tolerance), and the Lagrange conditions give

.. math:: t_i \\propto \\left(\\frac{k_i}{A_i f_i^2}\\right)^{1/3}

(with bounds, by clipping and re-solving the free parameters). For an RMS
target this is the optimum; for a percentile target (``"p95"``, ``"p99"``)
the same proportions are scaled until the percentile of the linear model
(over the workspace, with common random numbers) meets the target, which is
optimal when the percentile is a fixed multiple of the RMS. The allocation is
then checked with the nonlinear Monte Carlo of :func:`tolerance_study` and,
where that exceeds the target, scaled down and checked again.
"""

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..mechanism.constants import N_PARAMS, PARAM_NAMES
from ..mechanism.forward import forward_kinematics
from ..mechanism.geometry import Geometry, check_errors
from ..mechanism.kinematics import check_lengths
from ..options import METRICS, Distribution, Metric
from ..uncertainty.distributions import resolve_distributions
from ..uncertainty.montecarlo import tolerance_study
from ..validation import check_choice
from .linear import LinearModel


@dataclass(frozen=True)
class ToleranceAllocation:
    """Result of :func:`allocate_tolerances`.

    Attributes
    ----------
    tolerances : ndarray, shape (23,)
        Allocated tolerances, mm.
    reference : ndarray, shape (23,)
        The tolerances compared against (Table 1 by default), mm.
    metric, target : str, float
    linear_value : float
        The metric under the linear model at the allocation, mm.
    verified_value : float
        The metric from the nonlinear Monte Carlo check, mm.
    meets_target : bool
    cost, reference_cost : float
        ``sum k_i / t_i`` of the allocation and of the reference.
    table : list of dict
        One row per parameter: name, reference, allocated, ratio.
    """

    tolerances: np.ndarray
    reference: np.ndarray
    metric: str
    target: float
    linear_value: float
    verified_value: float
    meets_target: bool
    cost: float
    reference_cost: float
    table: list
    verify_samples: int


def _proportions(A: np.ndarray, f: np.ndarray, k: np.ndarray, scale: float, lo: float, hi: float) -> np.ndarray:
    """Tolerances ``scale * (k / (A f^2))^(1/3)`` clipped to bounds, re-solving the free ones
    so that the mean-square budget ``sum A f^2 t^2`` equals that of the unclipped solution."""
    shape = (k / np.maximum(A * f * f, 1e-300)) ** (1.0 / 3.0)
    t = scale * shape
    budget = np.sum(A * f * f * t * t)
    fixed = np.zeros(N_PARAMS, dtype=bool)
    for _ in range(N_PARAMS):
        t = np.where(fixed, np.clip(t, lo, hi), t)
        free = ~fixed
        rest = budget - np.sum((A * f * f * t * t)[fixed])
        denom = np.sum((A * f * f * shape * shape)[free])
        if not free.any() or rest <= 0 or denom <= 0:
            break
        t[free] = shape[free] * np.sqrt(rest / denom)
        newly = free & ((t < lo) | (t > hi))
        if not newly.any():
            break
        fixed |= newly
    return np.clip(t, lo, hi)


def allocate_tolerances(
    geometry: Geometry,
    lengths: ArrayLike,
    target: float,
    metric: Metric = "p95",
    *,
    cost: ArrayLike | None = None,
    reference: ArrayLike | None = None,
    distribution: Distribution | dict[str, Distribution] = "normal",
    bounds: tuple[float, float] = (1e-4, 1.0),
    nominal_poses: ArrayLike | None = None,
    n_linear: int = 1000,
    verify_samples: int = 2000,
    rng: int | None = 0,
    margin: float = 0.98,
) -> ToleranceAllocation:
    """Least-cost tolerances meeting a position-error target (module docstring).

    Parameters
    ----------
    geometry : Geometry
    lengths : array-like, shape (M, 3)
        Commanded lengths of the workspace poses, mm.
    target : float
        Largest allowed value of ``metric``, mm.
    metric : {"rms", "p50", "p95", "p99"}
        Of the position error norm over the workspace (all poses and samples).
    cost : array-like, shape (23,), optional
        ``k_i`` of ``cost_i = k_i / t_i`` (default: the reference tolerances).
    reference : array-like, shape (23,), optional
        Tolerances to compare with (default ``geometry.tolerances``, Table 1).
    distribution : str or dict
        As :func:`tolerance_study`.
    bounds : (float, float)
        Smallest and largest allowed tolerance, mm.
    nominal_poses : array-like, shape (M, 7), optional
    n_linear : int
        Common random samples of the linear percentile.
    verify_samples : int
        Samples of the nonlinear Monte Carlo check (0 to skip).
    rng : int
        Seed of the linear samples; the check uses a stream spawned from it.
    margin : float
        The linear model aims at ``margin * target`` (room for Monte Carlo error).

    Returns
    -------
    ToleranceAllocation
    """
    # validate
    check_choice(metric, METRICS, "metric")
    target = float(target)
    if not (np.isfinite(target) and target > 0):
        raise ValueError(f"The 'target' parameter must be a positive length in mm; got {target!r}")
    lengths = check_lengths(lengths)
    reference = geometry.tolerances if reference is None else check_errors(reference, "reference")
    k = reference if cost is None else check_errors(cost, "cost")
    if np.any(k <= 0):
        raise ValueError(f"The 'cost' argument must be positive; got {k}")
    lo, hi = (float(v) for v in bounds)
    if not (0 < lo < hi):
        raise ValueError(f"The 'bounds' parameter must be (min, max) with 0 < min < max; got {bounds!r}")
    resolve_distributions(distribution)  # checked here, before anything is computed
    # set up
    if nominal_poses is None:
        nominal_poses, ok = forward_kinematics(geometry, lengths)
        if not ok.all():
            raise ValueError("The 'lengths' argument holds poses the geometry cannot reach")
    lin_seed, mc_seed = np.random.SeedSequence(rng).spawn(2)
    model = LinearModel.of(geometry, np.asarray(nominal_poses, dtype=float), distribution, n_linear, np.random.default_rng(lin_seed))
    linear = _LinearAllocation(model, k, lo, hi, metric)
    # iterate: the linear allocation, checked by Monte Carlo and tightened where it misses
    goal = margin * target
    tol = linear.tolerances(linear.solve(goal))
    verified = np.nan
    for _ in range(4):
        if not verify_samples:
            break
        study = tolerance_study(
            geometry, lengths, verify_samples, tol, distribution, rng=np.random.default_rng(mc_seed), nominal_poses=nominal_poses, sobol_samples=0
        )
        verified = float(study.position_error.workspace[metric])
        if verified <= target:
            break
        goal *= margin * target / verified
        tol = linear.tolerances(linear.solve(goal))
    # summarise
    linear_value = linear.value_of(tol)
    table = [
        {"parameter": n, "reference": float(r), "allocated": float(t), "ratio": float(t / r) if r > 0 else np.inf}
        for n, r, t in zip(PARAM_NAMES, reference, tol)
    ]
    return ToleranceAllocation(
        tolerances=tol,
        reference=reference,
        metric=metric,
        target=target,
        linear_value=linear_value,
        verified_value=verified,
        meets_target=bool(verified <= target) if verify_samples else bool(linear_value <= target),
        cost=float(np.sum(k / tol)),
        reference_cost=float(np.sum(k / np.where(reference > 0, reference, np.inf))),
        table=table,
        verify_samples=int(verify_samples),
    )


@dataclass(frozen=True)
class _LinearAllocation:
    """The linear model of an allocation (:class:`~ucr3core.design.search.LinearModel`): tolerances of a
    given overall scale (:func:`_proportions`) and their metric, and the scale that meets a goal."""

    model: LinearModel
    k: np.ndarray  # (23,) cost coefficients
    lo: float
    hi: float
    metric: str

    def tolerances(self, scale: float) -> np.ndarray:
        m = self.model
        return _proportions(m.w / (m.f * m.f), m.f, self.k, scale, self.lo, self.hi)

    def value_of(self, tol: np.ndarray) -> float:
        return self.model.value(tol, f"position_{self.metric}")

    def solve(self, goal: float) -> float:
        """The scale whose tolerances give the metric ``goal`` (geometric bisection)."""

        def value(scale: float) -> float:
            return self.value_of(self.tolerances(scale))

        a, b = 1e-6, 1.0
        while value(b) < goal and b < 1e6:
            b *= 2.0
        for _ in range(60):
            mid = np.sqrt(a * b)
            a, b = (mid, b) if value(mid) < goal else (a, mid)
        return a
