"""How Linux shares 2 cores between sessions: 3 processes of ``--cpu`` CPU-s each (pure-Python
loops, in this benchmark's session), alone and beside 2 busy processes in each placement of
:data:`benchmarks.machine.BUSY_SESSIONS` ("each": a session of its own each, "one": one session
of their own, "same": this session). With autogroup on, a session gets its share before its
processes do, so the placement decides how much of the machine the 3 processes get.

Run from the repository root: ``python -m benchmarks.bench_sessions [--cpu 8]``. Prints the
machine and the wall time of the 3 processes in each case.
"""

import argparse
import subprocess
import sys
import time

from benchmarks.machine import BUSY_SESSIONS, busy, machine_line
from benchmarks.suite_under_load import autogroup

WORK = "import time\nt = time.process_time()\nwhile time.process_time() - t < {cpu}:\n    sum(i * i for i in range(10_000))\n"


def three(cpu):
    """Seconds until 3 processes of ``cpu`` CPU-s each are done."""
    t = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, "-c", WORK.format(cpu=cpu)]) for _ in range(3)]
    for p in procs:
        p.wait()
    return time.perf_counter() - t


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cpu", type=float, default=8.0, help="CPU-s of work per process (default 8)")
    args = ap.parse_args(argv)
    print(machine_line() + f", scheduler autogroup {autogroup()}")
    print(f"3 x {args.cpu:g} CPU-s alone: {three(args.cpu):.1f} s")
    for sessions in BUSY_SESSIONS:
        with busy(2, sessions):
            print(f"3 x {args.cpu:g} CPU-s beside 2 busy processes ({sessions}): {three(args.cpu):.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
