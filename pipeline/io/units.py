"""Units of the metrics and history fields a run reports, and the shape of a metric's row
(:class:`MetricRow`); the rows themselves are the run kinds' (``kind.metrics``,
:mod:`pipeline.kinds.metrics`).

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
CI = r"(?:_ci_low|_ci_high)?"


@dataclass(frozen=True)
class MetricRow:
    """One metric name (or family of names) a run's table reports, with its one meaning.

    Attributes
    ----------
    names : str
        As the docs list it, e.g. ``"share_<parameter>"``.
    pattern : str
        A regular expression of the whole names.
    unit : Unit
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
    what: str
    no_interval: str = ""

    def matches(self, name: str) -> bool:
        return re.fullmatch(self.pattern, name) is not None

    @property
    def rule(self) -> tuple[str, Unit]:
        """``(pattern, unit)``, as :func:`unit_of` takes its rules."""
        return self.pattern, self.unit


def parameter_of(name: str) -> str | None:
    """The parameter a per-parameter metric is of (``share_L_m`` -> ``L_m``), or None."""
    match = re.fullmatch(rf"(?:share|percentage|sobol_total|sobol_first|tol)_({PARAMETER})", name)
    return match.group(1) if match else None


#: The units of history fields and of names no kind's metric row defines: (pattern, unit),
#: first match wins; the patterns match whole names. A kind's rows and the units of its own
#: fields (``kind.metrics``, ``kind.units``: :func:`rules_of`) come before these.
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


def rules_of(kind) -> tuple[tuple[str, Unit], ...]:
    """The unit rules of a run kind (:mod:`pipeline.kinds`): its metric rows' (``kind.metrics``),
    then its own fields' (``kind.units``)."""
    return (*(m.rule for m in getattr(kind, "metrics", ())), *getattr(kind, "units", ()))


def run_unit_rules(kind, folders) -> tuple:
    """Unit rules that the runs' own configs decide (``kind.units_of_config``: a design's
    statistic in mm or deg, by its ``design.metric``), when every run in ``folders`` (their run
    folders) agrees; none otherwise, or for a kind without them."""
    import pathlib

    from .jsonio import read_json

    of = getattr(kind, "units_of_config", None)
    if of is None:
        return ()
    found = set()
    for folder in folders:
        config = read_json(pathlib.Path(folder) / "config.json")
        found.add(of(config.get("config") or {}) if isinstance(config, dict) else ())
    return next(iter(found)) if len(found) == 1 else ()


def unit_of(name: str, rules: tuple[tuple[str, Unit], ...] = ()) -> Unit:
    """The :class:`Unit` of a metric or history field (``RATIO`` if unknown): the first of
    ``rules`` (a kind's, :func:`rules_of`) whose pattern matches the whole name, else of the
    shared rules."""
    for pattern, unit in (*rules, *_RULES):
        if re.fullmatch(pattern, name):
            return unit
    return RATIO
