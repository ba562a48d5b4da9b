"""Compiling the numba kernels ahead of the work.

The kernels of :mod:`ucr3core.mechanism._fk_numba` are compiled on first use and cached
on disk by numba (``cache=True``: once per installation, next to the
sources, or under ``NUMBA_CACHE_DIR``). :func:`compile_kernels` calls each of
them once on a tiny problem, so that a campaign can compile them in one
process before its workers start, instead of every worker compiling the same
kernels at once inside its first run.
"""

import hashlib
import importlib
import os
import time
from typing import Any

#: The modules whose kernels numba compiles and caches (``@njit(cache=True)``).
KERNEL_MODULES = ("mechanism._fk_continuation", "mechanism._fk_home", "mechanism._fk_lanes", "mechanism._fk_newton", "uncertainty._stats_numba")


def kernels_cached() -> bool | None:
    """Whether numba's on-disk cache holds every kernel for this machine and this code, so that
    :func:`compile_kernels` only loads them (about a second) instead of compiling them.

    Every kernel's cache index (numba's ``IndexDataCacheFile``) that exists must be fresh for its
    source file and hold an entry for this CPU (the codegen's magic tuple) and this bytecode, as
    numba's own lookup requires, and each module must have at least one. A kernel with no index
    was never compiled with this cache (one the work does not use, or one that only other
    kernels call: it is compiled into them); a stale source file makes every kernel of it stale
    (numba then reads its index as empty), and so a module none of whose kernels is fresh is not
    cached, while one stale kernel beside fresh ones is one the warm-up does not compile (a
    test's reference solver, compiled before the source changed).

    Returns
    -------
    bool or None
        None when it cannot tell: numba is not installed, or its cache layout is not the one
        this reads (numba's cache internals are not a public API).
    """
    try:
        from numba.core.registry import CPUDispatcher
    except ImportError:
        return None
    try:
        for name in KERNEL_MODULES:
            module = importlib.import_module(f"{__package__}.{name}")
            kernels = {k: v for k, v in vars(module).items() if isinstance(v, CPUDispatcher) and v.__module__ == module.__name__}
            # a kernel that other kernels call is compiled into them and has no cache entry of its own
            called = {n for v in kernels.values() for n in v.py_func.__code__.co_names}
            fresh = 0
            for kernel in (v for k, v in kernels.items() if k not in called):
                cache: Any = getattr(kernel, "_cache", None)  # numba's internals: read, never changed
                if not hasattr(cache, "_cache_file"):  # a kernel without cache=True: compiled every time
                    return False
                if not os.path.exists(cache._cache_file._index_path):  # never compiled here: one the work does not use
                    continue
                entries = cache._cache_file._load_index()  # empty when its source file changed since (numba's stamp)
                if not entries:  # stale, and not compiled since: one the warm-up does not call (a test's), were the module's others fresh
                    continue
                code = hashlib.sha256(kernel.py_func.__code__.co_code).hexdigest()
                target: Any = kernel.targetctx
                magic = target.codegen().magic_tuple()
                if not any(key[1] == magic and key[2][0] == code for key in entries):
                    return False  # stale (the source changed), or compiled for another machine
                fresh += 1
            if not fresh:  # nothing of this module compiled yet: a cold cache
                return False
    except (AttributeError, IndexError, TypeError):
        return None
    return True


#: The parts of :func:`compile_kernels`: the forward kinematics' kernels (their continuation
#: included), the tolerance study's lanes and statistics, and its continuation grid (whose
#: kernels but one the forward part compiles: after both, it takes a few seconds).
KERNEL_PARTS = ("forward", "study", "continuation")


def compile_kernels(parts: tuple = KERNEL_PARTS) -> float:
    """Call every compiled kernel once on a tiny problem; returns the seconds it took
    (about a second when numba's cache is warm; tens of seconds the first time).

    Parameters
    ----------
    parts : tuple of str
        Which of :data:`KERNEL_PARTS` to compile (default both); two processes can compile one
        part each at once, sharing numba's on-disk cache.

    Returns
    -------
    float
        Seconds it took.
    """
    import numpy as np

    from .mechanism.forward import compiled_kernels, forward_kinematics
    from .mechanism.geometry import Geometry
    from .mechanism.workspace import Workspace
    from .uncertainty.montecarlo import tolerance_study

    t = time.perf_counter()
    if compiled_kernels("auto") is None:  # no numba: nothing to compile
        return time.perf_counter() - t
    unknown = set(parts) - set(KERNEL_PARTS)
    if unknown:
        raise ValueError(f"The 'parts' argument must hold names of {KERNEL_PARTS}; got {sorted(unknown)}")
    g = Geometry()
    sample = Workspace().sample(g, 4, rng=0)
    if "forward" in parts:
        forward_kinematics(g, sample.lengths, sample.poses)
        forward_kinematics(g.perturbed(g.tolerances * 0.5), sample.lengths)
    if "study" in parts:
        tolerance_study(g, sample.lengths, 8, rng=np.random.default_rng(0), batch_size=8, nominal_poses=sample.poses, sobol_samples=0)
    if "continuation" in parts:
        # errors large enough that some pairs need the continuation (and some do not assemble): 16 x the tolerances, since
        # the Newton fast path certifies nearly every pair at 8 x (tests/test_pipeline.py checks that nothing is left to compile)
        tolerance_study(g, sample.lengths, 64, rng=np.random.default_rng(0), batch_size=64, scale=16.0, nominal_poses=sample.poses, sobol_samples=0)
    return time.perf_counter() - t


def compile_in_two_processes() -> float:
    """:func:`compile_kernels` on two cores: the study's lanes and statistics in a second process
    (its whole process group ended in ``finally``) while this one compiles the forward
    kinematics and then the continuation grid, which loads the lanes the other process cached.
    From an empty cache on 2 cores about two thirds of the time of one process (``python -m
    benchmarks.bench_compile``); on one core, or without numba, :func:`compile_kernels` here.

    Returns
    -------
    float
        Seconds it took.
    """
    import signal
    import subprocess
    import sys

    from .mechanism.forward import compiled_kernels

    t = time.perf_counter()
    if compiled_kernels("auto") is None or (os.cpu_count() or 1) < 2:
        return compile_kernels()
    code = "import ucr3core.warmup as w; w.compile_kernels(parts=('study',))"
    proc = subprocess.Popen([sys.executable, "-c", code], start_new_session=True, stdout=subprocess.DEVNULL)
    try:
        compile_kernels(parts=("forward", "continuation"))
        proc.wait(timeout=3600)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    compile_kernels(parts=("study",))  # loaded from the cache (or compiled here, had the other process failed)
    return time.perf_counter() - t


_COMPILED = False


def ensure_compiled(processes: int = 1) -> float:
    """:func:`compile_kernels` once per process: its seconds the first time, then 0.

    Parameters
    ----------
    processes : {1, 2}
        Compile in this process, or in two at once (:func:`compile_in_two_processes`: for a
        cold cache, before any work starts).

    Returns
    -------
    float
        Seconds spent compiling in this call.
    """
    global _COMPILED
    if _COMPILED:
        return 0.0
    seconds = compile_in_two_processes() if processes == 2 else compile_kernels()
    _COMPILED = True
    return seconds
