"""One run in a worker: :func:`compute_run` computes a run where the launcher put
it (the kind's computation, :mod:`pipeline.kinds`, while its logger writes the
MCAP and rerun files) in a scratch folder of the worker's own, reads the files
back and returns them with a :class:`RunReturn`; it never raises. A watchdog
(:func:`parent_watchdog`) ends the worker when its campaign process is gone.
The parent commits what a worker returns (:func:`pipeline.tracking.store.commit_run`).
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
import tempfile
import threading
import time
import traceback
from typing import Literal

import numpy as np

from ucr3core import ensure_compiled

from ..config import RunSpec
from ..io.files import PathLike, atomic_path
from ..io.jsonio import write_json
from ..kinds import registry
from ..tracking.catalog import owner_alive
from ..tracking.logger import RunLogger
from ..tracking.store import ARRAYS_NAME, CONFIG_NAME, EXTRA_RUN_FILES, HISTORY_NAME, RUN_FILES, file_record
from .launchers import current_dask_task
from .progress import ProgressObserver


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


def compute_run(
    spec: RunSpec, code: str, threads: int | None = None, live: str | None = None, scratch_root: PathLike | None = None, progress_dir: PathLike | None = None
) -> RunReturn:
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
        from ucr3core import set_threads

        set_threads(max(1, int(threads)))  # the kernels' threads in this worker
    compile_s = ensure_compiled()  # once per worker process, kept out of the run's duration
    started = time.time()
    scratch = None
    try:
        scratch = pathlib.Path(tempfile.mkdtemp(prefix=f"ucr3-{spec.run_id}-{os.getpid()}-", dir=scratch_root))
        write_json(scratch / CONFIG_NAME, {**spec.resolved(), "config_hash": spec.config_hash, "run_id": spec.run_id, "point_index": spec.point_index})
        rng = np.random.default_rng(spec.seed_sequence())
        kind = registry.get(spec.config.kind)
        with RunLogger(scratch, spec, code, kind, live=live) as log:  # logs each iteration as the run computes
            output = kind.run(spec, rng, ProgressObserver(log, spec, progress_dir, kind.expected_iterations(spec.config)))
            last = int(output.history[-1]["iteration"]) if output.history else 0
            log.summary(last, output.metrics, output.view)
        write_json(scratch / HISTORY_NAME, output.history)
        with atomic_path(scratch / ARRAYS_NAME) as tmp, open(tmp, "wb") as f:
            np.savez_compressed(f, **output.arrays)
        extra = sorted(output.files)
        for name in extra:
            if name not in EXTRA_RUN_FILES:
                raise RuntimeError(f"the kind {spec.config.kind!r} returned a file {name!r}, not one of a run's files {list(RUN_FILES + EXTRA_RUN_FILES)}")
            (scratch / name).write_bytes(output.files[name])
        finished = time.time()
        names = (*RUN_FILES, *extra)
        total = sum((scratch / n).stat().st_size for n in names)
        if total > MAX_RUN_BYTES:  # checked before reading them into memory
            raise RuntimeError(
                f"the run's files hold {total / 1024**2:.0f} MiB, more than the {MAX_RUN_BYTES / 1024**2:.0f} MiB a worker may hand "
                "back to the parent (MAX_RUN_BYTES): make it smaller (fewer poses, samples or iterations) or split it"
            )
        files = {n: (scratch / n).read_bytes() for n in names}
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


def worker_name() -> str:
    """``host:pid`` of this process."""
    return f"{socket.gethostname()}:{os.getpid()}"


def indexed_run(i, spec, job):
    """``(i, compute_run(spec, ...))`` with the campaign's :class:`~.runner.Job` settings, under the
    watchdog of its process (``job.owner``): what a launcher maps over the pending runs."""
    if current_dask_task() is None:
        watch_parent_process(job.owner)  # a local worker: for as long as it lives (computing, handing back, idle)
    if job.flight_dir:  # the parent knows which runs had started when a worker is lost
        with contextlib.suppress(OSError):
            pathlib.Path(job.flight_dir, spec.run_id).write_text(str(os.getpid()))
    with parent_watchdog(job.owner):
        return i, compute_run(spec, job.code, job.threads, job.live, progress_dir=job.progress_dir)


#: How often a worker checks that its campaign process is still there, s.
WATCHDOG_PERIOD_S = 0.25

_watched: list = []  # the owner a local worker's process-wide watchdog watches (once per process)


def watch_parent_process(owner: str) -> None:
    """In a local worker process (loky's, a child of the campaign process ``owner``), start once
    a daemon thread that ends the process (``os._exit``) within WATCHDOG_PERIOD_S of the campaign
    process going away: while it computes, while it hands a result back into a pipe nobody reads
    any more, and while it waits for the next run. The kernels release the GIL (``nogil``), so
    the thread runs even inside a long one. Does nothing in the campaign's own process."""
    if owner == worker_name() or _watched:
        return
    _watched.append(owner)
    parent = os.getppid()

    def watch():
        while True:
            time.sleep(WATCHDOG_PERIOD_S)
            if os.getppid() != parent or not owner_alive(owner):  # reparented: the campaign process is gone
                os._exit(3)

    threading.Thread(target=watch, name="ucr3-campaign-watchdog", daemon=True).start()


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
    dask_task = current_dask_task()  # (worker, key) when this runs as a Dask task: read in the task's own thread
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
