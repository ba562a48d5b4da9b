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
def reference():
    """The population's statistics: a run with 32 x the samples and 32 x the poses of SMALL."""
    n, m = SMALL
    ref_poses = Workspace().sample(NOMINAL, 32 * m, rng=12345, method="random")
    return tolerance_study(NOMINAL, ref_poses.lengths, 32 * n, rng=999, nominal_poses=ref_poses.poses, sobol_samples=0).summary()


def small_runs(sampling, control):
    """The small case's summaries over SEEDS seeds (poses drawn uniformly at random: the
    jackknife's independent units)."""
    ws = Workspace()
    n, m = SMALL
    runs = []
    for seed in range(SEEDS):
        s = ws.sample(NOMINAL, m, rng=seed, method="random")
        kw = dict(nominal_poses=s.poses, sobol_samples=0, sampling=sampling, control_variates=control)
        runs.append(tolerance_study(NOMINAL, s.lengths, n, rng=10_000 + seed, **kw).summary())
    return runs


@pytest.mark.parametrize(("sampling", "control"), [("sobol", True), ("random", False)], ids=["sobol+control", "random"])
def test_intervals_cover_the_reference_close_to_95_percent(reference, sampling, control):
    """With the default sampling (randomized QMC, the linear model as control variate of the mean
    square) and with plain random sampling, each metric's interval over SEEDS seeds against the
    reference run (every metric of one set of runs in one test, so that the runs are made once)."""
    ref, runs = reference, small_runs(sampling, control)
    found, wrong = {}, []
    for metric in METRICS:
        truth = ref[metric]
        low = np.array([r[f"{metric}_ci_low"] for r in runs])
        high = np.array([r[f"{metric}_ci_high"] for r in runs])
        est = np.array([r[metric] for r in runs])
        covered = np.mean((low <= truth) & (truth <= high))
        # not wider than needed: the mean width against that of an exact interval from the
        # spread of the estimates over the seeds (1.96 sd each side)
        ratio = np.mean(high - low) / (2 * 1.96 * est.std(ddof=1))
        narrow = (ref[f"{metric}_ci_high"] - ref[f"{metric}_ci_low"]) / np.mean(high - low)
        found[metric] = f"covered {covered:.2f}, width ratio {ratio:.2f}, reference's width {narrow:.2f} of theirs"
        # 100 seeds: a binomial standard deviation of 2.2 points at 95 %; the reference's own
        # sampling (its interval is a sixth as wide) costs a point or two more
        if not (0.88 <= covered <= 0.995 and 0.85 <= ratio <= 1.35 and narrow < 0.3):
            wrong.append(metric)
    assert not wrong, (wrong, found)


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


def test_randomized_qmc_is_batch_independent_and_the_control_narrows_the_rms():
    """Sample i is the next point of scramble i mod 16 whatever the batches; the linear model as
    control variate of the mean square narrows the RMS's interval (the same samples) and the
    controlled estimate lies in the plain one's interval."""
    s = Workspace().sample(NOMINAL, 24, rng=2)
    kw = dict(nominal_poses=s.poses, sobol_samples=0, pose_variance=False)
    a = tolerance_study(NOMINAL, s.lengths, 256, rng=3, batch_size=256, **kw)
    b = tolerance_study(NOMINAL, s.lengths, 256, rng=3, batch_size=37, **kw)
    assert a.position_error.workspace == b.position_error.workspace and a.summary() == pytest.approx(b.summary(), rel=1e-12)
    plain = tolerance_study(NOMINAL, s.lengths, 256, rng=3, control_variates=False, sampling="random", **kw).summary()
    controlled = tolerance_study(NOMINAL, s.lengths, 256, rng=3, sampling="random", **kw).summary()
    assert controlled["position_p95"] == plain["position_p95"]  # the control touches the mean square only
    width = lambda r: r["position_rms_ci_high"] - r["position_rms_ci_low"]  # noqa: E731
    assert width(controlled) < 0.6 * width(plain)
    assert plain["position_rms_ci_low"] < controlled["position_rms"] < plain["position_rms_ci_high"]
    with pytest.raises(ValueError, match="'sampling' parameter must be one of"):
        tolerance_study(NOMINAL, s.lengths, 8, sampling="halton", **kw)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_error_rows_are_numpys_statistics_with_each_group_left_out(dtype):
    """ErrorRows (what ucr3 compare recomputes every run's statistics with) against NumPy on the
    kept values directly: over all pairs and with each sample group and each pose group left out,
    to the last bit, for float32 errors (sorted as their bits) and float64 ones (argsorted), with
    ties, exact zeros and pairs left out (NaN)."""
    from ucr3core import STATISTICS, ErrorRows, Layout

    rng = np.random.default_rng(7)
    errors = np.round(rng.gamma(2.0, 1.0, (200, 70)), 1).astype(dtype)  # rounded: many ties
    errors[rng.random(errors.shape) < 0.05] = 0.0
    errors[rng.random(errors.shape) < 0.02] = np.nan
    pose_ids = rng.choice(10_000, 70, replace=False)
    layout = Layout()
    rows = ErrorRows(errors, pose_ids, layout)
    sample_group = np.arange(len(errors)) % layout.n_sample_groups
    pose_group = pose_ids % layout.n_pose_groups
    masks = [np.ones(errors.shape, bool)]
    masks += [np.broadcast_to((sample_group != g)[:, None], errors.shape) for g in range(layout.n_sample_groups)]
    masks += [np.broadcast_to((pose_group != h)[None, :], errors.shape) for h in range(layout.n_pose_groups)]
    present = np.r_[True, np.isin(np.arange(layout.n_sample_groups), sample_group), np.isin(np.arange(layout.n_pose_groups), pose_group)]
    for statistic in STATISTICS:
        got = rows.rows(statistic)
        for k, (mask, there) in enumerate(zip(masks, present)):
            v = errors[mask & np.isfinite(errors)].astype(float)
            if not there:
                assert np.isnan(got[k])
            elif statistic.startswith("p"):
                assert got[k] == np.percentile(v, float(statistic[1:])), (statistic, k)
            else:
                want = {"mean": v.mean(), "rms": np.sqrt(np.mean(v * v)), "std": v.std(ddof=1)}[statistic]
                assert got[k] == pytest.approx(want, rel=1e-12), (statistic, k)
