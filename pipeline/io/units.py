"""The unit of every metric and history field a run reports, in one table.

Values are stored as the core computes them (mm, degrees, fractions); a
:class:`Unit` says how to show them: ``scale`` multiplies the stored value
(``100`` turns a fraction into %), ``label`` is what an axis shows.
"""

import re
from dataclasses import dataclass


@dataclass(frozen=True)
class Unit:
    """How to show a value: ``shown = scale * stored``, in ``label``."""

    label: str
    scale: float = 1.0

    def axis(self, name: str) -> str:
        """An axis label: ``name / unit`` (or just the name for counts)."""
        return f"{name} / {self.label}" if self.label else name


MM = Unit("mm")
DEG = Unit("deg")
PERCENT = Unit("%", 100.0)
COUNT = Unit("")
RATIO = Unit("1")

#: (pattern, unit), first match wins; the patterns match whole names. A kind adds the units
#: of its own names (``kind.units``, :mod:`pipeline.kinds`), which come first.
_RULES: tuple[tuple[str, Unit], ...] = (
    (r"(share|paper|sobol_first|sobol_total|percentages)(_.*)?", PERCENT),
    (r"(p_no_assembly|continuation_fraction)(_ci_low|_ci_high)?", PERCENT),
    (r"stop_half_width_reached", PERCENT),
    (r"volume", Unit("mm (z_E, q1, q2): q1, q2 unitless")),
    (r"(mean|max)_eq19_std", Unit("mm (eq. 19 total)")),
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
    """The :class:`Unit` of a metric or history field (``RATIO`` if unknown): the first of
    ``rules`` (a kind's own, ``kind.units``) whose pattern matches the whole name, else of the
    shared table."""
    for pattern, unit in (*rules, *_RULES):
        if re.fullmatch(pattern, name):
            return unit
    return RATIO
