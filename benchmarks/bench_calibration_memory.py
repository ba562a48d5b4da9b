"""Memory of a large real-data calibration (issue 14): ``ucr3 calibrate`` on a simulated
measurement file of N poses (default 520,000, about 100 MB), in a subprocess; prints its
wall time and peak resident memory (the OS's figure for the child).

Run from the repository root: ``python -m benchmarks.bench_calibration_memory [--poses 520000]``
"""

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.machine import machine_line
from pipeline.io.simulate import simulate_file


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=520000)
    args = ap.parse_args(argv)
    print(machine_line())
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        path = simulate_file(Path(tmp) / "big.csv", n_poses=args.poses)
        made = time.perf_counter() - t
        t = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "pipeline", "calibrate", str(path), "--logs", str(Path(tmp) / "logs")],
                              capture_output=True, text=True, check=False)
        wall = time.perf_counter() - t
        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        print(f"measurement file: {args.poses} poses, {path.stat().st_size / 1e6:.0f} MB (made in {made:.0f} s)")
        print(f"ucr3 calibrate: exit {proc.returncode}, {wall:.0f} s, peak resident memory {peak:.0f} MB")
        print("  " + "\n  ".join(line for line in proc.stdout.splitlines() if line.startswith(("method", "held-out", "fit"))))
        if proc.returncode not in (0, 1):
            print(proc.stderr[-2000:])


if __name__ == "__main__":
    main()
