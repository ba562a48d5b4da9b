import numpy as np
import pytest

from ucr3core import PARAM_NAMES, Geometry, Workspace, allocate_tolerances, tolerance_study
from ucr3core.uncertainty.distributions import TRUNCATION, errors_from_uniform, resolve_tolerances

NOMINAL = Geometry.paper()
IDX = {n: i for i, n in enumerate(PARAM_NAMES)}


@pytest.fixture(scope="module")
def sample():
    return Workspace(min_conditioning=0.15).sample(NOMINAL, 60, rng=0)


def test_monte_carlo_matches_the_linear_model_at_small_tolerances(sample):
    """Tolerances / 100: within 4 standard errors per pose, workspace ratio 1 within 3/sqrt(2N)."""
    n = 4000
    st = tolerance_study(NOMINAL, sample.lengths, n, rng=1, scale=0.01, nominal_poses=sample.poses, sobol_samples=0)
    assert st.n_failed == 0 and st.n_samples == n
    rel_se = 1 / np.sqrt(2 * n)
    for m in (0, 7, 19, 33, 59):  # a handful of poses
        np.testing.assert_array_less(np.abs(st.std[m] / st.linear_std[m] - 1), 4 * rel_se)
    np.testing.assert_array_less(np.abs(st.mean_ratio - 1), 3 * rel_se)
    # the reported interval agrees with the standard error of a normal sample
    np.testing.assert_allclose(st.std_se / st.std, rel_se, rtol=0.15)
    assert np.all(st.ratio_ci[..., 0] < st.ratio) and np.all(st.ratio < st.ratio_ci[..., 1])


def test_same_seed_same_numbers_whatever_the_batch_size(sample):
    kwargs = {"rng": 7, "nominal_poses": sample.poses, "sobol_samples": 0}
    a = tolerance_study(NOMINAL, sample.lengths, 300, batch_size=300, **kwargs)
    b = tolerance_study(NOMINAL, sample.lengths, 300, batch_size=37, **kwargs)
    np.testing.assert_allclose(a.std, b.std, rtol=1e-12)
    np.testing.assert_allclose(a.mean, b.mean, rtol=1e-9, atol=1e-15)
    for key in ("p50", "p95", "p99", "max"):
        assert a.position_error.workspace[key] == b.position_error.workspace[key]
        np.testing.assert_array_equal(a.position_error.per_pose[key], b.position_error.per_pose[key])
    assert a.n_failed == b.n_failed and len(b.history) == 9


def test_same_numbers_whatever_the_number_of_threads(sample):
    kwargs = {"rng": 7, "nominal_poses": sample.poses, "sobol_samples": 0}
    from ucr3core import set_threads

    before = set_threads(1)
    try:
        a = tolerance_study(NOMINAL, sample.lengths, 200, **kwargs)
        set_threads(3)  # more threads than cores: chunks in any order
        b = tolerance_study(NOMINAL, sample.lengths, 200, **kwargs)
    finally:
        set_threads(before)
    np.testing.assert_array_equal(a.std, b.std)
    assert a.position_error.workspace == b.position_error.workspace


def test_compiled_and_numpy_paths_agree(sample):
    kwargs = {"rng": 3, "nominal_poses": sample.poses[:10], "sobol_samples": 0}
    a = tolerance_study(NOMINAL, sample.lengths[:10], 40, backend="numba", **kwargs)
    b = tolerance_study(NOMINAL, sample.lengths[:10], 40, backend="numpy", **kwargs)
    np.testing.assert_allclose(a.std, b.std, rtol=1e-8)
    np.testing.assert_allclose(a.position_error.per_pose["max"], b.position_error.per_pose["max"], rtol=1e-8)


def test_zero_tolerance_has_zero_importance(sample):
    st = tolerance_study(
        NOMINAL,
        sample.lengths[:20],
        256,
        rng=2,
        overrides={"A1_z": 0.0},
        nominal_poses=sample.poses[:20],
        sobol_samples=64,
        sobol_poses=8,
    )
    imp = st.importance.to_frame().loc["A1_z"]
    assert imp["variance_share"] == 0 and imp["sobol_first"] == 0 and imp["sobol_total"] == 0
    assert imp["paper"] > 0  # the paper's percentage is a property of the geometry alone
    assert st.tolerances[IDX["A1_z"]] == 0 and st.sigma[IDX["A1_z"]] == 0
    shares = st.importance.variance_share
    assert shares.shape == (23,) and shares.sum() == pytest.approx(1.0)


def test_sobol_indices_against_the_variance_share(sample):
    """Nearly linear (tolerances / 10): first- and total-order Sobol indices of the
    position error equal the linear variance share within their intervals."""
    st = tolerance_study(NOMINAL, sample.lengths, 16, rng=4, scale=0.1, nominal_poses=sample.poses, sobol_samples=512, sobol_poses=16)
    for name in ("L_m", "r1", "A1_z", "a1_y"):
        imp = st.importance.to_frame().loc[name]
        lo, hi = imp["sobol_total_low"], imp["sobol_total_high"]
        share = imp["variance_share"]
        assert lo - 0.02 < share < hi + 0.02, (name, imp)
        assert abs(imp["sobol_first"] - share) < 0.1


def test_distributions():
    u = np.random.default_rng(0).random((200000, 23))
    tol = np.full(23, 0.1)
    for kind, std in (("normal", 0.1), ("uniform", 0.1 / np.sqrt(3))):
        e = errors_from_uniform(u, (kind,) * 23, tol)
        np.testing.assert_allclose(e.std(axis=0), std, rtol=0.01)
    e = errors_from_uniform(u, ("truncnorm",) * 23, tol)
    assert np.abs(e).max() <= TRUNCATION * 0.1
    assert np.abs(errors_from_uniform(u, ("uniform",) * 23, tol)).max() <= 0.1


def test_a_study_stops_at_its_precision_and_records_it(sample):
    """Issue 21, part 6, and issue 37's stopping rule: with the poses as the population (a task),
    the interval narrows with the samples and the study stops at the first check of its schedule
    (doubling from 256 samples) whose interval meets the target; the recorded interval meets it
    and no check before did, though batches between checks may have; every interval of the study
    is at 1 - 0.05 / K for its K checks. With the poses a sample, their part of the interval does
    not shrink with more samples: a target below it is not met, and the study says so."""
    from ucr3core.uncertainty.montecarlo import relative_half_width, stop_schedule

    common = dict(rng=5, batch_size=100, nominal_poses=sample.poses, sobol_samples=0, stop_metric="position_p95")
    st = tolerance_study(NOMINAL, sample.lengths, 5000, stop_half_width=0.03, pose_variance=False, **common)
    checks = stop_schedule(5000, 100)
    assert checks == [300, 600, 1200, 2400, 4800, 5000] and st.stop["checks"] == len(checks) and st.stop["level"] == 1 - 0.05 / 6
    assert st.stopped_early and st.n_samples in checks and st.stop["met"]
    reached = {h["n_samples"]: relative_half_width(h, "position_p95") for h in st.history}
    assert reached[st.n_samples] <= 0.03 and st.stop["reached"] == reached[st.n_samples]
    assert all(reached[c] > 0.03 for c in checks if c < st.n_samples) and st.n_samples > checks[1]
    assert [h["n_samples"] for h in st.history] == list(range(100, st.n_samples + 1, 100))
    lo, hi = st.history[-1]["position_p95_ci_low"], st.history[-1]["position_p95_ci_high"]
    assert (hi - lo) / 2 <= 0.03 * st.history[-1]["position_p95"]
    sampled = tolerance_study(NOMINAL, sample.lengths, 600, stop_half_width=0.03, **common)
    assert not sampled.stopped_early and not sampled.stop["met"] and sampled.n_samples == 600 and sampled.stop["reached"] > 0.03
    assert any("stop_half_width" in n for n in sampled.notes)


def test_failures_are_counted_not_averaged():
    """Large errors near the singular boundary: some perturbed poses do not assemble."""
    ws = Workspace(min_conditioning=0.05).sample(NOMINAL, 40, rng=8)
    st = tolerance_study(NOMINAL, ws.lengths, 200, rng=1, scale=5.0, nominal_poses=ws.poses, sobol_samples=0)
    assert st.n_failed > 0 and st.n_failed == st.n_failed_per_pose.sum()
    assert np.all(np.isfinite(st.std)) and np.isfinite(st.position_error.workspace["max"])
    assert st.notes and "do not assemble" in st.notes[0] and "conditional on assembly" in st.notes[0]
    assert st.n_failed == st.n_no_assembly + st.n_solver_failures and st.n_solver_failures == 0
    np.testing.assert_allclose(st.p_no_assembly, st.n_failed_per_pose / st.n_samples)


def test_allocated_tolerances_meet_the_target_in_a_fresh_run(sample):
    alloc = allocate_tolerances(NOMINAL, sample.lengths, 0.5, "p95", nominal_poses=sample.poses, verify_samples=1000, rng=0)
    assert alloc.meets_target and alloc.verified_value <= 0.5
    fresh = tolerance_study(NOMINAL, sample.lengths, 2000, alloc.tolerances, rng=12345, nominal_poses=sample.poses, sobol_samples=0)
    assert fresh.position_error.workspace["p95"] <= 0.5
    # tighter than Table 1 where the target demands it, and the cost is reported
    table1 = tolerance_study(NOMINAL, sample.lengths, 500, rng=1, nominal_poses=sample.poses, sobol_samples=0)
    assert table1.position_error.workspace["p95"] > 0.5
    assert alloc.cost > alloc.reference_cost == pytest.approx(23.0)
    assert [row["parameter"] for row in alloc.table] == list(PARAM_NAMES)
    # an RMS target is met exactly by the linear model (closed form)
    rms = allocate_tolerances(NOMINAL, sample.lengths, 0.3, "rms", nominal_poses=sample.poses, verify_samples=0)
    assert rms.linear_value == pytest.approx(0.3 * 0.98, rel=1e-6)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"n_samples": 1}, "'n_samples' parameter must be an integer >= 2"),
        ({"distribution": "cauchy"}, "'distribution' argument must be one of"),
        ({"distribution": {"r9": "normal"}}, "unknown parameter names"),
        ({"scale": -1}, "'scale' parameter must be a non-negative number"),
        ({"overrides": {"A9_z": 0.1}}, "unknown parameter names \\['A9_z'\\]"),
        ({"batch_size": 0}, "'batch_size' parameter must be a positive integer"),
        ({"sobol_samples": 100}, "'sobol_samples' parameter must be 0 or a power of 2"),
        ({"stop_half_width": 2.0}, "'stop_half_width' parameter must be in \\(0, 1\\)"),
        ({"stop_metric": "position_max"}, "'stop_metric' parameter must be one of"),
        ({"pose_ids": [0, 1]}, "'pose_ids' argument must hold 3 non-negative integers"),
    ],
)
def test_bad_input(sample, kwargs, message):
    args = {"n_samples": 10, **kwargs}
    with pytest.raises(ValueError, match=message):
        tolerance_study(NOMINAL, sample.lengths[:3], args.pop("n_samples"), **args)


def test_resolve_tolerances():
    tol = resolve_tolerances(NOMINAL, scale=2.0, overrides={"r1": 0.01})
    assert tol[IDX["r1"]] == 0.01 and tol[IDX["L_OE"]] == pytest.approx(0.2)
