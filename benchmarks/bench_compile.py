"""How long the numba kernels take to compile, each, from an empty cache (issue 41).

One subprocess per measurement, with ``NUMBA_CACHE_DIR`` pointed at a new empty folder (so
nothing is loaded from any cache): it runs ``ucr3core.compile_kernels`` (the kernels a campaign
compiles before its work) and records numba's own compile events (``numba.core.event``,
``numba:compile``), from which each kernel's time is its own, the kernels it calls (compiled
inside it) not counted; then, compiled, the tolerance study's rate on the benchmark's study
(``tolerance_study``, 64 poses x 2,000 samples, best of 3); and the wall time of the campaign's
way, the kernels compiled in two processes at once (``compile_in_two_processes``, the figure
the compile notice quotes). ``--against REV`` runs the first in a
worktree of that commit, side by side in the same invocation (the machine is shared and noisy:
compare the two as a ratio).

Run from the repository root: ``python -m benchmarks.bench_compile [--against REV] [--busy 0]``
"""

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile

from benchmarks.machine import busy, machine_line

ROOT = pathlib.Path(__file__).resolve().parent.parent

CHILD = r"""
import json, sys, time
from numba.core import event

spans = []


class Recorder(event.Listener):
    def on_start(self, ev):
        spans.append([ev.data["dispatcher"].py_func.__qualname__, time.perf_counter(), None, len([s for s in spans if s[2] is None])])

    def on_end(self, ev):
        name = ev.data["dispatcher"].py_func.__qualname__
        for s in reversed(spans):
            if s[0] == name and s[2] is None:
                s[2] = time.perf_counter()
                break


event.register("numba:compile", Recorder())
t0 = time.perf_counter()
import ucr3core
from ucr3core.warmup import compile_kernels

compile_kernels()
total = time.perf_counter() - t0
# each kernel's own time: its span less the spans of the kernels compiled inside it
own = {}
for i, (name, start, end, depth) in enumerate(spans):
    inner = sum(e - s for n, s, e, d in spans[i + 1 :] if d == depth + 1 and s >= start and e <= end)
    own[name] = own.get(name, 0.0) + (end - start) - inner
import numpy as np
from ucr3core import Geometry, Workspace, tolerance_study

g = Geometry.paper(1.36)
s = Workspace().sample(g, 64, rng=0)
best = float("inf")
for _ in range(3):
    t = time.perf_counter()
    tolerance_study(g, s.lengths, 2000, rng=np.random.default_rng(1), batch_size=500, nominal_poses=s.poses, sobol_samples=0)
    best = min(best, time.perf_counter() - t)
print(json.dumps({"total_s": total, "own": own, "rate": 64 * 2000 / best}))
"""

#: The campaign's way (``compile_in_two_processes``), timed from an empty cache.
TWO = r"""
import json, time
t0 = time.perf_counter()
from ucr3core.warmup import compile_in_two_processes

compile_in_two_processes()
print(json.dumps({"two_s": time.perf_counter() - t0}))
"""


def measure(root: pathlib.Path, child: str = CHILD) -> dict:
    """The child's figures for the code at ``root``, from an empty numba cache."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "PYTHONDONTWRITEBYTECODE": "1", "PYTHONPATH": str(root)}
        out = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, env=env, cwd=root, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def worktree(rev: str, folder: pathlib.Path) -> pathlib.Path:
    subprocess.run(["git", "worktree", "add", "--detach", str(folder), rev], cwd=ROOT, check=True, capture_output=True)
    return folder


def show(label: str, r: dict) -> None:
    print(f"{label}: all kernels compiled in {r['total_s']:.1f} s from an empty cache; study rate after {r['rate'] / 1e6:.3f} M solves/s")
    total = sum(r["own"].values())
    for name, s in sorted(r["own"].items(), key=lambda kv: -kv[1])[:15]:
        print(f"  {name:28s} {s:7.1f} s  {100 * s / total:5.1f} %")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", help="a commit to measure side by side (in a git worktree)")
    ap.add_argument("--busy", type=int, default=0, help="processes that keep a core busy meanwhile")
    a = ap.parse_args(argv)
    print(machine_line() + (f"; {a.busy} busy processes beside" if a.busy else ""))
    with busy(a.busy), tempfile.TemporaryDirectory() as tmp:
        here = measure(ROOT)
        show("this checkout", here)
        print(f"  in two processes at once, as a campaign does (compile_in_two_processes): {measure(ROOT, TWO)['two_s']:.1f} s")
        if a.against:
            there = measure(worktree(a.against, pathlib.Path(tmp) / "other"))
            show(a.against, there)
            print(
                f"compile time this / {a.against}: {here['total_s'] / there['total_s']:.3f}; study rate this / {a.against}: {here['rate'] / there['rate']:.3f}"
            )
            subprocess.run(["git", "worktree", "remove", "--force", str(pathlib.Path(tmp) / "other")], cwd=ROOT, check=False, capture_output=True)


if __name__ == "__main__":
    main()
