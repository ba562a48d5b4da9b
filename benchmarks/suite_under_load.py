"""The test suite on a busy machine: the README's test command, ``python -m pytest -n 3 --dist
worksteal`` (``--serial``: without pytest-xdist),
with ``--busy N`` processes keeping a core busy each beside it, with numba's cache warm (the
project's) or cold (``--cold``: an empty ``NUMBA_CACHE_DIR``, as on a fresh clone).

Run from the repository root: ``python -m benchmarks.suite_under_load [--busy 2] [--cold]
[--serial] [-- PYTEST ARGS]``. Prints the machine, the pytest summary line and the wall time; exits with
pytest's code.
"""

import argparse
import os
import pathlib
import shlex
import subprocess
import sys
import tempfile
import time

from benchmarks.machine import busy, machine_line

ROOT = pathlib.Path(__file__).resolve().parent.parent


def readme_workers():
    """The pytest-xdist options of the README's test command, read from ``.ci/run`` (which runs
    exactly that command): ``["-n", "3", "--dist", "worksteal"]``."""
    words = shlex.split((ROOT / ".ci" / "run").read_text().strip().splitlines()[-1])
    args = words[words.index("pytest") + 1 :]
    return [w for i, w in enumerate(args) if w in ("-n", "--dist") or (i and args[i - 1] in ("-n", "--dist"))]


README_WORKERS = readme_workers()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--busy", type=int, default=2, help="busy processes beside the suite (default 2)")
    ap.add_argument("--cold", action="store_true", help="an empty numba cache (every kernel compiles, as on a fresh clone)")
    ap.add_argument("--serial", action="store_true", help="one pytest process (without the README's -n 3 --dist worksteal)")
    ap.add_argument("pytest_args", nargs="*", help="more pytest arguments (after --)")
    args = ap.parse_args(argv)
    workers = [] if args.serial else README_WORKERS
    print(machine_line())
    with tempfile.TemporaryDirectory() as cache, busy(args.busy):
        env = {**os.environ, **({"NUMBA_CACHE_DIR": cache} if args.cold else {})}
        t = time.perf_counter()
        out = subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *workers, *args.pytest_args], cwd=ROOT, env=env, capture_output=True, text=True
        )
        wall = time.perf_counter() - t
    summary = [line for line in out.stdout.splitlines() if " passed" in line or " failed" in line or "error" in line.lower()][-1:]
    how = "serial" if args.serial else " ".join(README_WORKERS)
    print(f"{args.busy} busy processes, numba cache {'cold' if args.cold else 'warm'}, {how}: {summary[0] if summary else out.stdout[-500:]}")
    print(f"wall time {wall:.0f} s ({wall / 60:.1f} min); pytest exit code {out.returncode}")
    if out.returncode:
        print(out.stdout[-3000:])
    return out.returncode


if __name__ == "__main__":
    sys.exit(main())
