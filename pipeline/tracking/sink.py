"""The base of the run-log sinks, and their simulated clock.

A sink writes to a temporary file beside its target and renames it into place
in :meth:`FileSink.finish` (idempotent; on failure the temporary is removed),
and flushes every :data:`FLUSH_EVERY` iterations, so a run killed part-way
leaves a temporary file holding all but the last few iterations.

Message time is simulated: iteration ``i`` is logged at
``T0_NS + i * STEP_NS``, so two runs of one config give the same files.
"""

import contextlib
import os
import pathlib
import tempfile
from typing import Protocol, runtime_checkable

#: Simulated clock: 2011-01-01T00:00:00Z (the paper's year), one second per iteration.
T0_NS = 1_293_840_000 * 1_000_000_000
STEP_NS = 1_000_000_000
FLUSH_EVERY = 8


def iteration_time(i: int) -> int:
    """The message time of iteration ``i``, ns."""
    return T0_NS + int(i) * STEP_NS


@runtime_checkable
class Sink(Protocol):
    """What a run logger asks of each of its sinks (:class:`~.logger.RunLogger`): to be told
    that an iteration's records are all written (it may flush), and to finish, once
    (idempotent), keeping its file only on ``success``. A context manager."""

    def end_iteration(self) -> None: ...

    def finish(self, success: bool = True) -> None: ...

    def __enter__(self) -> "Sink": ...

    def __exit__(self, exc_type, exc, tb) -> None: ...


class FileSink:
    """A sink that writes to a temporary file beside ``path`` and renames it into
    place in :meth:`finish` (idempotent; on failure the temporary is removed)."""

    def _open_tmp(self, path):
        self.path = pathlib.Path(path)
        fd, self._tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
        self._count = 0
        self._done = False
        return fd

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.finish(success=exc_type is None)

    def end_iteration(self):
        self._count += 1
        if self._count % FLUSH_EVERY == 0:
            self._flush()

    def _flush(self):
        raise NotImplementedError

    def _close(self):
        raise NotImplementedError

    def finish(self, success=True):
        """Close the sink; rename the file into place when ``success`` (idempotent)."""
        if self._done:
            return
        self._done = True
        try:
            self._close()
        finally:
            if success:
                os.chmod(self._tmp, 0o644)
                os.replace(self._tmp, self.path)
            else:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(self._tmp)
