"""One name, one meaning: every metric a run of each kind reports is defined by exactly one row
among the rows the registered kinds declare (``kind.metrics``), a row of its kind, and
``docs/tracking.md`` shows that table."""

import pathlib

import numpy as np
import pytest

from pipeline.config import load_campaign
from pipeline.io.units import parameter_of
from pipeline.kinds import get, registry
from pipeline.kinds.metrics import has_interval, markdown_table, metric_of, metric_rows

ROOT = pathlib.Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "experiments"
#: Smaller runs of the shipped campaigns (the same metrics), and variants that add metrics:
#: Sobol indices, a precision target, a 6-DOF probe.
SMALLER = {
    "tolerance_sweep.toml": [
        *("tolerance.n_samples=200", "workspace.n_poses=32", "tolerance.sobol_samples=64", "tolerance.sobol_poses=4"),
        "tolerance.stop_half_width=0.5",
    ],
    "tolerance_design.toml": ["tolerance.n_samples=200", "workspace.n_poses=32", "design.max_iter=2"],
    "eta_scales.toml": ["workspace.n_poses=64"],
    "paper_sensitivity.toml": ["workspace.n_poses=64"],
}


@pytest.fixture(scope="module")
def reported(tmp_path_factory):
    """``{(kind, metric name)}`` of one run of each kind of each shipped campaign, and of a
    tracker calibration with a 6-DOF probe."""
    from pipeline.io.simulate import simulate_tracker_file

    probe = simulate_tracker_file(tmp_path_factory.mktemp("probe") / "probe.csv", n_probes=1)
    config = tmp_path_factory.mktemp("cfg") / "probe.toml"
    config.write_text((EXPERIMENTS / "tracker_calibration.toml").read_text().replace('"data/tracker_measurements.csv"', f'"{probe}"'))
    names = set()
    for path in [*sorted(EXPERIMENTS.glob("*.toml")), config]:
        seen = set()
        for spec in load_campaign(path, SMALLER.get(path.name)).runs():
            if spec.config.kind in seen:
                continue
            seen.add(spec.config.kind)
            out = get(spec.config.kind).run(spec, np.random.default_rng(spec.seed_sequence()))
            names |= {(spec.config.kind, name) for name in out.metrics}
    return names


def test_every_metric_of_every_kind_has_one_definition_of_its_kind(reported):
    assert {kind for kind, _ in reported} == set(registry.KINDS)  # every shipped kind ran
    problems = []
    rows_of = {id(row): kinds for row, kinds in metric_rows()}
    for kind, name in sorted(reported):
        rows = [m for m, _ in metric_rows() if m.matches(name)]
        if len(rows) != 1:
            problems.append(f"{kind} {name}: {len(rows)} definitions ({[m.names for m in rows]})")
        elif rows[0] not in get(kind).metrics:
            problems.append(f"{kind} {name}: defined for {rows_of[id(rows[0])]} only")
    assert not problems, "\n".join(problems)
    # and no row names a kind that does not report it (a definition of nothing); notes are written only when there is
    # something to say
    unused = [(m.names, k) for m, kinds in metric_rows() for k in kinds if m.names != "notes" and not any(kk == k and m.matches(n) for kk, n in reported)]
    assert not unused, unused


def test_the_eq21_percentages_and_the_variance_shares_have_distinct_names(reported):
    """The collision of the first pass: share_<p> held eq. (21) percentages in sensitivity runs
    and variance shares in tolerance runs."""
    assert ("sensitivity", "percentage_L_m") in reported and ("tolerance", "percentage_L_m") in reported
    assert ("tolerance", "share_L_m") in reported and ("sensitivity", "share_L_m") not in reported
    assert metric_of("share_L_m") is not metric_of("percentage_L_m")
    assert parameter_of("percentage_A2_y") == "A2_y" and parameter_of("share_r1_ci_low") is None
    assert registry.unit_of("share_r1").scale == 100 and registry.unit_of("tol_r1").label == "mm"


def test_the_docs_metrics_table_is_generated_from_the_code():
    """docs/tracking.md holds markdown_table() (``python -m pipeline.kinds.metrics``) verbatim."""
    text = (ROOT / "docs" / "tracking.md").read_text()
    assert markdown_table() in text, "docs/tracking.md: regenerate the metrics table with python -m pipeline.kinds.metrics"


def test_every_number_a_comparison_shows_has_an_interval_or_says_why_not():
    """Issue 37: each column ``ucr3 compare`` plots (a kind's plots and default metric) or lists
    (a kind's default columns) is reported with ``_ci_low``/``_ci_high``, or its row of the units
    table says why it has none; the sample maxima are in neither."""
    problems = []
    for kind in registry.all_kinds():
        shown = {*kind.columns, *([kind.default_metric] if kind.default_metric else []), *(c for p in kind.plots for c in p.columns)}
        for name in sorted(shown):
            row = metric_of(name)
            if row is None:
                problems.append(f"{kind.name} {name}: no row")
            elif not has_interval(name) and not row.no_interval:
                problems.append(f"{kind.name} {name}: no interval and no reason")
            elif has_interval(name) and row.no_interval:
                problems.append(f"{kind.name} {name}: an interval and a reason for none")
    assert not problems, problems
    tolerance = registry.get("tolerance")
    maxima = {"position_max", "orientation_max"}
    assert not maxima & {*tolerance.columns, *(c for p in tolerance.plots for c in p.columns)}
    assert all(metric_of(m).no_interval for m in maxima) and not any(has_interval(m) for m in maxima)
    assert has_interval("volume") and has_interval("percentage_L_m") and has_interval("mean_eq19_std") and has_interval("ratio_z")


def test_a_designs_statistic_is_shown_in_its_metrics_unit(tmp_path):
    """``ucr3 table`` and ``ucr3 compare`` label a design's ``achieved`` (and its bounds) in the
    unit of the runs' ``design.metric`` when they all agree, not "mm (deg for an orientation
    metric)"; runs that disagree keep the general label."""
    import json

    from pipeline.io.units import run_unit_rules, unit_of
    from pipeline.kinds import registry

    design = registry.get("design")
    folders = []
    for k, metric in enumerate(["orientation_p95", "orientation_rms", "position_p95"]):
        folder = tmp_path / f"run{k}"
        folder.mkdir()
        (folder / "config.json").write_text(json.dumps({"config": {"design": {"metric": metric}}}))
        folders.append(folder)
    assert unit_of("achieved_ci_high", run_unit_rules(design, folders[:2])).label == "deg"
    assert unit_of("upper_bound", run_unit_rules(design, folders[2:])).label == "mm"
    assert run_unit_rules(design, folders) == ()  # mixed: the kind's own rule
    assert run_unit_rules(registry.get("tolerance"), folders) == ()
