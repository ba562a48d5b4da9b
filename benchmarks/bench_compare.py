"""How long ``ucr3 compare`` takes on a real campaign (issue 37: the 54-run ``tolerance_sweep``
comparison in at most 5 s on 2 cores).

The campaign is ``experiments/tolerance_sweep.toml`` run three times into a fresh logs folder
(as made, then with ``tolerance.n_samples=200`` and ``tolerance.n_samples=500``: 54 runs, each
with its kept errors), then ``ucr3 compare --campaign tolerance_sweep --by geometry.eta`` is timed
as a user runs it (a process of its own, wall and CPU time), ``--repeat`` times; with
``--against DIR`` the same command of another checkout on the same runs, in turn with this one.
``--logs DIR`` reuses a folder that already holds the runs.

Run from the repository root: ``python -m benchmarks.bench_compare [--repeat 3] [--against DIR] [--logs DIR]``
"""

import argparse
import os
import pathlib
import resource
import shutil
import subprocess
import sys
import tempfile
import time

from benchmarks.machine import machine_line

HERE = pathlib.Path(__file__).resolve().parent.parent
OVERRIDES = ([], ["tolerance.n_samples=200"], ["tolerance.n_samples=500"])


def make_runs(logs: pathlib.Path) -> None:
    config = HERE / "experiments" / "tolerance_sweep.toml"
    for extra in OVERRIDES:
        subprocess.run([sys.executable, "-m", "pipeline", "run", str(config), *extra, "--logs", str(logs)], cwd=HERE, check=True, stdout=subprocess.DEVNULL)


def commit_of(checkout: pathlib.Path) -> str:
    """How the output names another checkout: its commit (``git rev-parse --short HEAD``), else its path."""
    r = subprocess.run(["git", "-C", str(checkout), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    return f"commit {r.stdout.strip()}" if r.returncode == 0 and r.stdout.strip() else str(checkout)


def time_compare(where: pathlib.Path, logs: pathlib.Path) -> tuple[float, float]:
    """Wall and CPU seconds of one ``ucr3 compare`` (its process and children)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    env = {**os.environ, "PYTHONPATH": str(where)}
    cmd = [sys.executable, "-m", "pipeline", "compare", "--campaign", "tolerance_sweep", "--by", "geometry.eta", "--logs", str(logs)]
    subprocess.run(cmd, cwd=where, env=env, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--against", help="another checkout, timed in turn with this one on the same runs")
    ap.add_argument("--logs", help="a logs folder that already holds the runs (kept)")
    a = ap.parse_args(argv)
    print(machine_line())
    tmp = None if a.logs else tempfile.mkdtemp(prefix="ucr3-bench-compare-")
    logs = pathlib.Path(a.logs or tmp) / "logs"
    try:
        if not a.logs:
            t = time.perf_counter()
            make_runs(logs)
            print(f"made the 54 runs in {time.perf_counter() - t:.0f} s")
        where = [("this checkout", HERE)] + ([(commit_of(pathlib.Path(a.against).resolve()), pathlib.Path(a.against).resolve())] if a.against else [])
        times: dict = {name: [] for name, _ in where}
        for _ in range(a.repeat):
            for name, path in where:
                times[name].append(time_compare(path, logs))
        for name, got in times.items():
            best = min(got)
            every = ", ".join(f"{w:.2f}" for w, _ in got)
            print(f"{name}: ucr3 compare of 54 runs {best[0]:.2f} s wall, {best[1]:.2f} CPU-s (best of {len(got)}; all: {every} s)")
        best_here = min(times["this checkout"])[0]
        print(f"target <= 5 s: {'met' if best_here <= 5.0 else 'NOT met'}")
        if a.against:
            other = where[1][0]
            print(f"ratio, this checkout / {other}: {best_here / min(times[other])[0]:.3f}")
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
