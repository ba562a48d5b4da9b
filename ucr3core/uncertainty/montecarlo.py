"""Monte-Carlo tolerance studies with the full nonlinear model.

The paper's statistical model (eq. 15-21) is linear: ``dE_S = T_R dE_R``.
Here each error sample ``dE_R`` is a perturbed geometry whose forward
kinematics is solved at the commanded lengths of every workspace pose
(batched, warm-started from the linear prediction ``nominal + T_R dE_R``,
which shares the Jacobian work across samples), and the pose error against
the nominal pose is accumulated batch by batch:

* per pose and component ``[dx_E, dy_E, dz_E, dq1, dq2, dq3]``: mean and
  standard deviation (streaming moments up to the fourth, merged with the
  formulas of Chan and Pebay, so memory does not grow with the number of
  samples);
* the position error norm (mm) and the orientation error angle (deg): mean,
  standard deviation, maximum, and the 50th, 95th and 99th percentiles, per
  pose and over the workspace (there also the RMS), from fixed-bin histograms
  whose range is set by the linear model (4096 bins over 12 linear standard
  deviations of each pose for its own histogram, of the largest for the
  workspace's; values beyond are kept exactly), so the result does not depend
  on the batch size;
* a 95 % interval on every workspace statistic but the max, and on the share
  that does not assemble and the variance shares, honest for both sources of
  sampling, the error samples and the workspace poses (a grouped jackknife:
  :mod:`~ucr3core.uncertainty.intervals`);
* the linear model's standard deviation of eq. (19) per pose and component
  beside the Monte Carlo one, and their ratio with a confidence interval.

The pose of a perturbed robot is the one on its home aspect: the pose it
reaches when driven from its home pose along a straight path in length space
without crossing a singularity (:func:`~ucr3core.forward_kinematics`). A
(sample, pose) whose motion meets a fold does not assemble: it is counted
(``p_no_assembly``, per pose and over the workspace) and left out, so every
moment and percentile is **conditional on assembly**.

Error distributions are those of :mod:`~ucr3core.uncertainty.distributions` (inverse CDF
from one stream of uniforms in sample order, so a seed gives the same samples
whatever the batch size); the streaming statistics are those of
:mod:`~ucr3core.uncertainty.stats`, the Sobol indices of the importance those of
:mod:`~ucr3core.uncertainty.sobol`.
"""

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..history import History
from ..mechanism.error_model import error_jacobian
from ..mechanism.fk_constants import FK_STROKE
from ..mechanism.forward import forward_kinematics
from ..mechanism.geometry import Geometry
from ..mechanism.kinematics import check_lengths, check_poses
from ..mechanism.perturbed import StudyGrid, solve_perturbed
from ..options import N_SAMPLES_RANGE, SAMPLINGS, STOP_HALF_WIDTH_RANGE, STOP_METRICS, Backend, Distribution, Sampling
from ..validation import check_choice, check_interval
from .accumulate import StudyAccumulator, linear_model
from .distributions import UniformStream, error_std, errors_from_uniform, resolve_distributions, resolve_tolerances
from .error_rows import WorkspaceErrors
from .importance import Importance, parameter_importance
from .intervals import LEVEL, POSE_GROUPS, SAMPLE_GROUPS, jackknife_variances, pose_mean_rows
from .stats import ErrorSummary, Quantiles

#: Default number of (sample, pose) solves in one batch.
BATCH_SOLVES = 250_000


@dataclass
class ToleranceStudy:
    """Result of :func:`tolerance_study`.

    Attributes
    ----------
    std, mean : ndarray, shape (M, 6)
        Monte Carlo standard deviation and mean of ``[dx_E, dy_E, dz_E, dq1, dq2, dq3]``,
        conditional on assembly.
    std_se : ndarray, shape (M, 6)
        Standard error of ``std``.
    linear_std : ndarray, shape (M, 6)
        The linear model (eq. 19 per component, at the distributions' standard deviations).
    ratio : ndarray, shape (M, 6)
        ``std / linear_std``; ``ratio_ci`` (M, 6, 2) its 95 % interval.
    mean_ratio, mean_ratio_se : ndarray, shape (6,)
        Workspace average of ``ratio`` and the error samples' part of its standard error (an
        upper bound: all poses share the same error samples).
    mean_ratio_ci : ndarray, shape (6, 2)
        The interval of ``mean_ratio``: that part and the pose sampling's (the jackknife over
        the pose groups of the average; none with a task's poses), normal, at the study's level.
    position_error, orientation_error : ErrorSummary
        Position error norm (mm) and orientation error angle (deg), over the
        robots that assemble at each pose (conditional on assembly; see
        :meth:`position_percentile` to count the others), the workspace
        statistics with their 95 % intervals (``workspace_ci``).
    p_no_assembly_ci : (float, float)
        The 95 % interval of :attr:`p_no_assembly_workspace`.
    importance : Importance
    n_samples, n_failed : int
        Error samples drawn; (sample, pose) pairs left out (not assembling, or a solver failure).
    n_failed_per_pose : ndarray, shape (M,)
    n_no_assembly : int
        Pairs that do not assemble: the motion of that robot from its home pose
        meets a singularity before the commanded lengths (``fold_s``: where, as
        the fraction of the way). A result, not noise: ``p_no_assembly`` (M,) is
        the fraction of robots built to these tolerances that cannot reach each
        pose, ``p_no_assembly_workspace`` over the workspace.
    n_solver_failures : int
        Pairs the solver could not settle (should be zero: a bug).
    continuation_fraction : float
        Fraction of pairs that needed the continuation (the rest were certified
        Newton iterations from the linear prediction).
    history : list of dict
        One record per batch (the running workspace statistics and their intervals).
    stopped_early : bool
        Whether the study stopped before ``n_samples`` at its precision target.
    replicates : dict
        ``{statistic name: (1 + G + H,)}``: each workspace statistic with an interval over all
        pairs and with each group left out, for paired differences with a study that shares
        this one's streams and poses (:func:`~ucr3core.uncertainty.intervals.paired_interval`).
    errors : dict
        With ``keep_errors``: ``{"position": (N, M), "orientation": (N, M)}`` float32, mm and
        deg, NaN where the pair is left out; else empty.
    stop : dict
        ``metric``, ``half_width`` (the target, None without one), ``met`` (whether
        the last record met it) and ``reached`` (the relative half-width of the
        metric's interval at the end).
    tolerances, sigma : ndarray, shape (23,)
        Tolerances and standard deviations of the parameter errors, mm.
    distributions : tuple of str
    """

    std: np.ndarray
    mean: np.ndarray
    std_se: np.ndarray
    linear_std: np.ndarray
    ratio: np.ndarray
    ratio_ci: np.ndarray
    mean_ratio: np.ndarray
    mean_ratio_se: np.ndarray
    mean_ratio_ci: np.ndarray
    position_error: ErrorSummary
    orientation_error: ErrorSummary
    importance: Importance
    n_samples: int
    n_failed: int
    n_failed_per_pose: np.ndarray
    history: list
    tolerances: np.ndarray
    sigma: np.ndarray
    distributions: tuple
    stopped_early: bool = False
    notes: list = field(default_factory=list)
    n_no_assembly: int = 0
    p_no_assembly: np.ndarray = field(default_factory=lambda: np.zeros(0))
    n_solver_failures: int = 0
    n_beyond_stroke: int = 0
    continuation_fraction: float = 0.0
    fold_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    position_workspace: WorkspaceErrors | None = field(default=None, repr=False)
    position_quantiles: Quantiles | None = field(default=None, repr=False)
    errors: dict = field(default_factory=dict, repr=False)
    replicates: dict = field(default_factory=dict, repr=False)
    p_no_assembly_ci: tuple = (np.nan, np.nan)
    stop: dict = field(default_factory=dict)

    def position_percentile(self, q: float, count_no_assembly: bool = False) -> float:
        """The ``q``-th percentile of the position error over the workspace, mm.

        Conditional on assembly (as every statistic of the study); with
        ``count_no_assembly`` the robots that do not assemble count as errors
        larger than any (inf when they are more than ``100 - q`` percent).
        """
        if self.position_workspace is None:
            raise ValueError("this study kept no quantiles")
        p = self.p_no_assembly_workspace if count_no_assembly else 0.0
        level = q / (1.0 - p) if p < 1 else np.inf
        if level > 100:
            return float("inf")
        return float(self.position_workspace.replicates((level,))[f"p{level}"][0])

    @property
    def p_no_assembly_workspace(self) -> float:
        """Fraction of (sample, pose) pairs that do not assemble, over the workspace."""
        return float(self.n_no_assembly / (self.n_samples * len(self.p_no_assembly))) if len(self.p_no_assembly) else 0.0

    def summary(self) -> dict:
        """Flat workspace-level metrics (for tables): each statistic with an interval also
        as ``<name>_ci_low`` and ``<name>_ci_high``."""
        out: dict = {
            "n_samples": self.n_samples,
            "n_failed": self.n_failed,
            "p_no_assembly": self.p_no_assembly_workspace,
            "p_no_assembly_ci_low": self.p_no_assembly_ci[0],
            "p_no_assembly_ci_high": self.p_no_assembly_ci[1],
            "n_no_assembly": self.n_no_assembly,
            "n_solver_failures": self.n_solver_failures,
            "continuation_fraction": self.continuation_fraction,
        }
        for prefix, s in (("position", self.position_error), ("orientation", self.orientation_error)):
            for k, v in s.workspace.items():
                out[f"{prefix}_{k}"] = v
                if k in s.workspace_ci:
                    out[f"{prefix}_{k}_ci_low"], out[f"{prefix}_{k}_ci_high"] = s.workspace_ci[k]
        for j, c in enumerate(("x", "y", "z", "q1", "q2", "q3")):
            out[f"ratio_{c}"] = float(self.mean_ratio[j])
            out[f"ratio_{c}_ci_low"], out[f"ratio_{c}_ci_high"] = (float(v) for v in self.mean_ratio_ci[j])
        return out


def position_covariance(geometry: Geometry, poses: ArrayLike, sigma: ArrayLike) -> np.ndarray:
    """Linear-model covariance of the end-effector position error (eq. 15, 19), mm^2.

    ``Cov = T_p diag(sigma^2) T_p^T`` with ``T_p`` the position rows of ``T_R``
    at ``poses`` (..., 7) and ``sigma`` (23,) the standard deviations of the
    parameter errors, mm (:attr:`ToleranceStudy.sigma`). Returns (..., 3, 3).

    Parameters
    ----------
    geometry : Geometry
        The nominal geometry.
    poses : array-like, shape (..., 7)
        Poses, mm, base frame.
    sigma : array-like, shape (23,)
        Standard deviations of the 23 parameter errors, mm.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        The covariance of ``[dx_E, dy_E, dz_E]``, mm^2, base frame.
    """
    T_p = error_jacobian(geometry, poses)[..., :3, :] * np.asarray(sigma, dtype=float)
    return T_p @ np.swapaxes(T_p, -1, -2)


def relative_half_width(record: dict, metric: str) -> float:
    """Half the width of the interval of ``metric`` in a study record, relative to its
    value (inf where not finite)."""
    v, lo, hi = (record.get(k, np.nan) for k in (metric, f"{metric}_ci_low", f"{metric}_ci_high"))
    with np.errstate(divide="ignore", invalid="ignore"):
        r = 0.5 * (hi - lo) / abs(v)
    return float(r) if np.isfinite(r) else float("inf")


def tolerance_study(
    geometry: Geometry,
    lengths: ArrayLike,
    n_samples: int,
    tolerances: ArrayLike | None = None,
    distribution: Distribution | dict[str, Distribution] = "normal",
    rng: np.random.Generator | int | None = None,
    batch_size: int | None = None,
    *,
    scale: float = 1.0,
    overrides: dict[str, float] | None = None,
    nominal_poses: ArrayLike | None = None,
    stop_metric: str = "position_p95",
    stop_half_width: float | None = None,
    pose_ids: ArrayLike | None = None,
    pose_variance: bool = True,
    keep_errors: bool = False,
    sampling: Sampling = "sobol",
    control_variates: bool = True,
    sobol_samples: int = 128,
    sobol_poses: int = 32,
    backend: Backend = "auto",
    callback: Callable[[dict], None] | None = None,
    stroke: tuple[float, float] | None = None,
) -> ToleranceStudy:
    """Monte-Carlo tolerance study over a workspace sample (module docstring).

    Parameters
    ----------
    geometry : Geometry
        The design (its errors, usually zero, are the centre of the samples).
    lengths : array-like, shape (M, 3)
        Commanded limb lengths of the workspace poses, mm.
    n_samples : int
        Error samples ``N`` (each a perturbed geometry solved at all M poses).
    tolerances : array-like, shape (23,), optional
        Tolerances, mm (default ``geometry.tolerances``, Table 1).
    distribution : str or dict
        ``"normal"``, ``"uniform"``, ``"truncnorm"``, or ``{name: kind}``.
    rng : numpy.random.Generator | int | None
    batch_size : int, optional
        Samples per batch (one history record each); default
        ``max(1, 250000 // M)``, at most ``N``.
    scale : float
        Global factor on the tolerances.
    overrides : dict, optional
        ``{parameter name: tolerance}`` applied after ``scale``.
    nominal_poses : array-like, shape (M, 7), optional
        Nominal poses of ``lengths`` (default: forward kinematics of ``geometry``).
    stop_metric : str
        The workspace statistic whose precision ends the study early (one of
        :data:`~ucr3core.options.STOP_METRICS`), with ``stop_half_width``.
    stop_half_width : float, optional
        Stop after the batch where the 95 % interval of ``stop_metric`` is at most
        this wide on each side, relative to its value (``stop_met`` says whether
        it was reached before ``n_samples``).
    pose_ids : array-like of int, shape (M,), optional
        An id of each pose (default ``0 .. M-1``): pose ``k`` is in the pose group
        ``pose_ids[k] mod POSE_GROUPS`` of the intervals, so two studies whose poses are
        candidates of one sequence (:meth:`~ucr3core.Workspace.candidates`) group a
        common pose alike.
    pose_variance : bool
        Whether the poses are a sample of the workspace, whose sampling counts in the
        intervals (``False`` when they are the population: a task's poses).
    sampling : {"random", "sobol"}
        How the error samples are drawn: independent uniforms, or randomized quasi-Monte
        Carlo (16 independently scrambled Sobol sequences, sample ``i`` from sequence ``i mod
        16``: :class:`~ucr3core.uncertainty.distributions.UniformStream`), whose intervals come from the
        independent scrambles (the sample groups of the jackknife). The Sobol indices draw
        their own samples either way.
    control_variates : bool
        Give the mean square of the position and orientation errors over the workspace (the
        RMS) the linear model's prediction as a control variate (its mean, eq. 19, is known
        at each pose: :class:`~ucr3core.uncertainty.error_rows.ControlledMean`).
    keep_errors : bool
        Keep every (sample, pose) position error (mm) and orientation angle (deg) as float32,
        NaN where the pair is left out (``errors``; 8 bytes a solve), for statistics over any
        subset of the poses afterwards (:func:`~ucr3core.uncertainty.error_rows.statistic_rows`).
    sobol_samples : int
        Base sample size (power of 2) of the Sobol indices estimated with
        ``scipy.stats.sobol_indices`` on ``sobol_poses`` poses; 0 to skip.
    sobol_poses : int
    backend : {"auto", "numba", "numpy"}
    callback : callable, optional
        Called with each batch's history record as soon as it is made.
    stroke : (float, float), optional
        Actuator limits, mm: poses whose commanded lengths leave them end, for
        every sample, beyond the actuator stroke (``n_beyond_stroke``) and are left out.

    Returns
    -------
    ToleranceStudy
    """
    # validate
    lengths = check_lengths(lengths)
    if lengths.ndim != 2:
        raise ValueError(f"The 'lengths' argument must have shape (M, 3); got {lengths.shape}")
    m = len(lengths)
    n_samples = int(check_interval(n_samples, N_SAMPLES_RANGE, "n_samples"))
    batch_size = _check_batch_size(batch_size, n_samples, m)
    check_choice(stop_metric, STOP_METRICS, "stop_metric")
    check_choice(sampling, SAMPLINGS, "sampling")
    if stop_half_width is not None:
        check_interval(stop_half_width, STOP_HALF_WIDTH_RANGE, "stop_half_width")
    pose_group = _pose_groups(pose_ids, m)
    if sobol_samples and (int(sobol_samples) != sobol_samples or sobol_samples < 2 or (int(sobol_samples) & (int(sobol_samples) - 1))):
        raise ValueError(f"The 'sobol_samples' parameter must be 0 or a power of 2; got {sobol_samples!r}")
    tol = resolve_tolerances(geometry, tolerances, scale, overrides)
    kinds = resolve_distributions(distribution)
    # set up
    sigma = error_std(kinds, tol)
    rng = np.random.default_rng(rng)
    sobol_rng = rng.spawn(1)[0]
    uniforms = UniformStream(rng.spawn(1)[0] if sampling == "sobol" else rng, sampling, SAMPLE_GROUPS)
    nominal = _nominal_poses(geometry, lengths, nominal_poses)
    grid = StudyGrid(geometry, lengths, nominal, error_jacobian(geometry, nominal))
    linear = linear_model(grid, sigma)
    # iterate
    outside = np.zeros(m, dtype=bool) if stroke is None else np.any((lengths < stroke[0]) | (lengths > stroke[1]), axis=-1)
    controls = (grid.T_R[:, :3], np.degrees(linear.angle_rows), sigma) if control_variates else None
    checks = stop_schedule(n_samples, batch_size) if stop_half_width is not None else []
    level = 1.0 - (1.0 - LEVEL) / len(checks) if checks else LEVEL
    acc = StudyAccumulator(m, linear, pose_group, bool(pose_variance), bool(keep_errors), controls, level)
    history = History(callback)
    stopped = met = False
    while acc.done < n_samples:
        b = min(batch_size, n_samples - acc.done)
        dE = errors_from_uniform(uniforms.draw(b), kinds, tol)
        poses, status, s, how = solve_perturbed(grid, dE, backend=backend)
        status[:, outside] = FK_STROKE
        acc.add(poses, status, s, how, nominal, dE)
        record = acc.record(len(history))
        history.append(record)
        if stop_half_width is not None and acc.done in checks and relative_half_width(record, stop_metric) <= stop_half_width:
            met = True
            stopped = acc.done < n_samples
            break
    # summarise
    importance = parameter_importance(grid, linear.angle_rows, sigma, tol, kinds, sobol_samples, sobol_poses, sobol_rng, backend, acc)
    study = _summarise(acc, linear, importance, list(history), tol, sigma, kinds, stopped, m)
    reached = relative_half_width(history[-1], stop_metric)
    study.stop = {"metric": stop_metric, "half_width": stop_half_width, "met": met, "reached": reached, "level": level, "checks": len(checks)}
    if stop_half_width is not None and not met:
        study.notes.append(_precision_note(acc, stop_metric, stop_half_width, reached))
    return study


#: The first check of a study run to a precision: 16 samples in each sample group, so that the
#: jackknife's standard error is not read from a handful of samples.
STOP_MIN_SAMPLES = 16 * SAMPLE_GROUPS


def stop_schedule(n_samples: int, batch_size: int) -> list[int]:
    """The sample counts at which a study run to a precision checks its target.

    The rule (``docs/statistics.md``, section 5): the first check after the first batch that
    brings at least :data:`STOP_MIN_SAMPLES` samples, each later one after the first batch that
    doubles the samples of the check before, and one at ``n_samples``. With ``K`` checks every
    interval of the study is made at level ``1 - 0.05 / K`` (Bonferroni over the checks), so the
    interval of the check the study stops at covers at 95 % or more whichever check it is, the
    earliest included (stopping where an interval happens to be narrow is what breaks a
    fixed-level interval); doubling keeps ``K`` at about ``log2(n_samples / 256) + 1`` (5
    checks, a 99 % level, for 4,000 samples).

    Parameters
    ----------
    n_samples : int
        The study's largest sample count.
    batch_size : int
        Samples per batch (a check is at the end of a batch).

    Returns
    -------
    list of int
        The sample counts of the checks, increasing, the last ``n_samples``.
    """
    out, done, due = [], 0, STOP_MIN_SAMPLES
    while done < n_samples:
        done = min(done + batch_size, n_samples)
        if done >= due or done == n_samples:
            out.append(done)
            due = 2 * done
    return out


def _precision_note(acc: StudyAccumulator, metric: str, target: float, reached: float) -> str:
    """Why a study ended at ``n_samples`` above its precision target: which source of sampling
    holds most of the variance of ``metric`` (the poses' part does not shrink with samples)."""
    rows = acc.replicate_rows().get(metric)
    text = f"the {metric} interval is +-{reached:.2%} at {acc.done} samples, not the +-{target:.2%} of stop_half_width"
    if rows is None:
        return text
    samples, poses = (float(v[0]) for v in jackknife_variances(rows, acc.layout))
    total = samples + (poses if acc.pose_variance else 0.0)
    if not total > 0:
        return text
    if acc.pose_variance and poses >= samples:
        return f"{text}: the pose sampling holds {poses / total:.0%} of its variance, which more samples do not reduce (raise workspace.n_poses)"
    return f"{text}: the error samples hold {samples / total:.0%} of its variance (raise tolerance.n_samples)"


def _pose_groups(pose_ids: ArrayLike | None, m: int) -> np.ndarray:
    """Each pose's group of the intervals, ``pose_ids mod POSE_GROUPS`` (M,)."""
    if pose_ids is None:
        return np.arange(m) % POSE_GROUPS
    ids = np.asarray(pose_ids)
    if ids.shape != (m,) or not np.issubdtype(ids.dtype, np.integer) or (m and ids.min() < 0):
        raise ValueError(f"The 'pose_ids' argument must hold {m} non-negative integers; got {pose_ids!r}")
    return ids % POSE_GROUPS


def _check_batch_size(batch_size: int | None, n_samples: int, m: int) -> int:
    if batch_size is None:
        return max(1, min(n_samples, BATCH_SOLVES // m))
    if int(batch_size) != batch_size or batch_size < 1:
        raise ValueError(f"The 'batch_size' parameter must be a positive integer; got {batch_size!r}")
    return int(batch_size)


def _nominal_poses(geometry: Geometry, lengths: np.ndarray, nominal_poses: ArrayLike | None) -> np.ndarray:
    """The nominal poses ``(M, 7)`` of the study: given (checked), or solved."""
    if nominal_poses is None:
        nominal, ok = forward_kinematics(geometry, lengths)
        if not ok.all():
            raise ValueError(f"The 'lengths' argument holds poses the geometry cannot reach: rows {np.flatnonzero(~ok).tolist()}")
        return nominal
    nominal = check_poses(nominal_poses, "nominal_poses")
    if nominal.shape != lengths.shape[:1] + (7,):
        raise ValueError(f"The 'nominal_poses' argument must have shape ({len(lengths)}, 7); got {nominal.shape}")
    return nominal


def _summarise(
    acc: StudyAccumulator, linear: Any, importance: Importance, history: list, tol: np.ndarray, sigma: np.ndarray, kinds: tuple, stopped: bool, m: int
) -> "ToleranceStudy":
    std = acc.components.std
    std_se = acc.components.std_se
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = std / linear.std
        ratio_se = std_se / linear.std
    ratio_ci = np.stack([ratio - 1.96 * ratio_se, ratio + 1.96 * ratio_se], axis=-1)
    finite = np.isfinite(ratio)
    mean_ratio = np.array([np.mean(ratio[finite[:, j], j]) if finite[:, j].any() else np.nan for j in range(6)])
    # the poses share the samples, so their errors are correlated: the mean of
    # the per-pose standard errors bounds that of the average from above
    mean_ratio_se = np.array([np.mean(ratio_se[finite[:, j], j]) if finite[:, j].any() else np.nan for j in range(6)])
    # and the poses are a sample of the workspace: their part, the jackknife over the pose groups
    pose_var = jackknife_variances(pose_mean_rows(ratio, acc.pose_group, acc.layout), acc.layout)[1] if acc.pose_variance else np.zeros(6)
    from scipy import special  # imported where used: a command that only reads runs loads this module, not scipy

    half = special.ndtri(0.5 + acc.level / 2) * np.sqrt(mean_ratio_se**2 + pose_var)
    mean_ratio_ci = np.stack([mean_ratio - half, mean_ratio + half], axis=-1)
    n_failed = int(acc.failed.sum())
    n_no = int(acc.no_assembly.sum())
    n_stroke = acc.beyond_stroke
    n_solves = acc.done * m
    _, ci, position, orientation = acc.workspace(per_pose=True)
    notes = []
    if n_no:
        notes.append(
            f"{n_no} of {n_solves} (sample, pose) pairs do not assemble (the motion from home meets a fold); the statistics are conditional on assembly"
        )
    if n_stroke:
        notes.append(f"{n_stroke} of {n_solves} (sample, pose) pairs are beyond the actuator stroke; left out")
    if n_failed - n_no - n_stroke:
        notes.append(f"{n_failed - n_no - n_stroke} of {n_solves} solves failed (a solver failure: please report it); left out")
    return ToleranceStudy(
        std=std,
        mean=acc.components.mean,
        std_se=std_se,
        linear_std=linear.std,
        ratio=ratio,
        ratio_ci=ratio_ci,
        mean_ratio=mean_ratio,
        mean_ratio_se=mean_ratio_se,
        mean_ratio_ci=mean_ratio_ci,
        position_error=position,
        orientation_error=orientation,
        importance=importance,
        n_samples=acc.done,
        n_failed=n_failed,
        n_failed_per_pose=acc.failed,
        history=history,
        tolerances=tol,
        sigma=sigma,
        distributions=kinds,
        stopped_early=stopped,
        notes=notes,
        n_no_assembly=n_no,
        p_no_assembly=acc.no_assembly / acc.done,
        n_solver_failures=n_failed - n_no - n_stroke,
        n_beyond_stroke=n_stroke,
        continuation_fraction=acc.continued / n_solves,
        fold_s=np.concatenate(acc.fold_s) if acc.fold_s else np.zeros(0),
        position_workspace=acc.position.workspace,
        position_quantiles=acc.position.quantiles,
        replicates=acc.replicate_rows(),
        errors={} if acc.kept is None else {k: np.concatenate(v) for k, v in zip(("position", "orientation"), acc.kept)},
        p_no_assembly_ci=ci["p_no_assembly"],
    )
