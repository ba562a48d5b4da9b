"""The test suite on a busy machine: the README's test command, ``python -m pytest -n 3 --dist
worksteal`` (``--serial``: without pytest-xdist),
with ``--busy N`` processes keeping a core busy each beside it (``--sessions``: where the kernel's
scheduler sees them, :data:`benchmarks.machine.BUSY_SESSIONS`; "each", a session of its own each, is
the hardest on the suite), with numba's cache warm (the project's) or cold (``--cold``: an empty
``NUMBA_CACHE_DIR``, as on a fresh clone).

Run from the repository root: ``python -m benchmarks.suite_under_load [--busy 2] [--cold]
[--serial] [--sessions each|one|same] [-- PYTEST ARGS]``. Prints the machine, the pytest summary line and the wall time; exits with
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

from benchmarks.machine import BUSY_SESSIONS, busy, machine_line

ROOT = pathlib.Path(__file__).resolve().parent.parent


def readme_workers():
    """The pytest-xdist options of the README's test command, read from ``.ci/run`` (which runs
    exactly that command): ``["-n", "3", "--dist", "worksteal"]``."""
    words = shlex.split((ROOT / ".ci" / "run").read_text().strip().splitlines()[-1])
    args = words[words.index("pytest") + 1 :]
    return [w for i, w in enumerate(args) if w in ("-n", "--dist") or (i and args[i - 1] in ("-n", "--dist"))]


README_WORKERS = readme_workers()
SESSION_WORDS = {"each": "a session of its own each", "one": "one session of their own", "same": "in the suite's session"}


def autogroup():
    """ "on" or "off": whether Linux shares the cores between sessions before processes."""
    try:
        return "on" if pathlib.Path("/proc/sys/kernel/sched_autogroup_enabled").read_text().strip() == "1" else "off"
    except OSError:
        return "unknown"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--busy", type=int, default=2, help="busy processes beside the suite (default 2)")
    ap.add_argument("--cold", action="store_true", help="an empty numba cache (every kernel compiles, as on a fresh clone)")
    ap.add_argument("--serial", action="store_true", help="one pytest process (without the README's -n 3 --dist worksteal)")
    ap.add_argument("--sessions", choices=BUSY_SESSIONS, default="each", help="the busy processes' sessions: each its own (default), one of theirs, this one")
    ap.add_argument("pytest_args", nargs="*", help="more pytest arguments (after --)")
    args = ap.parse_args(argv)
    workers = [] if args.serial else README_WORKERS
    print(machine_line() + f", scheduler autogroup {autogroup()}")
    with tempfile.TemporaryDirectory() as cache, busy(args.busy, args.sessions):
        env = {**os.environ, **({"NUMBA_CACHE_DIR": cache} if args.cold else {})}
        t = time.perf_counter()
        out = subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *workers, *args.pytest_args], cwd=ROOT, env=env, capture_output=True, text=True
        )
        wall = time.perf_counter() - t
    summary = [line for line in out.stdout.splitlines() if " passed" in line or " failed" in line or "error" in line.lower()][-1:]
    how = "serial" if args.serial else " ".join(README_WORKERS)
    load = f"{args.busy} busy processes ({args.sessions}: {SESSION_WORDS[args.sessions]})"
    print(f"{load}, numba cache {'cold' if args.cold else 'warm'}, {how}: {summary[0] if summary else out.stdout[-500:]}")
    print(f"wall time {wall:.0f} s ({wall / 60:.1f} min); pytest exit code {out.returncode}")
    if out.returncode:
        print(out.stdout[-3000:])
    return out.returncode


if __name__ == "__main__":
    sys.exit(main())
