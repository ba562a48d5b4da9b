"""Pose groups as randomized-QMC replicates: what each replicate count gains, and whether the
intervals are right at every workspace size (issue 37).

Part 1, the gain per replicate (pose sampling alone, no Monte Carlo): the workspace candidates
of ``sampling = "sobol"`` are ``R`` independently scrambled Sobol sequences, interleaved
(:meth:`ucr3core.Workspace._sequence`); with ``R`` replicates each holds ``n / R`` points instead
of ``n``, and the randomized-QMC gain over uniform random poses shrinks. For ``R`` in 1, 8, 16,
32, 64 and random poses, over ``--seeds`` seeds, at ``n`` = 256, 1024, 4096 reachable poses of the
paper geometry (Table 1 tolerances, normal): the variance over the seeds of three pose-sampling
estimates, random's variance divided by ``R``'s (the gain):

* ``volume``: the reachable fraction of the candidates (of eq. 20's V);
* ``lin_rms``: the root of the mean over the poses of the linear position variance (eq. 19);
* ``lin_p95``: the 95th percentile over (sample, pose) pairs of the linear position error
  ``|T_R[:3] dE|`` with 256 error samples fixed for every seed (so only the poses vary).

Part 2, the intervals of the study (``tolerance_study`` at the default ``R``, pose groups its
replicates, 500 samples), over ``--seeds`` seeds at the same sizes, with both samplings:
``ratio`` = mean half-width / (1.96 x the seeds' sd) and ``covered`` = the share of the intervals
that hold a reference run's estimate (``--ref-poses`` Sobol poses x ``--ref-samples`` samples; its
own half-width relative to the runs' in ``ref_hw``), for position_p95, position_rms,
orientation_p95 and share_L_m. Issue 37's targets: ``ratio`` in 0.8-1.3 and ``covered`` >= 90 %.

Part 3, ``p_no_assembly`` at 20-50 events (64 poses x 80 or 200 samples, at least 200 seeds):
the coverage of a 2048 x 2048 reference and the share of misses on each side, beside the plain
jackknife interval it replaced. Part 4, stopping at a precision (``--stop``, 4,000 samples at
most, 4096 Sobol poses, at least 40 seeds): where the studies stop, and the coverage of the
interval they stop with, over all seeds and in the earliest-stopping quarter (issue 37: >= 92 %
and >= 85 %).

Part 5, the error samples' side alone (96 task poses, the poses the population): the samples'
interval at 256, 1024 and 4096 samples over at least 32 seeds, randomized QMC (16 scrambles, the
sample groups) with the control variate and plain random sampling, against 65536 samples.
``--all-metrics`` adds to part 2 every other kind of interval (the mean, p50, p99, the
orientation RMS, p_no_assembly, ratio_z, the eq. 21 percentage of L_m, the volume).

Run from the repository root: ``python -m benchmarks.bench_pose_groups [--seeds 16] [--parts 12345] [--all-metrics]``
"""

import argparse
import time

import numpy as np

from benchmarks.machine import machine_line
from ucr3core import PARAM_NAMES, Geometry, Layout, Workspace, jackknife_interval, tolerance_study, volume_rows
from ucr3core.mechanism.error_model import error_jacobian
from ucr3core.uncertainty.distributions import error_std, resolve_distributions, resolve_tolerances

SIZES = (256, 1024, 4096)
METRICS = ("position_p95", "position_rms", "orientation_p95", "share_L_m")
#: What ``--all-metrics`` adds to part 2: every other kind of interval a tolerance run reports.
MORE_METRICS = ("position_mean", "position_p50", "position_p99", "orientation_rms", "p_no_assembly", "ratio_z", "percentage_L_m", "volume")


def seed_spread(runs, metric, reference):
    """Over the seeds' summaries ``runs``: each seed's interval of ``metric`` (``lo``, ``hi``), the
    mean half-width over 1.96 x the seeds' standard deviation, and the share of intervals that
    hold ``reference``."""
    est = np.array([r[metric] for r in runs])
    lo = np.array([r[f"{metric}_ci_low"] for r in runs])
    hi = np.array([r[f"{metric}_ci_high"] for r in runs])
    ratio = np.mean((hi - lo) / 2) / (1.96 * est.std(ddof=1))
    covered = np.mean((lo <= reference) & (reference <= hi))
    return lo, hi, ratio, covered


def first_reachable(ws, g, n, seed, method, replicates):
    """The first ``n`` reachable candidates of the sequence with ``replicates`` replicates, and
    the candidates drawn to find them (as :meth:`Workspace.sample` does)."""
    found, count = [], 0
    for index, u in ws._sequence(seed, method, 2 * n, replicates=replicates):
        coords = ws.box_from_unit(u)
        ok, poses, _ = ws.reachable(g, coords)
        found.append((index[ok], poses[ok]))
        count += int(ok.sum())
        if count >= n:
            break
    index = np.concatenate([f[0] for f in found])[:n]
    poses = np.concatenate([f[1] for f in found])[:n]
    return poses, int(index[-1]) + 1


def part1(seeds, out):
    g, ws = Geometry(), Workspace()
    sigma = error_std(resolve_distributions("normal"), resolve_tolerances(g, None, 1.0, None))
    dE = np.random.default_rng(7).standard_normal((256, 23)) * sigma
    schemes = [("random", "random", 1)] + [(f"R={r}", "sobol", r) for r in (1, 8, 16, 32, 64)]
    print(f"part 1: variance gain over random poses (random's variance / the scheme's), {seeds} seeds", file=out)
    print(f"{'n':>5} {'scheme':>7} {'volume':>8} {'lin_rms':>8} {'lin_p95':>8}", file=out)
    for n in SIZES:
        var = {}
        for label, method, r in schemes:
            est = []
            for seed in range(seeds):
                poses, drawn = first_reachable(ws, g, n, 1000 + seed, method, r)
                T = error_jacobian(g, poses)[:, :3]  # (n, 3, 23)
                lin = np.sum((T * sigma) ** 2, axis=(-2, -1))
                e = np.linalg.norm(np.einsum("mjk,bk->bmj", T, dE), axis=-1)
                est.append((n / drawn, np.sqrt(lin.mean()), np.percentile(e, 95)))
            var[label] = np.var(np.array(est), axis=0, ddof=1)
        for label, _, _ in schemes:
            gain = var["random"] / var[label]
            print(f"{n:>5} {label:>7} {gain[0]:>8.2f} {gain[1]:>8.2f} {gain[2]:>8.2f}", file=out)


def metrics(study, sample=None):
    """The study's summary with the variance shares (share_L_m: a statistic of the poses alone), the
    eq. (21) percentage of L_m and, given the workspace ``sample``, the volume, with intervals."""
    out = {**study.summary(), **study.importance.share_metrics()}
    j = PARAM_NAMES.index("L_m")
    out["percentage_L_m"] = float(study.importance.paper[j])
    out["percentage_L_m_ci_low"], out["percentage_L_m_ci_high"] = (float(v) for v in study.importance.paper_ci[j])
    if sample is not None:
        rows = volume_rows(sample)
        out["volume"] = float(rows[0])
        out["volume_ci_low"], out["volume_ci_high"] = (float(v) for v in jackknife_interval(rows, Layout())[:2])
    return out


def reference_run(ref_poses, ref_samples, out):
    """The population's statistics: a large study of Sobol poses."""
    g, ws = Geometry(), Workspace()
    t = time.perf_counter()
    s = ws.sample(g, ref_poses, rng=987654)
    ref = metrics(tolerance_study(g, s.lengths, ref_samples, rng=4242, nominal_poses=s.poses, pose_ids=s.index, sobol_samples=0), s)
    print(f"\nreference: {ref_poses} poses x {ref_samples} samples ({time.perf_counter() - t:.0f} s)", file=out)
    return ref


def part2(seeds, ref, n_samples, out, names=METRICS):
    g, ws = Geometry(), Workspace()
    print(f"\npart 2: intervals over {seeds} seeds x {n_samples} samples", file=out)
    print(f"{'n':>5} {'sampling':>8} {'metric':>16} {'ratio':>6} {'covered':>8} {'ref_hw':>7}", file=out)
    rows = []
    for n in SIZES:
        for sampling in ("sobol", "random"):
            runs = []
            for seed in range(seeds):
                s = ws.sample(g, n, rng=seed, method=sampling)
                runs.append(metrics(tolerance_study(g, s.lengths, n_samples, rng=50_000 + seed, nominal_poses=s.poses, pose_ids=s.index, sobol_samples=0), s))
            for metric in names:
                lo, hi, ratio, covered = seed_spread(runs, metric, ref[metric])
                ref_hw = (ref[f"{metric}_ci_high"] - ref[f"{metric}_ci_low"]) / np.mean(hi - lo)
                rows.append((n, sampling, metric, ratio, covered))
                print(f"{n:>5} {sampling:>8} {metric:>16} {ratio:>6.2f} {covered:>8.0%} {ref_hw:>7.2f}", file=out, flush=True)
    return rows


def part3(seeds, out):
    """p_no_assembly's interval at 20-50 events: coverage of a 2048 x 2048 reference, and where
    the misses fall, against the plain jackknife interval it replaced."""
    g, ws = Geometry(), Workspace()
    s = ws.sample(g, 2048, rng=777)
    truth = tolerance_study(g, s.lengths, 2048, rng=778, nominal_poses=s.poses, pose_ids=s.index, sobol_samples=0).p_no_assembly_workspace
    print(f"\npart 3: p_no_assembly over {seeds} seeds of 64 poses (population {truth:.4%}: 2048 poses x 2048 samples)", file=out)
    print(f"{'samples':>7} {'sampling':>8} {'events':>6} {'covered':>8} {'below':>6} {'above':>6} {'jackknife':>9} {'its below':>9}", file=out)
    for n in (80, 200):
        for sampling in ("sobol", "random"):
            new, old, events = [], [], []
            for seed in range(seeds):
                p = ws.sample(g, 64, rng=seed, method=sampling)
                r = tolerance_study(g, p.lengths, n, rng=20_000 + seed, nominal_poses=p.poses, pose_ids=p.index, sobol_samples=0)
                x = r.summary()
                new.append((x["p_no_assembly_ci_low"], x["p_no_assembly_ci_high"]))
                lo, hi, _ = jackknife_interval(r.replicates["p_no_assembly"], Layout())
                old.append((lo, hi))
                events.append(r.n_no_assembly)
            new, old = np.array(new), np.array(old)
            cov = lambda a: (np.mean((a[:, 0] <= truth) & (truth <= a[:, 1])), np.mean(a[:, 1] < truth), np.mean(a[:, 0] > truth))  # noqa: E731
            (c, below, above), (c_old, below_old, _) = cov(new), cov(old)
            print(f"{n:>7} {sampling:>8} {np.median(events):>6.0f} {c:>8.1%} {below:>6.1%} {above:>6.1%} {c_old:>9.1%} {below_old:>9.1%}", file=out, flush=True)


def part4(seeds, ref, target, n_samples, out):
    """Studies run to a precision on 4096 Sobol poses: where they stop, and whether the interval
    they stop with covers the reference, over all seeds and in the earliest-stopping quarter."""
    g, ws = Geometry(), Workspace()
    print(f"\npart 4: position_p95 to +-{target:.0%} on 4096 Sobol poses (up to {n_samples} samples), {seeds} seeds", file=out)
    n, hit, level = [], [], None
    for seed in range(seeds):
        s = ws.sample(g, 4096, rng=seed)
        r = tolerance_study(g, s.lengths, n_samples, rng=70_000 + seed, nominal_poses=s.poses, pose_ids=s.index, sobol_samples=0, stop_half_width=target)
        x = r.summary()
        n.append(r.n_samples if r.stop["met"] else np.inf)
        hit.append(x["position_p95_ci_low"] <= ref["position_p95"] <= x["position_p95_ci_high"])
        level = r.stop["level"]
    n, hit = np.array(n), np.array(hit)
    early = np.argsort(n, kind="stable")[: max(1, seeds // 4)]
    counts = {int(k) if np.isfinite(k) else "not met": int(v) for k, v in zip(*np.unique(n, return_counts=True))}
    print(f"stopped at (samples: seeds) {counts}; intervals at {level:.2%}", file=out)
    print(f"covered: {hit.mean():.1%} of all (target >= 92 %), {hit[early].mean():.1%} of the earliest quarter (target >= 85 %)", file=out)
    return hit.mean() >= 0.92 and hit[early].mean() >= 0.85 and np.isfinite(n).all()


def part5(seeds, out):
    """The error samples' part alone: 96 task poses (the poses the population), the samples'
    interval (16 scrambles of randomized QMC, or random draws) at 256, 1024 and 4096 samples against
    a 65536-sample reference of the same poses."""
    g = Geometry()
    task = Workspace().sample(g, 96, rng=2024)
    kw = dict(nominal_poses=task.poses, sobol_samples=0, pose_variance=False)
    ref = tolerance_study(g, task.lengths, 65536, rng=31, **kw).summary()
    names = ("position_p95", "position_rms", "orientation_p95", "position_mean")
    print(f"\npart 5: the error samples alone (96 task poses), {seeds} seeds; reference 65536 samples", file=out)
    print(f"{'N':>5} {'sampling':>8} {'metric':>16} {'ratio':>6} {'covered':>8}", file=out)
    for n in SIZES:
        for sampling, control in (("sobol", True), ("random", False)):
            options = dict(sampling=sampling, control_variates=control, **kw)
            runs = [tolerance_study(g, task.lengths, n, rng=60_000 + seed, **options).summary() for seed in range(seeds)]
            for metric in names:
                _, _, ratio, covered = seed_spread(runs, metric, ref[metric])
                print(f"{n:>5} {sampling:>8} {metric:>16} {ratio:>6.2f} {covered:>8.0%}", file=out, flush=True)


def main(argv=None):
    import sys

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--parts", default="12345")
    ap.add_argument("--samples", type=int, default=500, help="error samples per run of part 2")
    ap.add_argument("--ref-poses", type=int, default=32768)
    ap.add_argument("--ref-samples", type=int, default=2000)
    ap.add_argument("--stop", type=float, default=0.05, help="stop_half_width of part 4")
    ap.add_argument("--all-metrics", action="store_true", help="part 2 for every kind of interval, not the four of issue 37's targets")
    a = ap.parse_args(argv)
    print(machine_line())
    t = time.perf_counter()
    if "1" in a.parts:
        part1(a.seeds, sys.stdout)
    ref = reference_run(a.ref_poses, a.ref_samples, sys.stdout) if ("2" in a.parts or "4" in a.parts) else None
    if "2" in a.parts:
        rows = part2(a.seeds, ref, a.samples, sys.stdout, METRICS + (MORE_METRICS if a.all_metrics else ()))
        sobol = [r for r in rows if r[1] == "sobol" and r[2] in METRICS]
        met = all(0.8 <= r[3] <= 1.3 and r[4] >= 0.9 for r in sobol)
        print(f"default sampling: ratio in 0.8-1.3 and covered >= 90 % for every metric and size: {'met' if met else 'NOT met'}")
    if "3" in a.parts:
        part3(max(a.seeds, 200), sys.stdout)
    if "4" in a.parts:
        met = part4(max(a.seeds, 40), ref, a.stop, 4000, sys.stdout)
        print(f"stopping: {'met' if met else 'NOT met'}")
    if "5" in a.parts:
        part5(max(a.seeds, 32), sys.stdout)
    print(f"({time.perf_counter() - t:.0f} s)")


if __name__ == "__main__":
    main()
