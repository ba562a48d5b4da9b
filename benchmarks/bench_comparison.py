"""Comparisons that show the design's effect: what shared streams, randomized QMC
and the control variate buy, measured.

1. **Paired differences.** Two designs, eta 1.30 and 1.42, scored on one task pose set
   (poses both reach), over 8 seeds: the spread (standard deviation over the seeds) of the
   difference of their position_p95 with shared streams (both studies of a seed draw the same
   errors) against independent streams (each its own), and the mean half-width of the paired
   interval against that of independent estimates.
2. **Samples to a precision.** On the same task poses (the poses the population, so only the
   error samples count), the samples a study needs to reach a relative half-width of 1 % on
   position_p95 (``stop_half_width``), with the default sampling (randomized QMC and the
   control variate) and with plain random sampling, over 8 seeds each, and their time.
3. **Variance reduction factors** of each statistic at a fixed size (``--n``), over seeds:
   the variance with plain random sampling over that with RQMC, with the control variate,
   and with both; and at the main job's size (``experiments/tolerance_sweep.toml``: eta 1.36,
   Table 1 tolerances, 1,000 samples over its 200 workspace poses, the poses held fixed, so
   the factor is that of the error sampling's part of the variance).

Run from the repository root: ``python -m benchmarks.bench_comparison [--poses 96] [--samples 500] [--seeds 8]``
"""

import argparse
import time

import numpy as np

from benchmarks.machine import machine_line
from ucr3core import Geometry, Layout, Workspace, jackknife_se, paired_interval, tolerance_study

STATS = ("position_p95", "position_rms", "position_mean", "position_p50", "orientation_p95", "orientation_rms")


def task_poses(n_poses, etas):
    """``n_poses`` poses of the default workspace that every design of ``etas`` reaches."""
    ws = Workspace()
    poses = ws.sample(Geometry(eta=etas[0]), 2 * n_poses, rng=2011).poses
    keep = np.ones(len(poses), bool)
    for eta in etas:
        sample, _ = ws.task(Geometry(eta=eta), poses)
        keep &= np.isin(np.arange(len(poses)), sample.index)
    return poses[keep][:n_poses]


def study(eta, poses, n, seed, **kw):
    g = Geometry(eta=eta)
    sample, _ = Workspace().task(g, poses)
    assert len(sample) == len(poses)
    return tolerance_study(g, sample.lengths, n, rng=seed, nominal_poses=sample.poses, sobol_samples=0, pose_variance=False, **kw)


def paired(poses, n, seeds):
    layout = Layout()
    shared, independent, half_paired, half_indep = [], [], [], []
    for seed in range(seeds):
        a, b = study(1.30, poses, n, seed), study(1.42, poses, n, seed)
        c = study(1.42, poses, n, 1000 + seed)
        shared.append(a.summary()["position_p95"] - b.summary()["position_p95"])
        independent.append(a.summary()["position_p95"] - c.summary()["position_p95"])
        lo, hi, _ = paired_interval(a.replicates["position_p95"], b.replicates["position_p95"], layout, pose_variance=False)
        half_paired.append((hi - lo) / 2)
        se_a, se_c = (jackknife_se(s.replicates["position_p95"], layout, pose_variance=False)[0][0] for s in (a, c))
        half_indep.append(1.96 * np.hypot(se_a, se_c))
    sd_s, sd_i = np.std(shared, ddof=1), np.std(independent, ddof=1)
    print(f"1. eta 1.30 - 1.42, position_p95, {len(poses)} task poses x {n} samples, {seeds} seeds:")
    print(f"   difference, shared streams     : mean {np.mean(shared):+.4f} mm, sd over seeds {sd_s:.4f} mm; mean half-width {np.mean(half_paired):.4f} mm")
    print(f"   difference, independent streams: mean {np.mean(independent):+.4f} mm, sd over seeds {sd_i:.4f} mm; mean half-width {np.mean(half_indep):.4f} mm")
    print(f"   spread shared / independent: {sd_s / sd_i:.2f} x (goal <= 0.6)")


def to_precision(poses, seeds, target=0.01, cap=2**16):
    """The samples a study needs to a ``target`` relative half-width on position_p95 (RQMC against
    plain random sampling) and on position_rms (RQMC and the control variate against neither),
    under the stopping rule of ``tolerance_study`` (checks doubling from 256 samples, intervals
    at 1 - 0.05 / K)."""
    cases = (
        ("position_p95", "default (RQMC + control variate)", {}),
        ("position_p95", "plain random", {"sampling": "random", "control_variates": False}),
        ("position_rms", "default (RQMC + control variate)", {}),
        ("position_rms", "plain random", {"sampling": "random", "control_variates": False}),
    )
    used = {}
    for metric, name, kw in cases:
        if name.startswith("default"):
            print(f"2. samples to a {100 * target:g} % relative half-width on {metric} ({len(poses)} task poses, eta 1.36, batches of 256):")
        counts, times = [], []
        study(1.36, poses, 64, 99, **kw)  # compiled and warm before the clock
        for seed in range(seeds):
            t = time.perf_counter()
            st = study(1.36, poses, cap, seed, batch_size=256, stop_half_width=target, stop_metric=metric, **kw)
            times.append(time.perf_counter() - t)
            counts.append(st.n_samples if st.stop["met"] else np.inf)
        used[metric, name] = np.mean(counts)
        print(f"   {name:34s}: {', '.join(str(int(c)) if np.isfinite(c) else f'>{cap}' for c in counts)} samples; {np.mean(times):.1f} s each")
        if not name.startswith("default"):
            a, b = used[metric, cases[0][1]], used[metric, name]
            goal = 3 if metric == "position_p95" else 8
            print(f"   fewer samples with the default: {b / a:.2f} x (goal >= {goal})")


def reduction(poses, n, seeds, label=None):
    variants = {
        "random": {"sampling": "random", "control_variates": False},
        "RQMC": {"sampling": "sobol", "control_variates": False},
        "control variate": {"sampling": "random", "control_variates": True},
        "RQMC + control variate (default)": {},
    }
    values = {}
    for name, kw in variants.items():
        values[name] = np.array([[study(1.36, poses, n, seed, **kw).summary()[s] for s in STATS] for seed in range(seeds)])
    base = values["random"].var(axis=0, ddof=1)  # a ratio of two variances over 48 seeds is known to within 0.56-1.8 x (F, 47 and 47 df)
    print(f"3. variance reduction factor over {seeds} seeds, {label or f'{len(poses)} task poses'} x {n} samples (variance with plain random / with):")
    print("   " + " " * 34 + "".join(f"{s:>17s}" for s in STATS))
    for name, v in values.items():
        print(f"   {name:34s}" + "".join(f"{b / x:17.2f}" for b, x in zip(base, v.var(axis=0, ddof=1))))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=96)
    ap.add_argument("--samples", type=int, default=500)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--n", type=int, default=4096, help="samples per study of part 3")
    ap.add_argument("--parts", default="123")
    args = ap.parse_args(argv)
    print(machine_line())
    poses = task_poses(args.poses, (1.30, 1.42))
    if "1" in args.parts:
        paired(poses, args.samples, args.seeds)
    if "2" in args.parts:
        to_precision(poses, 8)
    if "3" in args.parts:
        reduction(poses, args.n, 48)
        main_job = Workspace().sample(Geometry(eta=1.36), 200, rng=0).poses
        reduction(main_job, 1000, 48, "the main job's 200 poses (eta 1.36, scale 1)")


if __name__ == "__main__":
    main()
