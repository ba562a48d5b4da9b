"""Where the test suite's CPU time goes: the suite in one pytest process (``python -m pytest``,
without the README's xdist workers, so that pytest's own process is one group), with a
``sitecustomize`` on ``PYTHONPATH`` that writes each Python process's CPU time (user + system,
``getrusage`` at exit) to a file; the processes are then grouped by what they are.

Run from the repository root: ``python -m benchmarks.suite_cpu [--busy N] [-- PYTEST ARGS]``.
Prints the machine, the pytest summary line, the CPU time of pytest and everything it waited for
(``RUSAGE_CHILDREN``), and the CPU time by group:

- pytest's own process (the in-process tests, with numba's threads);
- the loky workers of its in-process campaigns (its children that carry its command line);
- CLI subprocesses (``python -m pipeline ...``) and their loky workers;
- Dask's scheduler and workers; everything else.

A process that ends without running ``atexit`` (SIGKILL, ``os._exit``: the killed campaigns and
workers of the reliability tests) is in the ``RUSAGE_CHILDREN`` total, not in the groups.
"""

import argparse
import ast
import collections
import os
import pathlib
import resource
import subprocess
import sys
import tempfile
import time

from benchmarks.machine import busy, machine_line

ROOT = pathlib.Path(__file__).resolve().parent.parent

SITECUSTOMIZE = """
import atexit, os, sys


def _record():
    import resource
    r = resource.getrusage(resource.RUSAGE_SELF)
    with open(os.environ["UCR3_CPU_LOG"], "a") as f:
        f.write(f"{os.getpid()}\\t{os.getppid()}\\t{r.ru_utime + r.ru_stime:.3f}\\t{' '.join(sys.argv)!r}\\n")


if os.environ.get("UCR3_CPU_LOG"):
    atexit.register(_record)
"""


def groups(rows, root):
    """``{group: [processes, CPU s]}`` of the logged ``rows`` ``{pid: (ppid, cpu, argv)}``, the
    pytest process being ``root``."""
    out = collections.defaultdict(lambda: [0, 0.0])
    for pid, (ppid, cpu, argv) in rows.items():
        parent = rows.get(ppid, (0, 0.0, ""))[2]
        if pid == root:
            group = "pytest's own process"
        elif ppid == root and argv == rows[root][2]:
            group = "loky workers of in-process campaigns"
        elif "pipeline" in argv and "pipeline" in parent:
            group = "loky workers of CLI subprocesses"
        elif "pipeline/__main__.py" in argv:
            group = "CLI subprocesses (python -m pipeline)"
        elif "dask" in argv or "distributed" in argv:
            group = "Dask scheduler and workers"
        else:
            group = "other"
        out[group][0] += 1
        out[group][1] += cpu
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--busy", type=int, default=0, help="busy processes beside the suite (default 0)")
    ap.add_argument("pytest_args", nargs="*", help="more pytest arguments (after --)")
    args = ap.parse_args(argv)
    print(machine_line())
    with tempfile.TemporaryDirectory(ignore_cleanup_errors=True) as hook, busy(args.busy):  # late exits still append
        pathlib.Path(hook, "sitecustomize.py").write_text(SITECUSTOMIZE)
        log = pathlib.Path(hook, "cpu.log")
        path = os.pathsep.join(p for p in (hook, os.environ.get("PYTHONPATH")) if p)
        env = {**os.environ, "PYTHONPATH": path, "UCR3_CPU_LOG": str(log)}
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t = time.perf_counter()
        command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *args.pytest_args]
        proc = subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True)
        out, _ = proc.communicate()
        wall = time.perf_counter() - t
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        rows = {}
        for line in log.read_text().splitlines() if log.exists() else []:
            pid, ppid, cpu, command = line.split("\t", 3)
            rows[int(pid)] = (int(ppid), float(cpu), ast.literal_eval(command))
    summary = [line for line in out.splitlines() if " passed" in line or " failed" in line][-1:]
    total = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    print(f"{args.busy} busy processes: {summary[0] if summary else out[-500:]}; wall {wall:.0f} s")
    for line in out.splitlines():  # pytest's short summary: which tests failed
        if line.startswith(("FAILED ", "ERROR ")):
            print(line)
    print(f"CPU of pytest and every process it waited for: {total:.0f} s")
    if proc.pid in rows:
        for group, (n, cpu) in sorted(groups(rows, proc.pid).items(), key=lambda g: -g[1][1]):
            print(f"  {cpu:7.1f} CPU-s  {n:4d} processes  {group}")
    return proc.returncode


if __name__ == "__main__":
    sys.exit(main())
