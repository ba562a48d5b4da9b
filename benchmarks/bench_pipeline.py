"""Pipeline benchmark: parallel efficiency of 2 workers against 1, and the
overhead of the pipeline per run (expansion, catalog, files, logs) against the
run's own compute.

Run from the repository root: ``python -m benchmarks.bench_pipeline``
"""

import argparse
import pathlib
import tempfile
import textwrap
import time

import numpy as np

from benchmarks.machine import machine_line
from pipeline.config import load_campaign
from pipeline.execution.runner import code_version, execute_run, run_campaign
from pipeline.kinds import get

CPU_BOUND = """
[experiment]
name = "cpu"
kind = "tolerance"
[workspace]
n_poses = 400
[tolerance]
n_samples = {samples}
batch_size = 250
sobol_samples = 0
[sweep]
grid = {{ "tolerances.scale" = [0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0, 2.25] }}
[execution]
threads_per_run = 1
"""

TINY = """
[experiment]
name = "tiny"
kind = "sensitivity"
[workspace]
n_poses = 16
[sensitivity]
chunks = 2
[sweep]
grid = {{ "geometry.eta" = {etas} }}
"""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=3000, help="Monte Carlo samples per CPU-bound run")
    ap.add_argument("--tiny-runs", type=int, default=40)
    args = ap.parse_args(argv)
    print(machine_line())
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        cfg = tmp / "cpu.toml"
        cfg.write_text(textwrap.dedent(CPU_BOUND.format(samples=args.samples)))
        # warm-up: JIT caches and imports, in this process and in the two loky workers (joblib reuses them)
        run_campaign(cfg, logs_root=tmp / "warm1", n_jobs=1, progress=False)
        t = time.perf_counter()
        run_campaign(cfg, logs_root=tmp / "warm2", n_jobs=2, progress=False)
        cold = time.perf_counter() - t
        walls = {}
        for jobs in (1, 2):
            t = time.perf_counter()
            report = run_campaign(cfg, logs_root=tmp / f"jobs{jobs}", n_jobs=jobs, progress=False)
            walls[jobs] = time.perf_counter() - t
            assert report.ok
        print(f"parallel efficiency: 8 CPU-bound tolerance runs (400 poses x {args.samples} samples, 1 thread each)")
        print(f"  1 worker : {walls[1]:7.2f} s")
        print(f"  2 workers: {walls[2]:7.2f} s")
        print(f"  speed-up : {walls[1] / walls[2]:7.2f} x  (efficiency {walls[1] / walls[2] / 2:.0%}), workers already started")
        print(f"  2 workers from a cold start (spawning them, imports, JIT cache): {cold:7.2f} s")

        etas = [round(float(x), 4) for x in np.linspace(1.0, 2.0, args.tiny_runs)]
        tiny = tmp / "tiny.toml"
        tiny.write_text(textwrap.dedent(TINY.format(etas=etas)))
        t = time.perf_counter()
        specs = load_campaign(tiny).runs()
        t_expand = (time.perf_counter() - t) / len(specs)
        t = time.perf_counter()
        for spec in specs:
            get(spec.config.kind).run(spec, np.random.default_rng(spec.seed_sequence()))
        t_compute = (time.perf_counter() - t) / len(specs)
        code = code_version()
        t = time.perf_counter()
        for spec in specs:
            execute_run(spec, tmp / "exec" / spec.run_id, code)
        t_execute = (time.perf_counter() - t) / len(specs)
        t = time.perf_counter()
        run_campaign(tiny, logs_root=tmp / "tinylogs", n_jobs=1, progress=False)
        t_campaign = (time.perf_counter() - t) / len(specs)
        t = time.perf_counter()
        run_campaign(tiny, logs_root=tmp / "tinylogs", n_jobs=1, progress=False)
        t_resume = (time.perf_counter() - t) / len(specs)
        print(f"pipeline overhead per run ({len(specs)} small sensitivity runs, 1 worker)")
        print(f"  expansion and validation : {1000 * t_expand:8.2f} ms")
        print(f"  the run's own compute    : {1000 * t_compute:8.2f} ms")
        print(f"  + files and logs         : {1000 * (t_execute - t_compute):8.2f} ms  (config, history, arrays, MCAP, rrd)")
        print(f"  + catalog, table, verify : {1000 * (t_campaign - t_execute):8.2f} ms  (campaign wall per run: {1000 * t_campaign:.1f} ms)")
        print(f"  resume check of a complete run: {1000 * t_resume:8.2f} ms (MCAP summary and rerun rrd verify)")


if __name__ == "__main__":
    main()
