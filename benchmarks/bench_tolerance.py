"""Tolerance-study benchmark: 10,000 error samples over 1,000 workspace poses.

10 million forward solves of perturbed geometries (Table 1 tolerances, normal),
timed as one ``tolerance_study`` call (Sobol indices off), against the
per-pose ``scipy.optimize.fsolve`` baseline of ``bench_fk`` measured in the
same run; peak resident memory of the process is read from the OS.

It also reports the fraction of (sample, pose) pairs that needed continuation
(the rest are certified chord steps; ``docs/kinematics.md``) and, with
``--against DIR`` (another checkout, e.g. ``git worktree add /tmp/before HEAD~1``),
the same study timed in that checkout in turn with this one, as a ratio.

Run from the repository root: ``python -m benchmarks.bench_tolerance [--samples 10000] [--poses 1000] [--against DIR]``
"""

import argparse
import resource
import time
import warnings

import numpy as np

from benchmarks.bench_fk import fsolve_one, lean_baseline_rate
from benchmarks.machine import machine_line
from ucr3core import Geometry, Workspace, tolerance_study


def peak_rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


STUDY = """
import json, time
from ucr3core import Geometry, Workspace, tolerance_study
g = Geometry.paper()
ws = Workspace().sample(g, {poses}, rng=0)
tolerance_study(g, ws.lengths[:8], 4, rng=0, sobol_samples=0)
t = time.perf_counter()
st = tolerance_study(g, ws.lengths, {samples}, rng=1, nominal_poses=ws.poses, sobol_samples=0)
wall = time.perf_counter() - t
print(json.dumps({{"rate": {samples} * {poses} / wall, "wall": wall, "continued": getattr(st, "continuation_fraction", 0.0),
                  "failed": st.n_failed, "p95": st.position_error.workspace["p95"], "max": st.position_error.workspace["max"]}}))
"""


def profile(n_poses, n_samples=2000, top=8):
    """Where a study spends its time: the functions with the most time of their own."""
    import cProfile
    import pstats

    print(machine_line())
    g = Geometry.paper()
    ws = Workspace().sample(g, n_poses, rng=0)
    tolerance_study(g, ws.lengths[:8], 4, rng=0, sobol_samples=0)  # JIT warm-up
    prof = cProfile.Profile()
    prof.enable()
    tolerance_study(g, ws.lengths, n_samples, rng=1, nominal_poses=ws.poses, sobol_samples=0)
    prof.disable()
    stats = pstats.Stats(prof)
    total = stats.total_tt  # type: ignore[attr-defined]
    rows = sorted(stats.stats.items(), key=lambda kv: -kv[1][2])[:top]  # type: ignore[attr-defined]
    print(f"tolerance study, {n_samples} samples x {n_poses} poses, {total:.2f} s under cProfile; own time by function:")
    for (file, line, name), (_cc, _nc, tt, _ct, _callers) in rows:
        where = "/".join(file.split("/")[-2:]) if "/" in file else file
        print(f"  {100 * tt / total:5.1f} %  {name}  ({where}:{line})")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=10000)
    ap.add_argument("--poses", type=int, default=1000)
    ap.add_argument("--n-baseline", type=int, default=500)
    ap.add_argument("--batch-size", type=int, default=None)
    ap.add_argument("--best-of", type=int, default=3, help="timings of the study and of each baseline (best kept)")
    ap.add_argument("--against", default=None, help="another checkout to time side by side (subprocesses, in turn)")
    ap.add_argument("--repeat", type=int, default=2, help="runs of each checkout with --against (best kept)")
    ap.add_argument("--profile", action="store_true", help="only profile a study of 2,000 samples (cProfile): the share of each function")
    args = ap.parse_args(argv)
    if args.profile:
        return profile(args.poses)
    print(machine_line())
    g = Geometry.paper()
    ws = Workspace().sample(g, args.poses, rng=0)
    tolerance_study(g, ws.lengths[:8], 4, rng=0, sobol_samples=0)  # JIT warm-up
    rss0 = peak_rss_mb()
    wall = np.inf
    for _ in range(args.best_of):  # the machine is shared: the best of a few, for the study and for the baselines alike
        t = time.perf_counter()
        study = tolerance_study(g, ws.lengths, args.samples, rng=1, nominal_poses=ws.poses, sobol_samples=0, batch_size=args.batch_size)
        wall = min(wall, time.perf_counter() - t)
    solves = args.samples * args.poses
    rng = np.random.default_rng(3)
    warnings.simplefilter("ignore", RuntimeWarning)  # fsolve's progress warnings on hard poses
    robots = [g.perturbed(g.tolerances * rng.standard_normal(23)) for _ in range(args.n_baseline)]  # set up outside the timers
    picks = [k % args.poses for k in range(args.n_baseline)]
    base = lean = 0.0
    for _ in range(args.best_of):
        t = time.perf_counter()
        for true, k in zip(robots, picks):
            fsolve_one(true, ws.lengths[k], ws.poses[k])
        base = max(base, args.n_baseline / (time.perf_counter() - t))
        lean = max(lean, lean_baseline_rate(robots, ws.lengths[picks], ws.poses[picks]))
    rate = solves / wall
    print(f"tolerance study: {args.samples} samples x {args.poses} poses = {solves:.3g} forward solves")
    print(f"  wall time      : {wall:8.2f} s  ({len(study.history)} batches; best of {args.best_of})")
    print(
        f"  pairs          : {study.n_no_assembly} do not assemble ({100 * study.p_no_assembly_workspace:.3f} %), "
        f"{study.n_solver_failures} solver failures; {100 * study.continuation_fraction:.3f} % needed continuation"
    )
    print(f"  study          : {rate:10.0f} solves/s")
    print(f"  fsolve baseline: {base:10.0f} solves/s  (per pose, {args.n_baseline} poses, best of {args.best_of}; quaternion helpers in the residual)")
    print(f"  lean fsolve    : {lean:10.0f} solves/s  (per pose, a bare NumPy residual: the fastest plain-SciPy baseline)")
    print(f"  ratio          : {rate / max(base, lean):10.1f} x the fastest baseline ({rate / base:.1f} x the first)")
    print(f"  peak memory    : {peak_rss_mb():8.0f} MB resident (before the study: {rss0:.0f} MB)")
    w = study.position_error.workspace
    print(f"  position error over the workspace: mean {w['mean']:.4f} mm, p95 {w['p95']:.4f} mm, max {w['max']:.3f} mm")
    if args.against:
        from benchmarks.against import alternate

        here, there = alternate(STUDY.format(samples=args.samples, poses=args.poses), args.against, args.repeat)
        print(f"side by side with {args.against} ({args.repeat} runs each, in turn, best kept):")
        for label, r in (("this checkout", here), ("the other", there)):
            print(
                f"  {label:14s}: {r['rate']:10.0f} solves/s, {100 * r['continued']:.3f} % continued, {r['failed']} left out, "
                f"p95 {r['p95']:.4f} mm, max {r['max']:.3f} mm"
            )
        print(f"  rate ratio this / other: {here['rate'] / there['rate']:.3f}")


if __name__ == "__main__":
    main()
