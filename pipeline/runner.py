"""Campaign runner: expansion, resume, parallel execution (joblib), catalog, tables.

Layout under the logs root (``logs/`` by default)::

    catalog.sqlite                 one row per run (all campaigns)
    <campaign>/campaign.toml       the experiment file as run
    <campaign>/results.parquet     one row per run: run_id, status, param_<key>, seed, metrics
    <campaign>/results.csv
    <campaign>/<run_id>/config.json   the resolved config (what the hash covers)
    <campaign>/<run_id>/history.json  one record per iteration
    <campaign>/<run_id>/arrays.npz    arrays of the run
    <campaign>/<run_id>/run.mcap      per-iteration log (MCAP)
    <campaign>/<run_id>/run.rrd       per-iteration log (rerun)
    <campaign>/<run_id>/result.json   metrics and status, written last
    <campaign>/<run_id>/error.txt     the traceback of a failed run

Every file is written to a temporary name and renamed when whole; a run
counts as complete only when ``result.json`` says so for the same config hash
and its logs read back, so a campaign killed at any moment is completed by
running it again.
"""

import contextlib
import dataclasses
import functools
import json
import os
import pathlib
import shutil
import subprocess
import sys
import time
import traceback

import numpy as np
import pandas as pd

from .catalog import Catalog
from .config import load_campaign
from .files import atomic_path, write_text
from .runs import RUNNERS


@functools.lru_cache(maxsize=1)
def code_version():
    """``ucr3 <version>`` plus the git commit (and ``+dirty``) when run from a checkout."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("ucr3")
    except PackageNotFoundError:
        v = "unknown"
    here = pathlib.Path(__file__).resolve().parent
    try:
        sha = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5)
        if sha.returncode == 0:
            dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here, capture_output=True, text=True, timeout=5)
            return f"ucr3 {v}+g{sha.stdout.strip()}{'.dirty' if dirty.stdout.strip() else ''}"
    except (OSError, subprocess.SubprocessError):
        pass
    return f"ucr3 {v}"


def _json_default(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, tuple):
        return list(v)
    raise TypeError(f"not JSON: {type(v).__name__}")


def write_json(path, data):
    write_text(path, json.dumps(data, indent=1, sort_keys=True, default=_json_default) + "\n")


def read_json(path):
    try:
        return json.loads(pathlib.Path(path).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None


def is_complete(run_dir, spec):
    """A run is complete when its ``result.json`` says so for this config hash and its logs verify."""
    result = read_json(pathlib.Path(run_dir) / "result.json")
    if not result or result.get("status") != "complete" or result.get("config_hash") != spec.config_hash:
        return False
    from .runlog import logs_complete

    return logs_complete(run_dir)


def execute_run(spec, run_dir, code, threads=None):
    """Do one run in a worker: compute, then write its files; never raises.

    Returns ``{"status", "metrics", "started", "finished", "error"}``.
    """
    from .runlog import RunLogger

    run_dir = pathlib.Path(run_dir)
    started = time.time()
    if threads:
        with contextlib.suppress(Exception):
            import numba

            numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))
    try:
        if run_dir.exists():
            shutil.rmtree(run_dir)  # what a killed or failed attempt left
        run_dir.mkdir(parents=True)
        write_json(run_dir / "config.json", {**spec.resolved(), "config_hash": spec.config_hash, "run_id": spec.run_id})
        rng = np.random.default_rng(spec.seed_sequence())
        with RunLogger(run_dir, spec, code) as log:  # logs each iteration as the run computes
            output = RUNNERS[spec.config.kind](spec, rng, log)
            last = int(output.history[-1]["iteration"]) if output.history else 0
            log.summary(last, output.metrics, output.arrays.get("percentages"))
        write_json(run_dir / "history.json", output.history)
        with atomic_path(run_dir / "arrays.npz") as tmp, open(tmp, "wb") as f:
            np.savez_compressed(f, **output.arrays)
        finished = time.time()
        result = {
            "status": "complete",
            "run_id": spec.run_id,
            "config_hash": spec.config_hash,
            "campaign": spec.campaign,
            "kind": spec.config.kind,
            "params": spec.params_dict,
            "seed": spec.seed,
            "metrics": output.metrics,
            "n_iterations": len(output.history),
            "code_version": code,
            "started": started,
            "finished": finished,
        }
        write_json(run_dir / "result.json", result)
        return {"status": "complete", "metrics": output.metrics, "started": started, "finished": finished, "error": None}
    except Exception:  # failure isolation: the campaign goes on
        tb = traceback.format_exc()
        with contextlib.suppress(Exception):
            run_dir.mkdir(parents=True, exist_ok=True)
            write_text(run_dir / "error.txt", tb)
        return {"status": "failed", "metrics": {}, "started": started, "finished": time.time(), "error": tb}


@dataclasses.dataclass
class CampaignReport:
    campaign: str
    n_runs: int
    n_skipped: int
    n_completed: int
    n_failed: int
    failures: list
    table_path: pathlib.Path
    logs_root: pathlib.Path
    duration_s: float

    @property
    def ok(self):
        return self.n_failed == 0


def _parallel(n_jobs, backend, scheduler):
    """A joblib ``Parallel`` for the backend (and a Dask client when asked)."""
    import joblib

    if backend == "dask":
        try:
            from distributed import Client
        except ImportError:
            raise ValueError("The 'dask' backend needs the dask extra: pip install 'ucr3[dask]'") from None
        client = Client(scheduler, timeout=30)
        return client, joblib.parallel_config(backend="dask"), joblib.Parallel(n_jobs=-1, return_as="generator_unordered")
    if backend == "sequential" or n_jobs == 1:
        return None, contextlib.nullcontext(), joblib.Parallel(n_jobs=1, return_as="generator")
    return None, contextlib.nullcontext(), joblib.Parallel(n_jobs=n_jobs, backend="loky", return_as="generator_unordered")


def run_campaign(config_path, logs_root="logs", n_jobs=None, backend=None, scheduler=None, progress=True):
    """Run (or resume) a campaign; returns a :class:`CampaignReport`.

    Runs already complete with the same config hash are skipped; failed and
    incomplete ones are redone. Raises ``ConfigError`` before anything runs
    when the config is bad.
    """
    import joblib

    t0 = time.time()
    campaign = load_campaign(config_path)
    ex = campaign.execution
    n_jobs = ex.n_jobs if n_jobs is None else int(n_jobs)
    backend = backend or ex.backend
    scheduler = scheduler or ex.scheduler
    if n_jobs < 1:
        raise ValueError(f"The '--jobs' option must be a positive integer; got {n_jobs}")
    if backend == "dask" and not scheduler:
        raise ValueError("The '--scheduler' option is needed with '--backend dask' (the address of a Dask scheduler)")
    specs = campaign.runs()
    root = pathlib.Path(logs_root)
    camp_dir = root / campaign.name
    camp_dir.mkdir(parents=True, exist_ok=True)
    for stale in camp_dir.glob(".*.tmp"):  # what a killed campaign left half-written
        stale.unlink(missing_ok=True)
    shutil.copyfile(campaign.path, camp_dir / ".campaign.toml.tmp")
    os.replace(camp_dir / ".campaign.toml.tmp", camp_dir / "campaign.toml")
    code = code_version()
    threads = ex.threads_per_run or max(1, (os.cpu_count() or 1) // max(1, min(n_jobs, len(specs))))
    failures = []
    with Catalog(root / "catalog.sqlite") as cat:
        pending = []
        for spec in specs:
            run_dir = camp_dir / spec.run_id
            if is_complete(run_dir, spec):
                result = read_json(run_dir / "result.json")
                cat.upsert(spec, "complete", run_dir, result.get("code_version", code), metrics=result.get("metrics"),
                           started=result.get("started"), finished=result.get("finished"),
                           duration_s=result.get("finished", 0) - result.get("started", 0), error=None)
            else:
                pending.append(spec)
                cat.upsert(spec, "queued", run_dir, code)
        skipped = len(specs) - len(pending)
        bar = _progress(len(pending), campaign.name, progress)
        if pending:
            client, ctx, parallel = _parallel(n_jobs, backend, scheduler)
            try:
                with ctx:
                    jobs = (joblib.delayed(_indexed)(i, spec, camp_dir / spec.run_id, code, threads) for i, spec in enumerate(pending))
                    for i, out in parallel(jobs):
                        spec = pending[i]
                        cat.upsert(spec, out["status"], camp_dir / spec.run_id, code, metrics=out["metrics"], started=out["started"],
                                   finished=out["finished"], duration_s=out["finished"] - out["started"], error=out["error"])
                        if out["status"] != "complete":
                            failures.append((spec.run_id, out["error"]))
                        bar.update(1)
            finally:
                bar.close()
                if client is not None:
                    client.close()
        table = campaign_table(campaign, camp_dir)
    table_path = write_table(table, camp_dir)
    return CampaignReport(campaign.name, len(specs), skipped, len(pending) - len(failures), len(failures), failures, table_path, root, time.time() - t0)


def _indexed(i, spec, run_dir, code, threads):
    return i, execute_run(spec, run_dir, code, threads)


class _NoBar:
    def update(self, n):
        pass

    def close(self):
        pass


def _progress(total, name, enabled):
    if not enabled or not total:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, desc=name, unit="run", file=sys.stderr, dynamic_ncols=True)


def campaign_table(campaign, camp_dir):
    """The results table: one row per run (in expansion order), built from the run folders."""
    rows = []
    keys = sorted({k for s in campaign.sweep.grids for k, _ in s})
    for spec in campaign.runs():
        result = read_json(pathlib.Path(camp_dir) / spec.run_id / "result.json") or {}
        ok = result.get("status") == "complete" and result.get("config_hash") == spec.config_hash
        row = {"run_id": spec.run_id, "status": "complete" if ok else ("failed" if (pathlib.Path(camp_dir) / spec.run_id / "error.txt").exists() else "missing")}
        row["kind"] = spec.config.kind
        params = spec.params_dict
        for k in keys:
            row[f"param_{k}"] = params.get(k)
        row["seed"] = spec.seed
        if ok:
            row.update({k: v for k, v in result["metrics"].items()})
        rows.append(row)
    return pd.DataFrame(rows)


def write_table(table, camp_dir):
    """Write ``results.parquet`` and ``results.csv`` atomically; returns the Parquet path."""
    camp_dir = pathlib.Path(camp_dir)
    with atomic_path(camp_dir / "results.parquet") as tmp:
        table.to_parquet(tmp, index=False)
    with atomic_path(camp_dir / "results.csv") as tmp:
        table.to_csv(tmp, index=False)
    return camp_dir / "results.parquet"


def load_table(logs_root, campaign):
    path = pathlib.Path(logs_root) / campaign / "results.parquet"
    if not path.exists():
        raise ValueError(f"no results table for campaign {campaign!r} under {logs_root} (run it first: ucr3 run experiments/{campaign}.toml)")
    return pd.read_parquet(path)
