"""Logging benchmark: the time and bytes that the MCAP and rerun logs add,
per iteration and in total, for the tolerance-study benchmark
(10,000 samples over 1,000 poses, batches of 250: 40 iterations).

Run from the repository root: ``python -m benchmarks.bench_logging [--samples 10000]``
"""

import argparse
import pathlib
import tempfile
import textwrap
import time

import numpy as np

from benchmarks.machine import machine_line
from pipeline.config import load_campaign
from pipeline.execution.runner import code_version
from pipeline.kinds import get
from pipeline.tracking.logger import MCAP_NAME, RRD_NAME, write_run_logs

CONFIG = """
[experiment]
name = "logbench"
kind = "tolerance"
[workspace]
n_poses = {poses}
[tolerance]
n_samples = {samples}
batch_size = 250
sobol_samples = 0
"""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=10000)
    ap.add_argument("--poses", type=int, default=1000)
    args = ap.parse_args(argv)
    print(machine_line())
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        cfg = tmp / "c.toml"
        cfg.write_text(textwrap.dedent(CONFIG.format(poses=args.poses, samples=args.samples)))
        spec = load_campaign(cfg).runs()[0]
        warm = tmp / "warm.toml"
        warm.write_text(textwrap.dedent(CONFIG.format(poses=8, samples=4)))
        tolerance = get("tolerance")
        tolerance.run(load_campaign(warm).runs()[0], np.random.default_rng(0))  # JIT warm-up
        t = time.perf_counter()
        output = tolerance.run(spec, np.random.default_rng(spec.seed_sequence()))
        t_run = time.perf_counter() - t
        code = code_version()
        times = []
        for k in range(3):
            d = tmp / f"run{k}"
            d.mkdir()
            t = time.perf_counter()
            write_run_logs(d, spec, output, code, tolerance)
            times.append(time.perf_counter() - t)
        t_log = min(times)
        n = len(output.history)
        mcap = (tmp / "run0" / MCAP_NAME).stat().st_size
        rrd = (tmp / "run0" / RRD_NAME).stat().st_size
        print(f"tolerance study {args.samples} samples x {args.poses} poses: {n} iterations, run {t_run:.2f} s")
        print(f"  logging (MCAP + rerun, best of 3): {t_log:.3f} s = {100 * t_log / t_run:.2f} % of the run time")
        print(f"  per iteration: {1000 * t_log / n:.2f} ms, {mcap / n / 1024:.1f} KiB MCAP + {rrd / n / 1024:.1f} KiB rrd")
        print(f"  files: run.mcap {mcap / 1024:.0f} KiB, run.rrd {rrd / 1024:.0f} KiB")


if __name__ == "__main__":
    main()
