"""The test suite on a busy machine: the README's test command, ``python -m pytest -n 3 --dist
worksteal`` (``--serial``: without pytest-xdist),
with ``--busy N`` processes keeping a core busy each beside it (``--sessions``: where the kernel's
scheduler sees them, :data:`benchmarks.machine.BUSY_SESSIONS`), with numba's cache warm (the
project's) or cold (``--cold``: an empty ``NUMBA_CACHE_DIR``, as on a fresh clone).

The suite's time targets (pytest under 6 minutes warm, under 10 cold, beside 2 busy processes) are
measured with the busy processes in the suite's own session (``same``, the default): each runnable
process gets an equal share of the cores, whoever started it. With Linux's scheduler autogroup on,
processes started from other sessions share by session first: the suite's session then gets half
the cores beside one busy session (``one``) and a third beside two (``each``), whatever the suite
does; those placements are measured too (docs/benchmarks.md) but are not what the targets mean.

Run from the repository root: ``python -m benchmarks.suite_under_load [--busy 2] [--cold]
[--serial] [--sessions same|one|each] [--timeline] [-- PYTEST ARGS]``. Prints the machine, the
pytest summary line, the wall time and, beside 2 busy processes in the suite's session, whether
pytest's time meets its target; with ``--timeline``, when each worker ran its first test and ended
its last (:mod:`benchmarks.timeline`); exits with pytest's code.
"""

import argparse
import os
import pathlib
import re
import shlex
import subprocess
import sys
import tempfile
import time

from benchmarks.machine import BUSY_SESSIONS, busy, machine_line
from benchmarks.timeline import report

ROOT = pathlib.Path(__file__).resolve().parent.parent


def readme_workers():
    """The pytest-xdist options of the README's test command, read from ``.ci/run`` (which runs
    exactly that command): ``["-n", "3", "--dist", "worksteal"]``."""
    words = shlex.split((ROOT / ".ci" / "run").read_text().strip().splitlines()[-1])
    args = words[words.index("pytest") + 1 :]
    return [w for i, w in enumerate(args) if w in ("-n", "--dist") or (i and args[i - 1] in ("-n", "--dist"))]


README_WORKERS = readme_workers()
#: pytest's time targets, s, with numba's cache warm and cold, beside 2 busy processes in its session.
TARGET_S = {"warm": 360.0, "cold": 600.0}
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
    ap.add_argument("--sessions", choices=BUSY_SESSIONS, default="same", help="the busy processes' sessions: this one (default), one of theirs, each its own")
    ap.add_argument("--timeline", action="store_true", help="print when each worker started and ended its tests")
    ap.add_argument("pytest_args", nargs="*", help="more pytest arguments (after --)")
    args = ap.parse_args(argv)
    workers = [] if args.serial else README_WORKERS
    print(machine_line() + f", scheduler autogroup {autogroup()}")
    with tempfile.TemporaryDirectory() as cache, busy(args.busy, args.sessions):
        env = {**os.environ, **({"NUMBA_CACHE_DIR": cache} if args.cold else {})}
        plugin = ["-p", "benchmarks.timeline"] if args.timeline else []
        if args.timeline:
            env["UCR3_TIMELINE"] = os.path.join(cache, "timeline.tsv")
        t, t0 = time.perf_counter(), time.time()
        command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *plugin, *workers, *args.pytest_args]
        out = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t
        timeline = report(env["UCR3_TIMELINE"], t0) if args.timeline and os.path.exists(env["UCR3_TIMELINE"]) else []
    summary = [line for line in out.stdout.splitlines() if " passed" in line or " failed" in line or "error" in line.lower()][-1:]
    how = "serial" if args.serial else " ".join(README_WORKERS)
    load = f"{args.busy} busy processes ({args.sessions}: {SESSION_WORDS[args.sessions]})"
    print(f"{load}, numba cache {'cold' if args.cold else 'warm'}, {how}: {summary[0] if summary else out.stdout[-500:]}")
    print(f"wall time {wall:.0f} s ({wall / 60:.1f} min); pytest exit code {out.returncode}")
    seconds = re.search(r" in ([0-9.]+)s", summary[0]) if summary else None
    if seconds and args.busy == 2 and args.sessions == "same" and not args.serial and not args.pytest_args:
        cache = "cold" if args.cold else "warm"
        took, target = float(seconds[1]), TARGET_S[cache]
        if out.returncode:
            verdict = "missed (a test failed)"
        else:
            verdict = f"met, {target - took:.0f} s to spare" if took < target else f"missed by {took - target:.0f} s"
        print(f"target, pytest under {target:.0f} s with a {cache} cache: {verdict} ({took:.0f} s)")
    for line in timeline:
        print(line)
    if out.returncode:
        print(out.stdout[-3000:])
    return out.returncode


if __name__ == "__main__":
    sys.exit(main())
