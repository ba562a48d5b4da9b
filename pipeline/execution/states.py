"""The states of a run in its logs, and which of them ``ucr3 run`` computes again."""

from typing import Literal

#: complete; stale (complete, made by another numerical core); failed; damaged (a result.json
#: that is not a run record); to do (not, or not fully, there).
STATES = ("complete", "stale", "failed", "damaged", "to do")
Rerun = Literal["failed", "stale", "all"]
#: The choices of ``--rerun``.
RERUN: tuple[str, ...] = ("failed", "stale", "all")


def redo(state: str, reuse_stale: bool = False, rerun: "Rerun | None" = None) -> bool:
    """Whether ``ucr3 run`` computes a run in ``state`` again: failed, damaged and to-do runs
    always, stale ones unless ``reuse_stale``, everything with ``rerun="all"``."""
    check_rerun(rerun)
    if state not in STATES:
        raise ValueError(f"The 'state' argument must be one of {STATES}; got {state!r}")
    if rerun == "all" or state in ("failed", "damaged", "to do"):
        return True
    return state == "stale" and (not reuse_stale or rerun == "stale")


def check_rerun(rerun: "Rerun | None") -> None:
    """ValueError unless ``rerun`` is None or one of :data:`RERUN`."""
    if rerun is not None and rerun not in RERUN:
        raise ValueError(f"The 'rerun' argument must be one of {RERUN}; got {rerun!r}")


class RunFailed(RuntimeError):
    """A run that a command made for the user did not complete (its error is in the run folder's
    ``error.txt``): the command exits 1 with this one line, as ``ucr3 run`` does for a failed run
    (``ucr3 calibrate``)."""
