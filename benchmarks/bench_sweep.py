"""Sweep benchmark: loading (expanding and validating) a 100,000-point
sweep, and building the runs of a 10,000-run campaign.

Run from the repository root: ``python -m benchmarks.bench_sweep``
"""

import argparse
import pathlib
import tempfile
import textwrap
import time

from benchmarks.machine import machine_line
from pipeline.config import load_campaign

CONFIG = """
[experiment]
name = "big"
kind = "tolerance"
[sweep]
grid = {{ "geometry.eta" = [{etas}], "tolerances.scale" = [{scales}], "workspace.n_poses" = [{poses}] }}
seeds = [{seeds}]
"""


def campaign_file(tmp, n_eta, n_scale, n_poses, n_seeds):
    path = pathlib.Path(tmp) / f"big{n_eta}x{n_scale}x{n_poses}x{n_seeds}.toml"
    path.write_text(
        textwrap.dedent(
            CONFIG.format(
                etas=", ".join(f"{1.0 + 1.5 * i / max(1, n_eta - 1):.6f}" for i in range(n_eta)),
                scales=", ".join(f"{0.25 + i * 0.25:.2f}" for i in range(n_scale)),
                poses=", ".join(str(64 + 8 * i) for i in range(n_poses)),
                seeds=", ".join(str(i) for i in range(n_seeds)),
            )
        )
    )
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.parse_args(argv)
    print(machine_line())
    with tempfile.TemporaryDirectory() as tmp:
        big = campaign_file(tmp, 100, 20, 10, 5)  # 20,000 points x 5 seeds = 100,000 runs
        t = time.perf_counter()
        camp = load_campaign(big)
        n = len(camp.sweep)
        t_load = time.perf_counter() - t
        print(
            f"sweep of {len(camp.sweep.points())} points x {len(camp.sweep.seeds)} seeds = {n} runs: "
            f"loaded (expanded, every swept value validated) in {t_load:.2f} s"
        )
        t = time.perf_counter()
        camp.sweep[n - 1]
        print(f"  the last point by index: {1e3 * (time.perf_counter() - t):.3f} ms")
        mid = campaign_file(tmp, 100, 20, 1, 5)  # 10,000 runs
        t = time.perf_counter()
        camp = load_campaign(mid)
        specs = camp.runs()
        print(f"campaign of {len(specs)} runs: loaded and every run built (config, hash) in {time.perf_counter() - t:.2f} s")


if __name__ == "__main__":
    main()
