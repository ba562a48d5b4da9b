"""Command-line overrides (Hydra style), dry runs and stale results (issue 13, parts 1-2)."""

import json
import os
import shutil

import pytest

from pipeline.cli import main
from pipeline.config import ConfigError, load_campaign
from pipeline.config.overrides import parse_override
from pipeline.execution.runner import plan_campaign, run_campaign
from pipeline.tracking.catalog import Catalog
from pipeline.tracking.fingerprint import ENV
from tests.factory import TOLERANCE, tree, write


def test_an_override_is_the_same_as_editing_the_file(tmp_path, small):
    edited = write(tmp_path, TOLERANCE.format(name="small", extra="").replace("n_samples = 48", "n_samples = 32"), name="edited.toml")
    by_override = load_campaign(small, ["tolerance.n_samples=32"])
    by_edit = load_campaign(edited)
    assert [s.run_id for s in by_override.runs()] == [s.run_id for s in by_edit.runs()]
    assert all(s.config.tolerance.n_samples == 32 for s in by_override.runs())
    assert [s.run_id for s in load_campaign(small).runs()] != [s.run_id for s in by_edit.runs()]


def test_a_sweep_override_adds_an_axis_or_replaces_one(small):
    three = load_campaign(small, ["tolerances.distribution=normal,uniform"])  # a new axis: bare words are strings
    assert len(three.runs()) == 8 and {s.params_dict["tolerances.distribution"] for s in three.runs()} == {"normal", "uniform"}
    replaced = load_campaign(small, ["geometry.eta=1.1,1.5,1.8"])
    assert len(replaced.runs()) == 6 and {s.params_dict["geometry.eta"] for s in replaced.runs()} == {1.1, 1.5, 1.8}
    fixed = load_campaign(small, ["geometry.eta=1.5"])  # a swept key set once is swept no more
    assert len(fixed.runs()) == 2 and all(s.config.geometry.eta == 1.5 for s in fixed.runs())
    assert "geometry.eta" not in fixed.runs()[0].params_dict
    seeds = load_campaign(small, ["sweep.seeds=0,1,2"])
    assert len(seeds.runs()) == 12
    assert parse_override("workspace.z_range=[300, 400]").values == ([300, 400],)
    assert parse_override("workspace.z_range=[300,400],[350,450]").values == ([300, 400], [350, 450])


@pytest.mark.parametrize(
    "override, named",
    [
        ("tolerance.n_samples=abc", "tolerance.n_samples"),
        ("tolerance.n_sample=5", "tolerance.n_sample"),
        ("geometry.eta=", "expected a value"),
        ("noequals", "KEY=VALUE"),
        ("experiment.seed=1,2", "cannot be swept"),
        ("geometry.eta=[1,2", "expected a value"),
    ],
)
def test_a_bad_override_exits_2_naming_it_and_writes_nothing(tmp_path, small, capsys, override, named):
    logs = tmp_path / "logs"
    assert main(["run", str(small), override, "--logs", str(logs), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert named in err and (override in err or "KEY=VALUE" in err or "expected a value" in err)
    assert not logs.exists()
    with pytest.raises(ConfigError):
        load_campaign(small, [override])


def test_cli_overrides_run_the_resolved_campaign_and_record_it(tmp_path, small):
    logs = tmp_path / "logs"
    assert main(["run", str(small), "--logs", str(logs), "--quiet", "tolerance.n_samples=32", "geometry.eta=1.2"]) == 0
    runs = sorted((logs / "small").glob("small-*"))
    assert len(runs) == 2
    for run in runs:
        cfg = json.loads((run / "config.json").read_text())["config"]
        assert cfg["tolerance"]["n_samples"] == 32 and cfg["geometry"]["eta"] == 1.2
    recorded = logs / "small" / "campaign.toml"
    assert "tolerance.n_samples=32" in recorded.read_text().splitlines()[0]
    assert {s.run_id for s in load_campaign(recorded).runs()} == {r.name for r in runs}  # the recorded file gives the same runs


def test_dry_run_lists_each_state_and_writes_nothing(tmp_path, small, capsys):
    logs = tmp_path / "logs"
    assert run_campaign(small, logs_root=logs, progress=False).ok
    specs = load_campaign(small).runs()
    (logs / "small" / specs[0].run_id / "result.json").unlink()  # to do
    (logs / "small" / specs[1].run_id / "result.json").unlink()
    (logs / "small" / specs[1].run_id / "error.txt").write_text("Traceback: ...")  # failed
    before = tree(logs)
    capsys.readouterr()
    assert main(["run", str(small), "--logs", str(logs), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert tree(logs) == before
    lines = {line.split()[0]: line for line in out.splitlines() if line.startswith("small-")}
    assert "to do" in lines[specs[0].run_id] and " failed " in lines[specs[1].run_id]
    assert all(" complete " in lines[s.run_id] and lines[s.run_id].endswith("keep") for s in specs[2:])
    assert "4 runs: 2 complete, 1 failed, 1 to do; 2 to run (nothing written)" in out
    assert main(["plan", str(small), "--logs", str(logs)]) == 0
    assert capsys.readouterr().out == out
    states = {r.run_id: r.state for r in plan_campaign(small, logs)}
    assert states[specs[0].run_id] == "to do" and states[specs[1].run_id] == "failed"


def test_results_of_another_core_are_stale(tmp_path, small, monkeypatch, capsys):
    """The core fingerprint changed (the test hook, not an edit of the source): status says
    stale, --reuse-stale keeps the runs, run redoes them, --rerun all forces."""
    logs = tmp_path / "logs"
    assert run_campaign(small, logs_root=logs, progress=False).n_completed == 4
    first = {p.parent.name: p.stat().st_mtime_ns for p in (logs / "small").glob("*/result.json")}
    monkeypatch.setenv(ENV, "core-another")
    with Catalog(logs / "catalog.sqlite") as cat:
        assert {r["status"] for r in cat.runs("small")} == {"stale"}
    capsys.readouterr()
    assert main(["status", "small", "--logs", str(logs)]) == 0
    assert "stale" in capsys.readouterr().out
    assert {r.state for r in plan_campaign(small, logs)} == {"stale"}
    kept = run_campaign(small, logs_root=logs, progress=False, reuse_stale=True)
    assert kept.n_skipped == 4 and kept.n_completed == 0
    redone = run_campaign(small, logs_root=logs, progress=False)
    assert redone.n_skipped == 0 and redone.n_completed == 4
    with Catalog(logs / "catalog.sqlite") as cat:
        assert {r["status"] for r in cat.runs("small")} == {"complete"}
    assert run_campaign(small, logs_root=logs, progress=False).n_skipped == 4
    assert run_campaign(small, logs_root=logs, progress=False, rerun="all").n_completed == 4
    assert all(p.stat().st_mtime_ns > first[p.parent.name] for p in (logs / "small").glob("*/result.json"))  # rewritten
    monkeypatch.delenv(ENV)
    assert {r.state for r in plan_campaign(small, logs)} == {"stale"}  # back on this core, the runs of "another" are stale


def test_ucr3_logs_sets_the_default_logs_root(tmp_path, small, monkeypatch, capsys):
    logs = tmp_path / "elsewhere"
    monkeypatch.setenv("UCR3_LOGS", str(logs))
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(small), "--quiet", "tolerance.n_samples=16"]) == 0
    assert (logs / "catalog.sqlite").exists() and not (tmp_path / "logs").exists()
    capsys.readouterr()
    assert main(["status"]) == 0
    assert "small" in capsys.readouterr().out
    other = tmp_path / "flag"
    assert main(["plan", str(small), "--logs", str(other), "tolerance.n_samples=16"]) == 0  # the flag wins
    shutil.rmtree(logs)
    assert not other.exists() and os.environ["UCR3_LOGS"] == str(logs)


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.startswith("ucr3 ")


def test_table_and_show_print_units_and_markdown_is_a_table(tmp_path, small, capsys):
    logs = tmp_path / "logs"
    assert run_campaign(small, logs_root=logs, progress=False).ok
    capsys.readouterr()
    assert main(["table", "small", "--logs", str(logs), "--format", "markdown"]) == 0
    md = capsys.readouterr().out.splitlines()
    assert md[0].startswith("|") and set(md[1]) <= set("|-: ") and len(md) == 2 + 4  # header, rule, one row per run
    assert "position_p95 [mm]" in md[0] and "orientation_p95 [deg]" in md[0] and "p_no_assembly [%]" in md[0]
    assert main(["table", "small", "--logs", str(logs)]) == 0
    text = capsys.readouterr().out
    assert "position_p95 [mm]" in text
    assert main(["table", "small", "--logs", str(logs), "--format", "csv"]) == 0
    assert "position_p95," in capsys.readouterr().out.splitlines()[0] + ","  # CSV: the stored names and values
    run_id = load_campaign(small).runs()[0].run_id
    assert main(["show", run_id, "--logs", str(logs)]) == 0
    shown = {line.split()[0]: line.split()[1:] for line in capsys.readouterr().out.splitlines() if line.startswith("    ")}
    assert shown["position_p95"][1] == "mm" and shown["orientation_p95"][1] == "deg" and shown["p_no_assembly"][1] == "%"
    with Catalog(logs / "catalog.sqlite") as cat:
        p = cat.run(run_id)["metrics"]["p_no_assembly"]
    assert float(shown["p_no_assembly"][0]) == pytest.approx(100 * p, rel=1e-5)  # stored as a fraction, shown in %


def test_no_metric_is_named_like_a_parameter_column():
    """The table's parameter columns are ``param_<key>``: no metric may look like one."""
    import pathlib

    import pipeline.kinds

    for path in pathlib.Path(pipeline.kinds.__file__).parent.glob("*.py"):
        assert '"param_' not in path.read_text(), path


def test_completion_script_knows_the_commands(capsys):
    assert main(["completion", "bash"]) == 0
    script = capsys.readouterr().out
    assert all(verb in script for verb in ("run", "plan", "status", "compare", "verify"))


def test_the_python_api_takes_a_path_a_dict_or_a_campaign(tmp_path, small):
    import tomllib

    import pandas as pd

    import ucr3

    logs = tmp_path / "logs"
    by_path = ucr3.run_campaign(small, logs_root=logs, progress=False, overrides=["geometry.eta=1.2"])
    assert isinstance(by_path.table, pd.DataFrame) and len(by_path.table) == 2
    pd.testing.assert_frame_equal(by_path.table, ucr3.load_results("small", logs=logs))
    raw = tomllib.loads(small.read_text())
    del raw["sweep"]["grid"]["geometry.eta"]  # what the override did: eta set once, swept no more
    raw["geometry"] = {"eta": 1.2}
    by_dict = ucr3.run_campaign(raw, logs_root=logs, progress=False)
    assert by_dict.n_skipped == 2  # the same runs: a dict is the file's contents
    campaign = ucr3.load_campaign(small)
    by_campaign = ucr3.run_campaign(campaign, logs_root=logs, progress=False)
    assert by_campaign.n_runs == 4 and by_campaign.n_skipped == 0
    # the table: these 4 runs, then the 2 of the override run (eta set once, not swept: the same configs under other run ids)
    everything = ucr3.load_results(campaign, logs=logs)
    assert len(everything) == 6 and len(by_campaign.all_runs) == 6 and len(by_campaign.table) == 4 and everything["latest"].sum() == 4
    pd.testing.assert_frame_equal(by_campaign.all_runs, everything)
    assert everything["param_geometry.eta"].tolist() == [1.2, 1.2, 1.36, 1.36, 1.2, 1.2]
    assert len(ucr3.load_results(campaign, logs=logs, last=True)) == 4
    with pytest.raises(ValueError, match="overrides"):
        ucr3.run_campaign(campaign, logs_root=logs, overrides=["geometry.eta=1.5"])
    with pytest.raises(ValueError, match="no results table"):
        ucr3.load_results("nothing", logs=logs)


def test_the_table_lists_every_complete_run_with_the_overridden_key_as_a_column(tmp_path, small, capsys):
    """A campaign run as the file says, then with an override: `table` (and load_results)
    hold both sets of runs, told apart by a param_ column of the overridden key; --last the
    latest set alone; plan and status show the override; compare groups by it (never pools
    the two) and says when it replaces a comparison."""
    import pandas as pd

    import ucr3

    logs = tmp_path / "logs"
    assert run_campaign(load_campaign(small), logs_root=logs, progress=False).ok
    assert run_campaign(load_campaign(small, ["tolerance.n_samples=32"]), logs_root=logs, progress=False).ok
    table = ucr3.load_results("small", logs=logs)
    assert len(table) == 8 and sorted(table["param_tolerance.n_samples"]) == [32] * 4 + [48] * 4
    assert table["latest"].tolist() == [True] * 4 + [False] * 4  # this invocation's first, in expansion order
    assert len(table.drop_duplicates(["param_geometry.eta", "param_tolerances.scale", "param_tolerance.n_samples", "seed"])) == 8  # none alike
    assert len(ucr3.load_results("small", logs=logs, last=True)) == 4
    assert main(["table", "small", "--logs", str(logs), "--format", "csv"]) == 0
    assert len(pd.read_csv(__import__("io").StringIO(capsys.readouterr().out))) == 8
    assert main(["table", "small", "--logs", str(logs), "--last", "--format", "csv"]) == 0
    assert set(pd.read_csv(__import__("io").StringIO(capsys.readouterr().out))["param_tolerance.n_samples"]) == {32}
    rows = plan_campaign(small, logs, overrides=["tolerance.n_samples=32"])
    assert all(r.params["tolerance.n_samples"] == 32 for r in rows)
    assert main(["status", "small", "--logs", str(logs)]) == 0
    status = capsys.readouterr().out
    assert status.count('"tolerance.n_samples": 32') == 4 and status.count("n_samples") == 4
    args = ["compare", "--campaign", "small", "--by", "geometry.eta", "--logs", str(logs)]
    assert main(args) == 0
    assert "wrote:" in capsys.readouterr().out
    runs = pd.read_csv(logs / "small" / "compare" / "by_geometry.eta" / "runs.csv")
    assert len(runs) == 8 and "param_tolerance.n_samples" in runs.columns
    csv = pd.read_csv(logs / "small" / "compare" / "by_geometry.eta" / "tolerance_position_p95.csv")
    assert set(csv["param_tolerance.n_samples"]) == {32, 48} and len(csv) == 8  # a line per value, never pooled
    assert main(args) == 0
    assert "replaced the earlier comparison in" in capsys.readouterr().out
