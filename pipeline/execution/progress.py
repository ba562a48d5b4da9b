"""Progress of a campaign: the fraction done inside each run, as its worker reports
it (:class:`ProgressObserver`: a Dask event, or a file in the campaign's
progress folder on this host), and the campaign's progress bar that shows runs
done plus those fractions (:class:`CampaignProgress`)."""

import contextlib
import os
import pathlib
import shutil
import sys
import tempfile
import threading
import time

from .launchers import PROGRESS_TOPIC, current_dask_task


class ProgressObserver:
    """The run's logger, plus the fraction done after each iteration: published as a
    Dask event (:data:`~pipeline.execution.launchers.PROGRESS_TOPIC`) when the run is
    a Dask task, else written to ``progress_dir/<run id>`` (the campaign's folder on
    this host). Best effort: progress never fails a run."""

    def __init__(self, log, spec, progress_dir, total):
        self.log = log
        self.run_id = spec.run_id
        self.dask = current_dask_task()  # read in the task's own thread
        self.path = pathlib.Path(progress_dir) / spec.run_id if progress_dir and self.dask is None else None
        self.total = max(1, int(total))  # the iterations the run makes, at most (its kind's expected_iterations)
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


def _is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # closed, or no such method
        return False


def read_progress(progress_dir, run_ids):
    """The fractions done of the runs in flight (``{run id: fraction}``) from ``progress_dir``."""
    out = {}
    for run_id in run_ids:
        with contextlib.suppress(OSError, ValueError):
            out[run_id] = float((pathlib.Path(progress_dir) / run_id).read_text())
    return out


class CampaignProgress:
    """The campaign's progress bar (tqdm, on stderr): runs done, plus the fractions of
    the runs in flight, which workers on this host write to a folder of the
    campaign's own (:class:`ProgressObserver`) and a thread reads twice a second,
    and Dask workers publish as events (:meth:`report`)."""

    POLL_S = 0.5

    #: Without a terminal (output to a file or a pipe): a line each time this share of the runs more is done.
    LINE_STEP = 0.1

    def __init__(self, total, name, enabled):
        self.bar = None
        self.dir = None
        self.done = 0
        self.in_flight: set = set()
        self.reported: dict = {}  # fractions published by Dask workers
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.lines = bool(enabled and total) and not _is_terminal(sys.stderr)  # a file gets lines, not a bar's carriage returns
        self.name, self.total, self._lined, self._t0 = name, total, 0, time.monotonic()
        if enabled and total and not self.lines:
            from tqdm import tqdm

            self.bar = tqdm(
                total=total, desc=name, unit="run", file=sys.stderr, dynamic_ncols=True, bar_format="{l_bar}{bar}| {n:.1f}/{total} runs [{elapsed}<{remaining}]"
            )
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
        if self.lines:
            self._line()
        self._show()

    def _line(self):
        """One line on stderr when another :data:`LINE_STEP` of the runs is done, and at the last."""
        step = max(1, round(self.LINE_STEP * self.total))
        if self.done >= min(self._lined + step, self.total) and self.done > self._lined:
            self._lined = self.done
            print(
                f"{self.name}: {self.done}/{self.total} runs done ({100 * self.done / self.total:.0f} %, {time.monotonic() - self._t0:.0f} s)",
                file=sys.stderr,
                flush=True,
            )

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
