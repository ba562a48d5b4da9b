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
  :mod:`~ucr3core.intervals`);
* the linear model's standard deviation of eq. (19) per pose and component
  beside the Monte Carlo one, and their ratio with a confidence interval.

The pose of a perturbed robot is the one on its home aspect: the pose it
reaches when driven from its home pose along a straight path in length space
without crossing a singularity (:func:`~ucr3core.forward_kinematics`). A
(sample, pose) whose motion meets a fold does not assemble: it is counted
(``p_no_assembly``, per pose and over the workspace) and left out, so every
moment and percentile is **conditional on assembly**.

Error distributions are those of :mod:`~ucr3core.distributions` (inverse CDF
from one stream of uniforms in sample order, so a seed gives the same samples
whatever the batch size); the streaming statistics are those of
:mod:`~ucr3core.stats`, the Sobol indices of the importance those of
:mod:`~ucr3core.sobol`.
"""

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike
from scipy import special

from .constants import N_PARAMS, PARAM_NAMES
from .distributions import UniformStream, error_std, errors_from_uniform, resolve_distributions, resolve_tolerances, scipy_distribution
from .error_model import error_jacobian
from .fk_constants import FK_CONVERGED, FK_NO_ASSEMBLY, FK_STROKE
from .forward import forward_kinematics
from .geometry import Geometry
from .history import History
from .intervals import (
    LEVEL,
    POSE_GROUPS,
    SAMPLE_GROUPS,
    ControlledMean,
    WorkspaceErrors,
    jackknife_interval,
    jackknife_variances,
    pose_mean_rows,
    pose_share_rows,
    proportion_interval,
)
from .kinematics import check_lengths, check_poses
from .options import N_SAMPLES_RANGE, SAMPLINGS, STOP_HALF_WIDTH_RANGE, STOP_METRICS, Backend, Distribution, Sampling
from .perturbed import StudyGrid, solve_perturbed
from .quaternions import (
    angle_jacobian_from_quaternion_error,
    quaternion_conjugate,
    quaternion_product,
    rotation_angle,
)
from .sensitivity import local_sensitivity
from .sobol import sobol_indices
from .stats import ErrorSummary, Moments, Quantiles, batch_kernels, error_summary
from .validation import check_choice, check_interval

#: Histogram range of the percentiles, in linear-model standard deviations.
RANGE_SIGMAS = 12.0
#: No pose's histogram range falls below this fraction of the largest (a pose whose linear
#: deviation is nearly zero still gets a range that holds its nonlinear errors' bulk).
MIN_RANGE_FRACTION = 1e-3
#: Default number of (sample, pose) solves in one batch.
BATCH_SOLVES = 250_000


@dataclass(frozen=True)
class Importance:
    """Importance of the 23 parameters in a tolerance study, each (23,) in
    eq. (13) order (:data:`~ucr3core.PARAM_NAMES`).

    Attributes
    ----------
    paper : ndarray, shape (23,)
        The paper's sensitivity percentages (eq. 21) over the study's poses, as
        fractions (independent of the tolerances); ``paper_ci`` (23, 2) their intervals over the
        sampling of the poses.
    variance_share, variance_share_orientation : ndarray, shape (23,)
        Share of each parameter in the workspace-integrated variance of the
        position error (and of the orientation angle) of the linear model:
        ``sum(T_R^2 sigma^2)`` normalised; 0 for a zero tolerance.
    sobol_first, sobol_total : ndarray, shape (23,)
        First- and total-order Sobol indices of the position error (nonlinear
        model); NaN when not estimated, 0 for a zero tolerance.
    sobol_first_ci, sobol_total_ci : ndarray, shape (23, 2)
        Their bootstrap 95 % intervals ``(low, high)``.
    variance_share_ci, variance_share_orientation_ci : ndarray, shape (23, 2)
        The 95 % intervals of the variance shares over the sampling of the poses
        (a grouped jackknife, :mod:`~ucr3core.intervals`; zero width for a task's poses).
    """

    paper: np.ndarray
    variance_share: np.ndarray
    variance_share_orientation: np.ndarray
    sobol_first: np.ndarray
    sobol_first_ci: np.ndarray
    sobol_total: np.ndarray
    sobol_total_ci: np.ndarray
    variance_share_ci: np.ndarray = field(default_factory=lambda: np.full((N_PARAMS, 2), np.nan))
    variance_share_orientation_ci: np.ndarray = field(default_factory=lambda: np.full((N_PARAMS, 2), np.nan))
    paper_ci: np.ndarray = field(default_factory=lambda: np.full((N_PARAMS, 2), np.nan))

    def share_metrics(self) -> dict:
        """``{"share_<parameter>": share, "share_<parameter>_ci_low": .., "share_<parameter>_ci_high": ..}``
        of the position error's variance shares, as a results table holds them."""
        out = {}
        for name, share, (lo, hi) in zip(PARAM_NAMES, self.variance_share, self.variance_share_ci):
            out[f"share_{name}"], out[f"share_{name}_ci_low"], out[f"share_{name}_ci_high"] = float(share), float(lo), float(hi)
        return out

    def to_frame(self):
        """A ``pandas.DataFrame`` indexed by parameter name, one column per
        index (the intervals as ``*_low`` and ``*_high`` columns)."""
        import pandas as pd

        columns = {}
        for name in ("paper", "variance_share", "variance_share_orientation", "sobol_first", "sobol_total"):
            columns[name] = getattr(self, name)
            if name != "paper":
                ci = getattr(self, f"{name}_ci")
                columns[f"{name}_low"], columns[f"{name}_high"] = ci[:, 0], ci[:, 1]
        return pd.DataFrame(columns, index=pd.Index(PARAM_NAMES, name="parameter"))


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
        this one's streams and poses (:func:`~ucr3core.intervals.paired_interval`).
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


# --------------------------------------------------------------------------- the study
def _pose_errors(poses, ok, nominal):
    """The errors of ``poses`` (B, M, 7) from ``nominal`` (M, 7) where ``ok`` (B, M), zero
    elsewhere: components (B, M, 6), position norm (B, M) mm, orientation angle (B, M) deg."""
    kernels = batch_kernels()
    if kernels is not None:
        return kernels.pose_errors(np.ascontiguousarray(poses), np.ascontiguousarray(ok), np.ascontiguousarray(nominal))
    poses = np.where(ok[..., None], poses, nominal)
    dp = poses[..., :3] - nominal[..., :3]
    dq = poses[..., 4:] - nominal[..., 4:]
    rel = quaternion_product(quaternion_conjugate(nominal[..., 3:]), poses[..., 3:])
    return np.concatenate([dp, dq], axis=-1), np.linalg.norm(dp, axis=-1), np.degrees(rotation_angle(rel))


@dataclass(frozen=True)
class _Linear:
    """The linear model of a study: eq. (19) per pose and component, and the
    linear standard deviations of the position norm (mm) and the angle (deg)."""

    std: np.ndarray  # (M, 6)
    angle_rows: np.ndarray  # (M, 3, 23): the rotation angle rows of T_R
    position: np.ndarray  # (M,)
    angle: np.ndarray  # (M,)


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


def _linear_model(grid, sigma):
    T_R = grid.T_R
    angle_rows = angle_jacobian_from_quaternion_error(grid.nominal[:, 3:]) @ T_R[:, 3:]
    return _Linear(
        std=np.sqrt(np.sum((T_R * sigma) ** 2, axis=-1)),
        angle_rows=angle_rows,
        position=np.sqrt(np.sum((T_R[:, :3] * sigma) ** 2, axis=(-2, -1))),
        angle=np.degrees(np.sqrt(np.sum((angle_rows * sigma) ** 2, axis=(-2, -1)))),
    )


def _ranges(linear_std):
    """The histogram ranges of an error magnitude from its linear standard deviation at
    each pose: pose ``k``'s ``RANGE_SIGMAS`` times its own (at least MIN_RANGE_FRACTION of
    the largest), so its percentiles are resolved to 12 / 4096 = 0.3 % of that deviation;
    the workspace's ``RANGE_SIGMAS`` times the largest. Returns ``(upper (M,), workspace)``."""
    std = np.nan_to_num(np.asarray(linear_std, dtype=float), nan=0.0, posinf=0.0)  # a pose without a linear deviation gets the floor
    top = max(float(np.max(std, initial=0.0)), 1e-300)
    return RANGE_SIGMAS * np.maximum(std, MIN_RANGE_FRACTION * top), RANGE_SIGMAS * top


class _Magnitude:
    """An error magnitude (position norm or orientation angle): per-pose moments and
    histograms, and the workspace's, by group (:class:`~ucr3core.intervals.WorkspaceErrors`);
    with ``rows`` (M, 3, 23), the linear model's rows of the magnitude's vector, the mean
    square over the workspace gets the squared norm of the linear prediction as a control
    variate (:class:`~ucr3core.intervals.ControlledMean`), whose mean at each pose is the
    linear variance (eq. 19: ``linear_std ** 2``)."""

    def __init__(self, linear_std, pose_group, rows=None, sigma=None):
        upper, workspace_upper = _ranges(linear_std)
        self.moments = Moments(len(upper))
        self.quantiles = Quantiles(len(upper), upper)
        self.workspace = WorkspaceErrors(workspace_upper, pose_group)
        self.pose_group = pose_group
        if rows is not None:
            H = self.workspace.layout.n_pose_groups
            gram = np.einsum("mjk,mjl->mkl", rows, rows)  # (M, 23, 23)
            quadratic = np.zeros((H, N_PARAMS, N_PARAMS))
            np.add.at(quadratic, pose_group, gram)
            mu = np.bincount(pose_group, np.einsum("mkk,k->m", gram, np.asarray(sigma) ** 2), minlength=H)
            self.workspace.control = ControlledMean(quadratic, mu, np.bincount(pose_group, minlength=H))

    def add(self, x, ok, first_sample, dE=None):
        self.moments.add(x, ok)
        self.quantiles.add(x, ok)
        self.workspace.add(x, ok, first_sample)
        control = self.workspace.control
        if control is not None:
            kernels = batch_kernels()
            H = control.layout.n_pose_groups
            if kernels is not None:
                y, n_ok = kernels.group_squares(np.ascontiguousarray(x), np.ascontiguousarray(ok), self.pose_group, H)
            else:
                y = np.stack([np.bincount(self.pose_group, np.where(o, v * v, 0.0), minlength=H) for v, o in zip(x, ok)])
                n_ok = np.stack([np.bincount(self.pose_group, o.astype(float), minlength=H) for o in ok])
            control.add(y, n_ok, dE, first_sample)

    def summary(self, per_pose=True, pose_variance=True, level=LEVEL):
        return error_summary(self.moments, self.quantiles, self.workspace, per_pose, pose_variance, level)


class _Accumulator:
    """The streaming statistics of a study, batch by batch."""

    def __init__(self, m, linear, pose_group, pose_variance, keep_errors=False, controls=None, level=LEVEL):
        self.components = Moments((m, 6))
        self.level = level  # of every interval: above 95 % for a study run to a precision (stop_schedule)
        position_rows, angle_rows, sigma = controls if controls else (None, None, None)
        self.position = _Magnitude(linear.position, pose_group, position_rows, sigma)
        self.angle = _Magnitude(linear.angle, pose_group, angle_rows, sigma)
        self.pose_group = pose_group
        self.pose_variance = pose_variance
        self.layout = self.position.workspace.layout
        self.failed = np.zeros(m, dtype=np.int64)
        self.no_assembly = np.zeros(m, dtype=np.int64)
        self.samples_by_group = np.zeros(self.layout.n_sample_groups, dtype=np.int64)
        self.no_assembly_by_group = np.zeros(self.layout.n_sample_groups, dtype=np.int64)
        self.continued = 0
        self.beyond_stroke = 0
        self.fold_s = []  # where the motion met the folds
        self.done = 0
        self.kept: tuple[list, list] | None = ([], []) if keep_errors else None  # float32 (B, M) per batch: position, angle

    def add(self, poses, status, s, how, nominal, dE=None):
        """One batch: poses (B, M, 7), status (B, M), fold s (B, M), how (B, M); the batch's
        errors ``dE`` (B, 23) (for the controls)."""
        ok = status == FK_CONVERGED
        no = status == FK_NO_ASSEMBLY
        b = len(ok)
        groups = (self.done + np.arange(b)) % self.layout.n_sample_groups
        self.no_assembly += no.sum(axis=0)
        self.samples_by_group += np.bincount(groups, minlength=len(self.samples_by_group))
        self.no_assembly_by_group += np.bincount(groups, no.sum(axis=1), minlength=len(self.samples_by_group)).astype(np.int64)
        self.beyond_stroke += int(np.count_nonzero(status == FK_STROKE))
        self.continued += int(np.count_nonzero(how))
        self.fold_s.append(s[no])
        comp, pos, ang = _pose_errors(poses, ok, nominal)
        self.components.add(comp, np.broadcast_to(ok[..., None], comp.shape))
        self.position.add(pos, ok, self.done, dE)
        self.angle.add(ang, ok, self.done, dE)
        self.failed += (~ok).sum(axis=0)
        self.done += b
        if self.kept is not None:
            for kept, x in zip(self.kept, (pos, ang)):
                kept.append(np.where(ok, x, np.nan).astype(np.float32))

    def no_assembly_rows(self):
        """The share of (sample, pose) pairs that do not assemble, over all pairs (row 0) and
        with each group left out (:class:`~ucr3core.intervals.Layout`)."""
        m = len(self.no_assembly)
        H = self.layout.n_pose_groups
        pairs = self.layout.leave_one_out(self.samples_by_group * m, self.done * np.bincount(self.pose_group, minlength=H))
        no = self.layout.leave_one_out(self.no_assembly_by_group, np.bincount(self.pose_group, self.no_assembly, minlength=H))
        return np.divide(no, pairs, out=np.full(len(pairs), np.nan), where=pairs > 0)

    def workspace(self, per_pose=False):
        """The workspace statistics ``{name: value}`` and their intervals ``{name: (low, high)}``
        (position, orientation, p_no_assembly), and the summaries of both magnitudes."""
        pos = self.position.summary(per_pose, self.pose_variance, self.level)
        ang = self.angle.summary(per_pose, self.pose_variance, self.level)
        values, ci = {}, {}
        for prefix, summary in (("position", pos), ("orientation", ang)):
            values.update({f"{prefix}_{k}": v for k, v in summary.workspace.items()})
            ci.update({f"{prefix}_{k}": v for k, v in summary.workspace_ci.items()})
        rows = self.no_assembly_rows()
        m = len(self.no_assembly)
        units = min(self.done, m) if self.pose_variance else self.done
        values["p_no_assembly"] = float(rows[0])
        ci["p_no_assembly"] = proportion_interval(rows, int(self.no_assembly.sum()), self.done * m, units, self.layout, self.pose_variance, self.level)
        return values, ci, pos, ang

    def replicate_rows(self):
        """``{statistic name: (1 + G + H,)}``: each workspace statistic with an interval, over
        all pairs and with each group left out (:class:`~ucr3core.intervals.Layout`)."""
        out = {}
        for prefix, mag in (("position", self.position), ("orientation", self.angle)):
            rows = mag.workspace.replicates()
            out.update({f"{prefix}_{k}": v for k, v in rows.items() if k != "n"})
        out["p_no_assembly"] = self.no_assembly_rows()
        return out

    def record(self, i):
        """The history record after batch ``i``: the workspace statistics with their 95 %
        intervals (``<name>_ci_low``, ``<name>_ci_high``) and the p95 position error of each
        pose (M,), mm."""
        values, ci, _, _ = self.workspace()
        out = {"iteration": i, "n_samples": int(self.done), "n_failed": int(self.failed.sum())}
        for name, v in values.items():
            out[name] = v
            if name in ci:
                out[f"{name}_ci_low"], out[f"{name}_ci_high"] = ci[name]
        out["position_p95_per_pose"] = self.position.quantiles.percentiles(qs=(95,))[95]
        return out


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
        16``: :class:`~ucr3core.distributions.UniformStream`), whose intervals come from the
        independent scrambles (the sample groups of the jackknife). The Sobol indices draw
        their own samples either way.
    control_variates : bool
        Give the mean square of the position and orientation errors over the workspace (the
        RMS) the linear model's prediction as a control variate (its mean, eq. 19, is known
        at each pose: :class:`~ucr3core.intervals.ControlledMean`).
    keep_errors : bool
        Keep every (sample, pose) position error (mm) and orientation angle (deg) as float32,
        NaN where the pair is left out (``errors``; 8 bytes a solve), for statistics over any
        subset of the poses afterwards (:func:`~ucr3core.intervals.statistic_rows`).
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
    linear = _linear_model(grid, sigma)
    # iterate
    outside = np.zeros(m, dtype=bool) if stroke is None else np.any((lengths < stroke[0]) | (lengths > stroke[1]), axis=-1)
    controls = (grid.T_R[:, :3], np.degrees(linear.angle_rows), sigma) if control_variates else None
    checks = stop_schedule(n_samples, batch_size) if stop_half_width is not None else []
    level = 1.0 - (1.0 - LEVEL) / len(checks) if checks else LEVEL
    acc = _Accumulator(m, linear, pose_group, bool(pose_variance), bool(keep_errors), controls, level)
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
    importance = _importance(grid, linear.angle_rows, sigma, tol, kinds, sobol_samples, sobol_poses, sobol_rng, backend, acc)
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


def _precision_note(acc, metric, target, reached):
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


def _pose_groups(pose_ids, m):
    """Each pose's group of the intervals, ``pose_ids mod POSE_GROUPS`` (M,)."""
    if pose_ids is None:
        return np.arange(m) % POSE_GROUPS
    ids = np.asarray(pose_ids)
    if ids.shape != (m,) or not np.issubdtype(ids.dtype, np.integer) or (m and ids.min() < 0):
        raise ValueError(f"The 'pose_ids' argument must hold {m} non-negative integers; got {pose_ids!r}")
    return ids % POSE_GROUPS


def _check_batch_size(batch_size, n_samples, m):
    if batch_size is None:
        return max(1, min(n_samples, BATCH_SOLVES // m))
    if int(batch_size) != batch_size or batch_size < 1:
        raise ValueError(f"The 'batch_size' parameter must be a positive integer; got {batch_size!r}")
    return int(batch_size)


def _nominal_poses(geometry, lengths, nominal_poses):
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


def _summarise(acc, linear, importance, history, tol, sigma, kinds, stopped, m):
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


def _shares(per_pose, acc):
    """The shares (23,) of per-pose contributions (M, 23) and their intervals (23, 2) over the
    sampling of the poses (the error samples do not enter them)."""
    lay = acc.layout
    rows = pose_share_rows(per_pose, acc.pose_group, lay)
    if not acc.pose_variance:
        return rows[0], np.stack([rows[0], rows[0]], axis=-1)
    lo, hi, _ = jackknife_interval(rows, lay, pose_variance=True, level=acc.level)
    zero = rows[0] == 0  # a zero tolerance: no share, no interval width
    return rows[0], np.stack([np.where(zero, 0.0, np.maximum(lo, 0.0)), np.where(zero, 0.0, np.minimum(hi, 1.0))], axis=-1)


def _importance(grid, ang_rows, sigma, tol, kinds, sobol_samples, sobol_poses, rng, backend, acc):
    T_R = grid.T_R
    paper, paper_ci = _shares(local_sensitivity(grid.geometry, grid.nominal), acc)  # eq. (21) over the poses, equal weights
    share, share_ci = _shares(np.sum((T_R[:, :3] * sigma) ** 2, axis=1), acc)
    share_ang, share_ang_ci = _shares(np.sum((ang_rows * sigma) ** 2, axis=1), acc)
    first = np.full(N_PARAMS, np.nan)
    total = np.full(N_PARAMS, np.nan)
    first_ci = np.full((N_PARAMS, 2), np.nan)
    total_ci = np.full((N_PARAMS, 2), np.nan)
    active = np.flatnonzero(tol > 0)
    if sobol_samples and active.size:
        s = _position_sobol(grid, tol, kinds, active, int(sobol_samples), sobol_poses, rng, backend)
        for out in (first, total, first_ci, total_ci):
            out[...] = 0.0
        first[active], total[active], first_ci[active], total_ci[active] = s.first, s.total, s.first_ci, s.total_ci
    return Importance(paper.astype(float), share, share_ang, first, first_ci, total, total_ci, share_ci, share_ang_ci, paper_ci)


def _position_sobol(grid, tol, kinds, active, n, n_poses, rng, backend):
    """Sobol indices of the position error (nonlinear model) of the ``active`` parameters.

    Outputs are the three position-error components at ``n_poses`` evenly
    spread workspace poses; the indices of each output are combined with
    weights proportional to its (linear-model) variance, which makes them the
    indices of the summed variance over the poses, comparable with the
    variance share.
    """
    m = len(grid.lengths)
    rows = np.unique(np.linspace(0, m - 1, min(n_poses, m)).round().astype(int))
    sub = grid.subset(rows)
    P, T = sub.nominal, sub.T_R

    def func(x):
        dE = np.zeros((x.shape[1], N_PARAMS))
        dE[:, active] = x.T
        poses, status, _s, _how = solve_perturbed(sub, dE, backend=backend)
        ok = status == FK_CONVERGED
        lin = np.einsum("mjk,bk->bmj", T[:, :3], dE)
        d = np.where(ok[..., None], poses[..., :3] - P[..., :3], lin)  # a failed solve gets its linear value
        return d.reshape(x.shape[1], -1).T

    dists = [scipy_distribution(kinds[i], tol[i]) for i in active]
    indices = sobol_indices(func, dists, n, rng)
    sigma = error_std(kinds, tol)
    return indices.combined(np.sum((T[:, :3] * sigma) ** 2, axis=-1).ravel())
