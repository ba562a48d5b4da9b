"""Confidence intervals of the workspace statistics of a Monte-Carlo study.

A workspace statistic of a tolerance study (the mean, standard deviation, RMS
and percentiles of an error magnitude over all (sample, pose) pairs, the share
of pairs that do not assemble, the variance shares of the parameters) has two
sources of sampling: the error samples and the workspace poses. The pairs are
not independent units: the poses of one error sample share its errors, and the
samples at one pose share that pose. The interval here is a **grouped
(delete-a-group) jackknife over each source**:

* error sample ``i`` is in sample group ``i mod G``, pose ``k`` in pose group
  ``id_k mod H``, its candidate index (so two designs scored on common candidates
  group the same poses alike, and their paired difference has an interval from
  the same groups); with Sobol candidates a pose group is one of the independently
  scrambled sequences the candidates interleave (:data:`~ucr3core.options.POSE_REPLICATES`,
  :meth:`~ucr3core.Workspace.sample`), a randomized-QMC replicate, not a slab of the
  workspace; ``G = SAMPLE_GROUPS = 16`` (with randomized QMC the groups are
  its independent scrambles, and fewer, longer scrambles converge faster: 16 of
  them divide the variance of the p95 by 11 at 4,096 samples, 32 by 4),
  ``H = POSE_GROUPS = 32``; the empty groups are left out;
* each source's variance is the jackknife variance
  ``(g - 1) / g * sum_j (theta_(-j) - mean(theta_(-.)))^2`` of the statistic
  recomputed with one group of that source left out (Shao and Wu 1989: the
  delete-d jackknife is consistent for sample quantiles when the groups are large,
  as here, where a group holds ``N / G`` samples of ``M`` poses each);
* the two variances are added: the samples and the poses are drawn
  independently, so the variance of a statistic over the pairs is the samples'
  part plus the poses' part plus an interaction of order ``1 / (N M)``, which the
  sum counts twice (Owen's pigeonhole bootstrap, 2007): the interval errs on the
  wide side by that term;
* the interval is ``estimate +- t * se`` with the Student quantile at the
  Welch-Satterthwaite degrees of freedom of the two parts (15 for the samples alone).

When the poses are the population (a task pose file) only the samples' part
counts (``pose_variance=False``). A share of pairs with few events (``p_no_assembly``)
gets the exact binomial interval on the effective number of pairs instead
(:func:`proportion_interval`); statistics of the poses alone (variance shares, eq. 21
percentages, means over the poses) have rows from :func:`pose_sum_rows`. Why this method rather than a bootstrap: a
group is one histogram row, so the statistic of each left-out group comes from
one subtraction of rows (``1 + G + H`` rows, microseconds), the accumulation
costs one increment more per solve, and the same group structure in two runs
that share their random streams gives their paired difference its interval
(:func:`paired_interval`) with no resampling weights to share.
"""

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..options import POSE_REPLICATES
from .stats import PERCENTILES

#: Groups of error samples of the jackknife (with randomized QMC: its independent scrambles).
SAMPLE_GROUPS = 16
#: Groups of poses of the jackknife: pose ``k`` of candidate index ``id_k`` is in group ``id_k mod
#: POSE_GROUPS``, with Sobol candidates its randomized QMC replicate (:data:`~ucr3core.options.POSE_REPLICATES`).
POSE_GROUPS = POSE_REPLICATES
#: Confidence level of every interval.
LEVEL = 0.95
#: The workspace statistics of an error magnitude that get an interval (the max has none).
STATISTICS = ("mean", "std", "rms", *(f"p{q}" for q in PERCENTILES))

if TYPE_CHECKING:
    from ..mechanism.workspace import WorkspaceSample


@dataclass(frozen=True)
class Layout:
    """Which rows of a replicate array are which: row 0 the estimate, rows
    ``1 .. G`` each with one sample group left out, rows ``G + 1 .. G + H`` each
    with one pose group left out."""

    n_sample_groups: int = SAMPLE_GROUPS
    n_pose_groups: int = POSE_GROUPS

    @property
    def n_rows(self) -> int:
        return 1 + self.n_sample_groups + self.n_pose_groups

    @property
    def sample_rows(self) -> slice:
        return slice(1, 1 + self.n_sample_groups)

    @property
    def pose_rows(self) -> slice:
        return slice(1 + self.n_sample_groups, self.n_rows)

    def leave_one_out(self, by_sample_group: np.ndarray, by_pose_group: np.ndarray) -> np.ndarray:
        """The replicate rows of an additive quantity given per group of each source
        (``(G, ...)`` and ``(H, ...)``, each summing to the total): ``(1 + G + H, ...)``."""
        total = by_sample_group.sum(axis=0)
        return np.concatenate([total[None], total - by_sample_group, total - by_pose_group])


def jackknife_se(theta: np.ndarray, layout: Layout, pose_variance: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The standard errors of statistics from their leave-one-group-out values (module docstring).

    Parameters
    ----------
    theta : ndarray, shape (layout.n_rows,) or (layout.n_rows, S)
        Row 0 the estimates, the others their leave-one-group-out values (NaN for an empty
        group: left out), as :meth:`WorkspaceErrors.replicates` and :func:`statistic_rows` give.
    layout : Layout
        Which rows are which.
    pose_variance : bool
        Whether the pose groups' part counts (False when the poses are the population).

    Returns
    -------
    se, df : ndarray, shape (S,)
        The standard errors and their Welch-Satterthwaite degrees of freedom; NaN where the
        estimate is not finite or fewer than two groups of a counted source have a value.
    """
    theta = np.asarray(theta, dtype=float)
    theta = theta.reshape(len(theta), -1)
    est = theta[0]
    parts = [theta[layout.sample_rows]] + ([theta[layout.pose_rows]] if pose_variance else [])
    var = np.zeros(theta.shape[1])
    welch = np.zeros(theta.shape[1])
    valid = np.isfinite(est)
    for rows in parts:
        v, g = _group_variance(rows)
        valid &= g >= 2
        var += v
        welch += np.divide(v * v, g - 1, out=np.zeros_like(est), where=g > 1)
    df = np.divide(var * var, welch, out=np.full_like(est, np.inf), where=welch > 0)
    return np.where(valid, np.sqrt(var), np.nan), np.where(valid, df, np.nan)


def _group_variance(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The jackknife variance ``(g - 1) / g sum_j (theta_(-j) - mean)^2`` of one source's
    leave-one-group-out rows ``(groups, S)`` (NaN rows left out) and the groups counted ``g``."""
    ok = np.isfinite(rows)
    g = ok.sum(axis=0)
    mean = np.divide(np.where(ok, rows, 0.0).sum(axis=0), g, out=np.zeros(rows.shape[1]), where=g > 0)
    return (g - 1) / np.maximum(g, 1) * np.where(ok, (rows - mean) ** 2, 0.0).sum(axis=0), g


def pose_sum_rows(per_pose: np.ndarray, pose_ids: np.ndarray, layout: Layout = Layout()) -> np.ndarray:
    """Sums over the poses of a quantity that depends on the poses alone, as replicate rows.

    Parameters
    ----------
    per_pose : array-like, shape (M, ...)
        Each pose's contribution (a variance share's, eq. 20's integrand times its weight).
    pose_ids : array-like of int, shape (M,)
        The poses' candidate indices (their groups are ``pose_ids mod POSE_GROUPS``).
    layout : Layout

    Returns
    -------
    ndarray, shape (layout.n_rows, ...)
        The sum over every pose in row 0 and in each sample group's row (the error samples do not
        enter it), then with each pose group left out (NaN for a group with no pose: left out).
    """
    per_pose = np.asarray(per_pose, dtype=float)
    groups = np.asarray(pose_ids) % layout.n_pose_groups
    by_group = np.zeros((layout.n_pose_groups, *per_pose.shape[1:]))
    np.add.at(by_group, groups, per_pose)
    total = by_group.sum(axis=0)
    absent = (np.bincount(groups, minlength=layout.n_pose_groups) == 0).reshape(-1, *([1] * (per_pose.ndim - 1)))
    left_out = np.where(absent, np.nan, total - by_group)
    return np.concatenate([np.broadcast_to(total, (1 + layout.n_sample_groups, *total.shape)), left_out])


def pose_mean_rows(values: np.ndarray, pose_ids: np.ndarray, layout: Layout = Layout()) -> np.ndarray:
    """The mean over the poses of per-pose values, as replicate rows (:func:`pose_sum_rows`).

    Parameters
    ----------
    values : array-like, shape (M, ...)
        A value at each pose (NaN entries are left out of their mean).
    pose_ids : array-like of int, shape (M,)
        The poses' candidate indices.
    layout : Layout

    Returns
    -------
    ndarray, shape (layout.n_rows, ...)
        The mean over every pose, then with each pose group left out (NaN for an empty group).
    """
    values = np.asarray(values, dtype=float)
    finite = np.isfinite(values)
    sums = pose_sum_rows(np.where(finite, values, 0.0), pose_ids, layout)
    counts = pose_sum_rows(finite.astype(float), pose_ids, layout)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(counts > 0, sums / counts, np.nan)


def pose_share_rows(per_pose: np.ndarray, pose_ids: np.ndarray, layout: Layout = Layout()) -> np.ndarray:
    """Each column's share of the sum over the poses, as replicate rows (:func:`pose_sum_rows`):
    the variance shares, eq. (21)'s percentages.

    Parameters
    ----------
    per_pose : array-like, shape (M, P)
        Each pose's contribution to each column.
    pose_ids : array-like of int, shape (M,)
        The poses' candidate indices.
    layout : Layout

    Returns
    -------
    ndarray, shape (layout.n_rows, P)
        The shares (summing to 1 over the columns) over every pose, then with each pose group left
        out (NaN for an empty group).
    """
    sums = pose_sum_rows(per_pose, pose_ids, layout)
    total = sums.sum(axis=-1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(total > 0, sums / total, np.where(np.isnan(total), np.nan, 0.0))


def jackknife_variances(theta: np.ndarray, layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    """Each source's part of a statistic's jackknife variance (module docstring): the error
    samples' and the poses', which :func:`jackknife_se` adds; what says which source a study's
    precision is waiting for.

    Parameters
    ----------
    theta : ndarray, shape (layout.n_rows,) or (layout.n_rows, S)
        As for :func:`jackknife_se`.
    layout : Layout

    Returns
    -------
    samples, poses : ndarray, shape (S,)
        The two variances, in the statistic's unit squared.
    """
    theta = np.asarray(theta, dtype=float)
    theta = theta.reshape(len(theta), -1)
    return _group_variance(theta[layout.sample_rows])[0], _group_variance(theta[layout.pose_rows])[0]


def proportion_interval(
    rows: np.ndarray, events: int, pairs: int, units: int, layout: Layout, pose_variance: bool = True, level: float = LEVEL
) -> tuple[float, float]:
    """The interval of a share of (sample, pose) pairs (``p_no_assembly``) that holds at small counts.

    A jackknife interval ``p +- t se`` is too narrow when the events are few: a low count gives
    both a low estimate and a small ``se`` (measured: 85 % coverage at about 45 events, its misses
    all on the low side). Here the interval is the exact binomial (Clopper-Pearson) interval on
    the effective number of pairs of a clustered sample (Korn and Graubard 1998): the jackknife
    gives the design effect of the two sources, ``deff = se^2 / (p (1 - p) / pairs)`` (at least
    1: the pairs of a sample, or of a pose, fail together more often than apart), ``n_eff =
    pairs / deff * (z / t)^2`` (``t`` Student's quantile at the jackknife's degrees of freedom:
    the design effect is itself estimated), and the Clopper-Pearson interval of ``p n_eff``
    events in ``n_eff``, whose width follows the share's binomial law rather than the estimate.

    With no event the design effect cannot be estimated: the interval is ``[0, U]``, ``U`` the
    exact (Clopper-Pearson) upper bound ``1 - ((1 - level) / 2) ** (1 / units)`` over ``units``
    independent units, ``min(N, M)`` (a failure could be a property of a pose or of a sample: the
    most clustered case of either source), ``N`` with the poses as the population.

    Parameters
    ----------
    rows : ndarray, shape (layout.n_rows,)
        The share over all pairs and with each group left out (:class:`Layout`).
    events, pairs : int
        The pairs that failed, and all pairs.
    units : int
        The independent units of the bound at no event (above).
    layout : Layout
    pose_variance : bool
        Whether the pose groups' part counts.
    level : float
        The confidence level, in (0, 1).

    Returns
    -------
    low, high : float
        In [0, 1]; NaN when there is no pair.
    """
    if pairs <= 0:
        return float("nan"), float("nan")
    if events <= 0:
        return 0.0, float(1.0 - ((1.0 - level) / 2.0) ** (1.0 / max(int(units), 1)))
    p = events / pairs
    se, df = (float(v[0]) for v in jackknife_se(rows, layout, pose_variance))
    binomial = p * (1.0 - p) / pairs
    deff = max(1.0, se * se / binomial) if np.isfinite(se) and binomial > 0 else 1.0
    z, t = (float(t_half_width(1.0, d, level)) for d in (np.inf, df if np.isfinite(df) else np.inf))
    n_eff = pairs / deff * (z / t) ** 2  # Korn and Graubard (1998): the design effect's own sampling
    return binomial_interval(p * n_eff, n_eff, level)


def binomial_interval(events: float, trials: float, level: float = LEVEL) -> tuple[float, float]:
    """The exact (Clopper-Pearson) interval of a share of ``events`` in ``trials`` independent
    trials: the Beta quantiles ``B(tail; x, n - x + 1)`` and ``B(1 - tail; x + 1, n - x)``, 0 and
    1 at the ends (``x = 0``, ``x = n``); fractional counts as an effective sample gives them
    (:func:`proportion_interval`).

    Parameters
    ----------
    events, trials : float
        ``0 <= events <= trials``, ``trials > 0``.
    level : float
        The confidence level, in (0, 1).

    Returns
    -------
    low, high : float
        In [0, 1].
    """
    if not (trials > 0 and 0 <= events <= trials):
        raise ValueError(f"The 'events' and 'trials' arguments must satisfy 0 <= events <= trials, trials > 0; got {events!r} and {trials!r}")
    from scipy import special  # imported where used (the quantile functions alone: scipy.stats costs a second)

    tail = (1.0 - level) / 2.0
    low = special.betaincinv(events, trials - events + 1.0, tail) if events > 0 else 0.0  # Beta(a, b).ppf(q)
    high = special.betaincinv(events + 1.0, trials - events, 1.0 - tail) if events < trials else 1.0
    return float(low), float(high)


def t_half_width(se: "np.ndarray | float", df: "np.ndarray | float", level: float = LEVEL) -> np.ndarray:
    """The half-width ``t * se`` of a ``level`` interval.

    Parameters
    ----------
    se : array-like
        Standard errors, in the statistic's unit.
    df : array-like
        Their degrees of freedom (Student's t; infinite: the normal quantile).
    level : float
        The confidence level, in (0, 1).

    Returns
    -------
    ndarray
        The half-widths, in the statistic's unit (NaN where ``se`` or ``df`` is).
    """
    df = np.asarray(df, dtype=float)
    from scipy import special  # imported where used: a command that only reads runs loads this module, not scipy

    return special.stdtrit(np.where(np.isfinite(df) | np.isnan(df), df, 1e12), 0.5 + level / 2) * np.asarray(se, dtype=float)


def jackknife_interval(theta: np.ndarray, layout: Layout, pose_variance: bool = True, level: float = LEVEL) -> tuple:
    """The interval of statistics from their leave-one-group-out values.

    Parameters
    ----------
    theta : ndarray, shape (layout.n_rows,) or (layout.n_rows, S)
        Row 0 the estimates, the others their leave-one-group-out values (NaN for an empty
        group: left out).
    layout : Layout
        Which rows are which.
    pose_variance : bool
        Whether the pose groups' part counts (False when the poses are the population).
    level : float
        The confidence level, in (0, 1).

    Returns
    -------
    low, high, se : ndarray, shape (S,)
        The ``level`` interval ``estimate +- t se`` and the standard error
        (:func:`jackknife_se`; module docstring); NaN where the standard error is; floats
        for a 1-D ``theta``.
    """
    theta = np.asarray(theta, dtype=float)
    squeeze = theta.ndim == 1
    est = theta.reshape(len(theta), -1)[0]
    se, df = jackknife_se(theta, layout, pose_variance)
    half = t_half_width(se, df, level)
    low, high = est - half, est + half
    return (low[0], high[0], se[0]) if squeeze else (low, high, se)


def paired_interval(theta_a: np.ndarray, theta_b: np.ndarray, layout: Layout, pose_variance: bool = True, level: float = LEVEL) -> tuple:
    """The interval of the paired difference ``a - b`` of two studies that share their random
    streams and their groups (the same samples, the same candidate poses).

    Parameters
    ----------
    theta_a, theta_b : ndarray, shape (layout.n_rows,) or (layout.n_rows, S)
        The two studies' statistics and leave-one-group-out values (:attr:`ToleranceStudy.replicates`).
    layout : Layout
        Which rows are which.
    pose_variance : bool
        Whether the pose groups' part counts.
    level : float
        The confidence level, in (0, 1).

    Returns
    -------
    low, high, se : ndarray or float
        The interval and standard error of the difference: the jackknife of the row-wise
        differences (:func:`jackknife_interval`).
    """
    return jackknife_interval(np.asarray(theta_a, dtype=float) - np.asarray(theta_b, dtype=float), layout, pose_variance, level)


def volume_rows(sample: "WorkspaceSample", layout: Layout = Layout()) -> np.ndarray:
    """A sampled workspace's volume estimate as replicate rows of the intervals (:class:`Layout`):
    the box volume times the reached fraction of the candidates, over all of them and with
    each candidate group (``index mod POSE_GROUPS``: a randomized-QMC replicate with Sobol
    candidates) left out; NaN rows for a task or a grid (a task is not a sample of a
    volume, a grid's points are not replicates), shape ``(layout.n_rows,)``.

    Two designs scored on the same candidates (:meth:`~ucr3core.Workspace.candidates`) have rows
    whose differences are paired exactly (:func:`paired_interval`).

    Parameters
    ----------
    sample : WorkspaceSample
        The reached poses of a workspace (:meth:`~ucr3core.Workspace.sample`), with their
        candidate indices and the candidates' box volume (mm for z_E, q1, q2 unitless).
    layout : Layout
        The groups of the intervals.

    Returns
    -------
    ndarray, shape (layout.n_rows,)
        The volume over all candidates, then with each group left out (the sample groups'
        rows equal the first: the volume has no error samples).
    """
    if not np.isfinite(sample.box_volume) or sample.n_candidates < 1:
        return np.full(layout.n_rows, np.nan)
    H = layout.n_pose_groups
    tried = np.bincount(np.arange(sample.n_candidates) % H, minlength=H)
    reached = np.bincount(sample.index % H, minlength=H)[:H]
    fraction = len(sample) / sample.n_candidates
    with np.errstate(divide="ignore", invalid="ignore"):
        left_out = np.where((tried > 0) & (tried < sample.n_candidates), (len(sample) - reached) / (sample.n_candidates - tried), np.nan)
    return sample.box_volume * np.r_[np.full(1 + layout.n_sample_groups, fraction), left_out]
