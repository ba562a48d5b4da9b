"""Issue 21, part 2: the 95 % intervals of the workspace statistics of a tolerance study
cover the statistic of the population, over both sources of sampling (the error samples and
the workspace poses), close to 95 % of the time and are not wider than needed."""

import numpy as np
import pytest

from ucr3core import Geometry, Workspace, tolerance_study

NOMINAL = Geometry()
SMALL = (64, 32)  # error samples, poses
SEEDS = 100
METRICS = ("position_p95", "position_rms", "orientation_p95", "position_mean")


@pytest.fixture(scope="module")
def coverage():
    """The small case over SEEDS seeds (poses drawn uniformly at random: the jackknife's
    independent units) against a reference run with 32 x the samples and 32 x the poses."""
    ws = Workspace()
    n, m = SMALL
    ref_poses = ws.sample(NOMINAL, 32 * m, rng=12345, method="random")
    ref = tolerance_study(NOMINAL, ref_poses.lengths, 32 * n, rng=999, nominal_poses=ref_poses.poses, sobol_samples=0).summary()
    runs = []
    for seed in range(SEEDS):
        s = ws.sample(NOMINAL, m, rng=seed, method="random")
        runs.append(tolerance_study(NOMINAL, s.lengths, n, rng=10_000 + seed, nominal_poses=s.poses, sobol_samples=0).summary())
    return ref, runs


@pytest.mark.parametrize("metric", METRICS)
def test_intervals_cover_the_reference_close_to_95_percent(coverage, metric):
    ref, runs = coverage
    truth = ref[metric]
    low = np.array([r[f"{metric}_ci_low"] for r in runs])
    high = np.array([r[f"{metric}_ci_high"] for r in runs])
    est = np.array([r[metric] for r in runs])
    covered = np.mean((low <= truth) & (truth <= high))
    # 100 seeds: a binomial standard deviation of 2.2 points at 95 %; the reference's own
    # sampling (its interval is a sixth as wide) costs a point or two more
    assert 0.88 <= covered <= 0.995, (metric, covered)
    # not wider than needed: the mean width against that of an exact interval from the
    # spread of the estimates over the seeds (1.96 sd each side)
    ratio = np.mean(high - low) / (2 * 1.96 * est.std(ddof=1))
    assert 0.85 <= ratio <= 1.35, (metric, ratio)
    # the reference's interval is narrow beside the small case's
    assert ref[f"{metric}_ci_high"] - ref[f"{metric}_ci_low"] < 0.3 * np.mean(high - low)


def test_with_task_poses_only_the_samples_count():
    """The poses as the population: the interval narrows (the poses' part is gone) and still
    covers, over seeds of the errors alone, a reference of the same poses with 32 x the samples."""
    ws = Workspace()
    poses = ws.sample(NOMINAL, 32, rng=1, method="random")
    kw = dict(nominal_poses=poses.poses, sobol_samples=0, pose_variance=False)
    ref = tolerance_study(NOMINAL, poses.lengths, 32 * 64, rng=7, **kw).summary()
    hits, widths = 0, []
    for seed in range(40):
        r = tolerance_study(NOMINAL, poses.lengths, 64, rng=100 + seed, **kw).summary()
        hits += r["position_p95_ci_low"] <= ref["position_p95"] <= r["position_p95_ci_high"]
        widths.append(r["position_p95_ci_high"] - r["position_p95_ci_low"])
    sampled = tolerance_study(NOMINAL, poses.lengths, 64, rng=100, nominal_poses=poses.poses, sobol_samples=0).summary()
    assert hits >= 34  # of 40: 85 %; a binomial sd of 3.4 points at 95 %
    assert np.mean(widths) < 0.8 * (sampled["position_p95_ci_high"] - sampled["position_p95_ci_low"])
