"""Resume benchmark: how long ``ucr3 run`` takes to find nothing to do
in a complete campaign of many tiny runs, per run.

Run from the repository root: ``python -m benchmarks.bench_resume [--runs 500]
[--against DIR]``; ``--against`` measures another checkout (a git worktree of
an older commit) in turn with this one, on campaigns of the same size.
"""

import argparse
import json

from benchmarks.against import alternate
from benchmarks.machine import machine_line

CODE = r"""
import json, pathlib, tempfile, textwrap, time
import numpy as np
from pipeline.execution.runner import run_campaign
N = {runs}
with tempfile.TemporaryDirectory() as tmp:
    tmp = pathlib.Path(tmp)
    cfg = tmp / "tiny.toml"
    etas = ", ".join(f"{{e:.6f}}" for e in np.linspace(1.0, 2.5, N))
    cfg.write_text(textwrap.dedent(f'''
        [experiment]
        name = "tiny"
        kind = "sensitivity"
        [workspace]
        n_poses = 8
        [sensitivity]
        chunks = 1
        [sweep]
        grid = {{{{ "geometry.eta" = [{{etas}}] }}}}
        '''))
    t = time.perf_counter()
    first = run_campaign(cfg, logs_root=tmp / "logs", progress=False)
    t_first = time.perf_counter() - t
    t = time.perf_counter()
    again = run_campaign(cfg, logs_root=tmp / "logs", progress=False)
    t_resume = time.perf_counter() - t
    assert first.n_completed == N and again.n_skipped == N, (first, again)
    print(json.dumps({{"first": t_first, "resume": t_resume, "rate": N / t_resume}}))
"""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=500)
    ap.add_argument("--against", help="another checkout to measure in turn with this one")
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args(argv)
    print(machine_line())
    code = CODE.format(runs=args.runs)
    if args.against:
        here, there = alternate(code, args.against, repeat=args.repeat)
        rows = [("this checkout", here), (args.against, there)]
    else:
        from benchmarks.against import HERE, measure

        rows = [("this checkout", measure(code, HERE))]
    print(f"campaign of {args.runs} tiny sensitivity runs (8 poses each), all complete, run again:")
    for name, r in rows:
        print(f"  {name:<16}: first run {r['first']:7.1f} s, resume {r['resume']:7.2f} s = {1000 * r['resume'] / args.runs:6.2f} ms per run")
    if args.against:
        print(f"  resume time ratio other / this: {rows[1][1]['resume'] / rows[0][1]['resume']:.1f}")
    print(json.dumps({name: r for name, r in rows}))


if __name__ == "__main__":
    main()
