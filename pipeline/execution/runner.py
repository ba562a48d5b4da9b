"""The campaign runner: resume, the campaign loop, and one run in a worker.

:func:`run_campaign` loads the experiment file, skips the runs already
complete (:func:`pipeline.tracking.store.is_complete`), hands the others to a
launcher (:mod:`.launchers`), records each in the catalog as it returns, and
writes the results table. :func:`compute_run` does one run where the launcher
put it: the kind's computation (:mod:`pipeline.kinds`) while its logger writes the
MCAP and rerun files, in a scratch folder of the worker's own; it returns the
files with a :class:`RunReturn` and never raises. The parent is the only
writer of the logs root (:func:`commit_run`), so the workers of a cluster need
no shared filesystem. See :mod:`pipeline.tracking.store` for the layout under
the logs root; every file is written to a temporary name and renamed when
whole, so a campaign killed at any moment is completed by running it again.
"""

import contextlib
import dataclasses
import errno
import functools
import os
import pathlib
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from typing import Literal

import numpy as np
import pandas as pd

from ucr3core.warmup import ensure_compiled

from ..config import Campaign, RunSpec, load_campaign
from ..kinds import registry
from ..io.files import PathLike, atomic_path, write_text
from ..io.jsonio import read_json, write_json
from ..tracking.catalog import Catalog, owner_alive
from ..tracking.fingerprint import core_fingerprint
from ..tracking.logger import RunLogger
from ..tracking.store import (
    ARRAYS_NAME,
    CATALOG_NAME,
    CONFIG_NAME,
    ERROR_NAME,
    HISTORY_NAME,
    RESULT_NAME,
    RUN_FILES,
    campaign_table,
    file_record,
    is_complete,
    write_table,
)
from .launchers import PROGRESS_TOPIC, Backend, check_scheduler, make_launcher
from .states import Rerun, check_rerun, redo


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


@dataclasses.dataclass(frozen=True)
class RunReturn:
    """What a worker hands back for one run (the role of Hydra's ``JobReturn``).

    Attributes
    ----------
    status : {"complete", "failed"}
    metrics : dict
        The run's flat metrics (one table row); empty when it failed.
    started, finished : float
        Wall-clock times, s since the epoch.
    error : str or None
        The traceback of a failed run.
    files : dict of str to bytes
        The run's files (``config.json``, ``history.json``, ``arrays.npz``, the
        logs), written by the parent: workers never write the logs root.
    result : dict or None
        The ``result.json`` of a complete run (file sizes and SHA-256 included).
    compile_s : float
        Seconds the worker spent compiling kernels before this run (not in its duration).
    worker : str
        ``host:pid`` of the process that computed it.
    os_error : (errno, strerror, filename) or None
        A failed run's :data:`STORAGE_ERRNOS` error (a full or read-only disk): the parent
        stops the campaign with it rather than fail every run the same way.
    """

    status: Literal["complete", "failed"]
    metrics: dict
    started: float
    finished: float
    error: str | None = None
    files: dict = dataclasses.field(default_factory=dict)
    result: dict | None = None
    compile_s: float = 0.0
    worker: str = ""
    os_error: tuple | None = None

    @property
    def ok(self) -> bool:
        return self.status == "complete"

    @property
    def duration_s(self) -> float:
        return self.finished - self.started


#: The most a run may hand back to the parent (its files together), bytes. A
#: run above it fails with a message saying so; the shipped campaigns' runs
#: are tens to hundreds of KiB, the 10-million-solve study about 1 MiB.
MAX_RUN_BYTES = 256 * 1024**2


def compute_run(spec: RunSpec, code: str, threads: int | None = None, live: str | None = None, scratch_root: PathLike | None = None,
                progress_dir: PathLike | None = None) -> RunReturn:
    """Do one run in a worker: compute it in a scratch folder of the worker's own
    (under ``scratch_root``, default the system's temporary folder), read its
    files back and remove the folder; never raises.

    The folder is named ``ucr3-<run id>-...``: a run killed part-way leaves its
    logs there, all but the last few iterations (see :mod:`pipeline.tracking.sink`),
    until an attempt of the same run completes on that machine and removes them.
    With ``progress_dir`` (the campaign's, on this host) each iteration writes
    ``<run id>`` there: the fraction of the run done, for the progress bar.
    """
    if threads:
        with contextlib.suppress(Exception):
            import numba

            numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))  # type: ignore[attr-defined]  # numba.config sets it at import
    compile_s = ensure_compiled()  # once per worker process, kept out of the run's duration
    started = time.time()
    scratch = None
    try:
        scratch = pathlib.Path(tempfile.mkdtemp(prefix=f"ucr3-{spec.run_id}-{os.getpid()}-", dir=scratch_root))
        write_json(scratch / CONFIG_NAME, {**spec.resolved(), "config_hash": spec.config_hash, "run_id": spec.run_id})
        rng = np.random.default_rng(spec.seed_sequence())
        kind = registry.get(spec.config.kind)
        with RunLogger(scratch, spec, code, kind, live=live) as log:  # logs each iteration as the run computes
            output = kind.run(spec, rng, ProgressObserver(log, spec, progress_dir))
            last = int(output.history[-1]["iteration"]) if output.history else 0
            log.summary(last, output.metrics, output.view)
        write_json(scratch / HISTORY_NAME, output.history)
        with atomic_path(scratch / ARRAYS_NAME) as tmp, open(tmp, "wb") as f:
            np.savez_compressed(f, **output.arrays)
        finished = time.time()
        total = sum((scratch / n).stat().st_size for n in RUN_FILES)
        if total > MAX_RUN_BYTES:  # checked before reading them into memory
            raise RuntimeError(f"the run's files hold {total / 1024**2:.0f} MiB, more than the {MAX_RUN_BYTES / 1024**2:.0f} MiB a worker may hand "
                               "back to the parent (MAX_RUN_BYTES): make it smaller (fewer poses, samples or iterations) or split it")
        files = {n: (scratch / n).read_bytes() for n in RUN_FILES}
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
            "compile_s": compile_s,
            "worker": worker_name(),
            "files": file_record(files),
        }
        shutil.rmtree(scratch, ignore_errors=True)
        for stale in scratch.parent.glob(f"ucr3-{spec.run_id}-*"):  # what killed attempts of this run left: superseded now
            if not _scratch_in_use(stale):
                shutil.rmtree(stale, ignore_errors=True)
        return RunReturn("complete", output.metrics, started, finished, files=files, result=result, compile_s=compile_s, worker=worker_name())
    except Exception as exc:  # failure isolation: the campaign goes on (but not on a full disk)
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)
        storage = (exc.errno, exc.strerror, exc.filename) if isinstance(exc, OSError) and exc.errno in STORAGE_ERRNOS else None
        return RunReturn("failed", {}, started, time.time(), traceback.format_exc(), compile_s=compile_s, worker=worker_name(), os_error=storage)


#: Errors of the disk, not of the run (full, over quota, read-only): every run would fail alike.
STORAGE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS})


def _scratch_in_use(folder: pathlib.Path) -> bool:
    """Whether a run's scratch folder ``ucr3-<run id>-<pid>-<random>`` belongs to a process
    that still runs (the same run may be computing for another logs root on this machine)."""
    pid = folder.name.rsplit("-", 2)[-2] if folder.name.count("-") >= 3 else ""
    return pid.isdigit() and int(pid) != os.getpid() and owner_alive(f"{socket.gethostname()}:{pid}")


def expected_iterations(spec: RunSpec) -> int:
    """How many iteration records a run makes (at most: a study may stop early)."""
    return registry.get(spec.config.kind).expected_iterations(spec.config)


class ProgressObserver:
    """The run's logger, plus the fraction done after each iteration: published as a
    Dask event (:data:`~pipeline.execution.launchers.PROGRESS_TOPIC`) when the run is
    a Dask task, else written to ``progress_dir/<run id>`` (the campaign's folder on
    this host). Best effort: progress never fails a run."""

    def __init__(self, log, spec, progress_dir):
        self.log = log
        self.run_id = spec.run_id
        self.dask = _dask_task()  # read in the task's own thread
        self.path = pathlib.Path(progress_dir) / spec.run_id if progress_dir and self.dask is None else None
        self.total = expected_iterations(spec)
        self.done = 0

    def scene(self, geometry, poses):
        self.log.scene(geometry, poses)

    def record(self, record):
        self.log.record(record)
        self.done += 1
        fraction = min(1.0, self.done / self.total)
        if self.dask is not None:
            with contextlib.suppress(Exception):
                self.dask[0].log_event(PROGRESS_TOPIC, {"run": self.run_id, "fraction": fraction})
        if self.path is not None:
            with contextlib.suppress(OSError):
                tmp = self.path.with_name(f".{self.path.name}.tmp")
                tmp.write_text(f"{fraction:.4f}")
                os.replace(tmp, self.path)


def read_progress(progress_dir, run_ids):
    """The fractions done of the runs in flight (``{run id: fraction}``) from ``progress_dir``."""
    out = {}
    for run_id in run_ids:
        with contextlib.suppress(OSError, ValueError):
            out[run_id] = float((pathlib.Path(progress_dir) / run_id).read_text())
    return out


def worker_name() -> str:
    """``host:pid`` of this process."""
    return f"{socket.gethostname()}:{os.getpid()}"


#: Compiling longer than this (s) in the parent means numba's cache was cold: say so.
COMPILE_NOTICE_AFTER_S = 1.5
#: What the first compilation took on the reference machine (docs/benchmarks.md), s.
COMPILE_TYPICAL_S = 50


def compile_in_parent(notify) -> float:
    """Compile the kernels here before any worker starts (numba caches them on disk
    for the workers); ``notify(text)`` is told when that takes more than a moment."""
    done = threading.Event()
    timer = threading.Timer(COMPILE_NOTICE_AFTER_S, lambda: done.is_set() or notify(
        f"compiling the numba kernels, once per installation: about {COMPILE_TYPICAL_S} s on 2 cores ..."))
    timer.daemon = True
    timer.start()
    try:
        seconds = ensure_compiled()
    finally:
        done.set()
        timer.cancel()
    if seconds > COMPILE_NOTICE_AFTER_S:
        notify(f"compiled in {seconds:.0f} s (cached for the next runs)")
    return seconds


def execute_run(spec: RunSpec, run_dir: PathLike, code: str, threads: int | None = None, live: str | None = None) -> RunReturn:
    """One run computed here (:func:`compute_run`) and its files committed to ``run_dir``."""
    out = compute_run(spec, code, threads, live)
    commit_run(run_dir, out)
    return out


def commit_run(run_dir: PathLike, out: RunReturn) -> None:
    """Write what a worker returned into the run folder (the parent's job).

    A complete run's files go to a new folder beside ``run_dir``, ``result.json``
    last, which then replaces ``run_dir`` whole; a failed run's folder gets its
    ``error.txt``.
    """
    run_dir = pathlib.Path(run_dir)
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    if not out.ok:
        if run_dir.exists():
            shutil.rmtree(run_dir)  # what an earlier attempt left
        run_dir.mkdir()
        write_text(run_dir / ERROR_NAME, out.error or "")
        return
    incoming = pathlib.Path(tempfile.mkdtemp(prefix=f".{run_dir.name}.", suffix=".incoming", dir=run_dir.parent))
    try:
        for name, data in out.files.items():
            with atomic_path(incoming / name) as tmp:
                tmp.write_bytes(data)
        write_json(incoming / RESULT_NAME, out.result)
        os.chmod(incoming, 0o755)
        if run_dir.exists():
            old = run_dir.with_name(f".{run_dir.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(run_dir, old)
            shutil.rmtree(old, ignore_errors=True)
        os.replace(incoming, run_dir)
    except BaseException as exc:
        shutil.rmtree(incoming, ignore_errors=True)
        if isinstance(exc, OSError) and exc.filename and pathlib.Path(exc.filename).parent == incoming:  # name the run's file, not the scratch copy
            raise type(exc)(exc.errno, exc.strerror, str(run_dir / pathlib.Path(exc.filename).name)) from exc
        raise


def run_state(run_dir: pathlib.Path, spec: RunSpec, core: str) -> str:
    """One of :data:`STATES` for the run ``spec`` in ``run_dir`` (O(1): the sizes and
    the record of ``result.json``), ``core`` the current :func:`core_fingerprint`."""
    if is_complete(run_dir, spec):
        return "complete" if read_json(run_dir / RESULT_NAME).get("core") == core else "stale"
    return "failed" if (run_dir / ERROR_NAME).exists() else "to do"


def plan_campaign(config: "PathLike | dict | Campaign", logs_root: PathLike = "logs", overrides=None, reuse_stale: bool = False,
                  rerun: "Rerun | None" = None) -> list[dict]:
    """What ``ucr3 run`` would do, writing nothing: one dict per run with ``run_id``,
    ``params``, ``seed``, ``state`` (:data:`STATES`) and ``redo`` (bool)."""
    campaign = as_campaign(config, overrides)
    camp_dir = pathlib.Path(logs_root) / campaign.name
    core = core_fingerprint()
    out = []
    for spec in campaign.runs():
        state = run_state(camp_dir / spec.run_id, spec, core)
        out.append({"run_id": spec.run_id, "params": spec.params_dict, "seed": spec.seed, "state": state, "redo": redo(state, reuse_stale, rerun)})
    return out


#: The lock file of a running campaign, in its folder: ``host:pid`` of the process holding it.
LOCK_NAME = ".lock"


@contextlib.contextmanager
def campaign_lock(camp_dir: pathlib.Path, name: str):
    """Hold ``<camp_dir>/.lock`` (``fcntl.flock``: the kernel releases it when the process
    ends, so a killed campaign leaves no stale lock) while a campaign runs; a second
    ``ucr3 run`` of the same campaign gets ValueError "campaign X is running (pid N)"
    (exit 2) instead of computing every run twice. Different campaigns do not wait for
    each other."""
    import fcntl

    path = camp_dir / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "another process"
            raise ValueError(f"campaign {name} is running ({holder.replace(':', ', pid ')}); wait for it to end, or stop it, then run again") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, worker_name().encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock


def as_campaign(config: "PathLike | dict | Campaign", overrides=None) -> Campaign:
    """The :class:`~pipeline.config.Campaign` of an experiment file, a dict of the same
    structure or a campaign, with ``overrides`` applied (not to a Campaign: it is final)."""
    if isinstance(config, Campaign):
        if overrides:
            raise ValueError("The 'overrides' argument applies to an experiment file or dict, not to a Campaign (load it with them)")
        return config
    return load_campaign(config, overrides)


def write_campaign_file(campaign: Campaign, path: pathlib.Path) -> None:
    """The campaign as it runs, to ``path``: the experiment file itself, or (overrides
    applied, or a campaign from a dict) its resolved contents as TOML."""
    import tomli_w

    with atomic_path(path) as tmp:
        if campaign.overrides or not os.path.isfile(campaign.path):
            header = f"# {campaign.path} with {' '.join(campaign.overrides)}\n" if campaign.overrides else f"# from {campaign.path}\n"
            tmp.write_text(header + tomli_w.dumps(campaign.raw), encoding="utf-8")
        else:
            shutil.copyfile(campaign.path, tmp)


@dataclasses.dataclass
class CampaignReport:
    """What :func:`run_campaign` did."""

    campaign: str
    n_runs: int
    n_skipped: int
    n_completed: int
    n_failed: int
    failures: list
    table_path: pathlib.Path
    logs_root: pathlib.Path
    duration_s: float
    table: "pd.DataFrame | None" = None  # the results table (as table_path holds it)

    @property
    def ok(self) -> bool:
        return self.n_failed == 0


def run_campaign(
    config_path: "PathLike | dict | Campaign",
    logs_root: PathLike = "logs",
    n_jobs: int | None = None,
    backend: Backend | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    live: str | None = None,
    overrides: "list[str] | dict | None" = None,
    reuse_stale: bool = False,
    rerun: "Rerun | None" = None,
) -> CampaignReport:
    """Run (or resume) a campaign; returns a :class:`CampaignReport`.

    ``config_path``: an experiment file, a dict of the same structure, or a
    :class:`~pipeline.config.Campaign`; ``overrides``: ``"key=value"`` /
    ``"key=a,b,c"`` strings (:mod:`pipeline.config.overrides`). Runs already
    complete with the same config hash and numerical core are skipped; failed,
    incomplete and stale ones (made by another core) are redone, stale ones
    kept with ``reuse_stale``; ``rerun`` ("failed", "stale", "all") forces those. Raises ``ConfigError`` before anything runs when the config is
    bad. ``live``: a ``rerun+http://host:port/proxy`` URL that every run's
    recording also streams to (:mod:`pipeline.tracking.live`).
    """
    t0 = time.time()
    check_rerun(rerun)  # before anything is written
    campaign = as_campaign(config_path, overrides)
    ex = campaign.execution
    n_jobs = ex.n_jobs if n_jobs is None else int(n_jobs)
    launcher_backend: Backend = backend or ex.backend
    explicit_scheduler = scheduler is not None
    scheduler = scheduler or ex.scheduler
    if n_jobs < 1:
        raise ValueError(f"The '--jobs' option must be a positive integer; got {n_jobs}")
    if launcher_backend == "dask" and not scheduler:
        raise ValueError("The '--scheduler' option is needed with '--backend dask' (the address of a Dask scheduler)")
    if launcher_backend == "dask" and scheduler:
        check_scheduler(scheduler, explicit_scheduler)
    specs = campaign.runs()
    root = pathlib.Path(logs_root)
    if root.exists() and not root.is_dir():
        raise ValueError(f"The '--logs' option names a file ({root}); expected a folder (the logs root, made if missing)")
    camp_dir = root / campaign.name
    camp_dir.mkdir(parents=True, exist_ok=True)
    with campaign_lock(camp_dir, campaign.name):  # one writer per campaign
        return _run_locked(campaign, specs, root, camp_dir, ex, n_jobs, launcher_backend, scheduler, progress, live, reuse_stale, rerun, t0)


def _run_locked(campaign, specs, root, camp_dir, ex, n_jobs, launcher_backend, scheduler, progress, live, reuse_stale, rerun, t0):
    """The body of :func:`run_campaign`, with the campaign's lock held."""
    for stale in camp_dir.glob(".*.tmp"):  # what a killed campaign left half-written
        stale.unlink(missing_ok=True)
    for stale in (*camp_dir.glob(".*.incoming"), *camp_dir.glob(".*.old")):  # run folders it was committing
        shutil.rmtree(stale, ignore_errors=True)
    write_campaign_file(campaign, camp_dir / "campaign.toml")
    code = code_version()
    core = core_fingerprint()
    threads = ex.threads_per_run or max(1, (os.cpu_count() or 1) // max(1, min(n_jobs, len(specs))))
    failures = []
    owner = worker_name()  # this campaign process: its rows read as interrupted once it is gone
    with Catalog(root / CATALOG_NAME) as cat:
        cat.mark_interrupted()  # what a killed campaign left queued or running
        pending, rows = [], []
        for spec in specs:
            run_dir = camp_dir / spec.run_id
            if not redo(run_state(run_dir, spec, core), reuse_stale, rerun):
                result = read_json(run_dir / RESULT_NAME)
                rows.append((spec, "complete", run_dir, result.get("code_version", code),
                             {"metrics": result.get("metrics"), "started": result.get("started"), "finished": result.get("finished"),
                              "duration_s": result.get("finished", 0) - result.get("started", 0), "error": None,
                              "worker": result.get("worker"), "core": result.get("core")}))
            else:
                pending.append(spec)
                rows.append((spec, "queued", run_dir, code, {"owner": owner, "worker": None}))
        cat.upsert_many(rows)  # one transaction for the whole campaign
        skipped = len(specs) - len(pending)
        if pending and launcher_backend != "dask":  # a cluster's workers compile on their own machines
            compile_in_parent(lambda text: print(f"ucr3: {text}", file=sys.stderr, flush=True))
        bar = CampaignProgress(len(pending), campaign.name, progress)
        if pending:
            try:
                with make_launcher(launcher_backend, n_jobs, scheduler) as launcher:
                    launcher.subscribe_progress(bar.report)
                    def dispatched():  # joblib takes each job when it hands it to a worker
                        for i, spec in enumerate(pending):
                            cat.set_status(spec.run_id, "running", owner=owner)
                            bar.dispatched(spec.run_id)
                            yield i, spec, code, threads, live, owner, bar.dir

                    for i, out in launcher.map(_indexed, dispatched()):
                        spec = pending[i]
                        if out.result is not None:
                            out.result["core"] = core  # the parent's: the core that dispatched the run is the one it was made by
                        if out.os_error:  # the worker's disk: stop here, one line (the run stays to do)
                            raise OSError(*out.os_error)
                        commit_run(camp_dir / spec.run_id, out)
                        cat.upsert(spec, out.status, camp_dir / spec.run_id, code, metrics=out.metrics, started=out.started,
                                   finished=out.finished, duration_s=out.duration_s, error=out.error, owner=owner, worker=out.worker,
                                   core=core)
                        if not out.ok:
                            failures.append((spec.run_id, out.error))
                        bar.finished(spec.run_id)
            finally:
                bar.close()
        table = campaign_table(campaign, camp_dir)
    table_path = write_table(table, camp_dir)
    return CampaignReport(campaign.name, len(specs), skipped, len(pending) - len(failures), len(failures), failures, table_path, root, time.time() - t0,
                          table)


def _indexed(i, spec, code, threads, live, owner, progress_dir):
    with parent_watchdog(owner):
        return i, compute_run(spec, code, threads, live, progress_dir=progress_dir)


#: How often a worker checks that its campaign process is still there, s.
WATCHDOG_PERIOD_S = 1.0


@contextlib.contextmanager
def parent_watchdog(owner):
    """While a worker computes a run for the campaign process ``owner`` (``host:pid``),
    a daemon thread checks every second that it is still there and ends the
    worker (``os._exit``) when it is not, so a killed campaign leaves no worker
    computing for nobody. On a Dask worker (where the campaign may be on another
    host) the campaign's going away shows as the task being released by the
    scheduler. Does nothing in the campaign's own process (the sequential launcher)."""
    if owner == worker_name():
        yield
        return
    dask_task = _dask_task()  # (worker, key) when this runs as a Dask task: read in the task's own thread
    stop = threading.Event()

    def gone():
        if not owner_alive(owner):
            return True
        if dask_task is not None:
            worker, key = dask_task
            task = worker.state.tasks.get(key)
            return task is None or task.state in ("cancelled", "released", "forgotten")
        return False

    def watch():
        while not stop.wait(WATCHDOG_PERIOD_S):
            if gone():
                os._exit(3)

    threading.Thread(target=watch, name="ucr3-parent-watchdog", daemon=True).start()
    try:
        yield
    finally:
        stop.set()


def _dask_task():
    try:
        from distributed import get_worker
        from distributed.worker import thread_state
    except ImportError:
        return None
    key = getattr(thread_state, "key", None)
    if key is None:
        return None
    try:
        return get_worker(), key
    except ValueError:
        return None


class CampaignProgress:
    """The campaign's progress bar (tqdm, on stderr): runs done, plus the fractions of
    the runs in flight, which workers on this host write to a folder of the
    campaign's own (:class:`ProgressObserver`) and a thread reads twice a second,
    and Dask workers publish as events (:meth:`report`)."""

    POLL_S = 0.5

    def __init__(self, total, name, enabled):
        self.bar = None
        self.dir = None
        self.done = 0
        self.in_flight: set = set()
        self.reported: dict = {}  # fractions published by Dask workers
        self._lock = threading.Lock()
        self._stop = threading.Event()
        if enabled and total:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=name, unit="run", file=sys.stderr, dynamic_ncols=True,
                            bar_format="{l_bar}{bar}| {n:.1f}/{total} runs [{elapsed}<{remaining}]")
            self.dir = tempfile.mkdtemp(prefix="ucr3-progress-")
            threading.Thread(target=self._poll, name="ucr3-progress", daemon=True).start()

    def dispatched(self, run_id):
        with self._lock:
            self.in_flight.add(run_id)

    def report(self, run_id, fraction):
        with self._lock:
            if run_id in self.in_flight:
                self.reported[run_id] = fraction

    def finished(self, run_id):
        with self._lock:
            self.in_flight.discard(run_id)
            self.reported.pop(run_id, None)
            self.done += 1
        if self.dir:
            with contextlib.suppress(OSError):
                os.unlink(os.path.join(self.dir, run_id))
        self._show()

    def _show(self):
        if self.bar is None:
            return
        with self._lock:
            fractions = {**(read_progress(self.dir, list(self.in_flight)) if self.dir else {}), **self.reported}
            partial = sum(fractions.values())
            self.bar.n = min(self.bar.total, self.done + partial)
        self.bar.refresh()

    def _poll(self):
        while not self._stop.wait(self.POLL_S):
            with contextlib.suppress(Exception):
                self._show()

    def close(self):
        self._stop.set()
        if self.bar is not None:
            self.bar.n = self.done
            self.bar.close()
        if self.dir:
            shutil.rmtree(self.dir, ignore_errors=True)
