"""The Dask backend (``execution.backend = "dask"``): the local results, progress from inside
the runs, and workers that share no folder with the parent. One scheduler and two ``dask
worker`` processes serve the module (their start-up, a few CPU-seconds each, is paid once)."""

import contextlib
import os
import pathlib
import signal
import subprocess
import sys

import pandas as pd
import pytest

from pipeline.config import load_campaign
from pipeline.execution.runner import run_campaign
from tests.factory import TOLERANCE, write


@pytest.fixture(scope="module")
def small_local(tmp_path_factory):
    """``(config, table)`` of the campaign ``small`` run here on 2 local workers: the results
    the Dask backend must give."""
    root = tmp_path_factory.mktemp("small_local")
    cfg = write(root, TOLERANCE.format(name="small", extra=""))
    return cfg, pd.read_parquet(run_campaign(cfg, logs_root=root / "logs", n_jobs=2, progress=False).table_path)


@pytest.fixture(scope="module")
def dask_elsewhere(tmp_path_factory):
    """``(scheduler address, folder)``: a Dask scheduler here and two ``dask worker`` processes
    (one thread each) whose working folder and TMPDIR are another folder than any test's; the
    workers' sessions are ended on leaving."""
    distributed = pytest.importorskip("distributed")
    import shutil

    elsewhere = tmp_path_factory.mktemp("elsewhere")
    dask = shutil.which("dask", path=str(pathlib.Path(sys.executable).parent))
    with distributed.LocalCluster(n_workers=0, processes=True, host="127.0.0.1", dashboard_address=None) as cluster:
        workers = []
        try:
            for _ in range(2):
                workers.append(
                    subprocess.Popen(
                        [dask, "worker", cluster.scheduler_address, "--nthreads", "1", "--no-dashboard", "--local-directory", str(elsewhere)],
                        cwd=elsewhere,
                        env={**os.environ, "TMPDIR": str(elsewhere)},
                        stdout=subprocess.DEVNULL,
                        stderr=subprocess.DEVNULL,
                        start_new_session=True,
                    )
                )
            with distributed.Client(cluster.scheduler_address) as client:
                client.wait_for_workers(2, timeout=120)
            yield cluster.scheduler_address, elsewhere
        finally:
            for w in workers:
                w.terminate()
            for w in workers:
                try:
                    w.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    pass
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(w.pid, signal.SIGKILL)
                w.wait()


def test_dask_backend_gives_the_local_results(tmp_path, small_local, dask_elsewhere):
    """... and the progress inside its runs reaches the parent's bar as Dask events
    (each run of ``small``: 3 batches, so fractions 1/3, 2/3, 1)."""
    import unittest.mock

    from pipeline.execution import runner

    small, local = small_local
    scheduler, _ = dask_elsewhere
    reports = []
    real = runner.CampaignProgress.report

    def spy(self, run_id, fraction):
        reports.append((run_id, fraction))
        real(self, run_id, fraction)

    with unittest.mock.patch.object(runner.CampaignProgress, "report", spy):
        remote = run_campaign(small, logs_root=tmp_path / "dask", backend="dask", scheduler=scheduler, progress=True)
    assert remote.ok
    pd.testing.assert_frame_equal(local, pd.read_parquet(remote.table_path))
    ids = {spec.run_id for spec in load_campaign(small).runs()}
    assert reports and {run for run, _ in reports} <= ids
    assert {round(f, 4) for _, f in reports} <= {0.3333, 0.6667, 1.0}
    assert len({run for run, f in reports if f < 1}) >= len(ids) // 2  # from inside the runs, not only at their ends


def test_dask_workers_without_the_parents_filesystem_give_the_local_results(tmp_path, small_local, dask_elsewhere, monkeypatch):
    """Workers in another working directory, the logs root relative to the parent's: had a
    worker written the run folder itself, it would have landed in the worker's folder."""
    small, local = small_local
    scheduler, elsewhere = dask_elsewhere
    parent = tmp_path / "parent"
    parent.mkdir()
    monkeypatch.chdir(parent)
    remote = run_campaign(small, logs_root="logs", backend="dask", scheduler=scheduler, progress=False)
    assert remote.ok and remote.n_completed == 4
    assert not (elsewhere / "logs").exists() and not list(elsewhere.glob("ucr3-*"))  # the workers wrote nothing that stayed
    pd.testing.assert_frame_equal(local, pd.read_parquet(parent / "logs" / "small" / "results.parquet"))
