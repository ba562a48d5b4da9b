"""The unit of every metric and history field a run reports, in one table.

Values are stored as the core computes them (mm, degrees, fractions); a
:class:`Unit` says how to show them: ``scale`` multiplies the stored value
(``100`` turns a fraction into %), ``label`` is what an axis shows.
"""

import re
from dataclasses import dataclass


@dataclass(frozen=True)
class Unit:
    """How to show a value: ``shown = scale * stored``, in ``label``; ``docs``: what the docs call
    a unit with no label (a count, text, a cost of no unit)."""

    label: str
    scale: float = 1.0
    docs: str = ""

    def axis(self, name: str) -> str:
        """An axis label: ``name / unit`` (or just the name for counts)."""
        return f"{name} / {self.label}" if self.label else name


MM = Unit("mm")
DEG = Unit("deg")
PERCENT = Unit("%", 100.0)
COUNT = Unit("", docs="count")
RATIO = Unit("1")
NONE = Unit("", docs="none")
TEXT = Unit("", docs="text")
#: A design's statistic: in the unit of its ``design.metric``.
STATISTIC = Unit("mm (deg for an orientation metric)")

#: A parameter's name in a metric name (``share_<parameter>``).
PARAMETER = r"(?:[Aa][123]_[xyz]|r[123]|L_m|L_OE)"
#: The bounds of a statistic's interval, as a metric name ends.
_CI = r"(?:_ci_low|_ci_high)?"


@dataclass(frozen=True)
class Metric:
    """One metric name (or family of names) a run's table reports, with its one meaning.

    Attributes
    ----------
    names : str
        As the docs list it, e.g. ``"share_<parameter>"``.
    pattern : str
        A regular expression of the whole names.
    unit : Unit
    kinds : tuple of str
        The run kinds that report it.
    what : str
        What it is (one meaning, whatever kind reports it).
    no_interval : str
        For a number a table or a comparison shows without a 95 % interval (``<name>_ci_low``,
        ``<name>_ci_high``): why it has none, and so why it is not read as a comparison of
        designs (``tests/test_units.py``: every column ``ucr3 compare`` plots or lists has an
        interval or this).
    """

    names: str
    pattern: str
    unit: Unit
    kinds: tuple
    what: str
    no_interval: str = ""

    def matches(self, name: str) -> bool:
        return re.fullmatch(self.pattern, name) is not None


#: Every metric of the built-in kinds, one meaning per name (``tests/test_units.py`` runs each
#: kind and checks that every metric it reports matches exactly one row, of its kind); the
#: table of ``docs/tracking.md`` is :func:`markdown_table` of it.
METRICS: tuple[Metric, ...] = (
    Metric(
        "position_mean, position_std, position_rms, position_p50, position_p95, position_p99",
        rf"position_(?:mean|std|rms|p50|p95|p99){_CI}",
        MM,
        ("tolerance",),
        "end-effector position error over the workspace (all (sample, pose) pairs that assemble), each with its 95 % "
        "interval `<statistic>_ci_low`, `<statistic>_ci_high` (`docs/statistics.md`)",
    ),
    Metric(
        "orientation_mean, orientation_std, orientation_rms, orientation_p50, orientation_p95, orientation_p99",
        rf"orientation_(?:mean|std|rms|p50|p95|p99){_CI}",
        DEG,
        ("tolerance",),
        "orientation error angle over the workspace, with intervals likewise",
    ),
    *(
        Metric(
            f"{magnitude}_max",
            f"{magnitude}_max",
            unit,
            ("tolerance",),
            f"the largest sampled {what} (not in the default columns nor the comparisons)",
            no_interval="the largest value of the sample, not a statistic of the population: it grows with n_poses and n_samples "
            "(22.5 mm at 256 poses, 25.6 mm at 4096)",
        )
        for magnitude, unit, what in (("position", MM, "position error"), ("orientation", DEG, "orientation error angle"))
    ),
    Metric("p_no_assembly", rf"p_no_assembly{_CI}", PERCENT, ("tolerance",), "pairs (sample, pose) whose robot does not assemble, with its interval"),
    Metric(
        "continuation_fraction",
        r"continuation_fraction",
        PERCENT,
        ("tolerance",),
        "pairs solved by the continuation (not Newton's fast path)",
        no_interval="what the solver did, not a property of the design",
    ),
    Metric(
        "share_<parameter>",
        rf"share_{PARAMETER}{_CI}",
        PERCENT,
        ("tolerance",),
        "the parameter's share of the position error variance (linear model, Monte Carlo poses), with its interval over the sampling of the poses",
    ),
    Metric(
        "percentage_<parameter>",
        rf"percentage_{PARAMETER}{_CI}",
        PERCENT,
        ("tolerance", "sensitivity"),
        "the paper's sensitivity percentage, eq. (21), over the run's poses (`sensitivity.definition` in a sensitivity run), with its "
        "interval over the sampling of the poses",
    ),
    Metric(
        "sobol_total_<parameter>, sobol_first_<parameter>",
        rf"sobol_(?:total|first)_{PARAMETER}{_CI}",
        PERCENT,
        ("tolerance",),
        "total and first-order Sobol index of the position error (with `sobol_samples`), with their bootstrap intervals",
    ),
    Metric(
        "stop_half_width_reached",
        r"stop_half_width_reached",
        PERCENT,
        ("tolerance",),
        "the relative half-width of `stop_metric`'s interval at the end",
    ),
    Metric(
        "stopped_early, stop_met", r"stopped_early|stop_met", COUNT, ("tolerance",), "whether the study stopped at its target half-width; whether it met it"
    ),
    Metric(
        "stop_level",
        r"stop_level",
        PERCENT,
        ("tolerance",),
        "the confidence level of every interval of a study run to a precision: 1 - 0.05 / K over its K checks (`docs/statistics.md`, section 5)",
    ),
    Metric(
        "n_poses",
        r"n_poses",
        COUNT,
        ("tolerance", "sensitivity", "calibration", "design"),
        "poses the run used: scored (tolerance, design), integrated (sensitivity), fitted (calibration)",
    ),
    Metric(
        "n_candidates, n_poses_unreachable",
        r"n_candidates|n_poses_unreachable",
        COUNT,
        ("tolerance", "sensitivity", "design"),
        "candidate poses tried (or task poses); task poses the design cannot reach",
    ),
    Metric(
        "n_samples, n_failed, n_no_assembly, n_solver_failures",
        r"n_samples|n_failed|n_no_assembly|n_solver_failures",
        COUNT,
        ("tolerance",),
        "Monte Carlo samples; pairs that failed, that do not assemble, whose solver failed",
        no_interval="counts of this run's pairs, which grow with its size; p_no_assembly is the rate, with its interval",
    ),
    Metric(
        "ratio_x, ratio_y, ratio_z, ratio_q1, ratio_q2, ratio_q3",
        rf"ratio_(?:x|y|z|q1|q2|q3){_CI}",
        RATIO,
        ("tolerance",),
        "Monte Carlo over linear-model standard deviation, per component, averaged over the poses, with its interval (the error "
        "samples' part, an upper bound, and the pose sampling's)",
    ),
    Metric(
        "volume",
        rf"volume{_CI}",
        Unit("mm (z_E, q1, q2): q1, q2 unitless"),
        ("tolerance", "sensitivity", "design"),
        "workspace volume in (z_E, q1, q2): the box times the reached fraction of the candidates, with its interval (the jackknife "
        "over the candidate groups; none for a task)",
    ),
    Metric(
        "mean_eq19_std",
        rf"mean_eq19_std{_CI}",
        Unit("mm (eq. 19 total)"),
        ("sensitivity",),
        "eq. (19) total standard deviation, mean over the poses, with its interval over their sampling",
    ),
    Metric(
        "max_eq19_std",
        r"max_eq19_std",
        Unit("mm (eq. 19 total)"),
        ("sensitivity",),
        "eq. (19) total standard deviation, largest over the poses",
        no_interval="the largest value of the sample of poses, not a statistic of the population",
    ),
    Metric(
        "top_parameter",
        r"top_parameter",
        TEXT,
        ("sensitivity",),
        "the parameter with the largest eq. (21) percentage",
        no_interval="a name; its percentage has the interval",
    ),
    Metric(
        "fit_rms_position, fit_max_position",
        r"fit_(?:rms|max)_position",
        MM,
        ("calibration",),
        "position error of the calibrated model at the fitted poses (tracker: RMS distance of the fitted target points)",
    ),
    Metric(
        "before_rms_position, after_rms_position, before_max_position, after_max_position",
        r"(?:before|after)_(?:rms|max)_position",
        MM,
        ("calibration",),
        "position error at the held-out poses of the nominal model and of the calibrated one (tracker: distance of the held-out target points)",
        no_interval="one robot's error at its own held-out poses, with their measurement noise: not yet a prediction over the workspace with an interval",
    ),
    Metric(
        "fit_rms_orientation, before_rms_orientation, after_rms_orientation, ..._max_orientation",
        r"(?:fit|before|after)_(?:rms|max)_orientation",
        DEG,
        ("calibration",),
        "orientation error at the fitted and held-out poses (tracker: of the 6-DOF probes' readings, RMS)",
    ),
    Metric(
        "fit_n_failed, before_n_failed, after_n_failed",
        r"(?:fit|before|after)_n_failed",
        COUNT,
        ("calibration",),
        "fitted and held-out poses at which the model does not assemble (left out of the errors)",
    ),
    Metric(
        "error_rms_before, error_rms_after",
        r"error_rms_(?:before|after)",
        MM,
        ("calibration",),
        "RMS of the identifiable part of the true parameter errors, before and after (simulated measurements)",
        no_interval="known exactly for a simulated robot (its true errors), one robot",
    ),
    Metric(
        "iterations, converged",
        r"iterations|converged",
        COUNT,
        ("calibration",),
        "iterations taken; whether the method converged",
        no_interval="what the solver did, not an estimate",
    ),
    Metric(
        "rank",
        r"rank",
        COUNT,
        ("calibration",),
        "rank of the identification Jacobian (column-normalised)",
        no_interval="a property of the poses, not an estimate",
    ),
    Metric(
        "rank_deficit, trustworthy",
        r"rank_deficit|trustworthy",
        COUNT,
        ("calibration",),
        "how far the rank falls short of what the measurements can identify at best (21 from end-effector poses); "
        "converged with no deficit (else `ucr3 calibrate` exits 1)",
    ),
    Metric("method, message", r"method|message", TEXT, ("calibration",), "the method that ran; what it said when it stopped"),
    Metric("n_validation", r"n_validation", COUNT, ("calibration",), "held-out poses"),
    Metric("registration_distance_mm", r"registration_distance_mm", MM, ("calibration",), "distance from the tracker to the identified base origin"),
    Metric("registration_angle_deg", r"registration_angle_deg", DEG, ("calibration",), "rotation angle of the identified tracker-to-base registration"),
    Metric(
        "n_targets, n_probes, n_observations",
        r"n_targets|n_probes|n_observations",
        COUNT,
        ("calibration",),
        "targets on the platform; those of them that are 6-DOF probes; target observations fitted",
    ),
    Metric(
        "cost, uniform_cost, linear_cost, reference_cost",
        rf"(?:uniform_|linear_|reference_)?cost{_CI}",
        NONE,
        ("design",),
        "cost of the design, of Table 1 scaled uniformly to meet the same target, of the linear step alone, of the reference; 1 is one "
        "parameter at its reference tolerance (`docs/design.md`), with the intervals the Monte Carlo's carries",
    ),
    Metric("achieved", rf"achieved{_CI}", STATISTIC, ("design",), "the design's statistic (`design.metric`) with its 95 % interval"),
    Metric(
        "upper_bound, linear_upper_bound, uniform_upper_bound, target",
        r"upper_bound|linear_upper_bound|uniform_upper_bound|target",
        STATISTIC,
        ("design",),
        "the design statistic's one-sided upper confidence bound at `design.confidence`, the same bound of the linear step and of the "
        "uniform design, the target",
        no_interval="a confidence bound is itself the end of an interval (of `achieved`); the target is set",
    ),
    Metric("tol_<parameter>", rf"tol_{PARAMETER}", MM, ("design",), "the designed tolerance of each of the 23 parameters"),
    Metric(
        "meets_target, uniform_scale, confidence",
        r"meets_target|uniform_scale|confidence",
        COUNT,
        ("design",),
        "whether the upper bound is at most the target; the factor on the reference of the uniform design; the one-sided confidence",
        no_interval="a verdict from the upper bound; a factor and a level the design sets",
    ),
    Metric("notes", r"notes", TEXT, ("tolerance", "sensitivity", "calibration", "design"), "what a reader of the results must know, one line each"),
)


def has_interval(name: str) -> bool:
    """Whether the metric ``name`` is reported with a 95 % interval (``<name>_ci_low``, ``<name>_ci_high``)."""
    return metric_of(f"{name}{CI_SUFFIXES[0]}") is not None


def metric_of(name: str) -> Metric | None:
    """The row of :data:`METRICS` that defines ``name`` (the first; the test keeps it the only one), or None."""
    return next((m for m in METRICS if m.matches(name)), None)


def parameter_of(name: str) -> str | None:
    """The parameter a per-parameter metric is of (``share_L_m`` -> ``L_m``), or None."""
    match = re.fullmatch(rf"(?:share|percentage|sobol_total|sobol_first|tol)_({PARAMETER})", name)
    return match.group(1) if match else None


def markdown_table() -> str:
    """:data:`METRICS` as the markdown table of ``docs/tracking.md``
    (``python -m pipeline.io.units`` prints it)."""

    def unit(u: Unit) -> str:
        text = u.label or u.docs
        return f"{text} (x {u.scale:g} of the stored value)" if u.scale != 1 else text

    lines = ["| metrics | kind | unit | what |", "|---|---|---|---|"]
    why = lambda m: f" (no interval: {m.no_interval})" if m.no_interval else ""  # noqa: E731
    lines += [f"| `{m.names}` | {', '.join(m.kinds)} | {unit(m.unit)} | {m.what}{why(m)} |" for m in METRICS]
    return "\n".join(lines)


#: The units of history fields and of names no row of :data:`METRICS` defines: (pattern, unit),
#: first match wins; the patterns match whole names. A kind adds the units of its own fields
#: (``kind.units``, :mod:`pipeline.kinds`), which come after :data:`METRICS` and before these.
_RULES: tuple[tuple[str, Unit], ...] = (
    (r"(share|paper|percentage|sobol_first|sobol_total|percentages)(_.*)?", PERCENT),
    (r"(p_no_assembly|continuation_fraction)(_ci_low|_ci_high)?", PERCENT),
    (r"(ratio|kappa|cond).*|.*_ratio", RATIO),
    (r"(.*_)?n_.*|iterations|rank|rank_deficit|converged|trustworthy|stopped_early|stop_met", COUNT),
    (r".*orientation.*|.*_angle.*|.*_deg", DEG),
    (r".*position.*|error_rms_.*|fold_s|.*_mm|residual_norm|step_norm|d[EA]_.*", MM),
)


#: The suffixes of the bounds of a statistic's 95 % interval (``position_p95_ci_low``).
CI_SUFFIXES = ("_ci_low", "_ci_high")


def interval_of(name: str) -> tuple[str, str]:
    """The names of the bounds of the interval of the statistic ``name``."""
    return f"{name}{CI_SUFFIXES[0]}", f"{name}{CI_SUFFIXES[1]}"


def unit_of(name: str, rules: tuple[tuple[str, Unit], ...] = ()) -> Unit:
    """The :class:`Unit` of a metric or history field (``RATIO`` if unknown): its row of
    :data:`METRICS`, else the first of ``rules`` (a kind's own, ``kind.units``) whose pattern
    matches the whole name, else of the shared rules."""
    metric = metric_of(name)
    if metric is not None:
        return metric.unit
    for pattern, unit in (*rules, *_RULES):
        if re.fullmatch(pattern, name):
            return unit
    return RATIO


if __name__ == "__main__":
    print(markdown_table())
