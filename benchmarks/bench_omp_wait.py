"""How numba's OpenMP threads wait, alone and on a busy machine: the suite's numeric tests
(``tests/test_montecarlo.py``, ``tests/test_intervals.py``, ``tests/test_sensitivity.py``: in
this process, numba's parallel kernels on 2 threads) under each waiting policy, first alone, then
beside ``--busy`` processes that keep a core busy each.

Run from the repository root: ``python -m benchmarks.bench_omp_wait [--busy 2]``. Prints the
machine and, per policy, the wall time of the tests. ``ucr3core`` sets ``OMP_WAIT_POLICY=PASSIVE``
unless one of these variables is set; "spinning" is GNU OpenMP's own default, unset.
"""

import os
import subprocess
import sys
import time

from benchmarks.machine import alone_and_beside, policy_arguments

TESTS = ["tests/test_montecarlo.py", "tests/test_intervals.py", "tests/test_sensitivity.py"]
#: (name, environment): the policies compared.
POLICIES = [
    ("spinning (GNU OpenMP's default count)", {"GOMP_SPINCOUNT": "300000"}),
    ("GOMP_SPINCOUNT=10000", {"GOMP_SPINCOUNT": "10000"}),
    ("numba's workqueue layer", {"NUMBA_THREADING_LAYER": "workqueue"}),
    ("OMP_WAIT_POLICY=PASSIVE (ucr3core's default)", {"OMP_WAIT_POLICY": "PASSIVE"}),
]


def wall(env):
    """Seconds the tests take in a fresh process with ``env`` (without the variables set here)."""
    base = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT", "NUMBA_THREADING_LAYER")}
    t = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *TESTS], env={**base, **env}, capture_output=True, text=True)
    if out.returncode:
        raise SystemExit(out.stdout[-2000:])
    return time.perf_counter() - t


def main(argv=None):
    args = policy_arguments(__doc__, argv)
    alone, loaded = alone_and_beside(POLICIES, wall, args.busy)
    for name, _ in POLICIES:
        print(f"{name:46s} alone {alone[name]:6.1f} s   beside {args.busy} busy {loaded[name]:6.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
