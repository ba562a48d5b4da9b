"""Reliability and security (issue 14): one writer per campaign, identity of every input,
bad input refused before anything runs."""

import json
import pathlib
import threading

import pytest

from pipeline.cli import main
from pipeline.config import ConfigError, load_campaign
from pipeline.execution.runner import campaign_lock, run_campaign
from pipeline.io.measurements import write_geometry
from pipeline.tracking.catalog import Catalog
from tests.factory import TINY, write
from ucr3core import Geometry


def test_a_second_run_of_a_running_campaign_exits_2_naming_the_holder(tmp_path, capsys):
    small = write(tmp_path, TINY.format(name="small", extra=""))
    camp = tmp_path / "logs" / "small"
    camp.mkdir(parents=True)
    with campaign_lock(camp, "small"):
        assert main(["run", str(small), "--logs", str(tmp_path / "logs"), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert "campaign small is running" in err and "pid" in err
        other = write(tmp_path, TINY.format(name="other", extra=""), name="other.toml")
        assert main(["run", str(other), "--logs", str(tmp_path / "logs"), "--quiet"]) == 0  # another campaign does not wait
    assert not any((camp).glob("small-*"))  # the refused run wrote nothing
    assert main(["run", str(small), "--logs", str(tmp_path / "logs"), "--quiet"]) == 0  # the lock went with its holder


@pytest.mark.parametrize("trials", [pytest.param(5, id="5"), pytest.param(20, id="20", marks=pytest.mark.slow)])
def test_the_same_campaign_started_twice_at_once(tmp_path, trials):
    """Two `run`s of one campaign released at the same instant, ``trials`` times (5 in CI, 20
    under ``-m slow``): one computes, the other is refused (or finds everything complete); each
    point has one run folder, the catalog and the table agree, and no complete run holds an error.txt."""
    small = write(tmp_path, TINY.format(name="small", extra=""))
    n_runs = len(load_campaign(small).runs())
    for trial in range(trials):
        logs = tmp_path / f"logs{trial}"
        barrier = threading.Barrier(2)
        outcomes = []

        def go(barrier=barrier, outcomes=outcomes, logs=logs):
            barrier.wait()
            try:
                outcomes.append(run_campaign(small, logs_root=logs, n_jobs=1, progress=False))
            except ValueError as exc:
                outcomes.append(str(exc))

        threads = [threading.Thread(target=go) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        reports = [o for o in outcomes if not isinstance(o, str)]
        refused = [o for o in outcomes if isinstance(o, str)]
        assert all("is running" in r for r in refused) and len(reports) >= 1
        assert sum(r.n_completed for r in reports) == n_runs and all(r.n_failed == 0 for r in reports)
        folders = sorted(p.name for p in (logs / "small").glob("small-*"))
        assert len(folders) == n_runs and not list((logs / "small").glob("small-*/error.txt"))
        with Catalog(logs / "catalog.sqlite") as cat:
            assert {r["run_id"]: r["status"] for r in cat.runs("small")} == {f: "complete" for f in folders}


def test_the_same_campaign_started_twice_at_once_by_two_processes(tmp_path):
    """As above with two `ucr3 run` processes (the lock is the kernel's, per open file): one
    exits 0, the other 0 (everything complete by then) or 2 naming the first."""
    import os
    import subprocess
    import sys

    small = write(tmp_path, TINY.format(name="small", extra=""))
    logs = tmp_path / "logs"
    cmd = [sys.executable, "-m", "pipeline", "run", str(small), "--logs", str(logs), "--quiet", "--jobs", "1"]
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env) for _ in range(2)]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    codes = sorted(code for code, _ in results)
    assert codes in ([0, 0], [0, 2]), results
    assert all("is running" in err for code, err in results if code == 2)
    folders = sorted(p.name for p in (logs / "small").glob("small-*"))
    assert len(folders) == len(load_campaign(small).runs()) and not list((logs / "small").glob("small-*/error.txt"))
    with Catalog(logs / "catalog.sqlite") as cat:
        assert {r["run_id"]: r["status"] for r in cat.runs("small")} == {f: "complete" for f in folders}


def test_a_geometry_file_is_part_of_the_identity(tmp_path):
    geo = tmp_path / "robot.geometry.json"
    write_geometry(geo, Geometry.paper(1.36))
    cfg = write(
        tmp_path,
        TINY.format(name="g", extra="").replace("[sweep]", '[geometry]\nfile = "robot.geometry.json"\n\n[sweep]').replace('"geometry.eta" = [1.2, 1.36], ', ""),
    )
    first = {s.run_id for s in load_campaign(cfg).runs()}
    write_geometry(geo, Geometry.paper(1.8))
    assert {s.run_id for s in load_campaign(cfg).runs()}.isdisjoint(first)


@pytest.mark.parametrize(
    "content, expected",
    [
        ("{not json", "not a JSON geometry file"),
        ('{"wrong": 1}', "not a valid geometry"),
        ("[1, 2]", "expected an object"),
        (None, "not a regular file"),
    ],
)
def test_a_bad_geometry_file_is_refused_when_loaded(tmp_path, content, expected):
    geo = tmp_path / "robot.geometry.json"
    if content is None:
        geo.mkdir()
    else:
        geo.write_text(content)
    cfg = write(tmp_path, TINY.format(name="g", extra="").replace("[sweep]", '[geometry]\nfile = "robot.geometry.json"\n\n[sweep]'))
    with pytest.raises(ConfigError, match=f"geometry.file.*{expected}"):
        load_campaign(cfg)


def test_a_geometry_file_with_nan_is_refused(tmp_path):
    geo = tmp_path / "robot.geometry.json"
    write_geometry(geo, Geometry.paper(1.36))
    data = json.loads(geo.read_text())
    data["eta"] = float("nan")
    geo.write_text(json.dumps(data))
    cfg = write(tmp_path, TINY.format(name="g", extra="").replace("[sweep]", '[geometry]\nfile = "robot.geometry.json"\n\n[sweep]'))
    with pytest.raises(ConfigError, match="geometry.file"):
        load_campaign(cfg)


def _snapshot(root):
    """Every file's size and modification time, but SQLite's -wal and -shm: a read-only connection to a
    WAL database makes them where the folder lets it (on a read-only root it opens the file as immutable)."""
    return {p.relative_to(root): (p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*") if not p.name.endswith(("-wal", "-shm"))}


@pytest.fixture
def done(tmp_path, monkeypatch):
    """A complete tiny campaign run from one folder with a relative logs root."""
    small = write(tmp_path, TINY.format(name="small", extra=""))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main(["run", str(small), "--logs", "logs", "--quiet"]) == 0
    monkeypatch.chdir(tmp_path)
    return work / "logs", load_campaign(small).runs()


@pytest.mark.parametrize("damage", ["truncated", "garbage", "zeroed header", "overwritten pages"])
def test_a_damaged_catalog_is_rebuilt_from_the_run_folders(done, damage, capsys):
    logs, specs = done
    catalog = logs / "catalog.sqlite"
    data = bytearray(catalog.read_bytes())
    if damage == "truncated":
        data = data[: len(data) // 3]
    elif damage == "garbage":
        data = bytearray(b"\x8f garbage " * (len(data) // 10))
    elif damage == "zeroed header":
        data[:100] = bytes(100)
    else:
        page = 4096
        for k in (1, 2):
            data[k * page : (k + 1) * page] = bytes(range(256)) * (page // 256)
    catalog.write_bytes(bytes(data))
    capsys.readouterr()
    assert main(["status", "small", "--logs", str(logs)]) == 0
    out, err = capsys.readouterr()
    assert out.count(" complete ") == len(specs), out
    assert "catalog" in err and "run folders" in err
    assert main(["run", str(logs / "small" / "campaign.toml"), "--logs", str(logs), "--quiet"]) == 0  # rebuilt on disk, nothing redone
    out, err = capsys.readouterr()
    assert f"{len(specs)} already complete" in out
    with Catalog(catalog) as cat:
        assert {r["run_id"] for r in cat.runs("small")} == {s.run_id for s in specs}


def test_verify_rebuilds_the_catalog_on_request(done, capsys):
    logs, specs = done
    (logs / "catalog.sqlite").unlink()
    assert main(["verify", "--rebuild-catalog", "--logs", str(logs)]) == 0
    out = capsys.readouterr().out
    assert f"rebuilt the catalog from the run folders: {len(specs)} runs" in out and f"verified {len(specs)} complete runs: 0 damaged" in out


def test_read_only_commands_write_nothing_and_find_runs_from_anywhere(done, capsys, tmp_path):
    logs, specs = done  # run from tmp_path/work with --logs logs: the cwd is now tmp_path
    before = _snapshot(logs)
    run_id = specs[0].run_id
    assert main(["status", "--logs", str(logs)]) == 0
    assert main(["show", run_id, "--logs", str(logs)]) == 0
    shown = capsys.readouterr().out
    assert "run.mcap" in shown and "result.json" in shown  # the folder is found although the run was started elsewhere
    assert main(["replay", run_id, "--mcap", "--logs", str(logs)]) == 0
    assert main(["table", "small", "--logs", str(logs)]) == 0
    assert _snapshot(logs) == before
    with Catalog(logs / "catalog.sqlite", readonly=True) as cat:
        assert all(pathlib.Path(r["path"]).is_absolute() and pathlib.Path(r["path"]).is_dir() for r in cat.runs("small"))


def test_a_missing_catalog_is_read_from_the_folders_without_writing(done, capsys):
    logs, specs = done
    (logs / "catalog.sqlite").unlink()
    for extra in logs.glob("catalog.sqlite-*"):
        extra.unlink()
    capsys.readouterr()
    assert main(["status", "small", "--logs", str(logs)]) == 0
    out, err = capsys.readouterr()
    assert out.count(" complete ") == len(specs) and "is missing" in err
    assert not (logs / "catalog.sqlite").exists()  # status only reads


def test_a_run_removes_only_the_scratch_of_its_dead_attempts(tmp_path):
    """The same run computed for two logs roots on one machine: neither removes the other's
    scratch folder (it did, and the other run failed); a killed attempt's folder is removed."""
    import subprocess
    import sys

    from pipeline.execution.runner import compute_run

    spec = load_campaign(write(tmp_path, TINY.format(name="small", extra=""))).runs()[0]
    alive = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    try:
        other = tmp_path / f"ucr3-{spec.run_id}-{alive.pid}-abc123"
        killed = tmp_path / f"ucr3-{spec.run_id}-{dead.pid}-def456"
        other.mkdir()
        killed.mkdir()
        out = compute_run(spec, "test", scratch_root=tmp_path)
        assert out.ok
        assert other.exists() and not killed.exists()
        assert not [p for p in tmp_path.glob(f"ucr3-{spec.run_id}-*") if p not in (other,)]  # its own is gone too
    finally:
        alive.kill()
        alive.wait()


def test_a_full_disk_is_one_line_and_exit_1(tmp_path, monkeypatch, capsys):
    import errno

    from pipeline.execution import runner

    small = write(tmp_path, TINY.format(name="small", extra=""))

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "logs" / "small" / "campaign.toml"))

    monkeypatch.setattr(runner, "write_campaign_file", full)
    assert main(["run", str(small), "--logs", str(tmp_path / "logs"), "--quiet"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"ucr3 run: error: No space left on device ({tmp_path / 'logs' / 'small' / 'campaign.toml'})"]


@pytest.mark.parametrize(
    "body, key",
    [
        ('[experiment]\nname = "' + "a" * 250 + '"\nkind = "tolerance"\n', "experiment.name"),
        ('[experiment]\nkind = "tolerance"\n[execution]\nn_jobs = 99999999999999999999\n', "execution.n_jobs"),
        ('[experiment]\nkind = "tolerance"\n[tolerances]\nscale = 1e400\n', "tolerances.scale"),
        ('[experiment]\nkind = "tolerance"\n[execution]\nbackend = "dask"\nscheduler = 5\n', "execution.scheduler"),
        ('[experiment]\nkind = "tolerance"\n[execution]\nbackend = "dask"\nscheduler = "tcp://10.1.2.3:8786"\n', "beyond this machine"),
        ('[experiment]\nkind = "tolerance"\n[execution]\nbackend = "dask"\nscheduler = "tcp://127.0.0.1:9"\n', "does not answer"),
        ('[experiment]\nkind = "tolerance"\n[tolerances]\nscale = 0\n', "tolerances.scale"),
        ('[experiment]\nkind = "tolerance"\ndescription = {a = 1}\n', "experiment.description"),
        ('[experiment]\nkind = "tolerance"\n[sweep]\ngrid = {}\n', "sweep.grid"),
        ('[experiment]\nkind = "tol\udcff"\n', "not UTF-8"),
        ('[experiment]\nkind = "tolerance"\n[workspace]\nz_range = [0.0, 1.0]\n', "'workspace' must be a workspace with reachable poses"),
        ('[experiment]\nkind = "tolerance"\n[geometry]\nplatform_radius = 1e9\n', "'workspace' must be a workspace with reachable poses"),
    ],
)
def test_bad_input_exits_2_naming_it_and_writes_nothing(tmp_path, capsys, body, key):
    cfg = tmp_path / "c.toml"
    cfg.write_bytes(body.encode("utf-8", "surrogateescape"))
    logs = tmp_path / "logs"
    assert main(["run", str(cfg), "--logs", str(logs), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert key in err and "Traceback" not in err
    assert not logs.exists()


def test_a_bom_is_read_and_the_logs_root_must_be_a_folder(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_bytes(b"\xef\xbb\xbf" + TINY.format(name="bom", extra="").encode())
    assert len(load_campaign(cfg).runs()) == 4
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["run", str(cfg), "--logs", str(afile), "--quiet"]) == 2
    assert "names a file" in capsys.readouterr().err
    assert main(["compare", "--campaign", "../x/y", "--by", "geometry.eta", "--logs", str(tmp_path)]) == 2
    assert "campaign name" in capsys.readouterr().err


def test_standard_errors_and_identifiability_take_memory_linear_in_the_rows(monkeypatch):
    """60,000 rows: a (rows x rows) left factor would be 28.8 GB (the old full SVD); the thin one
    gives the same standard errors as the covariance formula, with the null space found."""
    import numpy as np

    from ucr3core.calibration.reduced import standard_errors, thin_svd

    rng = np.random.default_rng(0)
    J = rng.standard_normal((60000, 23))
    J[:, 22] = J[:, 0] + J[:, 1]  # one exact null combination
    r = rng.standard_normal(60000)
    se = standard_errors(J, r)
    assert np.isinf(se[[0, 1, 22]]).all() and np.isfinite(se[2:22]).all()
    small = J[:200, 2:22]
    s2 = float(np.sum(r[:200] ** 2)) / (200 - 20)  # r: the residual at the solution, as the calibration passes it
    expect = np.sqrt(s2 * np.diag(np.linalg.inv(small.T @ small)))
    np.testing.assert_allclose(standard_errors(small, r[:200]), expect, rtol=1e-8)
    from ucr3core.calibration import reduced

    monkeypatch.setattr(reduced, "QR_BLOCK", 7000)  # several blocks of rows
    s, Vt = thin_svd(J, np.arange(1, 24))
    _, s_full, Vt_full = np.linalg.svd(J / np.arange(1, 24), full_matrices=False)
    np.testing.assert_allclose(s[:22], s_full[:22], rtol=1e-10)
    assert s[22] < 1e-12 * s[0] and s_full[22] < 1e-12 * s[0]  # the null direction: zero to roundoff
    np.testing.assert_allclose(np.abs(Vt[:21]), np.abs(Vt_full[:21]), atol=1e-9)  # up to sign (the last two: tiny and equal-ish)
    assert Vt.shape == (23, 23)


@pytest.fixture
def small_disk(tmp_path):
    """A real 4 MiB file system (tmpfs) with about 50 KiB free: a disk that fills during a run, and
    holds the whole campaign (4 runs of about 400 KiB) once the filler is gone."""
    import shutil
    import subprocess

    disk = tmp_path / "disk"
    disk.mkdir()
    if (
        shutil.which("mount") is None
        or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(disk)], capture_output=True, check=False).returncode
    ):
        pytest.skip("mounting a small tmpfs needs root (CAP_SYS_ADMIN)")
    try:
        (disk / "filler").write_bytes(b"\0" * 4_142_000)
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)


def _ucr3(args, env=None, timeout=180):
    """The CLI in a process of its own (a full disk may leave rerun's writer dead in it)."""
    import os
    import subprocess
    import sys

    return subprocess.run(
        [sys.executable, "-m", "pipeline", *args], capture_output=True, text=True, timeout=timeout, env={**os.environ, **(env or {})}, check=False
    )


def _own_lines(stderr):
    """stderr without rerun's own log lines (they name the same cause, in rerun's words)."""
    return [line for line in stderr.splitlines() if line.strip() and "re_log_encoding" not in line and "re_sdk" not in line]


@pytest.mark.parametrize("full", ["scratch", "logs"])
def test_a_disk_that_fills_during_a_run_is_one_line_exit_1_and_nothing_half_written(tmp_path, small_disk, full):
    """A real full disk under the workers' scratch folders (rerun's file writer dies there) or
    under the logs root (the parent's writes): exit 1 with one line naming the file, within
    seconds (not rerun's wait without end), no half-written run folder; with room again the
    same command completes the campaign."""
    small = write(tmp_path, TINY.format(name="small", extra=""))
    logs = small_disk / "logs" if full == "logs" else tmp_path / "logs"
    env = {"TMPDIR": str(small_disk)} if full == "scratch" else {}
    proc = _ucr3(["run", str(small), "--logs", str(logs), "--quiet", "execution.n_jobs=1"], env=env)
    assert proc.returncode == 1, proc.stderr
    lines = _own_lines(proc.stderr)
    assert len(lines) == 1 and str(small_disk) in lines[0], lines
    assert lines[0].startswith("ucr3 run: error: No space left on device (") or lines[0].startswith(
        f"ucr3 run: error: the catalog ({logs / 'catalog.sqlite'}) could not be written: database or disk is full"
    ), lines
    assert "Traceback" not in proc.stderr
    camp = logs / "small"
    assert not list(camp.glob(".*.incoming")) and not [p for p in camp.glob("small-*") if not (p / "result.json").exists() and not (p / "error.txt").exists()]
    assert not list(small_disk.glob("ucr3-small-*"))  # the scratch folders went with the failure
    (small_disk / "filler").unlink()
    if full == "logs":
        again = _ucr3(["run", str(small), "--logs", str(logs), "--quiet", "execution.n_jobs=1"])  # the same command
        assert again.returncode == 0, again.stderr
        assert len(list(camp.glob("small-*/result.json"))) == len(load_campaign(small).runs())


def test_a_read_only_file_system_serves_the_read_only_commands_and_refuses_run_in_one_line(tmp_path, capfd):
    """A logs root on a file system mounted read-only (root ignores permission bits; a
    read-only mount it cannot): status, show, table and replay --mcap work (here, in this
    process: they start nothing); run exits 1 with one line naming the file it could not write
    (in a process of its own, to see all it prints)."""
    import shutil
    import subprocess

    disk = tmp_path / "disk"
    disk.mkdir()
    if (
        shutil.which("mount") is None
        or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=8m", "tmpfs", str(disk)], capture_output=True, check=False).returncode
    ):
        pytest.skip("mounting a tmpfs needs root (CAP_SYS_ADMIN)")
    try:
        small = write(tmp_path, TINY.format(name="small", extra=""))
        logs = disk / "logs"
        assert run_campaign(small, logs_root=logs, n_jobs=1, progress=False).ok
        run_id = load_campaign(small).runs()[0].run_id
        assert subprocess.run(["mount", "-o", "remount,ro", str(disk)], capture_output=True, check=False).returncode == 0
        with pytest.raises(OSError):
            (logs / "probe").write_text("x")  # read-only for root too
        capfd.readouterr()
        for args in (["status"], ["show", run_id], ["table", "small"], ["replay", run_id, "--mcap"]):
            code = main([*args, "--logs", str(logs)])
            out, err = capfd.readouterr()
            assert code == 0 and "Traceback" not in err, (args, err)
            if args == ["status"]:
                assert out.strip().startswith("small: 4 complete; ") and out.strip().endswith(" on disk"), out
        other = write(tmp_path, TINY.format(name="other", extra=""), name="other.toml")
        proc = _ucr3(["run", str(other), "--logs", str(logs), "--quiet"])
        lines = _own_lines(proc.stderr)
        assert proc.returncode == 1 and len(lines) == 1 and "Read-only file system" in lines[0] and str(logs) in lines[0], proc.stderr
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)
