"""Launchers: how a campaign's runs are spread over workers (joblib).

One class per backend (Hydra's launcher plugins): :class:`SequentialLauncher`
(in this process), :class:`LokyLauncher` (local worker processes) and
:class:`DaskLauncher` (a Dask cluster, through joblib's ``dask`` backend).
A launcher is a context manager; :meth:`Launcher.map` yields the results of
``func(*args)`` for each job as they finish (in any order but for the
sequential launcher). This module imports joblib and Dask only when used, so
the config can take :data:`BACKENDS` from it cheaply.
"""

import contextlib
import sys
import warnings
from collections.abc import Callable, Iterable, Iterator
from typing import Any, ClassVar

from ..io.files import quoted
from ..options import BACKENDS, LauncherBackend

#: The Dask event topic of the progress inside runs.
PROGRESS_TOPIC = "ucr3-progress"


def current_dask_task():
    """``(worker, key)`` when this thread runs a Dask task, else None (read in the task's own thread).
    A process that has not imported ``distributed`` is no Dask worker: it is not imported here
    (about 0.7 s of every loky worker's start)."""
    if "distributed" not in sys.modules:
        return None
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


class Launcher:
    """Runs jobs with a joblib ``Parallel``; subclasses choose the backend."""

    name: ClassVar[str]

    def __init__(self, n_jobs: int = 1, scheduler: str | None = None):
        self.n_jobs = n_jobs
        self.scheduler = scheduler
        self._stack = contextlib.ExitStack()

    def __enter__(self) -> "Launcher":
        return self

    def __exit__(self, *exc) -> None:
        self._stack.close()

    def parallel(self):
        raise NotImplementedError

    def subscribe_progress(self, callback: Callable[[str, float], None]) -> None:
        """Have ``callback(run_id, fraction)`` called with the progress that workers
        publish from inside their runs (:data:`PROGRESS_TOPIC`); local workers
        write theirs to a folder instead (``pipeline.execution.runner``)."""

    def map(self, func: Callable[..., Any], jobs: Iterable[tuple]) -> Iterator[Any]:
        """``func(*job)`` for each job, yielded as they finish. When the caller stops early (an
        error writing a result), joblib cancels the jobs still running without its warning:
        the caller reports the error."""
        import joblib

        results = self.parallel()(joblib.delayed(func)(*job) for job in jobs)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=r".*tasks which were still being processed by the workers have been cancelled", category=UserWarning)
            yield from results


class SequentialLauncher(Launcher):
    """Every run in this process, in order."""

    name = "sequential"

    def parallel(self):
        import joblib

        return joblib.Parallel(n_jobs=1, return_as="generator")


class LokyLauncher(Launcher):
    """Local worker processes (joblib's loky backend)."""

    name = "loky"

    def parallel(self):
        import joblib

        return joblib.Parallel(n_jobs=self.n_jobs, backend="loky", return_as="generator_unordered")


class DaskLauncher(Launcher):
    """The workers of a Dask cluster (``scheduler``: its address)."""

    name = "dask"

    def __enter__(self) -> "DaskLauncher":
        try:
            from distributed import Client
        except ImportError:
            raise ValueError("The 'dask' backend needs the dask extra: pip install 'ucr3[dask]'") from None
        import joblib

        client = Client(self.scheduler, timeout=30)
        self.client = client
        self._stack.callback(client.close)
        self._stack.enter_context(joblib.parallel_config(backend="dask"))
        return self

    def subscribe_progress(self, callback: Callable[[str, float], None]) -> None:
        """Workers publish ``{"run": id, "fraction": f}`` events on :data:`PROGRESS_TOPIC`
        (``Worker.log_event``); the scheduler forwards them to this client."""

        def handler(event):
            msg = event[1]
            callback(str(msg["run"]), float(msg["fraction"]))

        self.client.subscribe_topic(PROGRESS_TOPIC, handler)
        self._stack.callback(self.client.unsubscribe_topic, PROGRESS_TOPIC)

    def parallel(self):
        import joblib

        return joblib.Parallel(n_jobs=-1, return_as="generator_unordered")


LAUNCHERS: dict[str, type[Launcher]] = {cls.name: cls for cls in (LokyLauncher, DaskLauncher, SequentialLauncher)}
assert tuple(LAUNCHERS) == BACKENDS, "one launcher class per backend name"


def dask_address(address: str) -> tuple[str, str, int]:
    """``(scheme, host, port)`` of a Dask scheduler address, read by Dask's own parser
    (``distributed.comm.addressing``), so that what is checked is where Dask connects;
    ValueError naming the address when Dask cannot read it."""
    try:
        from distributed.comm.addressing import parse_address, parse_host_port
    except ImportError:
        raise ValueError("The 'dask' backend needs the dask extra: pip install -e '.[dask]'") from None
    try:
        scheme, location = parse_address(address)
        if scheme not in ("tcp", "tls"):
            return scheme, location, 0
        host, port = parse_host_port(location, 8786)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"The Dask scheduler address {quoted(address)} is not one Dask reads ({exc})") from None
    return scheme, host, int(port)


def check_scheduler(address: str, explicit: bool, timeout: float = 5.0) -> None:
    """Before a campaign writes anything: a scheduler outside loopback must be named on the
    command line (``--scheduler``), not only in an experiment file someone may have shared
    (Dask unpickles what its scheduler sends: only trusted endpoints), and it must answer
    within ``timeout`` s. ValueError otherwise."""
    import ipaddress
    import socket

    scheme, host, port = dask_address(address)
    try:
        loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False
    if not loopback and not explicit:
        raise ValueError(
            f"The experiment file's execution.scheduler names {host!r}, a host beyond this machine: pass it on the command line "
            f"(--scheduler {address}) to confirm; Dask runs what its scheduler sends, so use only endpoints you trust"
        )
    if scheme in ("tcp", "tls"):
        try:
            socket.create_connection((host, port), timeout=timeout).close()
        except OSError as exc:
            raise ValueError(f"The Dask scheduler {address} does not answer ({exc}); start it (dask scheduler) or check the address") from None


def make_launcher(backend: LauncherBackend, n_jobs: int, scheduler: str | None = None) -> Launcher:
    """The launcher of ``backend``; one local job (``n_jobs=1``: one worker asked for, or one run
    to compute) runs sequentially, in this process."""
    if backend == "loky" and n_jobs == 1:
        backend = "sequential"
    return LAUNCHERS[backend](n_jobs, scheduler)
