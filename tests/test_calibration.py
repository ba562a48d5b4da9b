import numpy as np
import pytest

from ucr3core import (
    PAPER_ERRORS,
    Geometry,
    Workspace,
    accuracy,
    calibrate,
    compensate,
    forward_kinematics,
    identifiability,
    identification_jacobian,
    inverse_kinematics,
    observability,
    pose_error,
    pose_error_matrix,
    select_poses,
    simulate_measurements,
)
from ucr3core.calibration.measurement import pose_error_magnitudes, structural_null_space
from ucr3core.mechanism.quaternions import quaternion_from_rotation_vector, quaternion_product

NOMINAL = Geometry.paper()
WS = Workspace(min_conditioning=0.15)


@pytest.fixture(scope="module")
def robot():
    """A true robot with errors uniform within the tolerances; fit and held-out poses."""
    rng = np.random.default_rng(42)
    true = NOMINAL.perturbed(NOMINAL.tolerances * rng.uniform(-1, 1, 23))
    fit = WS.sample(NOMINAL, 40, rng=1).lengths
    held = WS.sample(NOMINAL, 60, rng=2).lengths
    return true, fit, held


def test_pose_error_follows_eq25():
    rng = np.random.default_rng(0)
    model = WS.sample(NOMINAL, 10, rng=3).poses
    theta = 1e-3 * rng.standard_normal((10, 3))
    measured = model.copy()
    measured[:, :3] += 0.01 * rng.standard_normal((10, 3))
    measured[:, 3:] = quaternion_product(quaternion_from_rotation_vector(theta), model[:, 3:])
    dEW = pose_error_matrix(model, measured)
    np.testing.assert_allclose(dEW[:, 3], 0.0, atol=1e-15)  # the printed lower-right 1 is 0
    # position part: body-frame error; orientation part skew to first order (eq. 26)
    dS = pose_error(model, measured)
    np.testing.assert_allclose(dS[:, :3], measured[:, :3] - model[:, :3], atol=1e-12)
    np.testing.assert_allclose(dS[:, 3:], measured[:, 4:] - model[:, 4:], atol=1e-12)
    skew = dEW[:, :3, :3]
    np.testing.assert_allclose(skew + np.swapaxes(skew, 1, 2), 0, atol=3e-5)  # 2nd order: |theta|^2 ~ 1e-5


def test_identification_jacobian_against_finite_differences(robot):
    """d dE_S / d dE_R = -J_R at fixed measurements (eq. 27)."""
    true, fit, _ = robot
    lengths = fit[:5]
    measured, _ = simulate_measurements(true, lengths)
    model, _ = forward_kinematics(NOMINAL, lengths, measured, branch="any")
    J = identification_jacobian(NOMINAL, model)
    h = 1e-6
    cols = []
    for k in range(23):
        e = np.zeros(23)
        e[k] = h
        up = pose_error(forward_kinematics(NOMINAL.perturbed(e), lengths, measured, branch="any")[0], measured)
        dn = pose_error(forward_kinematics(NOMINAL.perturbed(-e), lengths, measured, branch="any")[0], measured)
        cols.append(-(up - dn).ravel() / (2 * h))
    np.testing.assert_allclose(J, np.stack(cols, axis=1), rtol=0, atol=1e-6 * np.abs(J).max())


@pytest.mark.parametrize("method, options", [("lm", {}), ("paper", {"tol": 1e-9})])
def test_noise_free_calibration_is_exact_on_held_out_poses(robot, method, options):
    true, fit, held = robot
    measured, ok = simulate_measurements(true, fit)
    held_measured, ok2 = simulate_measurements(true, held)
    assert ok.all() and ok2.all()
    result = calibrate(NOMINAL, fit, measured, method=method, validation=(held, held_measured), **options)
    assert result.converged, result.message
    before, after = result.validation["before"], result.validation["after"]
    assert before.rms_position > 0.1
    assert after.max_position < 1e-6 and after.max_orientation < 1e-6
    assert result.rank == 21 and result.notes
    # identifiable combinations are recovered, unidentifiable ones need not be
    N = structural_null_space()
    err = true.errors - result.dE
    np.testing.assert_allclose(err - N @ (N.T @ err), 0, atol=1e-6)


def test_noisy_calibration_meets_the_targets(robot):
    """Noise 0.01 mm and 1e-5 per quaternion component on the fitted poses."""
    true, fit, held = robot
    measured, _ = simulate_measurements(true, fit[:30], 0.01, 1e-5, rng=7)
    held_measured, _ = simulate_measurements(true, held)
    for method in ("lm", "map"):
        result = calibrate(NOMINAL, fit[:30], measured, method=method, validation=(held, held_measured))
        before, after = result.validation["before"], result.validation["after"]
        assert after.rms_position <= 0.01, method
        assert before.rms_position >= 30 * after.rms_position, method
        assert np.all(np.isfinite(result.standard_errors[[2, 3, 6, 7, 8]]))


def test_the_reduced_system_is_the_least_squares_problem_of_all_its_rows():
    """R, qtr of blocks of rows: the same |A x - r| for every x, hence the same normal equations."""
    from ucr3core.calibration.reduced import reduce_rows

    rng = np.random.default_rng(0)
    A, r = rng.standard_normal((1000, 23)), rng.standard_normal(1000)
    system = reduce_rows((A[lo : lo + 64], r[lo : lo + 64]) for lo in range(0, 1000, 64))  # 15 blocks and a short one
    assert system.rows == 1000 and system.R.shape == (24, 23)
    np.testing.assert_allclose(system.R.T @ system.R, A.T @ A, rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(system.R.T @ system.qtr, A.T @ r, rtol=1e-12, atol=1e-10)
    for x in rng.standard_normal((5, 23)):
        assert np.linalg.norm(system.R @ x - system.qtr) == pytest.approx(np.linalg.norm(A @ x - r), rel=1e-12)
    assert system.rss == pytest.approx(r @ r, rel=1e-12)


@pytest.mark.parametrize("method", ["lm", "map"])
def test_levenberg_marquardt_on_the_reduced_system_reaches_the_minimum_of_scipys(robot, method, monkeypatch):
    """The default solver of "lm" and "map" (blocks of poses, never the whole Jacobian) against
    solver="minpack" (scipy.optimize.least_squares(method="lm") on the whole Jacobian) on the
    same weighted problem: the same estimate to 1e-6 of each tolerance, the same cost to 1e-10."""
    from ucr3core.calibration import measurement as C

    monkeypatch.setattr(C, "JACOBIAN_CHUNK", 7)  # 40 poses: 5 blocks and a short one
    true, fit, _ = robot
    measured, _ = simulate_measurements(true, fit, 0.01, 1e-5, rng=7)
    ours = calibrate(NOMINAL, fit, measured, method=method)
    minpack = calibrate(NOMINAL, fit, measured, method=method, solver="minpack", step_tol=1e-12)
    assert ours.converged and minpack.converged, (ours.message, minpack.message)
    assert "step below" in ours.message and "xtol" in minpack.message  # two solvers indeed
    assert np.all(np.abs(ours.dE - minpack.dE) <= 1e-6 * NOMINAL.tolerances)
    w = 1 / np.repeat(C.DEFAULT_NOISE, 3)

    def cost(g):  # the weighted sum of squares each minimises (with the prior's rows for MAP)
        r = pose_error(forward_kinematics(g, fit, measured, branch="any")[0], measured) * w
        return float(np.sum(r**2)) + (float(np.sum((g.errors / NOMINAL.tolerances) ** 2)) if method == "map" else 0.0)

    assert cost(ours.geometry) == pytest.approx(cost(minpack.geometry), rel=1e-10)
    assert abs(ours.dE - true.errors).max() > 1e-4  # noise: the minimum is not the truth, the comparison means something


def test_damped_least_squares_never_holds_the_whole_jacobian(monkeypatch):
    """6,000 poses: the (36,000 x 23) Jacobian is 6.6 MB; "lm" allocates at most half of it
    at any moment (numpy's allocations, as tracemalloc sees them), in blocks of 64 poses."""
    import tracemalloc

    from ucr3core.calibration import measurement as C

    monkeypatch.setattr(C, "JACOBIAN_CHUNK", 64)
    rng = np.random.default_rng(5)
    true = NOMINAL.perturbed(NOMINAL.tolerances * rng.uniform(-1, 1, 23))
    lengths = WS.sample(NOMINAL, 6000, rng=6).lengths
    measured, _ = simulate_measurements(true, lengths, 0.01, 1e-5, rng=7)
    jacobian_bytes = 6 * len(lengths) * 23 * 8
    tracemalloc.start()
    try:
        result = calibrate(NOMINAL, lengths, measured, method="lm")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert result.converged and result.rank == 21
    assert peak < jacobian_bytes / 2, f"peak {peak / 1e6:.1f} MB, Jacobian {jacobian_bytes / 1e6:.1f} MB"


def test_standard_errors_match_the_spread_over_noise_draws(robot):
    true, fit, _ = robot
    ids = [2, 3, 6, 8]  # r1, a1_x, A1_x, A1_z: identifiable
    estimates, ses = [], []
    for seed in range(24):
        measured, _ = simulate_measurements(true, fit[:30], 0.01, 1e-5, rng=100 + seed)
        r = calibrate(NOMINAL, fit[:30], measured, method="lm")
        estimates.append(r.dE[ids])
        ses.append(r.standard_errors[ids])
    spread = np.std(estimates, axis=0, ddof=1)
    predicted = np.mean(ses, axis=0)
    # with 24 draws the sample std is within about +-40 % (3 sigma of 1/sqrt(2*23))
    np.testing.assert_allclose(spread / predicted, 1.0, atol=0.45)


def test_unidentifiable_directions_against_brute_force(robot):
    """Along the reported null combinations the poses do not change to first order."""
    _, fit, _ = robot
    ident = identifiability(NOMINAL, fit)
    assert ident.rank == 21 and len(ident.null_combinations) == 2
    assert len(ident.base_parameters) == 21 and ident.condition_number > 1
    base, _ = forward_kinematics(NOMINAL, fit)
    for k in range(2):
        v = ident.null_space[:, k]
        change = [np.abs(forward_kinematics(NOMINAL.perturbed(eps * v), fit, base)[0] - base).max() for eps in (0.05, 0.1)]
        assert max(change) < 1e-9  # exact symmetries: no change at all
    # any direction orthogonal to them does change the poses, at first order
    rng = np.random.default_rng(0)
    w = rng.standard_normal(23)
    w -= ident.null_space @ (ident.null_space.T @ w)
    w /= np.linalg.norm(w)
    moved = np.abs(forward_kinematics(NOMINAL.perturbed(0.05 * w), fit, base)[0] - base).max()
    assert moved > 1e-4
    # named combinations: L_OE with the three a_iz; L_m with radial platform shifts
    names = [set(c) for c in ident.null_combinations]
    assert {"L_OE", "a1_z", "a2_z", "a3_z"} in names
    assert any("L_m" in n and "a1_y" in n for n in names)


def test_paper_four_poses_rank_deficient_but_defined():
    from ucr3core.paper_tables import table3_lengths

    true = NOMINAL.perturbed(PAPER_ERRORS)
    lengths, guess = table3_lengths()
    measured, ok = simulate_measurements(true, lengths, guess=guess, branch="any")
    assert ok.all()
    result = calibrate(NOMINAL, lengths, measured, method="paper")
    assert result.converged and np.all(np.isfinite(result.dE))
    assert result.rank < 23 and "singular" in result.notes[0]
    assert result.history[-1]["residual_norm"] < 0.01
    improved = np.abs(true.errors - result.dE) < np.abs(true.errors)
    assert improved.sum() >= 15  # Fig. 5: most errors decrease


def test_sensitivity_scaling_changes_the_path_not_the_fixed_point(robot):
    true, fit, _ = robot
    measured, _ = simulate_measurements(true, fit[:20])
    a = calibrate(NOMINAL, fit[:20], measured, method="paper", tol=1e-10)
    b = calibrate(NOMINAL, fit[:20], measured, method="paper", tol=1e-10, sensitivity=False)
    assert a.history[0]["step_norm"] != pytest.approx(b.history[0]["step_norm"], rel=1e-6)
    pa, _ = forward_kinematics(a.geometry, fit, branch="any")
    pb, _ = forward_kinematics(b.geometry, fit, branch="any")
    np.testing.assert_allclose(pa, pb, rtol=0, atol=1e-8)


def test_map_keeps_unidentifiable_directions_at_the_prior(robot):
    true, fit, _ = robot
    measured, _ = simulate_measurements(true, fit[:30], 0.01, 1e-5, rng=3)
    result = calibrate(NOMINAL, fit[:30], measured, method="map")
    N = structural_null_space()
    # the prior (zero mean, Table 1 sigmas) decides the null component: the
    # MAP estimate minimises sum (dE_i / tol_i)^2 along those directions
    W = np.diag(1 / NOMINAL.tolerances**2)
    grad = N.T @ W @ result.dE
    np.testing.assert_allclose(grad, 0, atol=1e-3 * np.linalg.norm(W @ result.dE))
    assert np.all(np.isfinite(result.standard_errors))


def test_robust_loss_resists_an_outlier(robot):
    true, fit, held = robot
    measured, _ = simulate_measurements(true, fit[:30], 0.01, 1e-5, rng=5)
    measured[4, 0] += 5.0  # a 5 mm blunder
    held_measured, _ = simulate_measurements(true, held)
    plain = calibrate(NOMINAL, fit[:30], measured, method="lm", validation=(held, held_measured))
    robust = calibrate(NOMINAL, fit[:30], measured, method="lm", loss="soft_l1", validation=(held, held_measured))
    assert robust.validation["after"].rms_position < 0.5 * plain.validation["after"].rms_position


def test_history_records_each_iteration(robot):
    true, fit, _ = robot
    measured, _ = simulate_measurements(true, fit)
    r = calibrate(NOMINAL, fit, measured, method="paper", tol=1e-9)
    assert [h["iteration"] for h in r.history] == list(range(len(r.history)))
    norms = [h["residual_norm"] for h in r.history]
    assert norms[-1] < 1e-9 < norms[0]
    assert all(h["dE"].shape == (23,) and h["step"].shape == (23,) for h in r.history)
    np.testing.assert_allclose(r.history[1]["dE"], r.history[0]["dE"] + r.history[0]["step"])


def test_accuracy_counts_poses_that_do_not_assemble_and_leaves_them_out(robot):
    true, fit, _ = robot
    measured, _ = simulate_measurements(true, fit[:10])
    whole = accuracy(NOMINAL, fit[:10], measured)
    lengths = fit[:10].copy()
    lengths[3] = [1000.0, 300.0, 300.0]  # no assembly of the model reaches this
    report = accuracy(NOMINAL, lengths, measured)
    keep = np.arange(10) != 3
    expected = accuracy(NOMINAL, fit[:10][keep], measured[keep])
    assert (report.n_poses, report.n_failed, whole.n_failed) == (10, 1, 0)
    assert report.rms_position == pytest.approx(expected.rms_position, rel=1e-12) and np.isfinite(report.max_orientation)
    none = accuracy(NOMINAL, np.tile([1000.0, 300.0, 300.0], (2, 1)), measured[:2])
    assert none.n_failed == 2 and np.isnan(none.rms_position)
    assert report.as_dict("after_")["after_n_failed"] == 1


def test_compensation_reaches_the_targets(robot):
    """Commanding the corrected lengths on the true robot reaches the targets."""
    true, fit, _held = robot
    measured, _ = simulate_measurements(true, fit)
    result = calibrate(NOMINAL, fit, measured, method="lm")
    targets = WS.sample(NOMINAL, 25, rng=11).poses
    naive, _ = forward_kinematics(true, inverse_kinematics(NOMINAL, targets), targets)
    commands = compensate(result.geometry, targets, match="position")
    reached, ok = forward_kinematics(true, commands, targets, branch="any")
    assert ok.all()
    pos_naive = pose_error_magnitudes(naive, targets)[0]
    pos = pose_error_magnitudes(reached, targets)[0]
    assert pos_naive.max() > 0.1 and pos.max() < 1e-6
    # full-pose matching: as close as the true robot itself can get (3 DOF)
    best = forward_kinematics(true, compensate(true, targets), targets, branch="any")[0]
    got = forward_kinematics(true, compensate(result.geometry, targets), targets, branch="any")[0]
    np.testing.assert_allclose(got, best, rtol=0, atol=1e-6)
    assert compensate(result.geometry, targets.reshape(5, 5, 7)).shape == (5, 5, 3)


def test_pose_selection_beats_random_poses():
    pool = WS.sample(NOMINAL, 150, rng=4).lengths
    sel = select_poses(NOMINAL, pool, 8, index="O1", rng=0, n_random=10)
    assert len(set(sel.indices.tolist())) == 8
    assert sel.value > sel.random_values.max()
    obs = observability(NOMINAL, pool[sel.indices], sel.base_parameters)
    assert obs["O1"] == pytest.approx(sel.value, rel=1e-12)
    assert set(obs) == {"O1", "O2", "O3", "O4"} and all(v > 0 for v in obs.values())


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"method": "newton"}, "'method' parameter must be one of"),
        ({"jacobian": "5-point"}, "'jacobian' parameter"),
        ({"position_sigma": 0.0}, "'position_sigma' parameter must be positive"),
        ({"method": "map", "prior_sigma": np.ones(3)}, "'prior_sigma' argument must be 23 positive"),
    ],
)
def test_bad_arguments(robot, kwargs, message):
    true, fit, _ = robot
    measured, _ = simulate_measurements(true, fit[:6])
    with pytest.raises(ValueError, match=message):
        calibrate(NOMINAL, fit[:6], measured, **kwargs)


def test_mismatched_shapes(robot):
    true, fit, _ = robot
    measured, _ = simulate_measurements(true, fit[:6])
    with pytest.raises(ValueError, match="shapes \\(N, 3\\) and \\(N, 7\\)"):
        calibrate(NOMINAL, fit[:5], measured)
    with pytest.raises(ValueError, match="'measured_poses\\[\\.\\.\\., 3:7\\]' argument must hold unit quaternions"):
        bad = measured.copy()
        bad[0, 3] = 2.0
        calibrate(NOMINAL, fit[:6], bad)
