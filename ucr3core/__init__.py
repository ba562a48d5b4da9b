"""ucr3core: pure numerics of the 3-UCR parallel manipulator (quaternion error model).

The core is four wings over a base, each a package with its own face and import rule
(``tests/test_layout.py`` checks them):

* :mod:`~ucr3core.mechanism`: the manipulator and how it moves (geometry, Table 1, eq. 13;
  quaternions, eq. 1-3; kinematics, eq. 4, 8-10; forward kinematics and its compiled kernels;
  the error model ``T_R``, eq. 5-14; the workspace V of eq. 20);
* :mod:`~ucr3core.uncertainty`: tolerances as distributions and what they do over the
  workspace (the Monte Carlo study and its streaming statistics, intervals, Sobol indices, the
  paper's sensitivity model, eq. 15-21);
* :mod:`~ucr3core.calibration`: identification from measured poses or tracker points (eq.
  22-29, identifiability, the tracker model, compensation);
* :mod:`~ucr3core.design`: the cheapest tolerances that meet an accuracy target, and the
  paper's allocation.

The base modules, which no wing's import rule forbids: :mod:`~ucr3core.options` (every option
list and range), :mod:`~ucr3core.validation` (the checks built on them),
:mod:`~ucr3core.history` (per-iteration records) and :mod:`~ucr3core.threads` (the threads the
compiled kernels run on). Above the wings: :mod:`~ucr3core.warmup`
(compiles the kernels) and :mod:`~ucr3core.paper_tables` (the paper's printed numbers).
Lengths are in mm, poses ``(..., 7)`` ``[x_E, y_E, z_E, q0, q1, q2, q3]``.

The public names (``__init__.pyi``) are imported on first use, so that
reading :mod:`ucr3core.options` (a command line's choices) loads no numerics.
"""

import os

import lazy_loader

# OpenMP's threads (numba's parallel kernels ran on them; the core's run on ucr3core.threads now,
# but numpy's or another library's may still); GNU OpenMP's idle threads spin for a while
# before they sleep, which on a machine whose cores other processes use (a shared workstation,
# CI) takes those cores from them and from this process's own work: the suite's numeric tests
# ran about 3 x faster beside 2 busy processes with sleeping threads, and 5-8 % slower alone
# (python -m benchmarks.bench_omp_wait, docs/benchmarks.md). A policy the user set is kept.
if "OMP_WAIT_POLICY" not in os.environ and "GOMP_SPINCOUNT" not in os.environ:
    os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
# numpy's OpenBLAS threads spin the same way (2**28 cycles by default) between the small matrix
# products of the core (a design's linear model, the calibration's blocks of 64 poses): beside 2
# busy processes a 1000 x 23 by 23 x 96 product took 11 ms instead of 0.35 ms, and two of the
# design tests 34.5 s (22 CPU-s) instead of 19.5 s (12 CPU-s); alone 11.0 s (18 CPU-s) against
# 11.5 s (12 CPU-s) (python -m benchmarks.bench_blas_wait, docs/benchmarks.md). OpenBLAS reads this when numpy
# is first imported: import ucr3core (or pipeline) first, or set it yourself. A value set is kept.
if "OPENBLAS_THREAD_TIMEOUT" not in os.environ:
    os.environ["OPENBLAS_THREAD_TIMEOUT"] = "4"
# LLVM's level-1 pipeline for numba's kernels instead of level 3: they compile in about two thirds
# of the time from an empty cache and run as fast (the study kernel's lanes are written to be
# vectorized as they stand; IEEE arithmetic either way, so the same results to the bit) (python -m
# benchmarks.bench_compile, docs/benchmarks.md). numba reads it when it is first imported: a value
# set is kept, and numba imported before ucr3core keeps its own.
if "NUMBA_OPT" not in os.environ:
    os.environ["NUMBA_OPT"] = "1"

__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
