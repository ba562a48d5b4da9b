"""Issue 37: intervals that are right under the default workspace sampling (the pose groups are
independently scrambled Sobol replicates), a ``p_no_assembly`` interval that holds at small
counts, and stopping at a precision that keeps its promise."""

import numpy as np
import pytest
from scipy.stats import qmc

from ucr3core import Geometry, Workspace, tolerance_study, volume_rows
from ucr3core.options import POSE_REPLICATES
from ucr3core.uncertainty.intervals import POSE_GROUPS
from ucr3core.uncertainty.montecarlo import STOP_MIN_SAMPLES, stop_schedule

NOMINAL = Geometry()
METRICS = ("position_p95", "position_rms", "orientation_p95", "share_L_m")


def metrics(study):
    """The study's summary with the variance shares (share_L_m: a statistic of the poses alone)."""
    return {**study.summary(), **study.importance.share_metrics()}


def study(sample, n, seed, **kw):
    return tolerance_study(NOMINAL, sample.lengths, n, rng=seed, nominal_poses=sample.poses, pose_ids=sample.index, sobol_samples=0, **kw)


def test_sobol_candidates_interleave_independent_replicates():
    """Candidate k is point k // R of replicate k mod R, each replicate a scrambled Sobol sequence
    of its own (a child of the seed), whatever the batch sizes; the pose groups are the replicates."""
    ws = Workspace()
    assert POSE_GROUPS == POSE_REPLICATES
    first = next(ws._sequence(5, "sobol", 1024))[1]
    longer = next(ws._sequence(5, "sobol", 4096))[1]
    np.testing.assert_array_equal(first, longer[:1024])
    children = np.random.default_rng(5).spawn(POSE_REPLICATES)
    for h in (0, 7, POSE_REPLICATES - 1):
        own = qmc.Sobol(d=3, scramble=True, seed=children[h]).random(1024 // POSE_REPLICATES)
        np.testing.assert_array_equal(first[h::POSE_REPLICATES], own)
    # the common candidates of two designs are the same poses in the same groups
    a = ws.sample(NOMINAL, 64, rng=5)
    b = ws.candidates(NOMINAL, a.n_candidates, rng=5)
    np.testing.assert_array_equal(a.index, b.index)
    np.testing.assert_array_equal(a.coords, b.coords)


@pytest.fixture(scope="module")
def reference():
    """The population: 8192 Sobol poses x 512 samples (a pose sd a sixth, a sample sd a third of
    the runs' below)."""
    s = Workspace().sample(NOMINAL, 8192, rng=424242)
    return metrics(study(s, 512, 4242))


@pytest.mark.parametrize("sampling", ["sobol", "random"])
def test_intervals_are_right_under_each_workspace_sampling(reference, sampling):
    """40 seeds of 256 poses x 64 samples: each metric's interval covers the reference and is
    as wide as the seeds' spread says. Under the old grouping (consecutive points of one Sobol
    sequence, group = index mod 32: slabs of the workspace) share_L_m's interval was 2.7 x too
    wide at 256 poses (issue 37) and this fails; with random poses it held then too."""
    ws = Workspace()
    runs = [metrics(study(ws.sample(NOMINAL, 256, rng=seed, method=sampling), 64, 10_000 + seed)) for seed in range(40)]
    found, wrong = {}, []
    for metric in METRICS:
        est = np.array([r[metric] for r in runs])
        lo = np.array([r[f"{metric}_ci_low"] for r in runs])
        hi = np.array([r[f"{metric}_ci_high"] for r in runs])
        covered = np.mean((lo <= reference[metric]) & (reference[metric] <= hi))
        ratio = np.mean(hi - lo) / (2 * 1.96 * est.std(ddof=1))
        found[metric] = f"covered {covered:.3f}, width ratio {ratio:.2f}"
        # 40 seeds: a binomial sd of 3.4 points at 95 %; the sd of 40 estimates is itself +-11 %
        if not (covered >= 0.85 and 0.7 <= ratio <= 1.4):
            wrong.append(metric)
    assert not wrong, (wrong, found)


@pytest.fixture(scope="module")
def no_assembly_truth():
    """The share of pairs that do not assemble over the workspace at Table 1: 2048 poses x 2048
    samples (about 0.4 %, 17,000 events)."""
    s = Workspace().sample(NOMINAL, 2048, rng=777)
    return study(s, 2048, 778).p_no_assembly_workspace


@pytest.fixture(scope="module")
def small_no_assembly_runs():
    """200 seeds of 64 poses x 200 samples in batches of 40: the records after 80 and 200 samples
    are those of studies of 80 and 200 samples (the same samples, in order)."""
    ws = Workspace()
    return [study(ws.sample(NOMINAL, 64, rng=seed), 200, 20_000 + seed, batch_size=40).history for seed in range(200)]


@pytest.mark.parametrize("n_samples", [80, 200], ids=["about 20 events", "about 50 events"])
def test_p_no_assembly_interval_holds_at_small_counts(no_assembly_truth, small_no_assembly_runs, n_samples):
    """At 20-50 failures (64 poses) the score interval with the jackknife's design effect covers
    the population's share at least 90 % of 200 seeds (the old jackknife interval: 85 %, its
    misses all on the low side), and its misses are not all on one side."""
    records = [next(r for r in history if r["n_samples"] == n_samples) for history in small_no_assembly_runs]
    lows = np.array([r["p_no_assembly_ci_low"] for r in records])
    highs = np.array([r["p_no_assembly_ci_high"] for r in records])
    events = np.array([r["p_no_assembly"] * n_samples * 64 for r in records])
    covered = np.mean((lows <= no_assembly_truth) & (no_assembly_truth <= highs))
    below = np.mean(highs < no_assembly_truth)
    assert 15 <= np.median(events) <= 60, np.median(events)  # the counts the issue names
    # 200 seeds: a binomial sd of 1.5 points at 95 %
    assert covered >= 0.90 and below <= 0.07, (covered, below, np.median(events))


def test_p_no_assembly_with_no_event_is_an_upper_bound():
    """No pair fails: the interval is [0, U], U the exact bound over min(N, M) units; with task
    poses (the population) over the N samples."""
    s = Workspace().sample(NOMINAL, 48, rng=3)
    r = study(s, 32, 4, scale=0.05)
    assert r.n_no_assembly == 0
    summary = r.summary()
    assert summary["p_no_assembly"] == 0.0
    assert summary["p_no_assembly_ci_low"] == 0.0
    assert summary["p_no_assembly_ci_high"] == pytest.approx(1 - 0.025 ** (1 / 32))
    task = study(s, 64, 4, scale=0.05, pose_variance=False).summary()
    assert task["p_no_assembly_ci_high"] == pytest.approx(1 - 0.025 ** (1 / 64))


def test_stop_schedule_doubles_from_the_minimum():
    assert stop_schedule(4000, 61)[0] == 61 * -(-STOP_MIN_SAMPLES // 61)
    assert stop_schedule(4000, 250) == [500, 1000, 2000, 4000]  # 250 < 256: the first check after the second batch
    assert stop_schedule(4000, 256) == [256, 512, 1024, 2048, 4000]
    assert stop_schedule(2048, 64) == [256, 512, 1024, 2048]
    assert stop_schedule(100, 1000) == [100]
    checks = stop_schedule(10_000, 7)
    assert all(b >= 2 * a for a, b in zip(checks[:-2], checks[1:-1])) and checks[-1] == 10_000


@pytest.fixture(scope="module")
def stop_reference():
    s = Workspace().sample(NOMINAL, 128, rng=31)
    return s, metrics(study(s, 16_384, 32, pose_variance=False))


def test_stopped_intervals_cover_including_the_earliest_stoppers(stop_reference):
    """40 seeds of a study run to +-3 % on position_p95 over one set of poses (the error samples
    the only source, so the target is reachable and the stop falls at different checks): the
    interval the study stops with covers the reference at least 87.5 % of the time, and the
    earliest-stopping quarter at least 80 % (a fixed 95 % interval read at every batch: 70-90 %);
    every interval of such a study is made at 1 - 0.05 / K."""
    poses, ref = stop_reference
    runs = [study(poses, 2048, 40_000 + seed, batch_size=64, stop_half_width=0.03, pose_variance=False) for seed in range(40)]
    assert {r.stop["level"] for r in runs} == {1 - 0.05 / 4} and all(r.stop["checks"] == 4 for r in runs)
    n = np.array([r.n_samples for r in runs])
    s = [r.summary() for r in runs]
    hit = np.array([x["position_p95_ci_low"] <= ref["position_p95"] <= x["position_p95_ci_high"] for x in s])
    assert all(r.stop["met"] for r in runs) and len(set(n)) >= 2, sorted(n)
    early = np.argsort(n, kind="stable")[:10]
    assert hit.mean() >= 0.875 and hit[early].mean() >= 0.8, (hit.mean(), hit[early].mean(), sorted(n))


def test_a_study_that_cannot_reach_its_precision_says_which_source_holds_it():
    """The pose part of a 32-pose workspace does not shrink with samples: the note says so."""
    s = Workspace().sample(NOMINAL, 32, rng=8)
    r = study(s, 512, 9, batch_size=128, stop_half_width=0.002)
    assert not r.stop["met"] and r.n_samples == 512
    note = [x for x in r.notes if "stop_half_width" in x]
    assert note and "pose sampling" in note[0] and "workspace.n_poses" in note[0], r.notes


def test_the_volume_interval_covers_and_pairs_on_common_candidates():
    """The volume (the box times the reached fraction of the candidates) over 64 seeds of 256
    poses: its interval (the jackknife over the candidate replicates) covers the volume of 2^17
    candidates and is as wide as the seeds' spread says; two designs on the same candidates
    differ with an interval narrower than either's (the shared candidates cancel)."""
    from ucr3core import Layout, jackknife_interval, paired_interval

    ws = Workspace()
    truth = ws.candidates(NOMINAL, 2**17, rng=99).volume
    est, lo, hi = [], [], []
    for seed in range(64):
        rows = volume_rows(ws.sample(NOMINAL, 256, rng=seed))
        a, b, _ = jackknife_interval(rows, Layout())
        est.append(rows[0])
        lo.append(a)
        hi.append(b)
    est, lo, hi = np.array(est), np.array(lo), np.array(hi)
    covered = np.mean((lo <= truth) & (truth <= hi))
    ratio = np.mean(hi - lo) / (2 * 1.96 * est.std(ddof=1))
    assert covered >= 0.87 and 0.75 <= ratio <= 1.35, (covered, ratio)
    a = ws.sample(NOMINAL, 256, rng=5)
    b = ws.candidates(Geometry(eta=1.6), a.n_candidates, rng=5)
    low, high, se = paired_interval(volume_rows(b), volume_rows(a), Layout())
    assert low <= b.volume - a.volume <= high
    assert high - low < 0.7 * min(np.ptp(jackknife_interval(volume_rows(s), Layout())[:2]) for s in (a, b))
    assert np.isnan(volume_rows(ws.grid(NOMINAL, 5, 5))).all()
