"""End-to-end tests of the campaign pipeline on small real campaigns."""

import contextlib
import json
import multiprocessing
import os
import pathlib
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np
import pandas as pd
import pytest

from pipeline.cli import main
from pipeline.config import ConfigError, load_campaign
from pipeline.execution.runner import run_campaign
from pipeline.tracking.catalog import Catalog
from pipeline.tracking.store import is_complete
from tests.factory import TOLERANCE, write
from ucr3core import Geometry, Workspace, forward_kinematics, inverse_kinematics


def test_table_has_one_row_per_run_with_the_right_values(tmp_path, small):
    report = run_campaign(small, logs_root=tmp_path / "logs", n_jobs=2, progress=False)
    assert report.ok and report.n_runs == 4 and report.n_completed == 4
    table = pd.read_parquet(report.table_path)
    assert len(table) == 4 and (table["status"] == "complete").all()
    assert list(table.columns[:7]) == ["run_id", "status", "kind", "param_geometry.eta", "param_tolerances.scale", "seed", "latest"]
    assert sorted(zip(table["param_geometry.eta"], table["param_tolerances.scale"])) == [(1.2, 0.5), (1.2, 1.0), (1.36, 0.5), (1.36, 1.0)]
    # the metrics are those of the run's own files, and physically ordered: twice the tolerance, about twice the error
    for eta in (1.2, 1.36):
        rows = table[table["param_geometry.eta"] == eta].set_index("param_tolerances.scale")
        assert 1.7 < rows.loc[1.0, "position_p95"] / rows.loc[0.5, "position_p95"] < 2.3
    shares = table[[c for c in table.columns if c.startswith("share_") and not c.endswith(("_ci_low", "_ci_high"))]].sum(axis=1)
    np.testing.assert_allclose(shares, 1.0, atol=1e-9)
    csv = pd.read_csv(report.table_path.with_suffix(".csv"))
    assert len(csv) == 4
    with Catalog(tmp_path / "logs" / "catalog.sqlite") as cat:
        rows = cat.runs("small")
    assert [r["status"] for r in rows] == ["complete"] * 4
    assert {r["run_id"] for r in rows} == set(table["run_id"])
    assert all(r["code_version"].startswith("ucr3") and r["duration_s"] > 0 for r in rows)
    assert rows[0]["metrics"]["position_p95"] == pytest.approx(table.set_index("run_id").loc[rows[0]["run_id"], "position_p95"])


def test_second_run_does_no_work(tmp_path, small):
    logs = tmp_path / "logs"
    first = run_campaign(small, logs_root=logs, progress=False)
    stamps = {p: p.stat().st_mtime_ns for p in logs.rglob("result.json")}
    second = run_campaign(small, logs_root=logs, progress=False)
    assert second.n_skipped == 4 and second.n_completed == 0 and second.ok
    assert {p: p.stat().st_mtime_ns for p in logs.rglob("result.json")} == stamps
    assert first.table_path.read_bytes() == second.table_path.read_bytes()


def test_jobs_1_and_2_give_identical_tables(tmp_path, small):
    a = run_campaign(small, logs_root=tmp_path / "a", n_jobs=1, progress=False)
    b = run_campaign(small, logs_root=tmp_path / "b", n_jobs=2, progress=False)
    pd.testing.assert_frame_equal(pd.read_parquet(a.table_path), pd.read_parquet(b.table_path))


def test_a_run_that_raises_leaves_the_others_complete(tmp_path, capsys, monkeypatch):
    """A run that raises while it computes (here: its runner, for the middle stroke) fails alone;
    the others complete and the failure is recorded with its traceback. (A workspace with no
    reachable pose, which used to fail here, is now refused when the config loads.)"""

    cfg = write(
        tmp_path,
        """
        [experiment]
        name = "fails"
        kind = "sensitivity"

        [workspace]
        n_poses = 32

        [sweep]
        grid = { "workspace.stroke" = [[250, 400], [245, 405], [240, 410]] }
        """,
    )
    from pipeline.kinds import get

    kind = get("sensitivity")
    real = kind.run

    def flaky(spec, rng, observer=None):
        if list(spec.config.workspace.stroke) == [245, 405]:
            raise ValueError("no reachable point (a failure while computing)")
        return real(spec, rng, observer)

    monkeypatch.setattr(kind, "run", flaky)
    assert main(["run", str(cfg), "--logs", str(tmp_path / "logs"), "--quiet", "--jobs", "1"]) == 1  # this process: the patch applies
    out = capsys.readouterr().out
    assert "1 failed" in out and "no reachable point" in out
    table = pd.read_parquet(tmp_path / "logs" / "fails" / "results.parquet")
    assert list(table["status"]) == ["complete", "failed", "complete"]
    failed = table.loc[1, "run_id"]
    assert "no reachable point" in (tmp_path / "logs" / "fails" / failed / "error.txt").read_text()
    with Catalog(tmp_path / "logs" / "catalog.sqlite") as cat:
        row = cat.run(failed)
    assert row["status"] == "failed" and "Traceback" in row["error"]


@pytest.mark.parametrize(
    "text, message",
    [
        ('[experiment]\nkind = "tolerance"\n[tolerance]\nn_sample = 10\n', "'tolerance.n_sample' must be one of the keys"),
        ('[experiment]\nkind = "tolerance"\n[geometry]\neta = "big"\n', "'geometry.eta' must be a number in \\[0.5, 4.0\\]; got 'big'"),
        ('[experiment]\nkind = "tolerance"\n[sweep]\ngrid = { "geometry.eta" = [1.0, 9.0] }\n', "'geometry.eta' must be a number in \\[0.5, 4.0\\]; got 9.0"),
        ('[experiment]\nkind = "tolerance"\n[sweep]\ngrid = { "geometry.eta" = [] }\n', "'sweep.grid.\"geometry.eta\"' must be a non-empty list"),
        ('[experiment]\nkind = "tolerance"\n[sweep]\ngrid = { "geometry.eta" = [1.2] }\nexclude = [{ "geometry.eta" = 1.2 }]\n', "at least one combination"),
        ('[experiment]\nkind = "sim"\n', "'experiment.kind' must be one of \\['tolerance', 'sensitivity', 'calibration', 'design'\\]; got 'sim'"),
        ('[experiment]\nkind = "tolerance"\n[tolerances.overrides]\nA9_z = 0.1\n', "'tolerances.overrides.A9_z' must be a parameter name"),
        ('[experiment]\nkind = "tolerance"\n[execution]\nn_jobs = 0\n', "'execution.n_jobs' must be an integer in \\[1, 1024\\]; got 0"),
        ("[experiment\nkind=1", "not valid TOML"),
    ],
)
def test_bad_config_is_refused_and_nothing_written(tmp_path, capsys, text, message):
    cfg = write(tmp_path, text, "bad.toml")
    logs = tmp_path / "logs"
    assert main(["run", str(cfg), "--logs", str(logs), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err
    assert pytest.importorskip("re").search(message, err), err
    assert not logs.exists()


def test_sweep_expansion_is_deterministic_and_like_parameter_grid(tmp_path):
    cfg = write(tmp_path, TOLERANCE.format(name="grid", extra='exclude = [{ "geometry.eta" = 1.2, "tolerances.scale" = 0.5 }]\nseeds = [3, 4]'))
    c = load_campaign(cfg)
    assert len(c.sweep) == 6
    runs = c.runs()
    assert [r.params for r in runs[:2]] == [(("geometry.eta", 1.2), ("tolerances.scale", 1.0))] * 2
    assert [r.seed for r in runs[:2]] == [3, 4]
    assert c.sweep[5] == c.sweep[-1]
    assert [r.run_id for r in load_campaign(cfg).runs()] == [r.run_id for r in runs]
    # the random stream is the campaign seed's spawn for the point, mixed with the seed value
    a, b = runs[0].seed_sequence(), runs[1].seed_sequence()
    assert a.generate_state(2).tolist() != b.generate_state(2).tolist()
    assert np.random.SeedSequence([5, 3]).spawn(1)[0].generate_state(2).tolist() == a.generate_state(2).tolist()
    with pytest.raises(IndexError):
        c.sweep[6]


def test_killed_campaign_is_completed_by_running_it_again(tmp_path):
    cfg = write(
        tmp_path,
        """
        [experiment]
        name = "killed"
        kind = "tolerance"

        [workspace]
        n_poses = 64

        [tolerance]
        n_samples = 400
        batch_size = 50
        sobol_samples = 0

        [sweep]
        grid = { "tolerances.scale" = [0.3, 0.5, 0.7, 0.9, 1.1, 1.3, 1.5, 1.7] }
        """,
    )
    logs = tmp_path / "logs"
    camp = logs / "killed"
    scratch = tmp_path / "scratch"  # where the killed workers' partial runs stay (not the machine's /tmp)
    scratch.mkdir()
    proc = subprocess.Popen(
        [sys.executable, "-m", "pipeline", "run", str(cfg), "--logs", str(logs), "--jobs", "2", "--quiet"],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "TMPDIR": str(scratch)},
    )
    deadline = time.time() + 120
    while time.time() < deadline and len(list(camp.glob("*/result.json"))) < 2:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done_before = len(list(camp.glob("*/result.json")))
    assert 2 <= done_before < 8, "the kill came too late to test anything"
    campaign = load_campaign(cfg)
    incomplete = [s for s in campaign.runs() if not is_complete(camp / s.run_id, s)]
    assert incomplete  # resume sees what is missing
    report = run_campaign(cfg, logs_root=logs, progress=False)
    assert report.ok and report.n_skipped >= 2 and report.n_skipped + report.n_completed == 8
    table = pd.read_parquet(report.table_path)
    assert len(table) == 8 and table["run_id"].is_unique and (table["status"] == "complete").all()
    with Catalog(logs / "catalog.sqlite") as cat:
        rows = cat.runs("killed")
    assert len(rows) == 8 and all(r["status"] == "complete" for r in rows)
    assert all(is_complete(camp / s.run_id, s) for s in campaign.runs())
    assert not list(logs.rglob("*.tmp"))


def test_two_campaigns_at_once_share_the_catalog(tmp_path):
    cfgs = [write(tmp_path, TOLERANCE.format(name=n, extra=""), f"{n}.toml") for n in ("one", "two")]
    logs = tmp_path / "logs"
    procs = [subprocess.Popen([sys.executable, "-m", "pipeline", "run", str(c), "--logs", str(logs), "--jobs", "1", "--quiet"]) for c in cfgs]
    assert [p.wait(timeout=300) for p in procs] == [0, 0]
    with Catalog(logs / "catalog.sqlite") as cat:
        assert cat.campaigns() == {"one": {"complete": 4}, "two": {"complete": 4}}


def _open_catalog(path, barrier, errors):
    barrier.wait()
    try:
        with Catalog(path) as cat:
            cat.campaigns()
    except Exception as exc:  # reported to the parent, which asserts there are none
        errors.put(repr(exc))


def test_catalog_created_by_many_processes_at_once(tmp_path):
    # Four processes released together on a new file: before the retry on
    # "database is locked" about one trial in seven failed here.
    ctx = multiprocessing.get_context("fork")
    errors = ctx.Queue()
    for trial in range(20):
        barrier = ctx.Barrier(4)
        procs = [ctx.Process(target=_open_catalog, args=(tmp_path / f"{trial}.sqlite", barrier, errors)) for _ in range(4)]
        for proc in procs:
            proc.start()
        for proc in procs:
            proc.join(timeout=60)
        assert [proc.exitcode for proc in procs] == [0, 0, 0, 0]
    assert errors.empty(), errors.get()


def test_status_show_table_commands(tmp_path, small, capsys):
    logs = str(tmp_path / "logs")
    assert main(["run", str(small), "--logs", logs, "--quiet"]) == 0
    capsys.readouterr()
    assert main(["status", "--logs", logs]) == 0
    assert "small: 4 complete" in capsys.readouterr().out
    assert main(["table", "small", "--logs", logs, "--format", "csv"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("run_id,param_geometry.eta,param_tolerances.scale,seed,status") and len(out) == 5
    run_id = out[1].split(",")[0]
    assert main(["show", run_id[:-3], "--logs", logs]) == 0
    shown = capsys.readouterr().out
    assert f"run {run_id}" in shown and "position_p95" in shown and "run.mcap" in shown
    assert main(["show", "nope", "--logs", logs]) == 2
    assert "no run 'nope'" in capsys.readouterr().err
    assert main(["table", "missing", "--logs", logs]) == 2


@pytest.mark.parametrize("name", ["paper_sensitivity", "eta_scales", "paper_calibration", "tolerance_sweep", "calibration_poses"])
def test_shipped_experiments_parse(name):
    import pathlib

    campaign = load_campaign(pathlib.Path(__file__).parent.parent / "experiments" / f"{name}.toml")
    assert len(campaign.sweep) >= 2 and campaign.execution.n_jobs == 2
    if name == "eta_scales":
        etas = {r.params_dict["geometry.eta"] for r in campaign.runs()}
        kinds = {r.config.kind for r in campaign.runs()}
        assert len(etas) >= 5 and kinds == {"sensitivity", "tolerance"}


def test_a_calibrated_geometry_file_drives_a_campaign(tmp_path):
    """The geometry file that ucr3 calibrate writes is what [geometry] file = ... loads."""
    from pipeline.io.measurements import write_geometry
    from ucr3core import Geometry

    true = Geometry.paper().perturbed(np.r_[[0.05] * 23])
    write_geometry(tmp_path / "robot.geometry.json", true, {"method": "lm"})
    cfg = write(
        tmp_path,
        """
        [experiment]
        name = "fromfile"
        kind = "sensitivity"
        [geometry]
        file = "robot.geometry.json"
        [workspace]
        n_poses = 32
        [sweep]
        grid = { "sensitivity.definition" = ["paper", "unit"] }
        """,
    )
    report = run_campaign(cfg, logs_root=tmp_path / "logs", progress=False)
    assert report.ok
    resolved = load_campaign(cfg).runs()[0].config.geometry
    assert resolved.file == str(tmp_path / "robot.geometry.json")
    missing = write(tmp_path, "[experiment]\nkind = 'sensitivity'\n[geometry]\nfile = 'nope.json'\n", "missing.toml")
    with pytest.raises(ConfigError, match="'geometry.file' must be a readable geometry file; got .*nope.json: no such geometry file"):
        load_campaign(missing)


def test_compilation_is_announced_and_kept_out_of_the_run_durations(tmp_path, small, monkeypatch):
    """A compilation is announced once in the parent when numba's cache is cold, whatever it
    takes (simulated: 0.4 s, twice the time after which a compilation that cannot be told from
    the cache is announced, made 0.2 s here); with a warm cache the parent loads nothing and says
    nothing; it is recorded apart from the runs' durations (workers compile nothing more: numba's
    cache is shared)."""
    import pipeline.execution.runner as runner
    import ucr3core

    said = []

    def compile_taking(seconds):
        def compiled(processes=1):
            time.sleep(seconds)
            return seconds

        return compiled

    monkeypatch.setattr(runner, "COMPILE_NOTICE_AFTER_S", 0.2)
    monkeypatch.setattr(runner, "ensure_compiled", compile_taking(0.4))
    monkeypatch.setattr(ucr3core, "kernels_cached", lambda: False)
    assert runner.compile_in_parent(said.append) == 0.4
    notice = f"compiling the numba kernels, once per installation (about {runner.COMPILE_S} s on 2 quiet cores; longer on a busy machine) ..."
    assert said == [notice, "compiled in 0 s (cached for the next runs)"]
    said.clear()
    monkeypatch.setattr(ucr3core, "kernels_cached", lambda: True)  # a warm cache: nothing to load here, nothing to say
    monkeypatch.setattr(runner, "ensure_compiled", lambda processes=1: pytest.fail("the kernels were loaded with a warm cache"))
    assert runner.compile_in_parent(said.append) == 0.0 and said == []
    monkeypatch.setattr(runner, "ensure_compiled", compile_taking(0.4))
    monkeypatch.setattr(ucr3core, "kernels_cached", lambda: None)  # cannot tell: by the time it takes
    assert runner.compile_in_parent(said.append) == 0.4 and len(said) == 2 and said[1].startswith("compiled in 0 s")
    said.clear()
    monkeypatch.setattr(runner, "ensure_compiled", compile_taking(0.0))
    assert runner.compile_in_parent(said.append) == 0.0 and said == []
    # a worker that compiles before its first run (a cluster's, say): 3 s, recorded apart
    counter = iter([0.0, 3.0])

    def first_run_compiles():
        seconds = next(counter, 0.0)
        time.sleep(seconds)
        return seconds

    from pipeline.execution import worker

    monkeypatch.setattr(worker, "ensure_compiled", first_run_compiles)
    report = run_campaign(small, logs_root=tmp_path / "logs", n_jobs=1, progress=False)  # sequential: this process
    results = [json.loads((tmp_path / "logs" / "small" / r / "result.json").read_text()) for r in pd.read_parquet(report.table_path)["run_id"]]
    assert sorted(r["compile_s"] for r in results) == [0.0, 0.0, 0.0, 3.0]
    assert all(r["finished"] - r["started"] < 3.0 for r in results)
    with Catalog(tmp_path / "logs" / "catalog.sqlite") as cat:
        assert all(row["duration_s"] < 3.0 for row in cat.runs("small"))


def test_a_killed_campaign_shows_interrupted_its_workers_exit_and_it_completes_again(tmp_path, capsys, monkeypatch):
    """SIGKILL to the campaign process only: its loky workers notice within seconds and exit;
    ``ucr3 status`` shows the runs it had in flight as interrupted; running it again completes.
    Each run takes about 3 s in its worker on an idle machine (16,000 samples over 100 poses, one
    thread), and the kill comes as soon as both are logging iterations, well inside them."""
    cfg = write(
        tmp_path,
        """
        [experiment]
        name = "killed"
        kind = "tolerance"
        [workspace]
        n_poses = 100
        [tolerance]
        n_samples = 16000
        batch_size = 500
        sobol_samples = 0
        [sweep]
        grid = { "tolerances.scale" = [0.5, 1.0] }
        [execution]
        n_jobs = 2
        """,
    )
    logs = tmp_path / "logs"
    scratch = tmp_path / "scratch"  # the workers' own folders
    scratch.mkdir()
    proc = subprocess.Popen(
        [sys.executable, "-m", "pipeline", "run", str(cfg), "--logs", str(logs), "--quiet"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "TMPDIR": str(scratch)},
    )
    workers, running, logged = [], [], []
    try:
        deadline = time.time() + 120
        while time.time() < deadline:
            if (logs / "catalog.sqlite").exists():
                with Catalog(logs / "catalog.sqlite") as cat:
                    running = [r for r in cat.runs("killed") if r["status"] == "running"]
                children = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()
                workers = [int(c) for c in children if _computing(int(c))]
                logged = list(scratch.glob("ucr3-killed-*/.run.mcap.*.tmp"))  # past the workers' start-up: logging iterations
                if len(running) == 2 and len(workers) >= 2 and len(logged) == 2:
                    break
            time.sleep(0.2)
        assert len(running) == 2 and len(workers) >= 2 and len(logged) == 2, "the campaign never had its two runs in flight"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    t = time.time()
    while time.time() - t < 60 and any(_exists(w) for w in workers):
        time.sleep(0.2)
    left = [w for w in workers if _exists(w)]
    for w in left:
        os.kill(w, signal.SIGKILL)
    assert not left, f"workers still computing {time.time() - t:.1f} s after the campaign was killed"
    assert len(list(scratch.glob("ucr3-killed-*/.run.mcap.*.tmp"))) == 2  # what the two runs had logged is still there
    assert main(["status", "killed", "--logs", str(logs)]) == 0
    out = capsys.readouterr().out
    assert out.count("interrupted") == 2, out
    monkeypatch.setenv("TMPDIR", str(scratch))
    tempfile.tempdir = None  # read TMPDIR again (in this process: the runs go sequentially here)
    try:
        report = run_campaign(cfg, logs_root=logs, n_jobs=1, progress=False)
    finally:
        tempfile.tempdir = None
    assert report.ok and report.n_completed == 2
    assert not list(scratch.glob("ucr3-killed-*"))  # the complete runs supersede the partial ones
    with Catalog(logs / "catalog.sqlite") as cat:
        rows = cat.runs("killed")
    assert [r["status"] for r in rows] == ["complete", "complete"] and all(r["worker"] for r in rows)


def _exists(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (exited, not yet reaped by its dead parent's reaper) counts as gone
    with contextlib.suppress(OSError):
        return pathlib.Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"
    return False


def _computing(pid):
    """A loky worker (a Python child of the campaign process, not its resource tracker)."""
    with contextlib.suppress(OSError):
        cmd = pathlib.Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        return "python" in cmd and "resource_tracker" not in cmd
    return False


def test_a_large_sweep_loads_lazily_and_still_refuses_a_bad_value(tmp_path):
    """Above VALIDATE_EVERY_RUN_UP_TO runs, each swept value is checked once and the runs are
    built when needed: 100 x 30 points x 2 seeds load at once; one bad value is named."""
    from pipeline.config.load import VALIDATE_EVERY_RUN_UP_TO

    etas = ", ".join(f"{1.0 + i / 100:.2f}" for i in range(100))
    scales = ", ".join(f"{0.1 * (i + 1):.1f}" for i in range(30))
    text = f"""
        [experiment]
        name = "big"
        kind = "tolerance"
        [sweep]
        grid = {{ "geometry.eta" = [{etas}], "tolerances.scale" = [{scales}] }}
        seeds = [0, 1]
        """
    camp = load_campaign(write(tmp_path, text))
    assert len(camp.sweep) == 6000 > VALIDATE_EVERY_RUN_UP_TO
    last = camp.runs()[-1]
    assert last.params_dict == {"geometry.eta": 1.99, "tolerances.scale": 3.0} and last.seed == 1
    assert len({s.run_id for s in camp.runs()}) == 6000
    with pytest.raises(ConfigError, match="geometry.eta"):
        load_campaign(write(tmp_path, text.replace("1.50,", "-1.50,"), name="bad.toml"))


def test_a_run_reports_the_fraction_it_has_done(tmp_path, small):
    """Each iteration writes the fraction done for the campaign's progress bar (batches of a
    tolerance study here: 48 samples in batches of 16, so 1/3, 2/3, 1)."""
    from pipeline.execution import progress, worker
    from pipeline.kinds import get

    spec = load_campaign(small).runs()[0]
    seen = []
    real = progress.ProgressObserver.record

    def spy(self, record):
        real(self, record)
        seen.append(progress.read_progress(tmp_path, [spec.run_id])[spec.run_id])

    import unittest.mock

    with unittest.mock.patch.object(progress.ProgressObserver, "record", spy):
        out = worker.compute_run(spec, "test", progress_dir=tmp_path)
    total = get(spec.config.kind).expected_iterations(spec.config)
    assert out.ok and len(seen) == total == len(json.loads(out.files["history.json"]))
    np.testing.assert_allclose(seen, np.arange(1, total + 1) / total, atol=1e-4)


def test_a_catalog_from_before_the_owner_and_worker_columns_is_migrated(tmp_path, small):
    """A catalog made before ``owner``/``worker`` existed gets them on opening; its runs left
    queued (no owner recorded) read as interrupted, and the next run completes them."""
    import sqlite3

    from pipeline.tracking.catalog import SCHEMA

    logs = tmp_path / "logs"
    logs.mkdir()
    old_schema = SCHEMA.replace(",\n    owner        TEXT,\n    worker       TEXT", "")
    assert "owner" not in old_schema
    db = sqlite3.connect(logs / "catalog.sqlite")
    db.executescript(old_schema)
    spec = load_campaign(small).runs()[0]
    db.execute(
        "INSERT INTO runs (run_id, campaign, kind, config_hash, params, status) VALUES (?, ?, ?, ?, '{}', 'queued')",
        (spec.run_id, spec.campaign, spec.config.kind, spec.config_hash),
    )
    db.commit()
    db.close()
    with Catalog(logs / "catalog.sqlite") as cat:
        assert {"owner", "worker"} <= {r["name"] for r in cat.db.execute("PRAGMA table_info(runs)")}
        assert cat.runs("small")[0]["status"] == "interrupted"
    assert run_campaign(small, logs_root=logs, progress=False).n_completed == 4
    with Catalog(logs / "catalog.sqlite") as cat:
        assert [r["status"] for r in cat.runs("small")] == ["complete"] * 4


def test_the_warm_up_names_an_unknown_part():
    from ucr3core.warmup import KERNEL_PARTS, compile_kernels

    with pytest.raises(ValueError, match=r"'parts' argument must hold names of \('forward', 'study', 'continuation'\); got \['nope'\]"):
        compile_kernels(parts=("forward", "nope"))
    assert KERNEL_PARTS == ("forward", "study", "continuation")


@pytest.mark.parametrize(
    "given, expected",
    [({}, "PASSIVE"), ({"OMP_WAIT_POLICY": "ACTIVE"}, "ACTIVE"), ({"GOMP_SPINCOUNT": "1000"}, None)],
)
def test_numbas_threads_sleep_when_idle_unless_the_user_says_otherwise(given, expected):
    """ucr3core sets OMP_WAIT_POLICY=PASSIVE on import (spinning threads take a busy machine's cores:
    docs/benchmarks.md) and keeps a policy the user set."""
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
    code = "import os, ucr3core; print(os.environ.get('OMP_WAIT_POLICY'))"
    out = subprocess.run([sys.executable, "-c", code], env={**env, **given}, capture_output=True, text=True, check=True).stdout.strip()
    assert out == str(expected)


#: Prints OPENBLAS_THREAD_TIMEOUT as numpy starts to load (OpenBLAS reads it then), then imports the module named by argv[1].
AT_NUMPY = """import os, sys
class AtNumpy:
    def find_spec(self, name, path=None, target=None):
        if name == "numpy":
            print(os.environ.get("OPENBLAS_THREAD_TIMEOUT"))
            sys.meta_path.remove(self)
sys.meta_path.insert(0, AtNumpy())
__import__(sys.argv[1])
"""


@pytest.mark.parametrize(
    "module, given, expected",
    [*((m, {}, "4") for m in ("ucr3core", "pipeline.execution.worker", "pipeline.cli", "ucr3")), ("ucr3core", {"OPENBLAS_THREAD_TIMEOUT": "28"}, "28")],
)
def test_openblas_threads_sleep_when_idle_unless_the_user_says_otherwise(module, given, expected):
    """ucr3core sets OPENBLAS_THREAD_TIMEOUT=4 on import, and every entry point (the core, a
    worker, the CLI, ``import ucr3``) imports it before numpy, whose OpenBLAS reads the variable
    as it loads (docs/benchmarks.md); a value the user set is kept. (The core and the command
    line load no numpy on import: numpy is imported after them.)"""
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_THREAD_TIMEOUT"}
    code = AT_NUMPY + "import numpy\n"
    out = subprocess.run([sys.executable, "-c", code, module], env={**env, **given}, capture_output=True, text=True, check=True).stdout.strip()
    assert out == expected


def _kernel_signatures():
    """``{(module, kernel): signatures compiled in this process}`` of every numba kernel."""
    from numba.core.registry import CPUDispatcher

    from ucr3core.mechanism import _fk_continuation, _fk_home, _fk_lanes, _fk_newton
    from ucr3core.uncertainty import _stats_numba

    return {
        (mod.__name__, name): set(f.signatures)
        for mod in (_fk_newton, _fk_lanes, _fk_continuation, _fk_home, _stats_numba)
        for name, f in vars(mod).items()
        if isinstance(f, CPUDispatcher)
    }


def test_the_warm_up_compiles_every_kernel_signature_the_shipped_campaigns_use():
    """compile_kernels() (what a campaign runs in the parent before its workers start) leaves
    nothing to compile for a run of each shipped campaign: no run's duration holds compilation."""
    from pipeline.kinds import get
    from ucr3core.warmup import compile_kernels

    compile_kernels()
    before = _kernel_signatures()
    root = pathlib.Path(__file__).resolve().parents[1] / "experiments"
    smaller = {"tolerance_design.toml": ["tolerance.n_samples=200", "workspace.n_poses=32", "design.max_iter=2"]}  # the same kernels, less work
    for path in sorted(root.glob("*.toml")):
        kinds_seen = set()
        for spec in load_campaign(path, smaller.get(path.name)).runs():
            if spec.config.kind in kinds_seen:
                continue
            kinds_seen.add(spec.config.kind)
            get(spec.config.kind).run(spec, np.random.default_rng(spec.seed_sequence()))
    new = {k: v - before.get(k, set()) for k, v in _kernel_signatures().items() if v - before.get(k, set())}
    assert not new, f"compiled during the runs, not by compile_kernels: {sorted(n for _, n in new)}"


def test_the_warm_up_compiles_each_kernel_once():
    """compile_kernels() in a fresh process gives every kernel one signature: a kernel called with
    a read-only array in one place and a writeable one in another (or a literal integer) compiles
    every kernel it calls twice (10 s of a cold compile of 42 s before ucr3core.threads.kernel_args;
    the test above: the campaigns add none)."""
    code = (
        "import json, tests.test_pipeline as t; from ucr3core.warmup import compile_kernels; compile_kernels(); "
        "print(json.dumps({f'{m}.{n}': [str(s) for s in v] for (m, n), v in t._kernel_signatures().items() if len(v) > 1}))"
    )
    root = pathlib.Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1]
    assert json.loads(out) == {}


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_writeable_arrays_of_one_pose_or_a_batch_compile_nothing_after_the_warm_up(backend):
    """forward_kinematics of one pose (lengths (3,), a guess (7,), writeable, as a user types them)
    from home and from a guess uses the kernels compile_kernels() compiled: a write flag is part of
    numba's argument type, and a second signature of the continuation costs 20 to 40 s cold."""
    from ucr3core.warmup import compile_kernels

    compile_kernels()
    before = _kernel_signatures()
    g = Geometry.paper(1.36)
    poses = Workspace().sample(g, 3, rng=1).poses.copy()  # writeable, as a user's own arrays are
    perturbed = g.perturbed(g.tolerances * 0.7)
    for pose, guess in [(poses[1], None), (poses[1], poses[1]), (poses, None), (poses, poses)]:  # one pose, and a batch
        got, ok = forward_kinematics(perturbed, inverse_kinematics(g, pose).copy(), guess, backend=backend)
        assert np.all(ok) and np.all(np.linalg.norm(got[..., :3] - pose[..., :3], axis=-1) < 5.0)
    new = {k: v - before.get(k, set()) for k, v in _kernel_signatures().items() if v - before.get(k, set())}
    assert not new, f"compiled by a one-pose call, not by compile_kernels: {sorted(n for _, n in new)}"


def test_numbas_cache_says_whether_the_kernels_must_compile(tmp_path):
    """kernels_cached(): True once compile_kernels() has run with this cache; False in a process
    whose cache folder (NUMBA_CACHE_DIR) is empty. (That it is True there after compiling is
    what benchmarks/bench_compile.py checks: a cold compilation takes a minute or more.)"""
    from ucr3core.warmup import compile_kernels, kernels_cached

    compile_kernels()
    assert kernels_cached() is True
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cold")}
    code = "from ucr3core.warmup import kernels_cached; print(kernels_cached())"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600, check=True)
    assert out.stdout.strip() == "False"
