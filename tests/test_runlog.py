"""Round trips of the per-iteration logs (MCAP and rerun), determinism, resume and compare."""

import json
import textwrap

import jsonschema
import numpy as np
import pandas as pd
import pytest

from pipeline.cli import main
from pipeline.execution.runner import run_campaign
from pipeline.kinds import get as kind_of
from pipeline.tracking.logger import SCENE_TOPIC, TF_TOPIC, logs_complete
from pipeline.tracking.mcap_sink import read_mcap
from pipeline.tracking.rrd import blueprint_views, read_rrd_scalars, rrd_compare, rrd_complete, rrd_verify
from pipeline.tracking.sink import T0_NS
from pipeline.tracking.store import is_complete
from tests.factory import campaign


@pytest.mark.parametrize("kind", ["calibration", "tolerance", "sensitivity"])
def test_mcap_round_trip(tmp_path, kind):
    _, runs = campaign(tmp_path, kind)
    spec, run_dir = runs[0]
    history = json.loads((run_dir / "history.json").read_text())
    summary, metadata, messages, attachments, schemas = read_mcap(run_dir / "run.mcap")
    topic = kind_of(kind).topic
    # exactly one message per iteration, in order, equal to the history, valid against the schema
    msgs = messages[topic]
    assert [m["iteration"] for m in msgs] == [h["iteration"] for h in history] == list(range(len(history)))
    _name, schema = schemas[topic]
    for m, h in zip(msgs, history):
        jsonschema.validate(m, schema)
        for k, v in h.items():
            if isinstance(v, float):
                assert m[k] == pytest.approx(v, rel=1e-15, abs=0), k
            elif isinstance(v, list) and v and isinstance(v[0], float):
                np.testing.assert_allclose(m[k], v, rtol=1e-15)
            else:
                assert m[k] == v, k
    # the manipulator in Foxglove's published protobuf schemas, once, at the first iteration's time, in metres
    scene, tf = messages[SCENE_TOPIC], messages[TF_TOPIC]
    assert (
        len(scene) == len(tf) == 1
        and schemas[SCENE_TOPIC] == ("foxglove.SceneUpdate", "protobuf")
        and schemas[TF_TOPIC] == ("foxglove.FrameTransform", "protobuf")
    )
    assert {"base", "platform", "limbs", "end_effector", "points"} <= {e.id for e in scene[0].entities}
    assert tf[0].timestamp.seconds == T0_NS // 10**9 and tf[0].parent_frame_id == "base" and tf[0].child_frame_id == "platform"
    assert 0.15 < tf[0].translation.z < 0.5  # the platform centre about 300 mm above the base, in metres
    # metadata, attachment, summary with statistics, zstd chunks
    assert metadata["run"]["run_id"] == spec.run_id and metadata["run"]["config_hash"] == spec.config_hash
    assert metadata["run"]["code_version"].startswith("ucr3")
    assert json.loads(attachments["config.json"]) == json.loads(json.dumps(spec.resolved()))
    assert summary.statistics.message_count == sum(len(v) for v in messages.values())
    assert summary.statistics.channel_count == len(messages)
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}


@pytest.mark.parametrize("kind", ["calibration", "tolerance"])
def test_rrd_verifies_and_its_scalars_equal_the_history(tmp_path, kind):
    _, runs = campaign(tmp_path, kind)
    _, run_dir = runs[-1]
    assert rrd_verify(run_dir / "run.rrd")
    history = json.loads((run_dir / "history.json").read_text())
    series = read_rrd_scalars(run_dir / "run.rrd")
    key = "residual_norm" if kind == "calibration" else "position_rms"
    it, values = series[f"/history/{key}"]
    np.testing.assert_array_equal(it, [h["iteration"] for h in history])
    np.testing.assert_allclose(values, [h[key] for h in history], rtol=1e-6)  # float32 precision is the bar; stored as float64
    if kind == "calibration":
        it, values = series["/estimate/r1"]
        np.testing.assert_allclose(values, [h["dE_identifiable"][2] for h in history], rtol=1e-6, atol=1e-12)


@pytest.mark.parametrize("kind", ["calibration", "tolerance", "sensitivity"])
def test_two_runs_of_one_config_give_identical_logs(tmp_path, kind):
    # plain ``rerun rrd compare`` (chunk order included): before the batcher was
    # told never to flush on its own timer, 5 of 14 such comparisons differed
    _, a = campaign(tmp_path, kind, "a")
    _, b = campaign(tmp_path, kind, "b")
    for (sa, da), (sb, db) in zip(a, b):
        assert sa.run_id == sb.run_id
        assert (da / "run.mcap").read_bytes() == (db / "run.mcap").read_bytes()
        same, text = rrd_compare(da / "run.rrd", db / "run.rrd")
        assert same, text


def test_damaged_logs_make_the_run_incomplete_and_resume_redoes_it(tmp_path):
    cfg, runs = campaign(tmp_path, "tolerance")
    (spec0, dir0), (spec1, dir1) = runs
    data = (dir0 / "run.mcap").read_bytes()
    (dir0 / "run.mcap").write_bytes(data[: len(data) // 2])  # a half-written log
    (dir1 / "run.rrd").write_bytes(b"not a recording")
    assert not logs_complete(dir0) and not is_complete(dir0, spec0) and not is_complete(dir1, spec1)
    report = run_campaign(cfg, logs_root=tmp_path / "logs", progress=False)
    assert report.n_completed == 2 and report.ok
    assert (dir0 / "run.mcap").read_bytes() == data and is_complete(dir1, spec1)


def test_compare_an_eta_campaign(tmp_path, capsys):
    _cfg, runs = campaign(tmp_path, "sensitivity")
    logs = str(tmp_path / "logs")
    assert main(["compare", "--campaign", "logsens", "--by", "geometry.eta", "--logs", logs]) == 0
    out = capsys.readouterr().out
    assert "param_geometry.eta" in out
    folder = tmp_path / "logs" / "logsens" / "compare" / "by_geometry.eta"
    table = (folder / "runs.csv").read_text().splitlines()
    assert len(table) == 4 and "percentage_L_m" in table[0] and "share_L_m" not in table[0]  # eq. (21) percentages, not variance shares
    merged = folder / "runs.rrd"
    assert rrd_verify(merged)
    # what compare checks of its own recording: written to its end (rerun reads its manifest)
    assert rrd_complete(merged, "compare-by_geometry.eta") and not rrd_complete(merged, "another")
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(merged.read_bytes()[: merged.stat().st_size // 2])
    assert not rrd_complete(cut, "compare-by_geometry.eta")
    paths = set(read_rrd_scalars(merged))
    for label in ("0_eta_1.1", "1_eta_1.36", "2_eta_1.8"):
        assert f"/runs/{label}/history/n_poses" in paths
    # the comparison overlays the three largest sensitivity percentages of these runs
    runs_table = pd.read_csv(folder / "runs.csv")
    names = [c for c in runs_table.columns if c.startswith("percentage_") and not c.endswith(("_ci_low", "_ci_high"))]
    shares = runs_table[names].mean().sort_values(ascending=False)
    top = {c[len("percentage_") :] for c in shares.index[:3]}
    views = blueprint_views(merged)
    assert {n[len("sensitivity percentage of ") : -len(" / %")] for n in views if n.startswith("sensitivity percentage of ")} == top
    for png in ("percentages", "volume", "mean_eq19_std", "tradeoff"):
        data = (folder / f"sensitivity_{png}.png").read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and (folder / f"sensitivity_{png}.csv").exists()
    # the trade-off: one point per eta, the main metric against the volume of that design's workspace
    tradeoff = pd.read_csv(folder / "sensitivity_tradeoff.csv")
    by_eta = runs_table.set_index("param_geometry.eta")
    assert sorted(tradeoff["param_geometry.eta"]) == [1.1, 1.36, 1.8]
    for _, row in tradeoff.iterrows():
        assert row["volume"] == pytest.approx(by_eta.loc[row["param_geometry.eta"], "volume"])
        assert row["mean"] == pytest.approx(by_eta.loc[row["param_geometry.eta"], "mean_eq19_std"])
    assert main(["compare", runs[0][0].run_id, runs[1][0].run_id, "--logs", logs, "--by", "geometry.eta"]) == 0
    assert main(["compare", "--campaign", "logsens", "--by", "geometry.size", "--logs", logs]) == 2
    assert "'--by' option must be one of the swept keys ['geometry.eta']" in capsys.readouterr().err


def test_replay(tmp_path, capsys, monkeypatch):
    _, runs = campaign(tmp_path, "calibration")
    spec, run_dir = runs[0]
    logs = str(tmp_path / "logs")
    assert main(["replay", spec.run_id, "--mcap", "--logs", logs]) == 0
    out = capsys.readouterr().out
    history = json.loads((run_dir / "history.json").read_text())
    assert f"{len(history)} iterations" in out and "residual_norm" in out
    from pipeline.views.replay import replay

    assert str(run_dir / "run.rrd") in replay(logs, spec.run_id, open_viewer=False)  # where it is; a viewer: tests/test_viewers.py


def _messages_in_partial_mcap(path, topic):
    """Messages readable from a (possibly truncated) MCAP file, with mcap's streaming reader."""
    from mcap.reader import NonSeekingReader

    out = []
    try:
        with open(path, "rb") as f:
            for _, channel, message in NonSeekingReader(f, validate_crcs=True).iter_messages(log_time_order=False):
                if channel.topic == topic:
                    out.append(json.loads(message.data))
    except Exception:  # the truncated end of a killed writer
        pass
    return out


def test_a_killed_run_keeps_all_but_the_last_few_iterations(tmp_path):
    """Logging happens while the run computes and flushes every few iterations."""
    import os
    import signal
    import subprocess
    import sys
    import time

    cfg = tmp_path / "long.toml"
    cfg.write_text(
        textwrap.dedent(
            """
            [experiment]
            name = "long"
            kind = "tolerance"
            [workspace]
            n_poses = 100
            [tolerance]
            n_samples = 2000000
            batch_size = 20
            sobol_samples = 0
            """
        )
    )
    logs = tmp_path / "logs"
    scratch = tmp_path / "scratch"  # the worker's own folder: it never writes the logs root
    scratch.mkdir()
    proc = subprocess.Popen(
        [sys.executable, "-m", "pipeline", "run", str(cfg), "--logs", str(logs), "--jobs", "1", "--quiet"],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "TMPDIR": str(scratch)},
    )
    try:
        deadline = time.time() + 120
        msgs = []
        while time.time() < deadline:
            tmps = list(scratch.glob("ucr3-long-*/.run.mcap.*.tmp"))
            if tmps:
                msgs = _messages_in_partial_mcap(tmps[0], kind_of("tolerance").topic)
                if len(msgs) >= 24:
                    break
            time.sleep(0.2)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    msgs = _messages_in_partial_mcap(tmps[0], kind_of("tolerance").topic)
    assert len(msgs) >= 24 and [m["iteration"] for m in msgs] == list(range(len(msgs)))
    assert not (tmps[0].parent / "run.mcap").exists()
    assert not list(logs.glob("long/long-*/result.json")) and not list(logs.glob("long/long-*/run.mcap"))  # incomplete, redone on resume


def test_the_share_that_does_not_assemble_is_a_metric_everywhere(tmp_path, capsys):
    """p_no_assembly: a column of the results table, a field of every MCAP batch and a rerun
    series, a per-pose array of the run, and a plot of the comparison."""
    cfg = tmp_path / "edge.toml"
    cfg.write_text(
        textwrap.dedent("""
        [experiment]
        name = "edge"
        kind = "tolerance"
        [workspace]
        n_poses = 24
        [tolerance]
        n_samples = 80
        batch_size = 40
        sobol_samples = 0
        [sweep]
        grid = { "tolerances.scale" = [1.0, 4.0] }
        """)
    )
    assert run_campaign(cfg, logs_root=tmp_path / "logs", progress=False).ok
    table = pd.read_parquet(tmp_path / "logs" / "edge" / "results.parquet")
    assert "p_no_assembly" in table and table["p_no_assembly"].iloc[1] > table["p_no_assembly"].iloc[0] >= 0
    assert (table["n_solver_failures"] == 0).all()
    run_dir = tmp_path / "logs" / "edge" / table["run_id"].iloc[1]
    _summary, _meta, messages, _att, _schemas = read_mcap(run_dir / "run.mcap")
    batches = messages[kind_of("tolerance").topic]
    assert all("p_no_assembly" in m for m in batches) and batches[-1]["p_no_assembly"] == pytest.approx(table["p_no_assembly"].iloc[1])
    assert "/history/p_no_assembly" in read_rrd_scalars(run_dir / "run.rrd")
    per_pose = np.load(run_dir / "arrays.npz")["p_no_assembly"]
    assert per_pose.shape == (24,) and per_pose.mean() == pytest.approx(table["p_no_assembly"].iloc[1])
    assert main(["compare", "--campaign", "edge", "--by", "tolerances.scale", "--logs", str(tmp_path / "logs")]) == 0
    assert (tmp_path / "logs" / "edge" / "compare" / "by_tolerances.scale" / "tolerance_p_no_assembly.png").stat().st_size > 1000
    assert main(["table", "edge", "--logs", str(tmp_path / "logs")]) == 0
    assert "p_no_assembly" in capsys.readouterr().out


def test_resume_checks_sizes_and_verify_catches_what_sizes_miss(tmp_path, capsys):
    """result.json records every file's size and SHA-256: resume compares sizes (O(1) per
    run); ``ucr3 verify`` compares contents, marks the damaged run, and the next run redoes it."""
    cfg, runs = campaign(tmp_path, "tolerance")
    logs = str(tmp_path / "logs")
    (spec0, dir0), (spec1, dir1) = runs
    result = json.loads((dir0 / "result.json").read_text())
    assert set(result["files"]) == {"config.json", "history.json", "arrays.npz", "run.mcap", "run.rrd"}
    assert all(rec["size"] == (dir0 / n).stat().st_size and len(rec["sha256"]) == 64 for n, rec in result["files"].items())
    good = (dir0 / "run.mcap").read_bytes()
    # a truncated file: resume sees it by its size
    (dir0 / "run.mcap").write_bytes(good[:-100])
    assert not is_complete(dir0, spec0) and is_complete(dir1, spec1)
    # the same size, other bytes: only verify sees it
    (dir0 / "run.mcap").write_bytes(good[:200] + bytes(b ^ 0xFF for b in good[200:210]) + good[210:])
    assert is_complete(dir0, spec0)
    assert main(["verify", "--logs", logs]) == 1
    out = capsys.readouterr().out
    assert f"damaged: {spec0.run_id}: run.mcap does not match its recorded SHA-256" in out and "verified 2 complete runs: 1 damaged" in out
    assert not is_complete(dir0, spec0) and (dir0 / "result.damaged.json").exists()
    assert main(["status", "logtol", "--logs", logs]) == 0 and "damaged" in capsys.readouterr().out
    report = run_campaign(cfg, logs_root=tmp_path / "logs", progress=False)
    assert report.n_skipped == 1 and report.n_completed == 1
    assert (dir0 / "run.mcap").read_bytes() == good
    assert main(["verify", "logtol", "--logs", logs]) == 0 and "verified 2 complete runs: 0 damaged" in capsys.readouterr().out
    assert main(["verify", "nope", "--logs", logs]) == 2
