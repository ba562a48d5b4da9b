"""Run kinds are objects: a kind registered from outside the pipeline (the toy kind of
``tests/toy_kind.py``) runs through ``ucr3 run``, ``status``, ``table``, ``compare`` and
``replay`` with no other module touched, and the registry refuses what is not a kind."""

import os
import pathlib
import subprocess
import sys
import textwrap

import pandas as pd
import pytest

from pipeline.cli import main
from pipeline.config import ConfigError, schema
from pipeline.kinds import Kind, get, names, register, registry, unregister

ROOT = pathlib.Path(__file__).resolve().parent.parent
TOY = """
[experiment]
name = "toys"
kind = "toy"

[sweep]
grid = { "toy.x" = [1.0, 2.0, 3.0] }
"""


def test_a_toy_kind_runs_through_every_command(tmp_path, monkeypatch, capsys):
    cfg = tmp_path / "toys.toml"
    cfg.write_text(textwrap.dedent(TOY))
    logs = tmp_path / "logs"
    env = {**os.environ, registry.ENV: "tests.toy_kind:ToyKind", "PYTHONPATH": str(ROOT)}
    run = subprocess.run(
        [sys.executable, "-m", "pipeline", "run", str(cfg), "--logs", str(logs), "--jobs", "2", "--quiet"], capture_output=True, text=True, env=env, timeout=600
    )  # real loky workers: they find the kind by UCR3_KINDS
    assert run.returncode == 0, run.stdout + run.stderr
    monkeypatch.setenv(registry.ENV, "tests.toy_kind:ToyKind")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert "toy" in names()
    from pipeline.kinds.metrics import markdown_table, metric_of

    assert metric_of("square").unit.label == "mm^2" and "| `square` | toy | mm^2 | x squared" in markdown_table()  # its own row, nowhere else

    assert main(["status", "toys", "--logs", str(logs)]) == 0
    assert capsys.readouterr().out.count("complete") >= 3
    assert main(["table", "toys", "--logs", str(logs)]) == 0
    assert "square [mm^2]" in capsys.readouterr().out  # the toy's own unit
    assert main(["table", "toys", "--logs", str(logs), "--format", "csv"]) == 0
    import io

    table = pd.read_csv(io.StringIO(capsys.readouterr().out))
    assert sorted(table["square"]) == [1.0, 4.0, 9.0]  # x squared: the toy's own metric
    assert main(["compare", "--campaign", "toys", "--by", "toy.x", "--logs", str(logs)]) == 0
    capsys.readouterr()
    folder = logs / "toys" / "compare" / "by_toy.x"
    plotted = pd.read_csv(folder / "toy_square.csv")
    assert list(plotted["mean"]) == [1.0, 4.0, 9.0] and set(plotted["unit"]) == {"mm^2"} and (folder / "toy_square.png").stat().st_size > 0
    assert (folder / "runs.rrd").exists()
    run_id = table.loc[table["square"] == 9.0, "run_id"].iloc[0]
    assert main(["replay", run_id, "--mcap", "--logs", str(logs)]) == 0
    out = capsys.readouterr().out
    assert "(toy), 1 iterations" in out and "9" in out.splitlines()[-1]
    assert main(["replay", run_id, "--logs", str(logs)]) == 0
    assert "run.rrd" in capsys.readouterr().out


def test_the_toy_section_is_its_own_runs_only(tmp_path):
    """A new kind's section joins the config (and the identity) of its own runs only, so
    that adding a kind changes no other run's id."""
    from pipeline.config import load_campaign
    from tests.toy_kind import ToyKind

    register(ToyKind)
    try:
        cfg = tmp_path / "t.toml"
        cfg.write_text(textwrap.dedent(TOY))
        toy = load_campaign(cfg).runs()[0].config
        assert toy.toy.x == 1.0 and "toy" in toy.to_dict()
        other = tmp_path / "s.toml"
        other.write_text('[experiment]\nkind = "sensitivity"\n')
        before = load_campaign(other).runs()[0]
        assert "toy" not in before.config.to_dict()
    finally:
        unregister("toy")
    assert load_campaign(other).runs()[0].run_id == before.run_id
    assert "toy" not in names()


def _legacy_id(spec):
    """The run id as it was made when every run held the tolerance, sensitivity and
    calibration sections: the run's config with each of those it does not hold, checked
    from nothing (its defaults), then hashed."""
    import hashlib

    from pipeline.config.schema import Checker
    from pipeline.io.jsonio import canonical_json

    data, empty = spec.resolved(), Checker("legacy.toml", {})
    for k in registry.all_kinds():
        if k.name in ("tolerance", "sensitivity", "calibration") and k.section not in data["config"]:
            data["config"][k.section] = schema.identity_dict(k.check(empty, empty.section(k.section, k.config)))
    return f"{spec.campaign}-{hashlib.sha256(canonical_json(data).encode()).hexdigest()[:12]}"


@pytest.mark.parametrize(
    "kind, extra",
    [("tolerance", ""), ("sensitivity", ""), ("calibration", "[calibration]\nn_poses = 12\n"), ("design", "[tolerance]\nn_samples = 64\n")],
)
def test_run_ids_are_those_made_when_every_run_held_three_sections(tmp_path, kind, extra):
    """Runs of the shipped kinds keep the ids they had when the tolerance, sensitivity and
    calibration sections were in every run's config, whose file gives no section of a kind its
    runs do not read; the run's own config (``config.json``) holds only the sections it reads."""
    from pipeline.config import load_campaign

    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[experiment]\nname = "ids"\nkind = "{kind}"\n{extra}')
    spec = load_campaign(cfg).runs()[0]
    assert spec.run_id == _legacy_id(spec)
    held = set(spec.config.to_dict()) - {"kind", "geometry", "tolerances", "workspace"}
    assert held == {kind, *get(kind).reads}


def test_another_kinds_section_is_not_part_of_a_run(tmp_path):
    """A section of a kind the run does not read is checked, but enters neither the run's
    config nor its id (a file that sweeps ``experiment.kind`` gives each kind's section)."""
    from pipeline.config import load_campaign

    plain, mixed, bad = tmp_path / "p.toml", tmp_path / "m.toml", tmp_path / "b.toml"
    plain.write_text('[experiment]\nname = "ids"\nkind = "sensitivity"\n')
    mixed.write_text('[experiment]\nname = "ids"\nkind = "sensitivity"\n[tolerance]\nn_samples = 64\n[calibration]\nn_poses = 12\n')
    a, b = load_campaign(plain).runs()[0], load_campaign(mixed).runs()[0]
    assert a.run_id == b.run_id and a.resolved() == b.resolved() and "tolerance" not in b.config.to_dict()
    bad.write_text('[experiment]\nname = "ids"\nkind = "sensitivity"\n[tolerance]\nn_samples = -1\n')
    with pytest.raises(ConfigError, match="'tolerance.n_samples'"):
        load_campaign(bad)


def test_the_registry_refuses_what_is_not_a_kind(monkeypatch):
    with pytest.raises(TypeError, match="not a run kind"):
        register(object())
    with pytest.raises(ValueError, match=r"must be one of \['tolerance', 'sensitivity', 'calibration', 'design'\]; got 'nope'"):
        get("nope")
    monkeypatch.setenv(registry.ENV, "tests.no_such_module:Kind")
    with pytest.raises(ValueError, match="tests.no_such_module:Kind' cannot be imported"):
        names()


def test_every_shipped_kind_satisfies_the_protocol():
    for kind in registry.all_kinds():
        assert isinstance(kind, Kind) and kind.topic.startswith("/") and kind.section == kind.name
        assert kind.default_metric and kind.plots and kind.compared and kind.views()


def test_a_kind_reads_its_section_typed(tmp_path):
    """``section_of(cfg, ToleranceConfig)`` is the run's [tolerance] as a ToleranceConfig (mypy
    checks its fields, where ``cfg.tolerance`` is an untyped lookup by name); a section the run
    does not hold is a TypeError naming those it holds."""
    from pipeline.config import load_campaign
    from pipeline.kinds.base import section_of
    from pipeline.kinds.design import DesignConfig
    from pipeline.kinds.tolerance import ToleranceConfig

    cfg = tmp_path / "t.toml"
    cfg.write_text('[experiment]\nkind = "tolerance"\n[tolerance]\nn_samples = 64\n')
    run = load_campaign(cfg).runs()[0].config
    assert section_of(run, ToleranceConfig) is run.tolerance and section_of(run, ToleranceConfig).n_samples == 64
    with pytest.raises(TypeError, match=r"holds no DesignConfig section; it holds \['tolerance'\]"):
        section_of(run, DesignConfig)
