"""Compiling the numba kernels ahead of the work.

The kernels of :mod:`ucr3core._fk_numba` are compiled on first use and cached
on disk by numba (``cache=True``: once per installation, next to the
sources, or under ``NUMBA_CACHE_DIR``). :func:`compile_kernels` calls each of
them once on a tiny problem, so that a campaign can compile them in one
process before its workers start, instead of every worker compiling the same
kernels at once inside its first run.
"""

import time


def compile_kernels() -> float:
    """Call every compiled kernel once on a tiny problem; returns the seconds it took
    (about a second when numba's cache is warm; tens of seconds the first time)."""
    import numpy as np

    from .forward import compiled_kernels, forward_kinematics
    from .geometry import Geometry
    from .montecarlo import tolerance_study
    from .workspace import Workspace

    t = time.perf_counter()
    if compiled_kernels("auto") is None:  # no numba: nothing to compile
        return time.perf_counter() - t
    g = Geometry()
    sample = Workspace().sample(g, 4, rng=0)
    forward_kinematics(g, sample.lengths, sample.poses)
    forward_kinematics(g.perturbed(g.tolerances * 0.5), sample.lengths)
    tolerance_study(g, sample.lengths, 8, rng=np.random.default_rng(0), batch_size=8, nominal_poses=sample.poses, sobol_samples=0)
    # errors large enough that some pairs need the continuation (and some do not assemble): 16 x the tolerances, since
    # the Newton fast path certifies nearly every pair at 8 x (tests/test_pipeline.py checks that nothing is left to compile)
    tolerance_study(g, sample.lengths, 64, rng=np.random.default_rng(0), batch_size=64, scale=16.0, nominal_poses=sample.poses, sobol_samples=0)
    return time.perf_counter() - t


_COMPILED = False


def ensure_compiled() -> float:
    """:func:`compile_kernels` once per process: its seconds the first time, then 0.

    Returns
    -------
    float
        Seconds spent compiling in this call.
    """
    global _COMPILED
    if _COMPILED:
        return 0.0
    seconds = compile_kernels()
    _COMPILED = True
    return seconds
