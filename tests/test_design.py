"""Issue 23 (in progress): the design kind's core, ``ucr3core.design``, and the kind itself."""

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.config import ConfigError, load_campaign
from tests.test_pipeline import write
from ucr3core import PARAM_NAMES, Geometry, Workspace
from ucr3core.design import CostModel, LinearModel, design_tolerances, lagrange_tolerances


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
    design = design_tolerances(geometry, sample.lengths, 0.5, nominal_poses=sample.poses, n_samples=500, rng=3)
    assert design.meets_target and design.upper_bound <= 0.5 and design.upper_bound >= 0.5 * 0.95
    # one-sided 95 %: above the estimate, below the two-sided 95 % interval's upper end
    assert design.achieved_ci[0] < design.achieved < design.upper_bound < design.achieved_ci[1]
    assert design.cost < design.uniform_cost and design.uniform_upper_bound <= 0.5
    assert [h["iteration"] for h in design.history] == list(range(len(design.history)))
    assert {h["phase"] for h in design.history} == {"design", "uniform"}
    # the same dice at every iteration: measuring the final design again gives the same number
    again = design_tolerances(geometry, sample.lengths, 0.5, nominal_poses=sample.poses, n_samples=500, rng=3)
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


DESIGN = """
[experiment]
name = "design"
kind = "design"
seed = 2

[workspace]
n_poses = 24

[tolerance]
n_samples = 400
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


def test_show_prints_the_allocation_and_exports_a_fragment_a_tolerance_study_takes(tmp_path, capsys):
    """`ucr3 show RUN` tables the allocation; `--export DIR` writes allocation.csv and a
    `[tolerances] overrides` fragment of all 23 parameters, which a tolerance campaign takes as it
    is and then studies exactly the designed tolerances."""
    import tomllib

    import pandas as pd

    cfg = write(tmp_path, DESIGN.format(extra="").replace("[1.2, 1.36]", "[1.36]"), name="design.toml")
    logs = tmp_path / "logs"
    assert main(["run", str(cfg), "--logs", str(logs), "--quiet"]) == 0
    (run,) = (logs / "design").glob("design-*")
    capsys.readouterr()
    assert main(["show", run.name, "--export", str(tmp_path / "out"), "--logs", str(logs)]) == 0
    out = capsys.readouterr().out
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
