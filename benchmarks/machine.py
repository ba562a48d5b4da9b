"""One line that says which machine a benchmark ran on."""

import os
import platform

import numpy as np


def machine_line():
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"machine: {cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}"


BUSY_LOOP = "import time\nwhile True:\n    sum(i * i for i in range(10_000))\n"


#: How ``busy`` places its processes for the kernel's scheduler. Linux with autogroup
#: (``/proc/sys/kernel/sched_autogroup_enabled``) shares the cores between sessions first, then
#: between the processes of a session: "each" (every busy process a session of its own, like
#: two users' jobs: with the suite's session, three equal shares of the 2 cores), "one" (both in
#: one session of their own, like another terminal's ``make -j2``: the suite's session gets
#: half), "same" (in the caller's session, peers of the suite's processes).
BUSY_SESSIONS = ("each", "one", "same")


class busy:
    """``with busy(n, sessions="each"):`` ``n`` processes that each keep one core busy
    (pure-Python loops), placed in sessions as :data:`BUSY_SESSIONS` says, ended (their process
    groups) on leaving, so a figure can be measured on a loaded machine."""

    def __init__(self, n: int, sessions: str = "each"):
        if sessions not in BUSY_SESSIONS:
            raise ValueError(f"sessions must be one of {BUSY_SESSIONS}, got {sessions!r}")
        self.n, self.sessions, self.procs = int(n), sessions, []

    def __enter__(self):
        import subprocess
        import sys

        if self.sessions == "one" and self.n:  # a session leader that starts the loops and waits
            loops = f"[subprocess.Popen([sys.executable, '-c', {BUSY_LOOP!r}]) for _ in range({self.n})]"
            starter = f"import subprocess, sys\nfor p in {loops}:\n    p.wait()\n"
            self.procs = [subprocess.Popen([sys.executable, "-c", starter], start_new_session=True)]
        else:
            where = {"start_new_session": True} if self.sessions == "each" else {"process_group": 0}  # a group each: ended by killpg
            self.procs = [subprocess.Popen([sys.executable, "-c", BUSY_LOOP], **where) for _ in range(self.n)]
        return self

    def __exit__(self, *exc):
        import signal

        for p in self.procs:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait()
        return False


def alone_and_beside(policies, timed, n_busy):
    """``(alone, loaded)``: ``{name: timed(env)}`` for each ``(name, env)`` of ``policies``, first
    on its own, then beside ``n_busy`` busy processes (:class:`busy`), as the benchmarks of a
    waiting policy compare them."""
    alone = {name: timed(env) for name, env in policies}
    with busy(n_busy):
        loaded = {name: timed(env) for name, env in policies}
    return alone, loaded


def policy_arguments(doc, argv=None):
    """The arguments of a waiting-policy benchmark (its ``--busy N``, default 2), parsed, with
    ``doc``'s first line as the description; prints the machine."""
    import argparse

    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--busy", type=int, default=2, help="busy processes beside the tests in the second pass (default 2)")
    args = ap.parse_args(argv)
    print(machine_line())
    return args
