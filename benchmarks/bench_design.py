"""Does a tolerance design meet its target when checked afresh? (``docs/design.md``)

Repeats the shipped design (``experiments/tolerance_design.toml`` at one structure scale: p95
position error <= 0.5 mm with 95 % confidence over 256 workspace poses, 2000 samples, reciprocal
cost) with ``--designs`` seeds. Each design is then checked in a fresh tolerance study of its
tolerances: another seed, another workspace sample, 10x the (pose, sample) pairs (by default 4x
the poses and 2.5x the samples: the sampling of the poses is most of a study's interval, and a
check is only as good as its own precision). The design's claim is that its statistic is at
most the target with 95 % confidence; over repeated designs, the fresh estimate should then be
at most the target in at least 95 % of them. Also counted: how often the fresh study's own
one-sided 95 % upper bound is at most the target (stricter: it adds the check's uncertainty to
the design's). The linear-only
allocation (the linear model's optimum at the target, no Monte Carlo step) and the reference
scaled uniformly (the baseline without the tool) are checked in the same fresh study.

Also: how well the cost's reported interval (``cost_ci``, from the statistic's interval) covers
the spread of the cost over the repeated designs.

Run from the repository root: ``python -m benchmarks.bench_design [--designs 20] [--eta 1.36]``.
"""

import argparse
import time

import numpy as np
from joblib import Parallel, delayed

from benchmarks.machine import machine_line
from ucr3core import Geometry, Workspace, design_tolerances, ensure_compiled, tolerance_study, upper_confidence_bound

TARGET, METRIC, CONFIDENCE = 0.5, "position_p95", 0.95
N_POSES, N_SAMPLES = 256, 2000


def one(eta: float, seed: int, pose_factor: float, sample_factor: float) -> dict:
    """One design (seed ``seed``) and its fresh check (seed ``seed + 10_000``)."""
    ensure_compiled()
    geometry = Geometry.paper(eta)
    design_rng, check_rng = np.random.default_rng(seed), np.random.default_rng(seed + 10_000)
    sample = Workspace().sample(geometry, N_POSES, rng=design_rng)
    t0 = time.perf_counter()
    sizes = {"n_samples": N_SAMPLES, "batch_size": 250}
    d = design_tolerances(geometry, sample.lengths, TARGET, METRIC, confidence=CONFIDENCE, nominal_poses=sample.poses, rng=design_rng, **sizes)
    seconds = time.perf_counter() - t0
    fresh = Workspace().sample(geometry, round(pose_factor * N_POSES), rng=check_rng)
    checked = {}
    for name, t in (("design", d.tolerances), ("linear", d.linear_tolerances), ("uniform", d.reference * d.uniform_scale)):
        dice = np.random.default_rng(check_rng.integers(2**63))
        n = round(sample_factor * N_SAMPLES)
        study = tolerance_study(geometry, fresh.lengths, n, t, rng=dice, nominal_poses=fresh.poses, sobol_samples=0, batch_size=500)
        checked[name] = upper_confidence_bound(study, METRIC, CONFIDENCE)
    return {
        "seed": seed,
        "seconds": seconds,
        "checks": len(d.history),
        "cost": d.cost,
        "cost_ci": d.cost_ci,
        "linear_cost": d.linear_cost,
        "uniform_cost": d.uniform_cost,
        "design_bound": d.upper_bound,
        **{f"{k}_fresh": v[0] for k, v in checked.items()},
        **{f"{k}_fresh_bound": v[2] for k, v in checked.items()},
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--designs", type=int, default=20, help="repeated designs (seeds 0 .. N-1)")
    parser.add_argument("--eta", type=float, default=1.36, help="structure scale")
    parser.add_argument("--jobs", type=int, default=2, help="parallel designs")
    parser.add_argument("--check-poses", type=float, default=4.0, help="the fresh study's poses over the design's")
    parser.add_argument("--check-samples", type=float, default=2.5, help="the fresh study's samples over the design's")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    rows = Parallel(n_jobs=args.jobs)(delayed(one)(args.eta, s, args.check_poses, args.check_samples) for s in range(args.designs))
    wall = time.perf_counter() - t0
    n = len(rows)
    col = lambda k: np.array([r[k] for r in rows])  # noqa: E731
    print(machine_line())
    print(
        f"{n} designs at eta = {args.eta:g}: {METRIC} <= {TARGET} mm with {CONFIDENCE:.0%} confidence, {N_POSES} poses x {N_SAMPLES} samples; "
        f"each checked in a fresh study (another seed, {round(args.check_poses * N_POSES)} poses x {round(args.check_samples * N_SAMPLES)} samples); "
        f"{wall:.0f} s on {args.jobs} workers"
    )
    print(f"design: {col('seconds').mean():.1f} s and {col('checks').mean():.1f} Monte Carlo checks on average")
    for name in ("design", "linear", "uniform"):
        fresh, bound = col(f"{name}_fresh"), col(f"{name}_fresh_bound")
        meets, strict = int(np.sum(fresh <= TARGET)), int(np.sum(bound <= TARGET))
        cost = col("cost" if name == "design" else f"{name}_cost")
        print(
            f"  {name:<8} fresh estimate <= target in {meets}/{n} ({meets / n:.0%}), fresh upper bound <= target in {strict}/{n}; "
            f"fresh {METRIC} {fresh.mean():.4f} mm on average (max {fresh.max():.4f}); cost {cost.mean():.2f} (sd {cost.std(ddof=1):.2f} over the designs)"
        )
    cost, lin, uni = col("cost"), col("linear_cost"), col("uniform_cost")
    print(f"cost of the design over the linear-only allocation: {np.mean(cost / lin):.3f}; over the uniformly scaled reference: {np.mean(cost / uni):.3f}")
    lo, hi = np.array([r["cost_ci"][0] for r in rows]), np.array([r["cost_ci"][1] for r in rows])
    covered = int(np.sum((lo <= cost.mean()) & (cost.mean() <= hi)))
    print(
        f"cost interval: half-width {np.mean((hi - lo) / 2):.2f} on average (as a standard error {np.mean((hi - lo) / 2) / 1.96:.2f}) "
        f"against the designs' sd {cost.std(ddof=1):.2f}; {covered}/{n} intervals hold the mean cost"
    )


if __name__ == "__main__":
    main()
