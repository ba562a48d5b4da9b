"""The threads the compiled kernels run on.

The kernels are serial loops over a range of their outer index (poses, samples, pairs), compiled
with ``nogil=True``; :func:`run_ranges` splits the index into chunks and runs them on a pool of
:func:`get_threads` threads, which hold no GIL while a kernel runs. This replaces numba's
``parallel=True``: its parfors lowering is numba's slowest path to compile (issue 41:
``python -m benchmarks.bench_compile``), and each chunk writes only its own slice of the outputs,
so the results do not depend on the number of threads.
"""

import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

#: Chunks per thread of one kernel call: one, as numba's static schedule of ``prange`` (four, for
#: balance, cost more in task overhead than they gained: the study rate 0.93 x against 1.00 x,
#: alternated 6 times side by side with the ``parallel=True`` kernels, 64 poses x 2,000 samples).
CHUNKS_PER_THREAD = 1

_LOCK = threading.Lock()
_THREADS: int | None = None
_POOL: tuple[int, int, ThreadPoolExecutor] | None = None  # (pid, threads, pool): a forked child makes its own


def _default_threads() -> int:
    """``NUMBA_NUM_THREADS`` when set (numba's own setting), else the cores this process may use."""
    given = os.environ.get("NUMBA_NUM_THREADS", "").strip()
    if given.isdigit() and int(given) > 0:
        return int(given)
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def get_threads() -> int:
    """The threads a kernel call runs on (default: ``NUMBA_NUM_THREADS``, else the usable cores).

    Returns
    -------
    int
        At least 1.
    """
    return _default_threads() if _THREADS is None else _THREADS


def set_threads(n: int | None) -> int:
    """Set the threads of the kernel calls (None: the default again); returns the number before.

    Parameters
    ----------
    n : int or None
        At least 1, or None.

    Returns
    -------
    int
        The number of threads before the call.
    """
    global _THREADS
    before = get_threads()
    if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
        raise ValueError(f"The 'n' argument must be a positive integer (threads) or None; got {n!r}")
    _THREADS = n
    return before


def _pool(threads: int) -> ThreadPoolExecutor:
    global _POOL
    with _LOCK:
        if _POOL is None or _POOL[:2] != (os.getpid(), threads):
            if _POOL is not None and _POOL[0] == os.getpid():
                _POOL[2].shutdown(wait=False)
            _POOL = (os.getpid(), threads, ThreadPoolExecutor(max_workers=threads, thread_name_prefix="ucr3-kernel"))
        return _POOL[2]


def kernel_args(*args: Any) -> tuple:
    """``args`` as a kernel takes them: each read-only array a writeable copy (the rest as given).

    numba compiles a kernel once per argument type, and an array's write flag is part of its
    type; the kernels' own arrays are writeable, and so every array a kernel is called with
    must be, else each kernel it calls compiles twice (a read-only geometry's joints beside a
    kernel's working copies: 10 s of 42 s of a cold compile, ``benchmarks/bench_compile``) and a
    caller's read-only array compiles a kernel afresh in the middle of a run. The arrays copied
    are a geometry's (3, 3) joints and inputs of a pose or sample set at most, beside a kernel
    call that solves each of them."""
    return tuple(np.array(x) if isinstance(x, np.ndarray) and not x.flags.writeable else x for x in args)


def run_ranges(kernel: Callable[..., Any], n: int, *args: Any) -> None:
    """Run ``kernel(lo, hi, *args)`` over ``[0, n)`` in chunks on :func:`get_threads` threads
    (in the calling thread alone when there is one thread or one chunk); a kernel writes its
    results into output arrays among ``args``, each chunk its own slice.

    Parameters
    ----------
    kernel : callable
        A compiled ``nogil`` kernel taking ``(lo, hi, *args)``.
    n : int
        The size of the index it loops over.
    *args
        Its other arguments (read-only arrays copied: :func:`kernel_args`).
    """
    args = kernel_args(*args)
    threads = min(get_threads(), max(n, 1))
    chunks = min(n, threads * CHUNKS_PER_THREAD) if threads > 1 else 1
    if chunks <= 1:
        kernel(0, n, *args)
        return
    bounds = [n * c // chunks for c in range(chunks + 1)]
    futures = [_pool(threads).submit(kernel, lo, hi, *args) for lo, hi in zip(bounds[:-1], bounds[1:]) if hi > lo]
    for f in futures:
        f.result()  # raises what a chunk raised
