"""Where a comparison's merged recording and figures are made (:func:`.compare.compare`): a
helper process forked from this one (:func:`helper`) and :class:`Drawer`, which keeps it and
this process busy with the figures until the last."""

import itertools
import multiprocessing
import sys
import threading
from collections.abc import Callable
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor


def helper() -> Executor:
    """Where a comparison's merged recording is made while this process computes and draws:
    one worker process forked from this one where processes fork (Linux: it starts with
    everything imported and loaded, in milliseconds), which then draws figures too; else a
    thread, for the recording only (matplotlib draws on one thread).

    For 54 runs the recording, the paired statistics and the figures take about 2, 2 and 5
    CPU-s; a thread beside the figures shares the interpreter's lock with them."""
    if sys.platform.startswith("linux"):  # forking is safe here before any thread of ours is started
        return ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("fork"))
    return ThreadPoolExecutor(max_workers=1)


class Drawer:
    """Makes a comparison's figures, each a call to make (:func:`_figure`), as they are ready.

    With a helper process (``pool``, :func:`helper`), the helper takes the heaviest figure not
    yet begun whenever it is idle (after ``after``, the recording it merges first), and at
    :meth:`finish` this process makes the rest, heaviest first, so that both stay busy until the
    last figure and the last to begin are the lightest (a figure's weight: its panels; on 54
    runs the first-come order left one process idle for most of a six-panel figure's 0.8 s). A
    helper is given one figure at a time: an executor's queue would hold a figure back from this
    process while the helper is still busy. Without a helper every figure is made here, at
    :meth:`finish`."""

    def __init__(self, pool: ProcessPoolExecutor | None = None, after: "Future | None" = None):
        self.pool, self.busy = pool, after
        self.waiting: list[tuple[float, int, Callable[[], object]]] = []  # (weight, order given, drawing)
        self.sent: list[Future] = []
        self.given = itertools.count()
        self.lock = threading.Lock()
        if after is not None:
            after.add_done_callback(self._feed)

    def __call__(self, drawing: Callable[[], object], weight: float = 1.0) -> None:
        """Takes a figure to make, ``weight`` its cost relative to the others' (its panels)."""
        with self.lock:
            self.waiting.append((weight, next(self.given), drawing))
        self._feed()

    def _heaviest(self) -> Callable[[], object]:
        """Removes and returns the heaviest waiting figure (the first given among equals); called holding the lock."""
        k = max(range(len(self.waiting)), key=lambda i: (self.waiting[i][0], -self.waiting[i][1]))
        return self.waiting.pop(k)[2]

    def _feed(self, _done: "Future | None" = None) -> None:
        """Hands the helper the next figure when it is idle (also run as the callback of its last job)."""
        with self.lock:
            if self.pool is None or not self.waiting or (self.busy is not None and not self.busy.done()):
                return
            self.busy = self.pool.submit(self._heaviest())
            self.sent.append(self.busy)
        self.busy.add_done_callback(self._feed)

    def finish(self) -> None:
        """Makes here the figures the helper has not begun (heaviest first), then waits for the helper's (raising its error)."""
        while True:
            with self.lock:
                if not self.waiting:
                    break
                drawing = self._heaviest()
            drawing()
        for future in self.sent:
            future.result()
