"""Cold-start benchmark: the README's main job with an empty numba cache
(as on a fresh clone) and then with the cache warm, and what the runs record.

Run from the repository root: ``python -m benchmarks.bench_cold_start [--busy 0 2]``. For each
``--busy`` count (processes that keep a core busy beside it), a cold and a warm pass run ``ucr3
run experiments/tolerance_sweep.toml`` in a subprocess with ``NUMBA_CACHE_DIR`` pointed at a
temporary folder (empty for the cold pass) and a fresh logs root, and say what
``ucr3core.kernels_cached()`` says before each pass (the compile notice is decided by it).
"""

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

from benchmarks.machine import busy, machine_line

ROOT = pathlib.Path(__file__).resolve().parent.parent


def main_job(cache, logs, config):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    t = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-m", "pipeline", "run", str(config), "--logs", str(logs), "--quiet"], capture_output=True, text=True, env=env, cwd=ROOT, check=True
    )
    wall = time.perf_counter() - t
    results = [json.loads(p.read_text()) for p in pathlib.Path(logs).glob("*/*/result.json")]
    return wall, out.stderr.strip().splitlines(), results


def cached(cache) -> str:
    """What ``kernels_cached()`` says in a process with this numba cache folder."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    code = "from ucr3core import kernels_cached; print(kernels_cached())"
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT, check=True).stdout.strip()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "experiments" / "tolerance_sweep.toml"))
    ap.add_argument("--busy", type=int, nargs="+", default=[0], help="busy processes beside each pair of passes (default 0)")
    args = ap.parse_args(argv)
    print(machine_line())
    for n_busy in args.busy:
        with tempfile.TemporaryDirectory() as tmp, busy(n_busy):
            tmp = pathlib.Path(tmp)
            for label in ("cold (empty numba cache)", "warm"):
                before = cached(tmp / "numba-cache")
                wall, said, results = main_job(tmp / "numba-cache", tmp / label.split()[0], args.config)
                durations = [r["finished"] - r["started"] for r in results]
                compile_s = [r["compile_s"] for r in results]
                print(
                    f"{n_busy} busy, {label}: kernels_cached() {before} before; {len(results)} runs in {wall:.1f} s; "
                    f"longest recorded run {max(durations):.2f} s, largest compile_s of a run {max(compile_s):.2f} s"
                )
                for line in said:
                    print(f"  {line}")


if __name__ == "__main__":
    main()
