"""The pose of a perturbed robot is the one its motion from home reaches
(``forward_kinematics``, ``tolerance_study``): checked against an independent,
fine-stepped motion continuation written here with SciPy (its own residual,
rotations from ``scipy.spatial.transform``, finite-difference Jacobians, the sign
of det J checked at every step)."""

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ucr3core import FK_STATUS, Geometry, Workspace, forward_kinematics, inverse_kinematics, pose_from_tilt, tolerance_study
from ucr3core.mechanism.fk_constants import FK_NO_ASSEMBLY, HOME_LENGTH
from ucr3core.mechanism.kinematics import loop_state

ETAS = (1.0, 1.36, 2.0)
N_STEPS = 400


# --------------------------------------------------------------------------- the reference
def residual(x, A, a, u, t):
    """Six constraints of flat batches: x (n, 6) = (O', rotation vector), joints (n, 3, 3), targets (n, 3)."""
    D = Rotation.from_rotvec(x[:, 3:]).as_matrix()
    d = x[:, None, :3] + np.einsum("njk,nik->nij", D, a) - A
    return np.concatenate([np.linalg.norm(d, axis=-1) - t, np.einsum("nik,ik->ni", d, u)], axis=-1)


def fd_jacobian(x, A, a, u, t, h=1e-6):
    """Central differences of :func:`residual`, (n, 6, 6): the 12 shifted copies of the batch in one call."""
    n = len(x)
    shifts = h * np.eye(6)[:, None, :]  # (6 steps, 1, 6)
    X = np.concatenate([x + shifts, x - shifts]).reshape(12 * n, 6)
    r = residual(X, np.tile(A, (12, 1, 1)), np.tile(a, (12, 1, 1)), u, np.tile(t, (12, 1))).reshape(2, 6, n, 6)
    return np.moveaxis((r[0] - r[1]) / (2 * h), 0, -1)


def newton(x, args, iters=6):
    for _ in range(iters):
        J = fd_jacobian(x, *args)
        x = x - np.linalg.solve(J, residual(x, *args)[..., None])[..., 0]
    return x, np.max(np.abs(residual(x, *args)), axis=-1), np.linalg.det(fd_jacobian(x, *args))


def reference_motion(geometries, lengths, n_steps=N_STEPS):
    """For each (geometry, commanded lengths): the pose reached from its home pose
    along the straight length path, or None where a fold is met (det J changes
    sign or Newton fails, also with steps down to 1e-6 of the way)."""
    n = len(geometries)
    A = np.stack([g.base_joints for g in geometries])
    a = np.stack([g.platform_joints for g in geometries])
    dr = np.stack([g.length_offsets for g in geometries])
    u = geometries[0].axes
    home = np.full((n, 3), HOME_LENGTH)
    # the home pose: level guess, then Newton (well conditioned)
    z = np.sqrt(np.mean(home + dr, axis=1) ** 2 - (geometries[0].base_radius - geometries[0].platform_radius) ** 2)
    x = np.zeros((n, 6))
    x[:, 2] = z
    x, res, det0 = newton(x, (A, a, u, home + dr), 12)
    assert np.all(res < 1e-9) and np.all(det0 > 0)
    alive = np.ones(n, dtype=bool)
    for k in range(1, n_steps + 1):
        s = k / n_steps
        t = home + s * (lengths - home) + dr
        idx = np.flatnonzero(alive)
        xn, res, det = newton(x[idx], (A[idx], a[idx], u, t[idx]), 5)
        bad = ~((res < 1e-9) & (det > 0))
        for j in idx[bad]:  # fine steps for the ones in trouble
            ok, xj = _fine_step(x[j], A[j], a[j], u, home[j] + (k - 1) / n_steps * (lengths[j] - home[j]) + dr[j], lengths[j] - home[j], 1.0 / n_steps)
            if ok:
                x[j] = xj
            else:
                alive[j] = False
        good = idx[~bad]
        x[good] = xn[~bad]
    x, res, det = newton(x, (A, a, u, lengths + dr), 4)
    out = []
    for j in range(n):
        if not alive[j] or res[j] > 1e-10 or det[j] <= 0:
            out.append(None)
            continue
        D = Rotation.from_rotvec(x[j, 3:]).as_matrix()
        E = x[j, :3] + D[:, 2] * geometries[j].L_OE
        out.append(E)
    return out


def _fine_step(x, A, a, u, t0, dt, span, h_min=1e-6):
    """One coarse step of the reference, retried in halves: True and the new x when
    the span is crossed with converged Newton steps and det J > 0 at each."""
    s, h = 0.0, span / 2
    while s < span - 1e-15:
        h = min(h, span - s)
        xn, res, det = newton(x[None], (A[None], a[None], u, (t0 + (s + h) * dt)[None]), 6)
        if res[0] < 1e-9 and det[0] > 0:
            x, s, h = xn[0], s + h, 2 * h
        else:
            h /= 2
            if h < h_min * span:
                return False, x
    return True, x


# --------------------------------------------------------------------------- the pairs
def near_singular_poses(geometry, n, rng, fraction=(0.95, 1.0)):
    """Nominal poses whose tilt is within 5 % of the forward singularity along
    their direction (home side), at random heights and directions."""
    poses = []
    while len(poses) < n:
        z = rng.uniform(300, 400)
        phi = rng.uniform(0, 2 * np.pi)
        c, s = np.cos(phi), np.sin(phi)

        def det(r, z=z, c=c, s=s):
            return np.linalg.det(loop_state(geometry, pose_from_tilt(geometry, z, r * c, r * s)).jacobian)

        rs = np.linspace(0.0, 0.95, 96)
        signs = np.sign(det(rs))
        if signs[0] <= 0 or np.all(signs > 0):
            continue
        k = int(np.argmax(signs <= 0))
        lo, hi = rs[k - 1], rs[k]
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if det(mid) > 0 else (lo, mid)
        r = lo * rng.uniform(*fraction)
        poses.append(pose_from_tilt(geometry, z, r * c, r * s))
    return np.array(poses)


def pairs(eta, n, scale, rng, near=0.5):
    """``n`` (perturbed geometry, nominal pose, lengths): a share ``near`` of the
    poses within 5 % of the singular tilt, the others from the default workspace."""
    nominal = Geometry.paper(eta)
    n_near = int(near * n)
    poses = np.concatenate([near_singular_poses(nominal, n_near, rng), Workspace().sample(nominal, n - n_near, rng=rng).poses])
    geometries = [nominal.perturbed(scale * nominal.tolerances * rng.standard_normal(23)) for _ in range(n)]
    return nominal, geometries, poses, inverse_kinematics(nominal, poses)


def check_against_reference(eta, n, scale, seed):
    rng = np.random.default_rng(seed)
    nominal, geometries, poses, lengths = pairs(eta, n, scale, rng)
    ref = reference_motion(geometries, lengths)
    solved = 0
    worst = 0.0
    for g, pose, L, E in zip(geometries, poses, lengths, ref):
        got, ok, info = forward_kinematics(g, L, guess=pose, return_info=True)
        if E is None:
            assert not ok, f"accepted a pose the reference does not reach: {got}"
            assert info.status == FK_NO_ASSEMBLY, FK_STATUS[info.status]
            continue
        solved += 1
        assert ok, f"the reference reaches these lengths, forward_kinematics says: {info.reason}"
        worst = max(worst, float(np.max(np.abs(got[:3] - E))))
    assert worst < 1e-8, worst
    return solved, n - solved


@pytest.mark.parametrize("eta", ETAS)
@pytest.mark.parametrize("scale", [1.0, 3.0])
def test_home_aspect_equals_the_reference_motion_hardest(eta, scale):
    """A few dozen of the hardest pairs per (eta, scale): half within 5 % of the singular tilt."""
    solved, folds = check_against_reference(eta, 40, scale, seed=int(100 * eta + scale))
    assert solved > 0


@pytest.mark.slow
@pytest.mark.parametrize("eta", ETAS)
@pytest.mark.parametrize("scale", [1.0, 3.0])
def test_home_aspect_equals_the_reference_motion_20000(eta, scale):
    """3,400 pairs per (eta, scale), 20,400 in all."""
    check_against_reference(eta, 3400, scale, seed=int(1000 * eta + scale))


def test_the_study_gives_the_forward_kinematics_of_the_nominal_guess():
    """tolerance_study solves each (sample, pose) as forward_kinematics does from the
    nominal pose: the same pairs do not assemble, the same largest errors."""
    from ucr3core.uncertainty.distributions import errors_from_uniform, resolve_distributions

    rng = np.random.default_rng(3)
    nominal = Geometry.paper(1.36)
    poses = np.concatenate([near_singular_poses(nominal, 6, rng), Workspace().sample(nominal, 6, rng=rng).poses])
    lengths = inverse_kinematics(nominal, poses)
    n = 64
    st = tolerance_study(nominal, lengths, n, rng=5, scale=3.0, nominal_poses=poses, sobol_samples=0, sampling="random")
    assert st.n_solver_failures == 0 and st.n_no_assembly > 0
    study_rng = np.random.default_rng(5)
    study_rng.spawn(1)  # the study's Sobol stream
    dE = errors_from_uniform(study_rng.random((n, 23)), resolve_distributions("normal"), 3.0 * nominal.tolerances)
    no_assembly = np.zeros(len(poses))
    worst = np.zeros(len(poses))
    for e in dE:
        got, ok, info = forward_kinematics(nominal.perturbed(e), lengths, guess=poses, return_info=True)
        no_assembly += info.status == FK_NO_ASSEMBLY
        worst = np.maximum(worst, np.where(ok, np.linalg.norm(got[:, :3] - poses[:, :3], axis=1), 0.0))
    np.testing.assert_array_equal(st.p_no_assembly * n, no_assembly)
    np.testing.assert_allclose(st.position_error.per_pose["max"], worst, rtol=0, atol=1e-8)


def test_the_missed_case_is_solved():
    """eta = 1.0, errors of 3 tolerances, a tilt of 84.5 deg: the nominal pose lies past this
    robot's singularity; Newton from it lands on the other mode (what forward kinematics used
    to report as not assembling), while the motion from home reaches a pose 37 mm away."""
    from ucr3core.mechanism.fk_constants import FK_WRONG_BRANCH
    from ucr3core.mechanism.forward import newton
    from ucr3core.mechanism.kinematics import constraint_residuals, origin_from_pose

    nominal = Geometry.paper(1.0)
    # (z_E, q1, q2) of a Sobol workspace point (the 291st reachable one of seed 11 before issue 37)
    coords = np.array([[342.7078708074987, -0.15241829543336938, -0.6548769354588213]])
    ok, poses, all_lengths = Workspace().reachable(nominal, coords)
    assert ok[0]
    pose, lengths = poses[0], all_lengths[0]
    g = nominal.perturbed(3 * nominal.tolerances * np.random.default_rng(913350807).standard_normal(23))
    p, q = origin_from_pose(pose[None], g.L_OE)
    status = newton(g.base_joints, g.platform_joints, g.axes, (lengths + g.length_offsets)[None], p, q, 1e-11, 50, "numpy", True)[2]
    assert status[0] == FK_WRONG_BRANCH  # the old answer
    got, ok = forward_kinematics(g, lengths, guess=pose)
    assert ok
    assert np.max(np.abs(constraint_residuals(g, got, lengths))) < 1e-10
    assert np.linalg.det(loop_state(g, got).jacobian) > 0
    assert 30 < np.linalg.norm(got[:3] - pose[:3]) < 45
    (E,) = reference_motion([g], lengths[None])
    np.testing.assert_allclose(got[:3], E, rtol=0, atol=1e-8)


#: No accepted pose of a study lies farther from its nominal pose than this many
#: times the largest linear prediction |T_R dE| (position) of the study at that
#: pose (docs/kinematics.md). Over the 18 runs of experiments/tolerance_sweep.toml
#: the largest accepted error is at most 1.51 times the run's largest linear
#: prediction (test_every_run_of_the_sweep_stays_within_the_bound); the bound
#: leaves room for the second-order term at the singular edge.
LINEAR_BOUND = 4.0


def test_the_433_mm_run_accepts_no_distant_pose():
    """experiments/tolerance_sweep.toml, tolerances.scale = 2, geometry.eta = 1.36, seed 0:
    the chord iteration used to accept a pose 433 mm (162 deg) away at its workspace
    pose 2, sample 990. The same samples now give no pose beyond the bound, and that
    robot does not assemble there."""
    import pathlib

    from pipeline.config import load_campaign
    from pipeline.kinds.build import build_geometry, build_workspace
    from ucr3core import error_jacobian
    from ucr3core.uncertainty.distributions import errors_from_uniform, resolve_distributions

    config = pathlib.Path(__file__).parent.parent / "experiments" / "tolerance_sweep.toml"
    spec = next(s for s in load_campaign(config).runs() if s.params_dict == {"geometry.eta": 1.36, "tolerances.scale": 2.0} and s.seed == 0)
    cfg = spec.config
    geometry = build_geometry(cfg.geometry)
    stream = np.random.SeedSequence(list(spec.seed_entropy), spawn_key=(spec.point_index,))  # the run's stream then: independent streams
    _, study_rng = np.random.default_rng(stream).spawn(2)
    # its workspace pose 2 then, (z_E, q1, q2) (issue 37 changed the workspace sequence)
    coords = np.array([[391.7158417403698, -0.5756198387615288, 0.1948788444890962]] * 3)
    ok, poses, lengths = build_workspace(cfg.workspace).reachable(geometry.nominal(), coords)
    assert ok.all()
    sample = SimpleNamespace(poses=poses, lengths=lengths)
    rows = [2]
    st = tolerance_study(
        geometry,
        sample.lengths[rows],
        cfg.tolerance.n_samples,
        rng=study_rng,
        batch_size=cfg.tolerance.batch_size,
        scale=cfg.tolerances.scale,
        nominal_poses=sample.poses[rows],
        sobol_samples=0,
    )
    # the same samples, drawn again: the largest linear prediction of the study at this pose
    _, again = np.random.default_rng(np.random.SeedSequence(list(spec.seed_entropy), spawn_key=(spec.point_index,))).spawn(2)
    again = np.random.default_rng(again)
    again.spawn(1)
    dE = errors_from_uniform(again.random((cfg.tolerance.n_samples, 23)), resolve_distributions("normal"), 2.0 * geometry.tolerances)
    T = error_jacobian(geometry, sample.poses[rows])[0, :3]
    linear = np.linalg.norm(dE @ T.T, axis=1)
    assert st.position_error.workspace["max"] <= LINEAR_BOUND * linear.max()
    assert st.orientation_error.workspace["max"] < 10.0  # degrees, where 162 was accepted
    got, ok, info = forward_kinematics(geometry.perturbed(dE[990]), sample.lengths[2], guess=sample.poses[2], return_info=True)
    assert not ok and info.status == FK_NO_ASSEMBLY and 0.9 < info.s < 1.0
    assert st.n_no_assembly > 0 and st.n_solver_failures == 0


def test_every_pair_ends_in_one_cause():
    """Solved, does not assemble, beyond the stroke, or (never) a solver failure: the counts add up."""
    nominal = Geometry.paper(1.36)
    sample = Workspace().sample(nominal, 30, rng=4)
    lengths = sample.lengths.copy()
    stroke = (250.0, float(np.sort(lengths.max(axis=1))[-3]))  # the two longest poses leave the stroke
    st = tolerance_study(nominal, lengths, 200, rng=2, scale=3.0, nominal_poses=sample.poses, sobol_samples=0, stroke=stroke)
    outside = np.any(lengths > stroke[1], axis=1)
    assert outside.sum() == 2 and st.n_beyond_stroke == 2 * 200
    assert st.n_failed == st.n_no_assembly + st.n_beyond_stroke + st.n_solver_failures and st.n_solver_failures == 0
    np.testing.assert_array_equal(st.n_failed_per_pose[outside], 200)
    assert any("beyond the actuator stroke" in n for n in st.notes)
    assert FK_STATUS[5] == "beyond the actuator stroke" and "fold" in FK_STATUS[FK_NO_ASSEMBLY]


@pytest.mark.slow
def test_every_run_of_the_sweep_stays_within_the_bound(tmp_path):
    """All 18 runs of experiments/tolerance_sweep.toml: no accepted position error beyond
    LINEAR_BOUND times the run's largest linear prediction, no solver failure, and the
    orientation maxima of one family (the 162 deg outlier is gone)."""
    import pathlib

    import pandas as pd

    from pipeline.config import load_campaign
    from pipeline.execution.runner import run_campaign
    from pipeline.kinds.build import build_geometry, pose_set
    from ucr3core import error_jacobian
    from ucr3core.uncertainty.distributions import errors_from_uniform, resolve_distributions

    config = pathlib.Path(__file__).parent.parent / "experiments" / "tolerance_sweep.toml"
    assert run_campaign(config, logs_root=tmp_path, progress=False).ok
    table = pd.read_parquet(tmp_path / "tolerance_sweep" / "results.parquet").set_index("run_id")
    assert (table["n_solver_failures"] == 0).all() and table["orientation_max"].max() < 15.0
    ratios = []
    for spec in load_campaign(config).runs():
        cfg = spec.config
        g = build_geometry(cfg.geometry)
        sample_rng, study_rng = np.random.default_rng(spec.seed_sequence()).spawn(2)
        sample = pose_set(spec, g, sample_rng).sample
        replay = np.random.default_rng(study_rng)
        replay.spawn(1)
        dE = errors_from_uniform(replay.random((cfg.tolerance.n_samples, 23)), resolve_distributions("normal"), cfg.tolerances.scale * g.tolerances)
        linear = np.linalg.norm(np.einsum("mjk,bk->bmj", error_jacobian(g, sample.poses)[:, :3], dE), axis=-1).max()
        assert table.loc[spec.run_id, "position_max"] <= LINEAR_BOUND * linear, spec.params_dict
        ratios.append(table.loc[spec.run_id, "position_max"] / linear)
    print(f"largest accepted position error / largest linear prediction over the 18 runs: {max(ratios):.2f}")


def test_the_home_pose():
    """docs/kinematics.md: level, every commanded length at HOME_LENGTH (the middle of the
    default stroke), z_E = 544.50 mm at eta = 1.36, well conditioned (0.69)."""
    from ucr3core.mechanism.forward import home_pose
    from ucr3core.mechanism.workspace import inverse_condition

    g = Geometry.paper()
    home = home_pose(g)
    assert HOME_LENGTH == np.mean(Workspace().stroke)
    np.testing.assert_allclose(inverse_kinematics(g, home), HOME_LENGTH, rtol=0, atol=1e-9)
    np.testing.assert_allclose(home[3:], [1, 0, 0, 0], atol=1e-12)
    assert home[2] == pytest.approx(544.50, abs=0.005)
    assert inverse_condition(loop_state(g, home).jacobian, g.platform_radius) == pytest.approx(0.69, abs=0.005)
    assert inverse_condition(loop_state(g, home).jacobian, g.platform_radius) > 10 * Workspace().min_conditioning


def test_the_study_lanes_and_the_lone_solver_give_the_same_certified_roots():
    """study_grid solves the samples of a pose in lanes (the nominal pivots, first-order
    rotation updates); the lone solver (partial pivoting, ``study_grid_alone``) is the same
    iteration one pair at a time: the same status for every pair, the same roots to
    1e-9 mm, and those roots are the constraints' roots (Newton to the floor)."""
    from ucr3core.mechanism import _fk_numba
    from ucr3core.mechanism.error_model import error_jacobian
    from ucr3core.mechanism.fk_constants import CONTRACTION, FK_TOL, RATIO_CHANGE
    from ucr3core.mechanism.forward import signed_ratio
    from ucr3core.mechanism.kinematics import origin_from_pose, pose_from_origin
    from ucr3core.uncertainty.distributions import errors_from_uniform, resolve_distributions

    rng = np.random.default_rng(11)
    nominal = Geometry.paper(1.36)
    poses = np.concatenate([near_singular_poses(nominal, 5, rng), Workspace().sample(nominal, 15, rng=rng).poses])
    lengths = inverse_kinematics(nominal, poses)
    J = np.ascontiguousarray(loop_state(nominal, poses).jacobian)
    n = 2 * _fk_numba.LANES + 13  # full blocks of lanes and a short one
    dE = errors_from_uniform(rng.random((n, 23)), resolve_distributions("normal"), 2.0 * nominal.tolerances)
    A, a, dr, L = (np.ascontiguousarray(v) for v in nominal.joints_of(nominal.errors + dE))
    args = (A, a, nominal.axes, L, dr, lengths, poses, signed_ratio(J), np.ascontiguousarray(error_jacobian(nominal, poses)), dE)
    lanes, status = _fk_numba.study_grid(*args, _fk_numba.factor_jacobians(J)[1], FK_TOL, CONTRACTION, RATIO_CHANGE)
    alone, alone_status = _fk_numba.study_grid_alone(*args, FK_TOL, CONTRACTION, RATIO_CHANGE)
    certified = status == 0
    assert 0.5 < certified.mean() < 1.0 and np.any(status == -1) and np.any(status == -2)  # some pairs are left to the continuation
    np.testing.assert_array_equal(status, alone_status)
    np.testing.assert_allclose(lanes[certified][:, :3], alone[certified][:, :3], rtol=0, atol=1e-9)
    # the roots: Newton steps from the lanes' poses bring the residual to the floor and move them by under 1e-9 mm
    b, m = np.nonzero(certified)
    p, q = origin_from_pose(lanes[b, m], L[b][:, None])
    P, Q, _st, res, _it = _fk_numba.newton(A[b], a[b], np.broadcast_to(nominal.axes, (len(b), 3, 3)).copy(), lengths[m] + dr[b], p, q, 1e-14, 5, 0.0, False)
    assert np.max(res) < 4e-13  # the floor: a few ulps of lengths of 300-400 mm (an ulp is 5.7e-14 mm)
    np.testing.assert_allclose(lanes[b, m, :3], pose_from_origin(P, Q, L[b])[:, :3], rtol=0, atol=1e-9)
