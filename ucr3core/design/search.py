"""Tolerance design: the cheapest tolerances that meet a workspace accuracy target with a
stated confidence, proven by the nonlinear Monte Carlo.

**Metrics** (:data:`DESIGN_METRICS`) are statistics over the workspace (every pose and
sample) of the position error norm (mm) or the orientation error angle (deg): ``rms``,
``p95``, ``p99``, and ``max_p95``, the largest over the poses of each pose's 95th percentile
(its interval covers the Monte Carlo dice only: the poses are taken as given,
:func:`~ucr3core.uncertainty.error_rows.max_percentile_rows`).

**The nonlinear step.** The design's statistic is then measured by :func:`tolerance_study`
with the same random numbers at every iteration (so that iterates compare on the same dice),
and the goal of the linear step is moved until the one-sided upper confidence bound of the
statistic, ``value + t se`` (``se`` and the degrees of freedom of Student's ``t`` from the
study's grouped jackknife, :func:`~ucr3core.uncertainty.intervals.jackknife_se`),
meets the target as closely as it can from below: the least cost that is met with the stated
confidence. The same is done for the reference tolerances scaled by one factor (the uniform
design a designer would make without this), for comparison.

The cost models are :mod:`.costs`'s, the linear step :mod:`.linear`'s.
"""

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from ..mechanism.constants import N_PARAMS, PARAM_NAMES
from ..mechanism.forward import forward_kinematics
from ..mechanism.geometry import Geometry
from ..mechanism.kinematics import check_lengths
from ..options import Distribution, Sampling
from ..uncertainty.error_rows import max_percentile_rows
from ..uncertainty.intervals import Layout, jackknife_interval, jackknife_se, t_half_width
from ..uncertainty.montecarlo import ToleranceStudy, tolerance_study
from ..validation import check_choice
from .costs import CostModel, CostName, ProcessTable
from .linear import LinearModel, metric_unit

DesignMetric = Literal[
    "position_rms",
    "position_p95",
    "position_p99",
    "position_max_p95",
    "orientation_rms",
    "orientation_p95",
    "orientation_p99",
    "orientation_max_p95",
]
DESIGN_METRICS: tuple[str, ...] = tuple(f"{m}_{s}" for m in ("position", "orientation") for s in ("rms", "p95", "p99", "max_p95"))
#: Iterations of the nonlinear step, at most.
MAX_ITER = 10
#: The nonlinear step stops when the upper bound is within this fraction below the target.
CLOSE = 0.005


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
    cost_ci, uniform_cost_ci : (float, float)
        95 % intervals of the two costs that the Monte Carlo's interval carries (:func:`_cost_interval`).
    history : list of dict
        One record per Monte Carlo iteration: the design's and then the uniform design's.
    notes : list of str
    per_pose : ndarray, shape (M,)
        The per-pose p95 of the metric's error magnitude at the design, mm or deg.
    processes : tuple of 23 str, or None
        With a process table, the process of each parameter ("" where pinned).
    unit : str
        Of ``target``, ``achieved`` and the bounds: "mm" or "deg" (:func:`metric_unit`).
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
    cost_ci: tuple = (np.nan, np.nan)
    uniform_cost_ci: tuple = (np.nan, np.nan)
    history: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    per_pose: np.ndarray | None = None
    processes: tuple | None = None
    unit: str = "mm"


def upper_confidence_bound(study: "ToleranceStudy", metric: str, confidence: float = 0.95, pose_variance: bool = True) -> tuple[float, tuple, float]:
    """A design metric of a tolerance study with its intervals.

    Parameters
    ----------
    study : ToleranceStudy
        From :func:`tolerance_study` (with ``keep_errors=True`` for a ``max_p95`` metric).
    metric : str, one of :data:`DESIGN_METRICS`
    confidence : float
        Of the one-sided bound.
    pose_variance : bool
        Whether the pose groups' part counts (False when the poses are the population: a task).

    Returns
    -------
    value, (ci_low, ci_high), upper : float, (float, float), float
        The statistic (mm or deg), its 95 % interval, and ``value + t se`` at ``confidence``
        (one-sided: the two-sided level ``2 confidence - 1``) with the standard error and
        degrees of freedom of the same grouped jackknife (a ``max_p95`` from the kept errors,
        over the sample groups only).
    """
    check_choice(metric, DESIGN_METRICS, "metric")
    layout = study.position_workspace.layout if study.position_workspace is not None else Layout()
    magnitude, statistic = metric.split("_", 1)
    if statistic == "max_p95":
        rows, pose_variance = max_percentile_rows(study.errors[magnitude], 95.0, layout), False
    else:
        rows = study.replicates[metric]
    se, df = jackknife_se(rows, layout, pose_variance)
    low, high, _ = jackknife_interval(rows, layout, pose_variance)
    bound = rows[0] + t_half_width(se[0], df[0], 2 * confidence - 1)
    low, high = np.ravel(low)[0], np.ravel(high)[0]
    return float(rows[0]), (float(max(low, 0.0)), float(high)), float(bound)


def _meet(target: float, max_iter: int, propose: Callable, measure: Callable, discrete: bool = False) -> tuple:
    """The largest step ``x`` (a goal, a scale) whose ``measure(propose(x))`` upper bound meets
    ``target``, searched from ``x = 1`` by ``x *= target / bound`` (the bound moves about in
    proportion), by bisection once a step falls outside the bracket of the largest ``x`` that
    meets and the smallest that misses, until the bound is within CLOSE below the target, the
    bracket closes, ``max_iter`` checks, or (continuous proposals) the proposal stops moving: at
    its bounds. A ``discrete`` proposal seen before is not measured again: its result is known.
    ``(x, proposal, measurement)`` of the cheapest check that meets the target, else of the
    last check; ``measure`` returns the bound first."""
    assert max_iter >= 1
    x, best, last = 1.0, None, None
    measured: list = []  # (proposal, measurement)
    meets = misses = None  # the largest x that meets, the smallest that misses
    checks = 0
    for _ in range(4 * max_iter + 40):  # discrete proposals can repeat; each repeat is free
        t = propose(x)
        known = next((m for seen, m in measured if np.array_equal(seen, t)), None)
        if known is not None and not discrete:
            break  # at the bounds: nothing more to move
        m = known if known is not None else measure(t, x)
        if known is None:
            measured.append((t, m))
            last, checks = (x, t, m), checks + 1
        if m[0] <= target:
            meets = x if meets is None else max(meets, x)
            if best is None or x > best[0]:
                best = (x, t, m)
        else:
            misses = x if misses is None else min(misses, x)
        if checks >= max_iter or (known is None and (1 - CLOSE) * target <= m[0] <= target):
            break
        if meets is not None and misses is not None and misses / meets < 1 + 1e-4:
            break
        step = x * (target / m[0]) * (1 - CLOSE / 2)
        if meets is not None and misses is not None and not (meets < step < misses):
            step = float(np.sqrt(meets * misses))
        x = step
    assert last is not None
    return best or last


def _cost_interval(model: "CostModel | ProcessTable", propose: Callable, step: float, value: float, ci: tuple) -> tuple[float, float]:
    """The 95 % interval of a design's cost that its statistic's interval ``ci`` carries: the
    costs of the proposals the search would settle on were the statistic at either end of it
    (the statistic is proportional to the step to first order: the linear design at step ``x``
    has the linear statistic ``x target``, and the uniform design's scales with ``x``):
    ``(cost(propose(x value / low)), cost(propose(x value / high)))``, the looser proposal the cheaper."""
    low, high = ci
    if not (np.isfinite(value) and value > 0 and np.isfinite(high) and high > 0):
        return (np.nan, np.nan)
    cheap = model.total(propose(step * value / low)) if low > 0 else np.nan
    return (float(cheap), float(model.total(propose(step * value / high))))


def _design_bounds(
    geometry: Geometry,
    cost: str,
    processes: dict | None,
    k: ArrayLike | None,
    reference: ArrayLike | None,
    lower: ArrayLike | None,
    upper: ArrayLike | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(reference, k, lower, upper)`` (23,) of a design, checked: the reference tolerances (default
    Table 1's), the cost coefficients (default 1) and the bounds (default reference / 100 and x 100;
    with processes, none), a parameter without tolerance held at 0."""
    ref = geometry.tolerances.astype(float) if reference is None else np.asarray(reference, dtype=float)
    coeff = np.ones(N_PARAMS) if k is None else np.asarray(k, dtype=float)
    if (cost == "process") != (processes is not None):
        raise ValueError(f"The 'processes' argument must be given with cost='process', and only then; got cost={cost!r}")
    by_process = processes is not None
    lo = (np.zeros(N_PARAMS) if by_process else ref / 100) if lower is None else np.asarray(lower, dtype=float)
    hi = (np.full(N_PARAMS, np.inf) if by_process else ref * 100) if upper is None else np.asarray(upper, dtype=float)
    for name, v in (("reference", ref), ("k", coeff), ("lower", lo), ("upper", hi)):
        if v.shape != (N_PARAMS,) or not np.all(np.isfinite(v) | (v == np.inf if name == "upper" else False)) or np.any(v < 0):
            raise ValueError(f"The '{name}' argument must be 23 finite non-negative values; got {v}")
    if np.any(lo > hi):
        i = int(np.flatnonzero(lo > hi)[0])
        raise ValueError(f"The bounds of {PARAM_NAMES[i]} are crossed: lower {lo[i]} > upper {hi[i]} mm")
    free = ref > 0
    return ref, coeff, np.where(free, np.maximum(lo, 1e-12), 0.0), np.where(free, hi, 0.0)


def _record(iteration: int, phase: str, step: float, cost: float, linear: float, value: float, ci: tuple, bound: float, target: float, t: np.ndarray) -> dict:
    """The history record of one Monte Carlo check of a design's tolerances ``t`` (23,)."""
    return {
        "iteration": iteration,
        "phase": phase,
        "step": step,
        "cost": cost,
        "linear": linear,
        "achieved": value,
        "achieved_ci_low": ci[0],
        "achieved_ci_high": ci[1],
        "upper_bound": bound,
        "target": target,
        "meets_target": bool(bound <= target),
        **{f"tol_{n}": float(v) for n, v in zip(PARAM_NAMES, t)},
    }


def _not_met(target: float, unit: str, confidence: float, bound: float, at_tightest: bool, by_process: bool) -> str:
    """The note of a design whose upper bound stays above the target."""
    where = "its tightest process" if by_process else "its lower bound"
    return f"the target {target:g} {unit} is not met with {confidence:.0%} confidence " + (
        f"even with every tolerance at {where} (upper bound {bound:.4g} {unit}): lower the bounds or pins"
        if at_tightest
        else f"at the last iterate (upper bound {bound:.4g} {unit}): take more samples for a narrower interval, or more iterations"
    )


def _checked_target(metric: str, target: float, confidence: float) -> float:
    """The target as a float, after checking ``metric``, ``target`` and ``confidence`` (ValueError naming the argument)."""
    check_choice(metric, DESIGN_METRICS, "metric")
    target = float(target)
    if not (np.isfinite(target) and target > 0):
        raise ValueError(f"The 'target' parameter must be a positive value in mm (deg for an orientation metric); got {target!r}")
    if not (0.5 <= float(confidence) <= 0.999):
        raise ValueError(f"The 'confidence' parameter must be in [0.5, 0.999]; got {confidence!r}")
    return target


def _design_streams(rng: np.random.Generator | int | None) -> tuple[np.random.Generator, np.random.SeedSequence]:
    """The linear model's generator and the Monte Carlo's seed (its dice, the same at every
    check), spawned from ``rng``'s seed sequence under a key of their own."""
    root = rng.bit_generator.seed_seq if isinstance(rng, np.random.Generator) else np.random.SeedSequence(rng)
    lin_seed, mc_seed = np.random.SeedSequence(root.entropy, spawn_key=(*root.spawn_key, 0x64)).spawn(2)  # type: ignore[attr-defined]
    return np.random.default_rng(lin_seed), mc_seed


def _nominal_poses(geometry: Geometry, lengths: np.ndarray, nominal_poses: ArrayLike | None) -> np.ndarray:
    """``nominal_poses`` as floats, or the forward kinematics of ``lengths`` (ValueError when one is not reached)."""
    if nominal_poses is None:
        nominal_poses, ok = forward_kinematics(geometry, lengths)
        if not ok.all():
            raise ValueError("The 'lengths' argument holds poses the geometry cannot reach")
    return np.asarray(nominal_poses, dtype=float)


def design_tolerances(
    geometry: Geometry,
    lengths: ArrayLike,
    target: float,
    metric: DesignMetric = "position_p95",
    *,
    confidence: float = 0.95,
    cost: CostName = "reciprocal",
    processes: dict | None = None,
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
        Largest allowed value of ``metric``, mm (deg for an orientation metric).
    metric : str, one of :data:`DESIGN_METRICS`
        Of the position error norm or the orientation error angle over the workspace (module
        docstring).
    confidence : float in [0.5, 0.999]
        The target is met when the one-sided upper confidence bound of the Monte Carlo
        statistic is at most it.
    cost : {"reciprocal", "reciprocal_squared", "exponential", "process"}
    processes : dict, optional
        With ``cost="process"``: ``{group: [(name, tolerance mm, cost), ...]}`` for every group of
        :data:`PARAM_GROUPS`; each parameter takes one of its group's processes within its bounds.
    k : array-like, shape (23,), optional
        Cost coefficients (default 1: each parameter costs 1 at its reference tolerance; with
        processes, a factor on its processes' costs).
    reference : array-like, shape (23,), optional
        The reference tolerances, mm (default ``geometry.tolerances``, Table 1).
    lower, upper : array-like, shape (23,), optional
        Bounds of each tolerance, mm (default ``reference / 100`` and ``reference * 100``; with
        processes, no bound: every process of the group); a parameter with ``lower == upper``
        is pinned (with processes: not chosen, and its cost not counted).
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
    target = _checked_target(metric, target, confidence)
    lengths = check_lengths(lengths)
    ref, coeff, lo, hi = _design_bounds(geometry, cost, processes, k, reference, lower, upper)
    by_process = processes is not None
    free = ref > 0  # a parameter with no tolerance stays exact
    table = ProcessTable.of(processes, coeff, lo, hi, np.where(~free | (lo == hi), lo, np.nan)) if processes is not None else None
    model: CostModel | ProcessTable = table if table is not None else CostModel(cost, coeff, np.where(free, ref, 1.0))
    tightest = table.extreme(True) if table is not None else lo
    magnitude = metric.split("_", 1)[0]
    unit = metric_unit(metric)
    lin_rng, mc_seed = _design_streams(rng)
    nominal_poses = _nominal_poses(geometry, lengths, nominal_poses)
    linear = LinearModel.of(geometry, nominal_poses, distribution, n_linear, lin_rng)
    history: list[dict] = []

    on_dice = dict(  # the Monte Carlo of every check, on the same dice every time
        distribution=distribution,
        batch_size=batch_size,
        nominal_poses=nominal_poses,
        pose_ids=pose_ids,
        pose_variance=pose_variance,
        sampling=sampling,
        sobol_samples=0,
        keep_errors=metric.endswith("max_p95"),
    )

    def measure(t: np.ndarray, phase: str, step: float) -> tuple:
        dice = np.random.default_rng(np.random.SeedSequence(mc_seed.entropy, spawn_key=mc_seed.spawn_key))
        study = tolerance_study(geometry, lengths, n_samples, t, rng=dice, **on_dice)  # type: ignore[arg-type]
        value, ci, bound = upper_confidence_bound(study, metric, confidence, pose_variance)
        record = _record(len(history), phase, step, model.total(t), linear.value(t, metric), value, ci, bound, target, t)
        history.append(record)
        if callback is not None:
            callback(record)
        return bound, value, ci, study

    # the design: the linear optimum at the goal step x target, the step moved until the upper bound meets the target
    design = lambda step: linear.design(model, step * target, metric, lo, hi)  # noqa: E731
    step, t, (bound, value, ci, study) = _meet(target, max_iter, design, lambda t, step: measure(t, "design", step), discrete=by_process)
    cost_ci = _cost_interval(model, design, step, value, ci)
    linear_t, linear_bound, n_design = design(1.0), history[0]["upper_bound"], len(history)  # the first check is the linear optimum's
    notes = [_not_met(target, unit, confidence, bound, np.array_equal(t, tightest), by_process)] if bound > target else []
    # the uniform design: the reference times one factor (within the bounds: a pinned parameter stays pinned;
    # with processes, each parameter's cheapest process that holds its scaled reference tolerance)
    uniform = lambda s: table.holding(ref * s) if table is not None else np.clip(ref * s, lo, hi)  # noqa: E731
    u_s, u_t, (u_bound, u_value, u_ci, _) = _meet(target, max_iter, uniform, lambda t, s: measure(t, "uniform", s), discrete=by_process)
    if history[n_design]["meets_target"] and history[n_design]["step"] == 1.0:  # the uniform design's first check: the reference itself
        notes.append(f"the reference tolerances already meet the target (upper bound {history[n_design]['upper_bound']:.4g} {unit}): the design loosens them")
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
        uniform_cost=model.total(u_t),
        cost_ci=cost_ci,
        uniform_cost_ci=_cost_interval(model, uniform, u_s, u_value, u_ci),
        uniform_upper_bound=float(u_bound),
        reference_cost=model.total(ref if table is None else table.holding(ref)),
        history=history,
        notes=notes,
        per_pose=np.asarray((study.position_error if magnitude == "position" else study.orientation_error).per_pose["p95"], dtype=float),
        processes=table.process_names(t) if table is not None else None,
        unit=unit,
    )
