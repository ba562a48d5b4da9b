"""Memory of a large real-data calibration: ``ucr3 calibrate`` on a simulated
measurement file of N poses (default 520,000, about 100 MB), in a subprocess; prints its
wall time and peak resident memory: the OS's figure for that child and its own workers
(``wait4``). The file is made in another child first: a child forked from a large process
counts that process's pages in its peak until it execs, so the benchmark stays small.

Run from the repository root: ``python -m benchmarks.bench_calibration_memory [--poses 520000]``
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.machine import machine_line


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=520000)
    args = ap.parse_args(argv)
    print(machine_line())
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        path = Path(tmp) / "big.csv"
        subprocess.run(
            [sys.executable, "-c", f"from pipeline.io.simulate import simulate_file; simulate_file({str(path)!r}, n_poses={args.poses})"], check=True
        )
        made = time.perf_counter() - t
        t = time.perf_counter()
        with open(Path(tmp) / "out.txt", "w+") as out, open(Path(tmp) / "err.txt", "w+") as err:
            proc = subprocess.Popen(
                [sys.executable, "-m", "pipeline", "calibrate", str(path), "--logs", str(Path(tmp) / "logs")], stdout=out, stderr=err, text=True
            )
            _pid, status, usage = os.wait4(proc.pid, 0)  # this child's tree only
            wall = time.perf_counter() - t
            returncode = os.waitstatus_to_exitcode(status)
            out.seek(0), err.seek(0)
            stdout, stderr = out.read(), err.read()
        peak = usage.ru_maxrss / 1024
        print(f"measurement file: {args.poses} poses, {path.stat().st_size / 1e6:.0f} MB (made in {made:.0f} s)")
        print(f"ucr3 calibrate: exit {returncode}, {wall:.0f} s, peak resident memory {peak:.0f} MB")
        print("  " + "\n  ".join(line for line in stdout.splitlines() if line.startswith(("method", "held-out", "fit"))))
        if returncode not in (0, 1):
            print(stderr[-2000:])


if __name__ == "__main__":
    main()
