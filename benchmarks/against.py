"""Side-by-side timing against another checkout of the project.

``measure(code, tree)`` runs ``code`` (a Python snippet that prints one JSON
line) in a subprocess that imports ``ucr3core`` from ``tree`` (a git worktree
of another commit, say); :func:`alternate` runs this checkout and the other one
in turn, ``repeat`` times each, so that both see the same load on a shared
machine, and keeps the best of each.
"""

import json
import os
import pathlib
import subprocess
import sys

HERE = pathlib.Path(__file__).resolve().parent.parent


def measure(code, tree):
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tree, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"the benchmark failed in {tree}:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def alternate(code, other, repeat=2, key="rate"):
    """``(best here, best in other)`` of ``key``, measured in turn."""
    here, there = [], []
    for _ in range(repeat):
        here.append(measure(code, HERE))
        there.append(measure(code, pathlib.Path(other).resolve()))
    return max(here, key=lambda r: r[key]), max(there, key=lambda r: r[key])
