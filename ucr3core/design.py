"""Tolerance design: the cheapest tolerances that meet a workspace accuracy target with a
stated confidence, proven by the nonlinear Monte Carlo.

Cost models (per parameter, ``t`` the tolerance in mm, ``k`` the coefficient, ``r`` the
reference tolerance; every model costs ``k`` at ``t = r`` with the default ``k = 1``):

* ``"reciprocal"``: ``k r / t`` (Chase and Greenwood 1988; Speckhart 1972 lists it among the
  classical tolerance-cost curves);
* ``"reciprocal_squared"``: ``k (r / t)^2`` (Spotts 1973);
* ``"exponential"``: ``k exp(1 - t / r)`` (Speckhart 1972).

**The linear step.** Under the linear model (eq. 15-19) the mean squared position error over
the workspace is ``sum_i w_i t_i^2`` with ``w_i = A_i f_i^2`` (``A_i`` the workspace mean of
the squared position rows of ``T_R`` in column ``i``, ``f_i`` the standard deviation per unit
tolerance of its distribution). The least cost for a given budget satisfies the Lagrange
conditions ``c_i'(t_i) + 2 lambda w_i t_i = 0`` within the bounds (every model above is convex,
so each ``t_i(lambda)`` is unique and falls as ``lambda`` grows); ``lambda`` is found by bisection
so that the linear model's statistic equals a goal. For an RMS target and the reciprocal cost
this is the closed form ``t_i ∝ (k_i r_i / w_i)^(1/3)``.

**The nonlinear step.** The design's statistic is then measured by :func:`tolerance_study`
with the same random numbers at every iteration (so that iterates compare on the same dice),
and the goal of the linear step is moved until the one-sided upper confidence bound of the
statistic, ``value + t se`` (``se`` and the degrees of freedom of Student's ``t`` from the
study's grouped jackknife, :func:`~ucr3core.intervals.jackknife_se`),
meets the target as closely as it can from below: the least cost that is met with the stated
confidence. The same is done for the reference tolerances scaled by one factor (the uniform
design a designer would make without this), for comparison.
"""

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from .constants import N_PARAMS, PARAM_NAMES
from .distributions import error_std, errors_from_uniform, resolve_distributions
from .error_model import error_jacobian
from .forward import forward_kinematics
from .geometry import Geometry
from .intervals import jackknife_se, t_half_width
from .kinematics import check_lengths
from .montecarlo import tolerance_study
from .options import Distribution, Sampling
from .validation import check_choice

CostName = Literal["reciprocal", "reciprocal_squared", "exponential"]
COSTS: tuple[str, ...] = ("reciprocal", "reciprocal_squared", "exponential")
DesignMetric = Literal["position_rms", "position_p95", "position_p99"]
DESIGN_METRICS: tuple[str, ...] = ("position_rms", "position_p95", "position_p99")
#: Iterations of the nonlinear step, at most.
MAX_ITER = 10
#: The nonlinear step stops when the upper bound is within this fraction below the target.
CLOSE = 0.005


@dataclass(frozen=True)
class CostModel:
    """A per-parameter cost ``c_i(t_i)`` (module docstring): ``name``, coefficients ``k`` (23,)
    and reference tolerances ``reference`` (23,), mm."""

    name: str
    k: np.ndarray
    reference: np.ndarray

    def __post_init__(self):
        check_choice(self.name, COSTS, "cost")

    def of(self, t: ArrayLike) -> np.ndarray:
        """The cost of each parameter, (..., 23)."""
        x = np.asarray(t, dtype=float) / self.reference
        if self.name == "reciprocal":
            return self.k / x
        if self.name == "reciprocal_squared":
            return self.k / x**2
        return self.k * np.exp(1.0 - x)

    def derivative(self, t: ArrayLike) -> np.ndarray:
        """``d c_i / d t_i``, (..., 23), per mm."""
        x = np.asarray(t, dtype=float) / self.reference
        if self.name == "reciprocal":
            return -self.k / (x**2 * self.reference)
        if self.name == "reciprocal_squared":
            return -2.0 * self.k / (x**3 * self.reference)
        return -self.k * np.exp(1.0 - x) / self.reference

    def total(self, t: ArrayLike) -> float:
        """The cost of a design: the sum over the parameters that have a tolerance."""
        t = np.asarray(t, dtype=float)
        return float(np.sum(np.where(self.reference > 0, self.of(np.where(self.reference > 0, t, 1.0)), 0.0)))


def lagrange_tolerances(cost: CostModel, w: np.ndarray, lam: float, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """The tolerances minimising ``sum c_i(t_i) + lam sum w_i t_i^2`` within ``[lower, upper]``:
    the root of ``c_i'(t) + 2 lam w_i t`` per parameter (bisection, vectorised; the function rises in ``t``).

    Parameters
    ----------
    cost : CostModel
    w : ndarray, shape (23,)
        Weights of the mean squared error budget ``sum w_i t_i^2``, mm^2 per mm^2.
    lam : float
        The Lagrange multiplier (larger: tighter).
    lower, upper : ndarray, shape (23,)
        Bounds, mm.

    Returns
    -------
    ndarray, shape (23,)
        The tolerances, mm.
    """
    lo, hi = lower.astype(float).copy(), upper.astype(float).copy()
    grad = lambda t: cost.derivative(t) + 2.0 * lam * w * t  # noqa: E731
    at_lo, at_hi = grad(lo) >= 0, grad(hi) <= 0
    for _ in range(100):
        mid = np.sqrt(lo * hi)
        rising = grad(mid) > 0
        hi = np.where(rising, mid, hi)
        lo = np.where(rising, lo, mid)
    t = np.sqrt(lo * hi)
    return np.where(at_lo, lower, np.where(at_hi, upper, t))


@dataclass(frozen=True)
class LinearModel:
    """The linear model of a design over a workspace: the position rows of ``T_R`` (M, 3, 23),
    ``w`` (23,), the standard deviation per unit tolerance ``f`` (23,), and common uniforms ``U``
    (K, 23) for its percentiles."""

    T: np.ndarray
    w: np.ndarray
    f: np.ndarray
    kinds: tuple
    U: np.ndarray

    @classmethod
    def of(
        cls, geometry: Geometry, nominal_poses: np.ndarray, distribution: "Distribution | dict[str, Distribution]", n_linear: int, rng: np.random.Generator
    ) -> "LinearModel":
        T = error_jacobian(geometry, nominal_poses)[:, :3]
        kinds = tuple(resolve_distributions(distribution))
        f = error_std(kinds, np.ones(N_PARAMS))
        return cls(T, np.mean(np.sum(T**2, axis=1), axis=0) * f**2, f, kinds, rng.random((n_linear, N_PARAMS)))

    def value(self, t: np.ndarray, metric: str) -> float:
        """The metric of the position error (mm) at tolerances ``t`` under the linear model."""
        if metric == "position_rms":
            return float(np.sqrt(np.sum(self.w * t**2)))
        dE = errors_from_uniform(self.U, self.kinds, t)  # (K, 23)
        err = np.linalg.norm(np.einsum("mjk,nk->nmj", self.T, dE), axis=-1)
        return float(np.percentile(err, float(metric.rsplit("_p", 1)[1])))

    def design(self, cost: CostModel, goal: float, metric: str, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """The least-cost tolerances whose linear ``metric`` is ``goal`` (bisection on the multiplier,
        geometric); the tightest (``lower``) when even they miss it."""
        a, b = 1e-12, 1e12
        if self.value(lagrange_tolerances(cost, self.w, b, lower, upper), metric) > goal:
            return lower.copy()
        for _ in range(80):
            mid = np.sqrt(a * b)
            if self.value(lagrange_tolerances(cost, self.w, mid, lower, upper), metric) > goal:
                a = mid
            else:
                b = mid
        return lagrange_tolerances(cost, self.w, b, lower, upper)


@dataclass(frozen=True)
class ToleranceDesign:
    """What :func:`design_tolerances` found.

    Attributes
    ----------
    tolerances : ndarray, shape (23,)
        The design, mm.
    cost : float
        Its cost.
    achieved, achieved_ci : float, (float, float)
        Its Monte Carlo statistic (mm) and 95 % interval.
    upper_bound : float
        ``achieved + t se`` (one-sided at ``confidence``): what is met with that confidence, mm.
    meets_target : bool
        ``upper_bound <= target``.
    linear_tolerances, linear_cost, linear_upper_bound
        The linear step alone (goal = target), and its Monte Carlo upper bound.
    uniform_scale, uniform_cost, uniform_upper_bound
        The reference tolerances times one factor, meeting the same target the same way.
    history : list of dict
        One record per Monte Carlo iteration: the design's and then the uniform design's.
    notes : list of str
    per_pose : ndarray, shape (M,)
        The per-pose p95 position error at the design, mm.
    """

    tolerances: np.ndarray
    reference: np.ndarray
    metric: str
    target: float
    confidence: float
    cost: float
    achieved: float
    achieved_ci: tuple
    upper_bound: float
    meets_target: bool
    linear_tolerances: np.ndarray
    linear_cost: float
    linear_upper_bound: float
    uniform_scale: float
    uniform_cost: float
    uniform_upper_bound: float
    reference_cost: float
    history: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    per_pose: np.ndarray | None = None


def _upper(study, metric: str, confidence: float, pose_variance: bool) -> tuple[float, tuple, float]:
    """``(value, (ci_low, ci_high), one-sided upper bound)`` of ``metric`` in a study: the 95 %
    interval it reports, and ``value + t se`` at ``confidence`` (one-sided: the two-sided level
    ``2 confidence - 1``) with the standard error and degrees of freedom of the same jackknife."""
    rows = study.replicates[metric]
    se, df = jackknife_se(rows, study.position_workspace.layout, pose_variance)
    summary = study.summary()
    bound = rows[0] + t_half_width(se[0], df[0], 2 * confidence - 1)
    return float(rows[0]), (float(summary[f"{metric}_ci_low"]), float(summary[f"{metric}_ci_high"])), float(bound)


def _meet(target: float, max_iter: int, propose, measure) -> tuple:
    """The largest step ``x`` (a goal, a scale) whose ``measure(propose(x))`` upper bound meets
    ``target``, searched from ``x = 1`` by ``x *= target / bound`` (the bound moves about in
    proportion) until it is within CLOSE below the target, ``max_iter`` checks, or the proposal
    stops changing (at its bounds). ``(x, proposal, measurement)`` of the cheapest check that
    meets it, else of the last check; ``measure`` returns the bound first."""
    x, best, last = 1.0, None, None
    assert max_iter >= 1
    for _ in range(max_iter):
        t = propose(x)
        if last is not None and np.array_equal(t, last[1]):
            break  # at the bounds: nothing more to move
        m = measure(t, x)
        last = (x, t, m)
        if m[0] <= target and (best is None or x > best[0]):
            best = last
        if (1 - CLOSE) * target <= m[0] <= target:
            break
        x *= (target / m[0]) * (1 - CLOSE / 2)
    assert last is not None
    return best or last


def design_tolerances(
    geometry: Geometry,
    lengths: ArrayLike,
    target: float,
    metric: DesignMetric = "position_p95",
    *,
    confidence: float = 0.95,
    cost: CostName = "reciprocal",
    k: ArrayLike | None = None,
    reference: ArrayLike | None = None,
    lower: ArrayLike | None = None,
    upper: ArrayLike | None = None,
    distribution: Distribution | dict[str, Distribution] = "normal",
    n_samples: int = 2000,
    batch_size: int | None = None,
    nominal_poses: ArrayLike | None = None,
    pose_ids: ArrayLike | None = None,
    pose_variance: bool = True,
    sampling: Sampling = "sobol",
    n_linear: int = 1000,
    rng: np.random.Generator | int | None = None,
    max_iter: int = MAX_ITER,
    callback: Callable[[dict], None] | None = None,
) -> ToleranceDesign:
    """The least-cost tolerances whose workspace ``metric`` is at most ``target`` (mm) with
    ``confidence`` (module docstring).

    Parameters
    ----------
    geometry : Geometry
    lengths : array-like, shape (M, 3)
        The workspace poses' commanded lengths, mm.
    target : float
        Largest allowed value of ``metric``, mm.
    metric : {"position_rms", "position_p95", "position_p99"}
        Of the position error norm over the workspace (every pose and sample).
    confidence : float in [0.5, 0.999]
        The target is met when the one-sided upper confidence bound of the Monte Carlo
        statistic is at most it.
    cost : {"reciprocal", "reciprocal_squared", "exponential"}
    k : array-like, shape (23,), optional
        Cost coefficients (default 1: each parameter costs 1 at its reference tolerance).
    reference : array-like, shape (23,), optional
        The reference tolerances, mm (default ``geometry.tolerances``, Table 1).
    lower, upper : array-like, shape (23,), optional
        Bounds of each tolerance, mm (default ``reference / 100`` and ``reference * 100``); a
        parameter with ``lower == upper`` is pinned.
    distribution, n_samples, batch_size, nominal_poses, pose_ids, pose_variance, sampling
        Of the Monte Carlo, as :func:`tolerance_study` (``pose_variance=False`` when the poses
        are the population: a task).
    n_linear : int
        Common random samples of the linear model's percentiles.
    rng : Generator or int
        The design's random stream: the linear model's samples and the Monte Carlo's dice
        (the same at every iteration).
    callback : callable, optional
        Called with each iteration's record.

    Returns
    -------
    ToleranceDesign
    """
    check_choice(metric, DESIGN_METRICS, "metric")
    target = float(target)
    if not (np.isfinite(target) and target > 0):
        raise ValueError(f"The 'target' parameter must be a positive length in mm; got {target!r}")
    if not (0.5 <= float(confidence) <= 0.999):
        raise ValueError(f"The 'confidence' parameter must be in [0.5, 0.999]; got {confidence!r}")
    lengths = check_lengths(lengths)
    ref = geometry.tolerances.astype(float) if reference is None else np.asarray(reference, dtype=float)
    coeff = np.ones(N_PARAMS) if k is None else np.asarray(k, dtype=float)
    lo = ref / 100 if lower is None else np.asarray(lower, dtype=float)
    hi = ref * 100 if upper is None else np.asarray(upper, dtype=float)
    for name, v in (("reference", ref), ("k", coeff), ("lower", lo), ("upper", hi)):
        if v.shape != (N_PARAMS,) or not np.all(np.isfinite(v)) or np.any(v < 0):
            raise ValueError(f"The '{name}' argument must be 23 finite non-negative values; got {v}")
    if np.any(lo > hi):
        i = int(np.flatnonzero(lo > hi)[0])
        raise ValueError(f"The bounds of {PARAM_NAMES[i]} are crossed: lower {lo[i]} > upper {hi[i]} mm")
    free = ref > 0  # a parameter with no tolerance stays exact
    lo, hi = np.where(free, np.maximum(lo, 1e-12), 0.0), np.where(free, hi, 0.0)
    model = CostModel(cost, coeff, np.where(free, ref, 1.0))
    root = rng.bit_generator.seed_seq if isinstance(rng, np.random.Generator) else np.random.SeedSequence(rng)
    lin_seed, mc_seed = np.random.SeedSequence(root.entropy, spawn_key=(*root.spawn_key, 0x64)).spawn(2)  # type: ignore[attr-defined]
    lin_rng = np.random.default_rng(lin_seed)
    if nominal_poses is None:
        nominal_poses, ok = forward_kinematics(geometry, lengths)
        if not ok.all():
            raise ValueError("The 'lengths' argument holds poses the geometry cannot reach")
    nominal_poses = np.asarray(nominal_poses, dtype=float)
    linear = LinearModel.of(geometry, nominal_poses, distribution, n_linear, lin_rng)
    history: list[dict] = []

    def measure(t, phase, step):
        study = tolerance_study(
            geometry,
            lengths,
            n_samples,
            t,
            distribution,
            rng=np.random.default_rng(np.random.SeedSequence(mc_seed.entropy, spawn_key=mc_seed.spawn_key)),  # the same dice every time
            batch_size=batch_size,
            nominal_poses=nominal_poses,
            pose_ids=pose_ids,
            pose_variance=pose_variance,
            sampling=sampling,
            sobol_samples=0,
        )
        value, ci, bound = _upper(study, metric, confidence, pose_variance)
        record = {
            "iteration": len(history),
            "phase": phase,
            "step": step,
            "cost": model.total(t),
            "linear": linear.value(t, metric),
            "achieved": value,
            "achieved_ci_low": ci[0],
            "achieved_ci_high": ci[1],
            "upper_bound": bound,
            "target": target,
            "meets_target": bool(bound <= target),
            **{f"tol_{n}": float(v) for n, v in zip(PARAM_NAMES, t)},
        }
        history.append(record)
        if callback is not None:
            callback(record)
        return bound, value, ci, study

    # the design: the linear optimum at the goal step x target, the step moved until the upper bound meets the target
    design = lambda step: linear.design(model, step * target, metric, lo, hi)  # noqa: E731
    _, t, (bound, value, ci, study) = _meet(target, max_iter, design, lambda t, step: measure(t, "design", step))
    linear_t, linear_bound, n_design = design(1.0), history[0]["upper_bound"], len(history)  # the first check is the linear optimum's
    notes = []
    if bound > target:
        at_lower = np.array_equal(t, lo)
        notes.append(
            f"the target {target:g} mm is not met with {confidence:.0%} confidence "
            + (
                f"even with every tolerance at its lower bound (upper bound {bound:.4g} mm): lower the bounds or pins"
                if at_lower
                else f"at the last iterate (upper bound {bound:.4g} mm): take more samples for a narrower interval, or more iterations"
            )
        )
    # the uniform design: the reference times one factor (within the bounds: a pinned parameter stays pinned)
    uniform = lambda s: np.clip(ref * s, lo, hi)  # noqa: E731
    u_s, _, (u_bound, *_) = _meet(target, max_iter, uniform, lambda t, s: measure(t, "uniform", s))
    if history[n_design]["meets_target"]:  # the uniform design's first check: the reference itself
        notes.append(f"the reference tolerances already meet the target (upper bound {history[n_design]['upper_bound']:.4g} mm): the design loosens them")
    return ToleranceDesign(
        tolerances=t,
        reference=ref,
        metric=metric,
        target=target,
        confidence=float(confidence),
        cost=model.total(t),
        achieved=value,
        achieved_ci=ci,
        upper_bound=bound,
        meets_target=bool(bound <= target),
        linear_tolerances=linear_t,
        linear_cost=model.total(linear_t),
        linear_upper_bound=linear_bound,
        uniform_scale=float(u_s),
        uniform_cost=model.total(uniform(u_s)),
        uniform_upper_bound=float(u_bound),
        reference_cost=model.total(ref),
        history=history,
        notes=notes,
        per_pose=np.asarray(study.position_error.per_pose["p95"], dtype=float),
    )
