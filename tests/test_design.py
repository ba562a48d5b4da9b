"""The design kind's core, ``ucr3core.design.search``, and the kind itself."""

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.config import ConfigError, load_campaign
from pipeline.tracking.rrd import blueprint_views, views_without_data
from tests.factory import write
from ucr3core import PARAM_NAMES, Geometry, Workspace
from ucr3core.design.costs import PARAM_GROUPS, CostModel, ProcessTable, lagrange_tolerances
from ucr3core.design.linear import LinearModel
from ucr3core.design.search import design_tolerances
from ucr3core.uncertainty.error_rows import max_percentile_rows

#: A process table whose tightest processes meet a 0.5 mm p95 target (Table 1 gives about 5 mm).
PROCESSES = {
    "lengths": [("turned", 0.05, 1.0), ("ground", 0.01, 3.0), ("lapped", 0.002, 10.0)],
    "stroke": [("rolled screw", 0.02, 1.0), ("ground screw", 0.005, 4.0), ("calibrated screw", 0.001, 12.0)],
    "platform_joints": [("milled", 0.05, 1.0), ("jig bored", 0.01, 2.5), ("ground", 0.003, 6.0), ("lapped", 0.001, 15.0)],
    "base_joints": [("milled", 0.05, 1.0), ("jig bored", 0.01, 2.5), ("ground", 0.003, 6.0), ("lapped", 0.001, 15.0)],
}


@pytest.fixture(scope="module")
def workspace():
    geometry = Geometry.paper(1.36)
    sample = Workspace().sample(geometry, 32, rng=np.random.default_rng(4))
    return geometry, sample


@pytest.mark.parametrize("name, power", [("reciprocal", 3.0), ("reciprocal_squared", 4.0)])
def test_the_linear_step_is_the_lagrange_solution_of_an_rms_target(workspace, name, power):
    """RMS target, reciprocal cost k r / t: t_i = (k_i r_i / (lambda w_i))^(1/3) scaled so that
    sqrt(sum w t^2) is the goal (reciprocal squared: the 4th root of 2 k r^2 / w); no bound active."""
    geometry, sample = workspace
    linear = LinearModel.of(geometry, sample.poses, "normal", 10, np.random.default_rng(0))
    ref = geometry.tolerances
    k = np.random.default_rng(1).uniform(0.5, 2.0, 23)
    cost = CostModel(name, k, np.where(ref > 0, ref, 1.0))
    lower, upper = ref / 1e4, ref * 1e4
    t = linear.design(cost, 0.3, "position_rms", lower, upper)
    shape = (k * (ref if power == 3 else ref**2) / linear.w) ** (1 / power)
    closed = shape * 0.3 / np.sqrt(np.sum(linear.w * shape**2))
    np.testing.assert_allclose(t, closed, rtol=1e-9)
    assert np.sqrt(np.sum(linear.w * t**2)) == pytest.approx(0.3, rel=1e-12)
    # and it is the least cost on that budget: any other point of the sphere costs more
    for direction in np.random.default_rng(2).normal(size=(20, 23)):
        other = np.abs(closed * (1 + 0.05 * direction))
        other *= 0.3 / np.sqrt(np.sum(linear.w * other**2))
        assert cost.total(other) > cost.total(closed)


def test_bounds_and_pins_hold_in_the_lagrange_step(workspace):
    geometry, sample = workspace
    linear = LinearModel.of(geometry, sample.poses, "normal", 10, np.random.default_rng(0))
    ref = geometry.tolerances
    cost = CostModel("exponential", np.ones(23), ref)
    lower, upper = ref * 0.5, ref * 2.0
    lower[4] = upper[4] = 0.03  # pinned
    t = lagrange_tolerances(cost, linear.w, 1e3, lower, upper)
    assert np.all(t >= lower) and np.all(t <= upper) and t[4] == 0.03


def test_a_design_meets_its_target_with_confidence_and_costs_less_than_uniform_scaling(workspace):
    geometry, sample = workspace
    design = design_tolerances(geometry, sample.lengths, 0.5, nominal_poses=sample.poses, n_samples=300, rng=3)
    assert design.meets_target and design.upper_bound <= 0.5 and design.upper_bound >= 0.5 * 0.95
    # one-sided 95 %: above the estimate, below the two-sided 95 % interval's upper end
    assert design.achieved_ci[0] < design.achieved < design.upper_bound < design.achieved_ci[1]
    assert design.cost < design.uniform_cost and design.uniform_upper_bound <= 0.5
    # the cost's interval: reciprocal cost and no bound active, so the linear design is homogeneous
    # in the goal and the cost of the step x v / ci_end is the cost times ci_end / v
    v, (lo, hi) = design.achieved, design.achieved_ci
    np.testing.assert_allclose(design.cost_ci, (design.cost * lo / v, design.cost * hi / v), rtol=1e-6)
    assert design.uniform_cost_ci[0] < design.uniform_cost < design.uniform_cost_ci[1]
    assert [h["iteration"] for h in design.history] == list(range(len(design.history)))
    assert {h["phase"] for h in design.history} == {"design", "uniform"}
    # the same dice at every iteration: measuring the final design again gives the same number
    again = design_tolerances(geometry, sample.lengths, 0.5, nominal_poses=sample.poses, n_samples=300, rng=3)
    assert again.achieved == design.achieved and np.array_equal(again.tolerances, design.tolerances)


def test_a_target_the_reference_already_meets_is_said_and_loosened(workspace):
    geometry, sample = workspace
    design = design_tolerances(geometry, sample.lengths, 20.0, nominal_poses=sample.poses, n_samples=200, rng=3)
    assert any("already meet the target" in n for n in design.notes)
    assert design.cost < design.reference_cost and design.uniform_scale > 1


def test_an_unreachable_target_is_said(workspace):
    geometry, sample = workspace
    ref = geometry.tolerances
    design = design_tolerances(geometry, sample.lengths, 0.5, nominal_poses=sample.poses, n_samples=200, rng=3, lower=ref, upper=ref * 2, max_iter=3)
    assert not design.meets_target and any("even with every tolerance at its lower bound" in n for n in design.notes)
    assert len([h for h in design.history if h["phase"] == "design"]) == 1  # the lower bounds cannot be tightened: no more iterations


@pytest.mark.parametrize("seed", range(6))
def test_the_process_choice_is_the_least_cost_of_a_brute_force_enumeration(workspace, seed):
    """A reduced case: 4 free parameters (the others pinned), 3 or 4 processes each, random
    costs and a budget between the tightest and the loosest choice; the integer program's cost
    equals the least cost over every combination within the budget (sum w t^2 <= B)."""
    import itertools

    geometry, sample = workspace
    rng = np.random.default_rng(seed)
    linear = LinearModel.of(geometry, sample.poses, "normal", 10, rng)
    free = rng.choice(23, 4, replace=False)
    table = {g: [(n, t, float(rng.uniform(0.5, 3.0)) * c) for n, t, c in rows] for g, rows in PROCESSES.items()}
    pins = np.where(np.isin(np.arange(23), free), np.nan, geometry.tolerances / 10)
    processes = ProcessTable.of(table, rng.uniform(0.5, 2.0, 23), np.zeros(23), np.full(23, np.inf), pins)
    w = linear.w
    fixed = float(np.nansum(w * np.where(np.isnan(pins), 0, pins) ** 2))
    lo = fixed + float(sum(w[i] * processes.tolerances[i].min() ** 2 for i in free))
    hi = fixed + float(sum(w[i] * processes.tolerances[i].max() ** 2 for i in free))
    for budget in rng.uniform(lo, hi, 5):
        best = np.inf
        for combo in itertools.product(*(range(len(processes.tolerances[i])) for i in free)):
            t = np.array([processes.tolerances[i][j] for i, j in zip(free, combo)])
            if fixed + np.sum(w[free] * t**2) <= budget:
                best = min(best, sum(processes.costs[i][j] for i, j in zip(free, combo)))
        chosen = processes.solve(w, budget)
        assert chosen is not None and np.sum(w * chosen**2) <= budget * (1 + 1e-9)
        assert processes.total(chosen) == pytest.approx(best, rel=1e-12)
        np.testing.assert_array_equal(chosen[~processes.chosen], pins[~processes.chosen])
    assert processes.solve(w, 0.5 * lo) is None  # below the tightest choice: no solution


def test_a_process_design_meets_its_target_and_names_each_parameters_process(workspace):
    geometry, sample = workspace
    design = design_tolerances(geometry, sample.lengths, 0.5, cost="process", processes=PROCESSES, nominal_poses=sample.poses, n_samples=300, rng=3)
    assert design.meets_target and design.cost < design.uniform_cost
    by_param = dict(zip(PARAM_NAMES, design.processes))
    group_of = {p: g for g, params in PARAM_GROUPS.items() for p in params}
    for name, t in zip(PARAM_NAMES, design.tolerances):  # each tolerance is the one its named process holds
        assert (by_param[name], t) in {(n, tol) for n, tol, _ in PROCESSES[group_of[name]]}
    with pytest.raises(ValueError, match="for every group"):
        design_tolerances(geometry, sample.lengths, 0.5, cost="process", processes={"stroke": PROCESSES["stroke"]}, nominal_poses=sample.poses)


@pytest.mark.parametrize("metric, target", [("orientation_p95", 0.05), ("position_max_p95", 0.8), ("orientation_max_p95", 0.08)])
def test_orientation_and_worst_pose_designs_meet_their_target_in_their_unit(workspace, metric, target):
    geometry, sample = workspace
    design = design_tolerances(geometry, sample.lengths, target, metric, nominal_poses=sample.poses, n_samples=400, rng=5)
    assert design.unit == ("deg" if metric.startswith("orientation") else "mm")
    assert design.meets_target and (1 - 0.05) * target <= design.upper_bound <= target
    assert design.achieved_ci[0] < design.achieved < design.upper_bound


def test_the_linear_model_predicts_the_monte_carlo_orientation_and_worst_pose_statistics(workspace):
    """At Table 1 / 20 the error is linear to a fraction of a per cent: the linear model's
    orientation RMS and worst-pose p95 agree with a 4000-sample Monte Carlo (tolerance from
    its interval); max_percentile_rows' row 0 is the worst pose's p95 of the kept errors."""
    from ucr3core import tolerance_study

    geometry, sample = workspace
    t = geometry.tolerances / 20
    linear = LinearModel.of(geometry, sample.poses, "normal", 4000, np.random.default_rng(7))
    study = tolerance_study(geometry, sample.lengths, 4000, t, rng=8, nominal_poses=sample.poses, keep_errors=True, sobol_samples=0)
    summary = study.summary()
    lo, hi = summary["orientation_rms_ci_low"], summary["orientation_rms_ci_high"]
    assert lo - 0.01 * (hi - lo) <= linear.value(t, "orientation_rms") <= hi + 0.01 * (hi - lo)
    rows = max_percentile_rows(study.errors["position"], 95.0)
    assert rows[0] == pytest.approx(np.max(np.percentile(study.errors["position"].astype(float), 95, axis=0)), rel=1e-12)
    assert np.isnan(rows[-1]) and np.isfinite(rows[1:17]).all()
    spread = np.std(rows[1:17]) * np.sqrt(15)  # the jackknife's standard error
    assert abs(linear.value(t, "position_max_p95") - rows[0]) < 4 * spread + 0.02 * rows[0]


DESIGN = """
[experiment]
name = "design"
kind = "design"
seed = 2

[workspace]
n_poses = 16

[tolerance]
n_samples = 200
batch_size = 200

[design]
target = 0.5
{extra}

[sweep]
grid = {{ "geometry.eta" = [1.2, 1.36] }}
"""


def test_the_design_kind_runs_and_tables_its_allocation(tmp_path, capsys):
    cfg = write(tmp_path, DESIGN.format(extra="pinned = { A1_z = 0.005 }\nk = { r1 = 2.0 }"), name="design.toml")
    logs = tmp_path / "logs"
    assert main(["run", str(cfg), "--logs", str(logs), "--quiet"]) == 0
    import pandas as pd

    table = pd.read_parquet(logs / "design" / "results.parquet")
    assert (table["status"] == "complete").all() and table["meets_target"].all()
    assert (table["tol_A1_z"] == 0.005).all() and all(f"tol_{n}" in table for n in PARAM_NAMES)
    assert (table["cost"] < table["uniform_cost"]).all() and (table["achieved_ci_low"] < table["achieved"]).all()
    assert ((table["cost_ci_low"] < table["cost"]) & (table["cost"] < table["cost_ci_high"])).all()
    for run_id in table["run_id"]:  # its recording: both bar charts with their tables, no view without data
        rrd = logs / "design" / run_id / "run.rrd"
        assert views_without_data(rrd) == [] and {"tolerances: the bars by number", "allocation: the bars by number"} <= set(blueprint_views(rrd))
    assert main(["compare", "--campaign", "design", "--by", "geometry.eta", "--metric", "cost", "--logs", str(logs)]) == 0
    assert "design_cost.png" in capsys.readouterr().out


@pytest.mark.parametrize(
    "extra, key",
    [
        ("confidence = 1.5", "design.confidence"),
        ('cost = "linear"', "design.cost"),
        ('metric = "position_p90"', "design.metric"),
        ("lower = { r1 = 0.2 }\nupper = { r1 = 0.1 }", "design.lower.r1"),
        ("pinned = { nope = 0.1 }", "design.pinned.nope"),
        ("target = -1", "design.target"),
    ],
)
def test_bad_design_input_names_the_key(tmp_path, extra, key):
    text = DESIGN.format(extra="").replace("target = 0.5", extra) if extra.startswith("target") else DESIGN.format(extra=extra)
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_campaign(write(tmp_path, text, name="design.toml"))


def processes_toml(groups=tuple(PROCESSES)) -> str:
    """``[design.processes]`` of :data:`PROCESSES` for the groups named."""
    lines = ['cost = "process"', "[design.processes]"]
    for g in groups:
        rows = ", ".join(f'{{ name = "{n}", tolerance = {t}, cost = {c} }}' for n, t, c in PROCESSES[g])
        lines.append(f"{g} = [{rows}]")
    return "\n".join(lines)


@pytest.mark.parametrize(
    "extra, key, why",
    [
        (processes_toml(("lengths", "platform_joints", "base_joints")), "design.processes.stroke", "every group"),
        ("lower = { r1 = 0.0005 }\n" + processes_toml(), "design.lower.r1", "tightest process of the group 'stroke'"),
        ("upper = { A2_x = 0.0001 }\n" + processes_toml(), "design.upper.A2_x", "no process holds less"),
        ('[design.processes]\nstroke = [{ name = "x", tolerance = 0.01, cost = 1 }]', "design.processes", "unless design.cost = 'process'"),
        (processes_toml() + '\nwheels = [{ name = "x", tolerance = 0.01, cost = 1 }]', "design.processes.wheels", "one of the groups"),
        (processes_toml().replace("cost = 4.0", "cost = -4.0"), "design.processes.stroke[1].cost", "a number > 0"),
        ("target = 0.02", "design.target", "tightest tolerances can meet"),
        ("target = 0.01\n" + processes_toml(), "design.target", "its tightest process"),
        # bounds that cross, named at the bound (issue 39: accepted, then "bounds crossed" mid-run, or blamed on design.target)
        ("upper = { r1 = 0.00001 }", "design.upper.r1", "at least its default lower bound, the reference / 100"),
        ("lower = { r1 = 9.0 }", "design.lower.r1", "at most its default upper bound, the reference x 100"),
        ("lower = { r1 = 0.01 }\nupper = { r1 = 0.02 }\n[design.pinned]\nr1 = 0.05", "design.pinned.r1", "within design.lower.r1 and design.upper.r1"),
    ],
)
def test_bad_process_tables_and_unreachable_targets_exit_2_naming_the_key(tmp_path, capsys, extra, key, why):
    """Refused when the campaign loads, before anything runs: a group without processes, a
    bound below what the group's tightest process holds, a target below what the tightest
    tolerances give to first order over the workspace (lower bounds Table 1 / 100, or the
    tightest processes)."""
    text = DESIGN.format(extra=extra)
    if extra.startswith("target"):
        text = text.replace("target = 0.5\n", "")
    cfg = write(tmp_path, text, name="design.toml")
    assert main(["run", str(cfg), "--logs", str(tmp_path / "logs"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"'{key}' must be" in err and why in err and not (tmp_path / "logs" / "design").exists()


def run_and_export(tmp_path, capsys, cfg):
    """Run the one-run design campaign ``cfg``, then `ucr3 show RUN --export tmp_path/out`:
    ``(logs, run folder, what show printed)``."""
    logs = tmp_path / "logs"
    assert main(["run", str(cfg), "--logs", str(logs), "--quiet"]) == 0
    (run,) = (logs / "design").glob("design-*")
    capsys.readouterr()
    assert main(["show", run.name, "--export", str(tmp_path / "out"), "--logs", str(logs)]) == 0
    return logs, run, capsys.readouterr().out


def test_a_process_design_run_shows_and_exports_each_parameters_process(tmp_path, capsys):
    import pandas as pd

    cfg = write(tmp_path, DESIGN.format(extra=processes_toml() + "\n[design.pinned]\nA1_z = 0.004").replace("[1.2, 1.36]", "[1.36]"), name="design.toml")
    logs, run, out = run_and_export(tmp_path, capsys, cfg)
    assert "  process" in out and "(pinned)" in out
    frame = pd.read_csv(tmp_path / "out" / "allocation.csv", keep_default_na=False)
    table = pd.read_parquet(logs / "design" / "results.parquet").iloc[0]
    assert table["meets_target"] and table["cost"] < table["uniform_cost"]
    holds = {(g, n): t for g, rows in PROCESSES.items() for n, t, _ in rows}
    group_of = {p: g for g, params in PARAM_GROUPS.items() for p in params}
    for r in frame.itertuples():
        assert r.allocated_mm == (0.004 if r.parameter == "A1_z" else holds[group_of[r.parameter], r.process])
    assert frame.set_index("parameter").loc["A1_z", "process"] == ""


def test_show_prints_the_allocation_and_exports_a_fragment_a_tolerance_study_takes(tmp_path, capsys):
    """`ucr3 show RUN` tables the allocation; `--export DIR` writes allocation.csv and a
    `[tolerances] overrides` fragment of all 23 parameters, which a tolerance campaign takes as it
    is and then studies exactly the designed tolerances."""
    import tomllib

    import pandas as pd

    cfg = write(tmp_path, DESIGN.format(extra="").replace("[1.2, 1.36]", "[1.36]"), name="design.toml")
    logs, run, out = run_and_export(tmp_path, capsys, cfg)
    assert "  allocation" in out and out.count(" mm") > 23 and "wrote " in out
    frame = pd.read_csv(tmp_path / "out" / "allocation.csv")
    table = pd.read_parquet(logs / "design" / "results.parquet").iloc[0]
    assert list(frame["parameter"]) == list(PARAM_NAMES)
    np.testing.assert_allclose(frame["allocated_mm"], [table[f"tol_{n}"] for n in PARAM_NAMES], rtol=1e-9)
    fragment = (tmp_path / "out" / "tolerances.toml").read_text()
    assert len(tomllib.loads(fragment)["tolerances"]["overrides"]) == 23
    tolerance = DESIGN.format(extra="").replace('kind = "design"', 'kind = "tolerance"').replace("[design]\ntarget = 0.5\n", "")
    study = write(tmp_path, tolerance + fragment, name="next.toml")
    spec = load_campaign(study).runs()[0]
    np.testing.assert_allclose([spec.config.tolerances.overrides[n] for n in PARAM_NAMES], [table[f"tol_{n}"] for n in PARAM_NAMES], rtol=1e-15)
    assert main(["show", run.name, "--export", str(run / "x"), "--logs", str(logs)]) == 2  # never into the run's own folder


def test_an_export_replaces_only_what_ucr3_exported(tmp_path, capsys):
    """``show --export DIR`` replaces its own earlier export, but refuses, before writing
    either file, a ``tolerances.toml`` or ``allocation.csv`` that ucr3 did not write (an
    experiment file, say) unless ``--force`` (issue 39: it replaced them)."""
    cfg = write(tmp_path, DESIGN.format(extra="").replace("[1.2, 1.36]", "[1.36]"), name="design.toml")
    logs, run, _ = run_and_export(tmp_path, capsys, cfg)
    out = tmp_path / "out"
    args = ["show", run.name, "--export", str(out), "--logs", str(logs)]
    assert main(args) == 0  # its own export again
    for name in ("tolerances.toml", "allocation.csv"):
        mine = out / name
        mine.write_text('[experiment]\nkind = "tolerance"\n')
        other = out / ("allocation.csv" if name == "tolerances.toml" else "tolerances.toml")
        before = other.read_bytes()
        capsys.readouterr()
        assert main(args) == 2
        err = capsys.readouterr().err
        assert "'--export'" in err and name in err and "did not write" in err
        assert mine.read_text() == '[experiment]\nkind = "tolerance"\n' and other.read_bytes() == before
        assert main([*args, "--force"]) == 0 and mine.read_text() != '[experiment]\nkind = "tolerance"\n'
