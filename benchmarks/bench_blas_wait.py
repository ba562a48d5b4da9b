"""How numpy's OpenBLAS threads wait, alone and on a busy machine: two of the design tests
(``tests/test_design.py``, whose linear model is a small matrix product per bisection step, in
this process on 2 BLAS threads) under each waiting policy, first alone, then beside ``--busy``
processes that keep a core busy each (a session of their own each).

Run from the repository root: ``python -m benchmarks.bench_blas_wait [--busy 2]``. Prints the
machine and, per policy, the wall and CPU time of the tests and the time of one small matrix
product (the design's, :data:`PRODUCT`). ``ucr3core`` sets
``OPENBLAS_THREAD_TIMEOUT=4`` unless it is set; OpenBLAS's own default is 28 (idle threads spin
for 2**28 cycles before they sleep).
"""

import os
import subprocess
import sys
import time

from benchmarks.machine import alone_and_beside, policy_arguments

TESTS = ["tests/test_design.py", "-k", "confidence_and_costs or process_design_meets"]
#: (name, environment): the policies compared.
POLICIES = [
    ("OPENBLAS_THREAD_TIMEOUT=28 (OpenBLAS's default)", {"OPENBLAS_THREAD_TIMEOUT": "28"}),
    ("OPENBLAS_THREAD_TIMEOUT=4 (ucr3core's default)", {"OPENBLAS_THREAD_TIMEOUT": "4"}),
    ("OPENBLAS_NUM_THREADS=1", {"OPENBLAS_NUM_THREADS": "1"}),
]


#: The design's linear-model product (1000 draws x 23 by 23 x 96 rows of 32 poses), best of 5 x 200, ms.
PRODUCT = """import time, numpy as np
Z, R, t = np.random.rand(1000, 23), np.random.rand(96, 23), np.random.rand(23)
best = 1e9
for _ in range(5):
    t0 = time.perf_counter()
    for _ in range(200):
        (Z * t) @ R.T
    best = min(best, (time.perf_counter() - t0) / 200)
print(1e3 * best)
"""


def timed(env):
    """(wall s, CPU s) of the tests and ms of one :data:`PRODUCT`, each in a fresh process with
    ``env`` (without the variables set here)."""
    base = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_THREAD_TIMEOUT", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    before, t = os.times(), time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *TESTS], env={**base, **env}, capture_output=True, text=True)
    wall, after = time.perf_counter() - t, os.times()
    if out.returncode:
        raise SystemExit(out.stdout[-2000:])
    product = float(subprocess.run([sys.executable, "-c", PRODUCT], env={**base, **env}, capture_output=True, text=True, check=True).stdout)
    return wall, (after.children_user - before.children_user) + (after.children_system - before.children_system), product


def main(argv=None):
    args = policy_arguments(__doc__, argv)
    alone, loaded = alone_and_beside(POLICIES, timed, args.busy)
    for name, _ in POLICIES:
        (aw, ac, ap), (lw, lc, lp) = alone[name], loaded[name]
        loaded_text = f"beside {args.busy} busy {lw:5.1f} s ({lc:5.1f} CPU-s, product {lp:5.2f} ms)"
        print(f"{name:50s} alone {aw:5.1f} s ({ac:5.1f} CPU-s, product {ap:5.2f} ms)   {loaded_text}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
