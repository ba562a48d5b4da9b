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


class busy:
    """``with busy(n):`` ``n`` processes that each keep one core busy (pure-Python loops), ended
    (their process group) on leaving, so a figure can be measured on a loaded machine."""

    def __init__(self, n: int):
        self.n, self.procs = int(n), []

    def __enter__(self):
        import subprocess
        import sys

        self.procs = [subprocess.Popen([sys.executable, "-c", BUSY_LOOP], start_new_session=True) for _ in range(self.n)]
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
