"""Issue 22, classes 6 and 11: a lost worker costs its run one retry; the workers of a killed
campaign are gone within 2 s, whatever they are doing.

Each test starts a campaign as a subprocess in a session of its own (so that every process it
starts can be found and, in ``finally``, ended), waits for readiness (files the campaign
writes), never for a fixed time."""

import contextlib
import hashlib
import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from tests.factory import write

SIX = """
[experiment]
name = "six"
kind = "tolerance"
seed = 3

[workspace]
n_poses = 24

[tolerance]
n_samples = {n_samples}
batch_size = {batch_size}
sobol_samples = 0

[sweep]
grid = {{ "tolerances.scale" = [{scales}] }}
"""


def _session(sid: int) -> list[int]:
    """The live processes of the session ``sid`` (zombies count as gone)."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        with contextlib.suppress(OSError, IndexError):
            fields = pathlib.Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
            if int(fields[3]) == sid and fields[0] != "Z":  # state, ppid, pgrp, session
                out.append(int(entry))
    return out


def _wait(condition, what: str, timeout: float = 180.0):
    deadline = time.time() + timeout
    while time.time() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


def _start(cfg, logs, scratch, *args):
    return subprocess.Popen(
        [sys.executable, "-m", "pipeline", "run", str(cfg), "--logs", str(logs), "--jobs", "2", "--quiet", *args],
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "TMPDIR": str(scratch)},
    )


def _end(proc):
    """End the campaign's whole session (it, its workers, their trackers)."""
    for pid in [proc.pid, *_session(proc.pid)]:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(pid, signal.SIGKILL)
    with contextlib.suppress(Exception):
        proc.communicate(timeout=30)


def _flights(scratch):
    """``{run id: worker pid}`` of the runs the campaign's workers have started."""
    out = {}
    for path in scratch.glob("ucr3-flight-*/*"):
        with contextlib.suppress(OSError, ValueError):
            out[path.name] = int(path.read_text())
    return out


def _results(logs):
    table = pd.read_parquet(logs / "six" / "results.parquet").set_index("run_id")
    mcaps = {r: hashlib.sha256((logs / "six" / r / "run.mcap").read_bytes()).hexdigest() for r in table.index if table.loc[r, "status"] == "complete"}
    return table, mcaps


@pytest.fixture(scope="module")
def six(tmp_path_factory):
    """A campaign of 6 runs of a few seconds each, and its undisturbed results."""
    from pipeline.execution.runner import run_campaign

    root = tmp_path_factory.mktemp("six")
    cfg = write(root, SIX.format(n_samples=800, batch_size=100, scales="0.4, 0.6, 0.8, 1.0, 1.2, 1.4"), name="six.toml")
    assert run_campaign(cfg, logs_root=root / "undisturbed", progress=False, n_jobs=2).ok
    return cfg, _results(root / "undisturbed")


def _kill_workers_of_one_run(cfg, logs, scratch, times: int):
    """Run the campaign and SIGKILL the worker of the first run that starts, then (``times=2``)
    the fresh worker of its retry; ``(run id, exit code, stdout, stderr)``."""
    scratch.mkdir()
    proc = _start(cfg, logs, scratch)
    try:
        run_id, pid = next(iter(_wait(lambda: _flights(scratch), "a worker to start a run").items()))
        for attempt in range(times):
            os.kill(pid, signal.SIGKILL)
            if attempt + 1 < times:
                pid = _wait(lambda old=pid: _flights(scratch).get(run_id) not in (None, old) and _flights(scratch)[run_id], "the retry on a fresh worker")
        out, err = proc.communicate(timeout=300)
    finally:
        _end(proc)
    return run_id, proc.returncode, out, err


def test_a_lost_worker_costs_its_run_one_retry_and_the_campaign_goes_on(six, tmp_path):
    """SIGKILL of the worker computing one run: exit 0, every run complete once, and results
    (metrics and MCAP files, byte for byte) identical to an undisturbed run."""
    cfg, (table, mcaps) = six
    logs = tmp_path / "logs"
    run_id, code, out, err = _kill_workers_of_one_run(cfg, logs, tmp_path / "scratch", times=1)
    assert code == 0, err
    (lost,) = [line for line in err.splitlines() if "a worker was lost" in line]
    assert lost.startswith("ucr3: a worker was lost (exit code SIGKILL(-9)) while computing ") and run_id in lost
    assert "Traceback" not in err and "Detailed tracebacks" not in err
    after, after_mcaps = _results(logs)
    assert (after["status"] == "complete").all() and len(after) == 6
    metrics = [c for c in table.columns if c.startswith(("position_", "orientation_", "p_no_assembly"))]
    assert np.array_equal(after.loc[table.index, metrics].to_numpy(float), table[metrics].to_numpy(float), equal_nan=True)
    assert after_mcaps == mcaps  # the retried run too: the same dice, the same log


def test_a_run_whose_worker_is_lost_twice_fails_with_one_line_and_the_rest_complete(six, tmp_path):
    cfg, (table, mcaps) = six
    logs = tmp_path / "logs"
    run_id, code, out, err = _kill_workers_of_one_run(cfg, logs, tmp_path / "scratch", times=2)
    assert code == 1, err
    failed = [line for line in out.splitlines() if line.startswith("  failed:")]
    assert len(failed) == 1 and run_id in failed[0] and "was lost twice (exit code SIGKILL(-9); then exit code SIGKILL(-9))" in failed[0]
    after, after_mcaps = _results(logs)
    assert after.loc[run_id, "status"] == "failed" and (after.drop(run_id)["status"] == "complete").all()
    assert after_mcaps == {r: h for r, h in mcaps.items() if r != run_id}


@pytest.mark.parametrize("moment", ["inside a long kernel call", "between short runs"])
@pytest.mark.parametrize("trials", [pytest.param(1, id="1"), pytest.param(20, id="20", marks=pytest.mark.slow)])
def test_the_workers_of_a_killed_campaign_are_gone(tmp_path, moment, trials):
    """SIGKILL of the campaign process: no process of it (workers, resource trackers) is left,
    whether the workers are inside a long kernel call (one batch of 20,000 samples over 200
    poses: seconds in compiled code) or between runs (handing back results, waiting). Each
    trial prints how long they took to go (under 2 s on an idle machine: a worker checks its
    parent every 0.25 s); the test waits up to 60 s for them, so a busy machine does not fail it."""
    if moment == "inside a long kernel call":
        text = SIX.format(n_samples=20000, batch_size=20000, scales="0.5, 1.0, 1.5, 2.0").replace("n_poses = 24", "n_poses = 200")
    else:
        text = SIX.format(n_samples=32, batch_size=32, scales=", ".join(f"{0.05 * k:.2f}" for k in range(1, 41)))
    cfg = write(tmp_path, text, name="six.toml")
    rng = np.random.default_rng(22)
    lingered = []
    for trial in range(trials):
        logs, scratch = tmp_path / f"logs{trial}", tmp_path / f"scratch{trial}"
        scratch.mkdir()
        proc = _start(cfg, logs, scratch, "--rerun", "all")
        try:
            _wait(lambda s=scratch: len(_flights(s)) >= 2, "both workers to start a run")
            if moment == "between short runs":
                n = len(_flights(scratch)) + int(rng.integers(0, 8))
                _wait(lambda s=scratch, n=n: len(_flights(s)) >= n, "more runs")
            else:
                time.sleep(float(rng.uniform(0, 0.5)))  # where in the kernel call: a random moment, not a wait for readiness
            processes = _session(proc.pid)
            assert len(processes) >= 3  # the campaign and its two workers at least
            os.kill(proc.pid, signal.SIGKILL)
            killed = time.time()
            proc.wait()
            while _session(proc.pid) and time.time() - killed < 60:
                time.sleep(0.02)
            lingered.append((time.time() - killed, len(_session(proc.pid))))
        finally:
            _end(proc)
    print(f"\n{moment}: {trials} kills, every process gone after at most {max(t for t, _ in lingered):.2f} s")
    assert all(n == 0 for _, n in lingered), lingered
