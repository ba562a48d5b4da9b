"""A pytest plugin that appends each test's worker, start and end (epoch s) and node id to the
file ``UCR3_TIMELINE`` names, and :func:`report` of such a file: when each pytest-xdist worker
ran its first test and ended its last, and the tests that ended last (a long tail shows there).

Loaded by ``python -m benchmarks.suite_under_load --timeline`` (``-p benchmarks.timeline``).
"""

import os
import time

import pytest


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    start = time.time()
    yield
    if os.environ.get("UCR3_TIMELINE"):
        with open(os.environ["UCR3_TIMELINE"], "a") as f:
            f.write(f"{os.environ.get('PYTEST_XDIST_WORKER', '-')}\t{start:.2f}\t{time.time():.2f}\t{item.nodeid}\n")


def report(path, t0, last=5):
    """Lines on the timeline file ``path``, times from ``t0`` (when pytest started), s."""
    rows = [line.rstrip("\n").split("\t", 3) for line in open(path)]
    rows = [(w, float(a) - t0, float(b) - t0, n) for w, a, b, n in rows]
    out = []
    for w in sorted({r[0] for r in rows}):
        mine = [r for r in rows if r[0] == w]
        first, end, busy = min(r[1] for r in mine), max(r[2] for r in mine), sum(r[2] - r[1] for r in mine)
        out.append(f"worker {w}: first test at {first:.0f} s, last ended at {end:.0f} s, {busy:.0f} s in tests")
    out.append(f"the {last} tests that ended last:")
    out += [f"  {w} {a:6.0f} -> {b:6.0f} s ({b - a:5.1f} s) {n}" for w, a, b, n in sorted(rows, key=lambda r: r[2])[-last:]]
    return out
