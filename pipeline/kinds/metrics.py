"""The metric rows that several run kinds report, one meaning each: each kind lists them in its
``metrics`` beside its own (:class:`~pipeline.io.units.MetricRow`), and the lookups here read
every registered kind's rows, so that a kind added outside this package needs no other file.

``python -m pipeline.kinds.metrics`` prints the table of ``docs/tracking.md``.
"""

from collections.abc import Sequence

from ..io.units import CI, COUNT, PARAMETER, PERCENT, TEXT, MetricRow, Unit, interval_of

#: Reported by tolerance, sensitivity (the shipped kinds).
PERCENTAGES = MetricRow(
    "percentage_<parameter>",
    rf"percentage_{PARAMETER}{CI}",
    PERCENT,
    "the paper's sensitivity percentage, eq. (21), over the run's poses (`sensitivity.definition` in a sensitivity run), with its "
    "interval over the sampling of the poses",
)
#: Reported by tolerance, sensitivity, calibration, design (the shipped kinds).
N_POSES = MetricRow(
    "n_poses",
    r"n_poses",
    COUNT,
    "poses the run used: scored (tolerance, design), integrated (sensitivity), fitted (calibration)",
)
#: Reported by tolerance, sensitivity, design (the shipped kinds).
REACH = MetricRow(
    "n_candidates, n_poses_unreachable",
    r"n_candidates|n_poses_unreachable",
    COUNT,
    "candidate poses tried (or task poses); task poses the design cannot reach",
)
#: Reported by tolerance, sensitivity, design (the shipped kinds).
VOLUME = MetricRow(
    "volume",
    rf"volume{CI}",
    Unit("mm"),
    "workspace volume in (z_E, q1, q2), mm (q1, q2 are dimensionless quaternion components): the box times the reached fraction "
    "of the candidates, with its interval (the jackknife over the candidate groups; none for a task)",
)
#: Reported by tolerance, sensitivity, calibration, design (the shipped kinds).
NOTES = MetricRow("notes", r"notes", TEXT, "what a reader of the results must know, one line each")


def metric_rows(kinds: Sequence | None = None) -> list:
    """``(row, kinds that report it)`` of every row of ``kinds`` (default: every registered kind),
    each once, in the registry's order."""
    from . import registry

    kinds = registry.all_kinds() if kinds is None else kinds
    rows: dict = {}
    for kind in kinds:
        for row in getattr(kind, "metrics", ()):
            rows.setdefault(id(row), (row, []))[1].append(kind.name)
    return list(rows.values())


def metric_of(name: str, kinds: Sequence | None = None) -> MetricRow | None:
    """The row that defines the metric ``name`` among the rows of ``kinds`` (default: every
    registered kind), or None (``tests/test_units.py`` keeps it the only one)."""
    return next((row for row, _ in metric_rows(kinds) if row.matches(name)), None)


def has_interval(name: str, kinds: Sequence | None = None) -> bool:
    """Whether the metric ``name`` is reported with a 95 % interval (``<name>_ci_low``, ``<name>_ci_high``)."""
    return metric_of(interval_of(name)[0], kinds) is not None


def markdown_table(kinds: Sequence | None = None) -> str:
    """The rows of every registered kind as the markdown table of ``docs/tracking.md``
    (``python -m pipeline.kinds.metrics`` prints it)."""

    def unit(u: Unit) -> str:
        text = u.label or u.docs
        return f"{text} (x {u.scale:g} of the stored value)" if u.scale != 1 else text

    lines = ["| metrics | kind | unit | what |", "|---|---|---|---|"]
    for m, names in metric_rows(kinds):
        why = f" (no interval: {m.no_interval})" if m.no_interval else ""
        lines.append(f"| `{m.names}` | {', '.join(names)} | {unit(m.unit)} | {m.what}{why} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown_table())
