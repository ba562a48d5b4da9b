"""The campaign runner: resume and the campaign loop.

:func:`run_campaign` loads the experiment file, skips the runs already
complete (:func:`pipeline.tracking.store.is_complete`), hands the others to a
launcher (:mod:`.launchers`), each computed by :func:`.worker.compute_run`
where the launcher puts it, records each in the catalog as it returns, commits
its files (:func:`pipeline.tracking.store.commit_run`: the parent is the only
writer of the logs root, so the workers of a cluster need no shared
filesystem) and writes the results table; :class:`.progress.CampaignProgress`
shows how far it is. See :mod:`pipeline.tracking.store` for the layout under
the logs root; every file is written to a temporary name and renamed when
whole, so a campaign killed at any moment is completed by running it again.
"""

import contextlib
import dataclasses
import os
import pathlib
import shutil
import sys
import tempfile
import threading
import time

import pandas as pd

from ucr3core import ensure_compiled

from ..config import Campaign, RunSpec, load_campaign
from ..io.files import PathLike, atomic_path
from ..options import LauncherBackend
from ..tracking.catalog import Catalog
from ..tracking.fingerprint import core_fingerprint
from ..tracking.store import (
    CATALOG_NAME,
    ERROR_NAME,
    campaign_table,
    commit_run,
    is_complete,
    read_result,
    recover_commits,
    result_damage,
    result_stamp,
    write_table,
)
from .launchers import check_scheduler, make_launcher
from .progress import CampaignProgress
from .states import Rerun, check_rerun, redo
from .worker import RunReturn, code_version, compute_run, indexed_run, worker_name

__all__ = ["CampaignReport", "RunReturn", "campaign_lock", "code_version", "compute_run", "execute_run", "plan_campaign", "run_campaign"]


#: When numba cannot say whether its cache is warm (:func:`ucr3core.warmup.kernels_cached` is
#: None): compiling longer than this (s) in the parent is announced.
COMPILE_NOTICE_AFTER_S = 1.5


#: What compiling every kernel with a cold cache takes on the reference machine (2 cores, quiet),
#: in two processes as :func:`compile_in_parent` does, s (``python -m benchmarks.bench_compile``,
#: docs/benchmarks.md): the figure the notice quotes.
COMPILE_S = 18


def compile_in_parent(notify) -> float:
    """Compile the kernels here before any worker starts (numba caches them on disk for the
    workers); the seconds it took. ``notify(text)`` is told once, before, when numba's cache
    holds no kernels for this machine and code (:func:`ucr3core.warmup.kernels_cached`), and
    told what it took after. With a warm cache nothing is done or said: each process that
    computes a run loads the kernels from the cache itself (:func:`compute_run`, this one
    included), so loading them here would only cost a second or two. When the cache cannot be
    read, a compilation that takes over :data:`COMPILE_NOTICE_AFTER_S` is announced."""
    from ucr3core import kernels_cached

    cached = kernels_cached()
    if cached:
        return 0.0
    text = f"compiling the numba kernels, once per installation (about {COMPILE_S} s on 2 quiet cores; longer on a busy machine) ..."
    done = threading.Event()
    timer = None
    if cached is None:
        timer = threading.Timer(COMPILE_NOTICE_AFTER_S, lambda: done.is_set() or notify(text))
        timer.daemon = True
        timer.start()
    elif cached is False:
        notify(text)
    try:
        seconds = ensure_compiled(processes=2 if cached is False else 1)  # a cold cache: on two cores
    finally:
        done.set()
        if timer is not None:
            timer.cancel()
    if cached is False or (cached is None and seconds > COMPILE_NOTICE_AFTER_S):
        notify(f"compiled in {seconds:.0f} s (cached for the next runs)")
    return seconds


def execute_run(spec: RunSpec, run_dir: PathLike, code: str, threads: int | None = None, live: str | None = None) -> RunReturn:
    """One run computed here (:func:`compute_run`) and its files committed to ``run_dir``."""
    out = compute_run(spec, code, threads, live)
    commit_run(run_dir, out)
    return out


def run_state(run_dir: pathlib.Path, spec: RunSpec, core: str) -> str:
    """One of :data:`STATES` for the run ``spec`` in ``run_dir`` (O(1): the sizes and
    the record of ``result.json``), ``core`` the current :func:`core_fingerprint`."""
    if is_complete(run_dir, spec):
        return "complete" if read_result(run_dir)["core"] == core else "stale"  # type: ignore[index]  # complete: a record
    if result_damage(run_dir):
        return "damaged"
    return "failed" if (run_dir / ERROR_NAME).exists() else "to do"


@dataclasses.dataclass(frozen=True)
class PlannedRun:
    """What ``ucr3 run`` would do with one run of a campaign (:func:`plan_campaign`).

    Attributes
    ----------
    run_id : str
    params : dict
        The swept values and overrides that tell the run apart, ``{dotted key: value}``.
    seed : int
    state : str
        One of :data:`~pipeline.execution.states.STATES` (complete, stale, damaged, failed, to do).
    redo : bool
        Whether ``ucr3 run`` (with the same ``reuse_stale`` and ``rerun``) computes it.
    """

    run_id: str
    params: dict
    seed: int
    state: str
    redo: bool


def plan_campaign(
    config: "PathLike | dict | Campaign", logs_root: PathLike = "logs", overrides=None, reuse_stale: bool = False, rerun: "Rerun | None" = None
) -> list[PlannedRun]:
    """What ``ucr3 run`` would do, writing nothing: one :class:`PlannedRun` per run, in the
    campaign's order."""
    campaign = as_campaign(config, overrides)
    camp_dir = pathlib.Path(logs_root) / campaign.name
    core = core_fingerprint()
    out = []
    for spec in campaign.runs():
        state = run_state(camp_dir / spec.run_id, spec, core)
        out.append(PlannedRun(spec.run_id, spec.shown_params, spec.seed, state, redo(state, reuse_stale, rerun)))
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
    all_runs: "pd.DataFrame | None" = None  # the results table, as table_path holds it: every complete run of the campaign
    kept: list = dataclasses.field(default_factory=list)  # run ids whose redo failed: their previous complete result stays

    @property
    def ok(self) -> bool:
        return self.n_failed == 0

    @property
    def table(self) -> "pd.DataFrame | None":
        """The rows of this call's runs, in its order (the results table's ``latest``: as ``ucr3
        table --last``); :attr:`all_runs` (and :func:`ucr3.load_results`) hold every complete run
        of the campaign, earlier invocations' (other overrides) too."""
        if self.all_runs is None or "latest" not in self.all_runs.columns:
            return self.all_runs
        return self.all_runs[self.all_runs["latest"].astype(bool)].reset_index(drop=True)

    @property
    def latest(self) -> "pd.DataFrame | None":
        """:attr:`table` (its name before issue 42)."""
        return self.table


@dataclasses.dataclass(frozen=True)
class Launch:
    """How :func:`run_campaign` runs a campaign's pending runs (its options, checked)."""

    n_jobs: int
    backend: LauncherBackend
    scheduler: str | None
    progress: bool
    live: str | None
    reuse_stale: bool
    rerun: "Rerun | None"
    threads_per_run: int | None


@dataclasses.dataclass(frozen=True)
class Job:
    """What every run of a campaign is computed with in a worker (:func:`.worker.indexed_run`)."""

    code: str
    threads: int
    live: str | None
    owner: str
    progress_dir: str | None
    flight_dir: str | None = None  # local workers write <run id> there when they start a run (see _compute)


def run_campaign(
    config_path: "PathLike | dict | Campaign",
    logs_root: PathLike = "logs",
    *,
    n_jobs: int | None = None,
    backend: LauncherBackend | None = None,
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
    launcher_backend: LauncherBackend = backend or ex.backend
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
    record = camp_dir / "campaign.toml"
    if campaign.overrides and record.exists() and os.path.isfile(campaign.path) and os.path.samefile(record, campaign.path):
        raise ValueError(
            f"The experiment file {campaign.path} is the campaign's own record ({record}), which this run with overrides would replace: "
            "copy it elsewhere and run the copy"
        )
    _refuse_linked_folders(camp_dir, specs)
    camp_dir.mkdir(parents=True, exist_ok=True)
    launch = Launch(n_jobs, launcher_backend, scheduler, progress, live, reuse_stale, rerun, ex.threads_per_run)
    with campaign_lock(camp_dir, campaign.name):  # one writer per campaign
        return _run_locked(campaign, specs, camp_dir, launch, t0)


def _refuse_linked_folders(camp_dir: pathlib.Path, specs: list) -> None:
    """ValueError, before anything is written, when the campaign's folder or one of its runs'
    is a symbolic link: ucr3 makes none, and never writes through one (a failed run's
    error.txt would land in the link's target); every verb leaves such a folder out."""
    if camp_dir.is_symlink():
        raise ValueError(
            f"the campaign folder {camp_dir} is a symbolic link, not a folder ucr3 made: refused, nothing written (move the folder it names in its place)"
        )
    if camp_dir.is_dir():
        linked = {p.name for p in camp_dir.iterdir() if p.is_symlink()} & {spec.run_id for spec in specs}
        if linked:
            raise ValueError(
                f"the run folder {camp_dir / sorted(linked)[0]} is a symbolic link, not a folder ucr3 made: refused, nothing written "
                "(remove the link, or move the folder it names in its place)"
            )


def _complete_row(spec: RunSpec, run_dir: pathlib.Path, code: str) -> tuple:
    """The catalog row (``(spec, status, path, code version, fields)``) of a complete run's folder."""
    result = read_result(run_dir) or {}
    return (
        spec,
        "complete",
        run_dir,
        result.get("code_version", code),
        {
            "metrics": result.get("metrics"),
            "started": result.get("started"),
            "finished": result.get("finished"),
            "duration_s": result.get("finished", 0) - result.get("started", 0),
            "error": None,
            "worker": result.get("worker"),
            "core": result.get("core"),
            "result_stamp": result_stamp(run_dir),
        },
    )


class Committer:
    """What the campaign does with each run a worker hands back: commit its files, record it in
    the catalog, count it on the progress bar; ``failures`` ``(run id, error)`` and ``kept``
    (failed redos whose previous complete result stays) as it goes."""

    def __init__(self, cat: Catalog, camp_dir: pathlib.Path, code: str, core: str, owner: str, bar: CampaignProgress):
        self.cat, self.camp_dir, self.code, self.core, self.owner, self.bar = cat, camp_dir, code, core, owner, bar
        self.failures: list = []
        self.kept: list = []

    def dispatched(self, spec: RunSpec) -> None:
        self.cat.set_status(spec.run_id, "running", owner=self.owner)
        self.bar.dispatched(spec.run_id)

    def __call__(self, spec: RunSpec, out: RunReturn) -> None:
        run_dir = self.camp_dir / spec.run_id
        if out.result is not None:
            out.result["core"] = self.core  # the parent's: the core that dispatched the run is the one it was made by
        if out.os_error:  # the worker's disk: stop here, one line (the run stays to do)
            raise OSError(*out.os_error)
        kept = commit_run(run_dir, out)
        if not out.ok and kept:  # a failed redo: the complete result it was to replace stays, and so does its row
            spec_, status, path, version, fields = _complete_row(spec, run_dir, self.code)
            self.cat.upsert(spec_, status, path, version, **{**fields, "error": f"a redo failed (kept the previous result): {out.error}"})
        else:
            fields = {"metrics": out.metrics, "started": out.started, "finished": out.finished, "duration_s": out.duration_s, "error": out.error}
            fields["result_stamp"] = result_stamp(run_dir) if out.ok else None  # the file this row records, as committed
            self.cat.upsert(spec, out.status, run_dir, self.code, **fields, owner=self.owner, worker=out.worker, core=self.core)
        if not out.ok:
            self.failures.append((spec.run_id, out.error))
            if kept:
                self.kept.append(spec.run_id)
        self.bar.finished(spec.run_id)


def _lost_worker_errors() -> tuple:
    """The exceptions by which joblib says a local worker process died (killed, out of memory)."""
    from joblib.externals.loky.process_executor import BrokenProcessPool

    return (BrokenProcessPool,)


def _compute(pending: list, launch: Launch, job: Job, commit: Committer) -> None:
    """Compute the ``pending`` runs with the launcher of ``launch``, each handed to ``commit``
    as it returns. A local worker that is lost (killed, out of memory) breaks joblib's pool:
    the runs it had started are then each retried once, alone on a fresh worker (so that a
    second loss is that run's own, and marks it failed with one line naming the cause), and
    the others go on in parallel. One run left to compute goes in this process: a pool of local
    workers would only add its start (seconds of imports and kernel loading per worker)."""
    queue = list(range(len(pending)))
    flight = pathlib.Path(tempfile.mkdtemp(prefix="ucr3-flight-")) if launch.backend == "loky" and min(launch.n_jobs, len(pending)) > 1 else None
    job = dataclasses.replace(job, flight_dir=str(flight) if flight else None)
    lost_errors = _lost_worker_errors() if flight else ()
    try:
        while queue:
            returned: set = set()

            def dispatched(indices):  # joblib takes each job when it hands it to a worker
                for i in indices:
                    commit.dispatched(pending[i])
                    yield i, pending[i], job

            try:
                with make_launcher(launch.backend, min(launch.n_jobs, len(queue)), launch.scheduler) as launcher:
                    launcher.subscribe_progress(commit.bar.report)
                    for i, out in launcher.map(indexed_run, dispatched(queue)):
                        returned.add(i)
                        commit(pending[i], out)
                queue = []
            except lost_errors as exc:
                assert flight is not None
                cause = _loss_cause(exc)
                left = [i for i in queue if i not in returned]
                started = [i for i in left if (flight / pending[i].run_id).exists()] or left[:1]
                queue = [i for i in left if i not in started]
                names = ", ".join(pending[i].run_id for i in started)
                print(f"ucr3: a worker was lost ({cause}) while computing {names}: retrying each once on a fresh worker", file=sys.stderr, flush=True)
                for i in started:
                    _retry_alone(pending[i], i, job, commit, cause, lost_errors)
    finally:
        if flight:
            shutil.rmtree(flight, ignore_errors=True)


def _retry_alone(spec: RunSpec, i: int, job: Job, commit: Committer, cause: str, lost_errors: tuple) -> None:
    """The one retry of a run whose worker was lost: alone on a fresh worker process; a second
    loss fails the run with one line."""
    from joblib.externals.loky import ProcessPoolExecutor

    t0 = time.time()
    solo = ProcessPoolExecutor(max_workers=1)  # loky's own, not joblib's: joblib would run a single job in this process
    try:
        _, out = solo.submit(indexed_run, i, spec, job).result()
    except lost_errors as exc:
        error = f"RuntimeError: the worker computing this run was lost twice ({cause}; then {_loss_cause(exc)}): killed, or out of memory; not retried again"
        out = RunReturn("failed", {}, t0, time.time(), error)
    finally:
        solo.shutdown(wait=True, kill_workers=True)
    commit(spec, out)


def _loss_cause(exc: BaseException) -> str:
    """How joblib says the worker ended, e.g. ``exit code SIGKILL(-9)``."""
    import re

    found = re.search(r"exit codes? of the workers? (?:are|is) \{?([^}\n]*)\}?", str(exc))
    return f"exit code {found[1].strip()}" if found else type(exc).__name__


def _run_locked(campaign: Campaign, specs: list, camp_dir: pathlib.Path, launch: Launch, t0: float) -> "CampaignReport":
    """The body of :func:`run_campaign`, with the campaign's lock held."""
    root = camp_dir.parent
    for stale in camp_dir.glob(".*.tmp"):  # what a killed campaign left half-written
        stale.unlink(missing_ok=True)
    recover_commits(camp_dir)  # run folders it was committing
    write_campaign_file(campaign, camp_dir / "campaign.toml")
    code = code_version()
    core = core_fingerprint()
    threads = launch.threads_per_run or max(1, (os.cpu_count() or 1) // max(1, min(launch.n_jobs, len(specs))))
    owner = worker_name()  # this campaign process: its rows read as interrupted once it is gone
    with Catalog(root / CATALOG_NAME) as cat:
        cat.mark_interrupted()  # what a killed campaign left queued or running
        pending, rows = [], []
        for spec in specs:
            run_dir = camp_dir / spec.run_id
            if not redo(run_state(run_dir, spec, core), launch.reuse_stale, launch.rerun):
                rows.append(_complete_row(spec, run_dir, code))
            else:
                pending.append(spec)
                rows.append((spec, "queued", run_dir, code, {"owner": owner, "worker": None}))
        cat.upsert_many(rows)  # one transaction for the whole campaign
        skipped = len(specs) - len(pending)
        if pending and launch.backend != "dask":  # a cluster's workers compile on their own machines
            compile_in_parent(lambda text: print(f"ucr3: {text}", file=sys.stderr, flush=True))
        bar = CampaignProgress(len(pending), campaign.name, launch.progress)
        commit = Committer(cat, camp_dir, code, core, owner, bar)
        if pending:
            try:
                _compute(pending, launch, Job(code, threads, launch.live, owner, bar.dir), commit)
            finally:
                bar.close()
        failures, kept_runs = commit.failures, commit.kept
        table = campaign_table(campaign, camp_dir)
    table_path = write_table(table, camp_dir)
    n_done = len(pending) - len(failures)
    return CampaignReport(campaign.name, len(specs), skipped, n_done, len(failures), failures, table_path, root, time.time() - t0, table, kept_runs)
