"""The laser-tracker measurement model (``ucr3core.calibration.tracker``): target points on the platform in
the tracker's frame, identified with the structure, the registration and the target offsets."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ucr3core import Geometry, Workspace
from ucr3core.calibration.null_space import known_null_directions
from ucr3core.calibration.tracker import calibrate_tracker, register_tracker
from ucr3core.calibration.tracker_model import TrackerSetup, predict_target_points, rotation_from_vector, tracker_jacobian, tracker_parameter_names

OFFSETS = np.array([[30.0, 0.0, 10.0], [-15.0, 26.0, 10.0], [-15.0, -26.0, 10.0]])


def far_tracker(offsets=OFFSETS) -> TrackerSetup:
    """A tracker about 2 m away, turned by 30 degrees about a skew axis."""
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    names = tuple(f"T{k + 1}" for k in range(len(offsets)))
    return TrackerSetup(rotation_from_vector(np.radians(30) * axis), np.array([1800.0, -600.0, 400.0]), offsets, names)


def every_target(n_poses: int, n_targets: int):
    return np.repeat(np.arange(n_poses), n_targets), np.tile(np.arange(n_targets), n_poses)


def points_of(geometry, setup, lengths):
    """The extended parameters' function: target points (N, K, 3) of a geometry and a setup moved by (23 + 6 + 3K,)."""

    def f(d):
        return predict_target_points(geometry.perturbed(d[:23]), lengths, setup.stepped(d[23:]))[0]

    return f


@pytest.fixture(scope="module")
def case():
    rng = np.random.default_rng(0)
    true = Geometry.paper(1.36).perturbed(rng.normal(0, 0.05, 23))
    sample = Workspace().sample(true.nominal(), 8, rng=np.random.default_rng(1))
    return true, sample.lengths, far_tracker()


def finite_difference_jacobian(geometry, setup, lengths, h=1e-5):
    f = points_of(geometry, setup, lengths)
    P = 29 + 3 * setup.n_targets
    return np.stack([(f(h * e) - f(-h * e)) / (2 * h) for e in np.eye(P)], axis=-1)


def test_the_analytic_jacobian_is_the_finite_difference_one(case):
    true, lengths, setup = case
    _, poses, ok = predict_target_points(true, lengths, setup)
    assert ok.all()
    J = tracker_jacobian(true, poses, setup)
    fd = finite_difference_jacobian(true, setup, lengths)
    assert J.shape == (len(lengths), 3, 3, 38) and len(tracker_parameter_names(setup.targets)) == 38
    np.testing.assert_allclose(J, fd, atol=1e-6 * np.abs(fd).max())


def test_the_rank_and_null_space_are_those_of_the_finite_difference_jacobian(case):
    """Rank and null space of the column-normalised analytic Jacobian against the finite-difference
    one's SVD: rank 38 - 11 with 3 targets, the same null space (principal angles), and each of the
    11 named symmetries moves no target point (finite differences of the nonlinear model)."""
    from scipy.linalg import subspace_angles

    true, lengths, setup = case
    _, poses, _ = predict_target_points(true, lengths, setup)
    J = tracker_jacobian(true, poses, setup).reshape(-1, 38)
    fd = finite_difference_jacobian(true, setup, lengths).reshape(-1, 38)
    c = np.linalg.norm(fd, axis=0)

    def rank_null(A):
        _, s, Vt = np.linalg.svd(A / c)
        r = int(np.sum(s > 1e-7 * s[0]))
        return r, Vt[r:].T

    (r, N), (r_fd, N_fd) = rank_null(J), rank_null(fd)
    assert r == r_fd == 38 - 11
    assert np.max(subspace_angles(N, N_fd)) < 1e-4
    known = known_null_directions(true, setup)
    assert len(known) == 11
    f = points_of(true, setup, lengths)
    still = f(np.zeros(38))
    for name, v in known:  # a step of 1e-3 along a symmetry moves the points by its second order at most
        moved = np.abs(f(1e-3 * v / np.abs(v).max()) - still).max()
        assert moved < 1e-6, (name, moved)
    assert np.abs(f(1e-3 * np.eye(38)[2]) - still).max() > 1e-4  # while a length offset moves them at first order


def test_a_noise_free_round_trip_recovers_the_registration_offsets_and_identifiable_structure(case):
    """Simulate 60 poses x 3 targets from a true structure, registration (2 m, 30 degrees) and
    offsets; start from the nominal structure, offsets off by up to 1 mm and a rigid registration;
    what the symmetries leave alone is recovered to 1e-8 mm (1e-10 rad), and the calibration
    predicts held-out poses' target points to 1e-8 mm."""
    true, _, setup = case
    rng = np.random.default_rng(3)
    lengths = Workspace().sample(true.nominal(), 60, rng=np.random.default_rng(4)).lengths
    points, _, ok = predict_target_points(true, lengths, setup)
    pi, ti = every_target(len(lengths), 3)
    start = TrackerSetup(np.eye(3), np.zeros(3), setup.offsets + rng.uniform(-1, 1, setup.offsets.shape), setup.targets)
    start = register_tracker(true.nominal(), start, lengths, pi, ti, points[pi, ti])
    cal = calibrate_tracker(true.nominal(), start, lengths, pi, ti, points[pi, ti])
    assert cal.converged and cal.rank == 27 and cal.rms_before > 0.1 and cal.rms_after < 1e-9
    assert len(cal.null_combinations) == 11 and not any(c.startswith("other") for c in cal.null_combinations)
    assert any(c.startswith("base frame z: A1_z + A2_z + A3_z") for c in cal.null_combinations)
    # what the symmetries leave alone is recovered exactly: the registration's rotation (the base
    # frame's rigid motions are translations only), the limb length offsets, the base joints
    # relative to each other, and every target point at held-out poses
    np.testing.assert_allclose(cal.setup.rotation, setup.rotation, atol=1e-10)
    est, tru = cal.geometry.errors_by_name(), true.errors_by_name()
    for name in ("r1", "r2", "r3"):
        assert est[name] == pytest.approx(tru[name], abs=1e-8)
    for c in "xyz":
        for i, j in ((1, 2), (2, 3)):
            assert est[f"A{i}_{c}"] - est[f"A{j}_{c}"] == pytest.approx(tru[f"A{i}_{c}"] - tru[f"A{j}_{c}"], abs=1e-8)
    held = Workspace().sample(true.nominal(), 20, rng=np.random.default_rng(5)).lengths
    np.testing.assert_allclose(predict_target_points(cal.geometry, held, cal.setup)[0], predict_target_points(true, held, setup)[0], atol=1e-8)


def test_bad_observations_name_the_argument(case):
    true, lengths, setup = case
    pi, ti = every_target(len(lengths), 3)
    points = predict_target_points(true, lengths, setup)[0][pi, ti]
    with pytest.raises(ValueError, match="'points'"):
        calibrate_tracker(true.nominal(), setup, lengths, pi, ti, points[:-1])
    with pytest.raises(ValueError, match="index 8 poses and 3 targets"):
        calibrate_tracker(true.nominal(), setup, lengths, pi, ti + 1, points)
    with pytest.raises(ValueError, match="'sigma'"):
        calibrate_tracker(true.nominal(), setup, lengths, pi, ti, points, sigma=0.0)


# ------------------------------------------------------------------ the tracker file and the calibration kind
ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "experiments" / "tracker_calibration.toml"


def test_the_shipped_tracker_calibration_predicts_held_out_targets_at_the_noise_floor(tmp_path, capsys):
    """experiments/tracker_calibration.toml (100 poses x 3 targets, position only, 0.015 mm noise,
    registration and offsets unknown): the held-out target points' RMS distance after calibration
    is within 1.5x the noise floor (0.015 sqrt 3 mm), against far more for the nominal structure with
    the registration and the offsets fitted alone; the rank and what cannot be identified are said."""
    import pandas as pd

    from pipeline.cli import main

    logs = tmp_path / "logs"
    assert main(["run", str(SHIPPED), "--logs", str(logs), "--quiet"]) == 0
    row = pd.read_parquet(logs / "tracker_calibration" / "results.parquet").iloc[0]
    floor = 0.015 * np.sqrt(3)
    assert row["status"] == "complete" and row["converged"] and row["rank"] == 27 and row["trustworthy"]
    assert row["after_rms_position"] < 1.5 * floor and row["before_rms_position"] > 10 * row["after_rms_position"]
    assert row["n_targets"] == 3 and row["n_poses"] == 80 and row["n_validation"] == 20 and row["n_observations"] == 240
    assert 1900 < row["registration_distance_mm"] < 2100 and row["registration_angle_deg"] == pytest.approx(30, abs=0.05)
    assert "base frame z: A1_z + A2_z + A3_z" in row["notes"]
    capsys.readouterr()
    (run,) = (logs / "tracker_calibration").glob("tracker_calibration-*")
    assert main(["show", run.name, "--logs", str(logs)]) == 0
    assert "after_rms_position" in capsys.readouterr().out


def test_a_base_frame_calibration_keeps_its_run_identity():
    """The tracker keys are part of a run's identity only when set: a calibration without them
    hashes as before they existed (its runs stay complete)."""
    from pipeline.config.schema import identity_dict
    from pipeline.kinds.calibration import CalibrationConfig

    plain = identity_dict(CalibrationConfig())
    assert not {"frame", "targets", "position_sigma", "position_sigma_per_m"} & set(plain)
    assert identity_dict(CalibrationConfig(frame="tracker"))["frame"] == "tracker"


BAD_TRACKER = [
    ('frame = "tracker"\n', "calibration.measurements", "a tracker file"),
    ('frame = "tracker"\ntarget_tolerance = 0\nmeasurements = "FILE"\n[calibration.targets]\nT1 = [40, 0, 10]\n', "calibration.target_tolerance", "> 0"),
    ('frame = "tracker"\nmethod = "paper"\nmeasurements = "FILE"\n[calibration.targets]\nT1 = [40, 0, 10]\n', "calibration.targets", "none for 'T2', 'T3'"),
    ('method = "paper"\n[calibration.targets]\nT1 = [40, 0, 10]\n', "calibration.targets", "unless calibration.frame = 'tracker'"),
    ('method = "paper"\nloss = "huber"\n', "calibration.loss", "unless calibration.method = 'lm' or frame = 'tracker'"),
    ('method = "map"\nloss = "cauchy"\n', "calibration.loss", "the base frame's paper and map fits have no robust loss"),
    ('frame = "tracker"\nmethod = "lm"\nloss = "l2"\nmeasurements = "FILE"\n[calibration.targets]\nT1 = [40, 0, 10]\n', "calibration.loss", "one of"),
    (  # a target declared but never measured (issue 39: accepted, its offset a parameter nothing tells)
        'frame = "tracker"\nmethod = "paper"\nmeasurements = "FILE"\n[calibration.targets]\nT1 = [40, 0, 10]\nT2 = [-20, 34.6, 10]\n'
        "T3 = [-20, -34.6, 10]\nT9 = [0, 0, 10]\n",
        "calibration.targets.T9",
        "a target that",
    ),
    ('frame = "tracker"\nmethod = "paper"\nmeasurements = "FILE"\n[calibration.targets]\nT1 = [40, 0]\n', "calibration.targets.T1", "[x, y, z]"),
    (
        'frame = "tracker"\nmethod = "paper"\nmeasurements = "WIDE"\n[calibration.targets]\nT1 = [40, 0, 10]\n',
        "calibration.measurements",
        "missing column(s) ['pose', 'target', 'x', 'y', 'z']",
    ),
]


@pytest.mark.parametrize("extra, key, why", BAD_TRACKER)
def test_bad_tracker_configs_exit_2_naming_the_key(tmp_path, capsys, extra, key, why):
    from pipeline.cli import main

    wide = ROOT / "experiments" / "data" / "robot_measurements.csv"
    text = '[experiment]\nkind = "calibration"\n[calibration]\n' + extra.replace(
        "FILE", str(ROOT / "experiments" / "data" / "tracker_measurements.csv")
    ).replace("WIDE", str(wide))
    cfg = tmp_path / "t.toml"
    cfg.write_text(text)
    assert main(["run", str(cfg), "--logs", str(tmp_path / "logs"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"'{key}' must be" in err and why in err, err


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda f: f.assign(r1=f["r1"].where(f.index != 4, f["r1"] + 1)), "column 'r1' row 5 gives pose 'P0002' the length"),
        (lambda f: f.assign(target=f["target"].where(f.index != 1, "T1")), "rows 1 and 2 both measure target 'T1' at pose 'P0001'"),
        (lambda f: f.assign(pose=f["pose"].where(f.index != 2, "")), "column 'pose' row 3 is empty"),
        (lambda f: f.assign(x=f["x"].astype(object).where(f.index != 7, "abc")), "column 'x' row 8 must be a finite number"),
        (lambda f: f[f["pose"].isin(["P0001", "P0002", "P0003"])], "holds 3 distinct pose(s)"),
    ],
)
def test_a_tracker_file_that_cannot_be_used_is_refused_naming_row_and_column(tmp_path, edit, message):
    import pandas as pd

    from pipeline.io.measurements import MeasurementError, read_tracker_measurements

    frame = pd.read_csv(ROOT / "experiments" / "data" / "tracker_measurements.csv", keep_default_na=False)
    bad = tmp_path / "bad.csv"
    edit(frame).to_csv(bad, index=False)
    with pytest.raises(MeasurementError, match=__import__("re").escape(message)):
        read_tracker_measurements(bad)


def test_a_tracker_file_round_trips_through_csv_and_parquet(tmp_path):
    from pipeline.io.measurements import read_tracker_measurements, write_tracker_measurements

    data = read_tracker_measurements(ROOT / "experiments" / "data" / "tracker_measurements.csv")
    for name in ("t.csv", "t.parquet"):
        again = read_tracker_measurements(write_tracker_measurements(tmp_path / name, data))
        assert again.poses == data.poses and again.targets == data.targets
        np.testing.assert_array_equal(again.points, data.points)
        np.testing.assert_array_equal(again.lengths, data.lengths)
        np.testing.assert_array_equal(again.pose_index, data.pose_index)


@pytest.mark.parametrize("method", ["paper", "lm", "map"])
def test_every_method_calibrates_the_extended_model(method):
    """On the shipped tracker file (80 poses fitted, 20 held out): each method predicts the
    held-out target points within 1.5x the noise floor; the paper's and lm's standard errors
    are infinite along what cannot be identified, map's prior makes every one finite."""
    import json

    from pipeline.io.measurements import read_tracker_measurements

    data = read_tracker_measurements(ROOT / "experiments" / "data" / "tracker_measurements.csv")
    truth = json.loads((ROOT / "experiments" / "data" / "tracker_measurements.truth.json").read_text())
    nominal = Geometry.paper(1.36)
    fit = data.pose_index < 80
    pi, ti, points = data.pose_index[fit], data.target_index[fit], data.points[fit]
    offsets = np.array([truth["nominal_offsets_mm"][t] for t in data.targets])
    start = register_tracker(nominal, TrackerSetup.identity(offsets, data.targets), data.lengths[:80], pi, ti, points)
    cal = calibrate_tracker(nominal, start, data.lengths[:80], pi, ti, points, method=method)
    predicted = predict_target_points(cal.geometry, data.lengths, cal.setup)[0][data.pose_index[~fit], data.target_index[~fit]]
    held = np.sqrt(np.mean(np.sum((predicted - data.points[~fit]) ** 2, axis=1)))
    assert cal.converged and cal.rank == 27 and held < 1.5 * 0.015 * np.sqrt(3)
    assert np.isfinite(cal.standard_errors).all() == (method == "map")
    with pytest.raises(ValueError, match="'method'"):
        calibrate_tracker(nominal, start, data.lengths[:80], pi, ti, points, method="nope")


def _join_logs(tmp_path):
    """A tracker log and a controller log made from the shipped tracker file (100 poses 2 s
    apart, the tracker rows within 20 ms of their pose, two stray rows between poses), written
    to ``tmp_path``: ``(the source tracker data, the join's arguments but --out)``."""
    import pandas as pd

    from pipeline.io.measurements import read_tracker_measurements

    source = read_tracker_measurements(ROOT / "experiments" / "data" / "tracker_measurements.csv")
    rng = np.random.default_rng(0)
    pose_time = 2.0 * np.arange(len(source.lengths)) + rng.uniform(0, 0.1, len(source.lengths))
    controller = pd.DataFrame({"time": pose_time, "r1": source.lengths[:, 0], "r2": source.lengths[:, 1], "r3": source.lengths[:, 2]})
    controller["pose"] = list(source.poses)
    tracker = pd.DataFrame(
        {
            "time": pose_time[source.pose_index] + rng.uniform(-0.02, 0.02, len(source.points)),
            "target": np.asarray(source.targets)[source.target_index],
            "x": source.points[:, 0],
            "y": source.points[:, 1],
            "z": source.points[:, 2],
        }
    )
    stray = pd.DataFrame({"time": [1.0, 3.0], "target": ["T1", "T2"], "x": [0.0, 0.0], "y": [0.0, 0.0], "z": [0.0, 0.0]})  # between poses
    tracker = pd.concat([tracker, stray], ignore_index=True)
    tracker.to_csv(tmp_path / "tracker.csv", index=False)
    controller.to_csv(tmp_path / "controller.csv", index=False)
    return source, ["measurements", "join", str(tmp_path / "tracker.csv"), str(tmp_path / "controller.csv"), "--tolerance", "50ms"]


def test_measurements_join_matches_the_tracker_log_to_the_controller_log_by_time(tmp_path, capsys):
    """`ucr3 measurements join`: tracker rows within the tolerance of a controller row take its
    lengths; the file written is the tracker file it came from (the same poses, targets and
    points); rows with no match are left out, counted on stderr and listed in OUT.unmatched.csv."""
    import pandas as pd

    from pipeline.cli import main
    from pipeline.io.measurements import read_tracker_measurements

    source, join = _join_logs(tmp_path)
    out = tmp_path / "joined.csv"
    args = [*join, "--out", str(out)]
    assert main(args) == 0
    captured = capsys.readouterr()
    assert "300 of 302 tracker rows matched, 100 poses" in captured.out
    assert "2 tracker rows have no controller row within 50ms (rows 301, 302)" in captured.err
    joined = read_tracker_measurements(out)
    assert joined.targets == source.targets and sorted(joined.poses) == sorted(source.poses)
    order = {p: i for i, p in enumerate(source.poses)}
    key = lambda d: [(order[d.poses[p]], t) for p, t in zip(d.pose_index, d.target_index)]  # noqa: E731
    np.testing.assert_array_equal(joined.points[np.lexsort(np.array(key(joined)).T[::-1])], source.points[np.lexsort(np.array(key(source)).T[::-1])])
    assert len(pd.read_csv(tmp_path / "joined.unmatched.csv")) == 2
    assert main(args) == 0  # its own output it may replace
    capsys.readouterr()
    assert main([*args[:-1], str(tmp_path / "tracker.csv")]) == 2  # never an input
    assert "names an input" in capsys.readouterr().err
    assert main([*args[:4], "--tolerance", "soon", "--out", str(out)]) == 2
    assert "'--tolerance' option must be a duration" in capsys.readouterr().err


def _bytes(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


@pytest.mark.parametrize("spelling", ["j.unmatched.csv", "./j.unmatched.csv", "sub/../j.unmatched.csv", "link.csv"])
def test_a_join_never_writes_its_list_of_unmatched_rows_over_an_input(tmp_path, capsys, monkeypatch, spelling):
    """The tracker log named as OUT.unmatched.csv (however spelled, or through a link) is refused
    before anything is written (issue 39: the join replaced the tracker log by its 2 unmatched
    rows); so is a user's own file of that name, unless --force."""
    from pipeline.cli import main

    _, join = _join_logs(tmp_path)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sub").mkdir()
    (tmp_path / "tracker.csv").rename(tmp_path / "j.unmatched.csv")
    (tmp_path / "link.csv").symlink_to(tmp_path / "j.unmatched.csv")
    join[2] = spelling
    before = _bytes(tmp_path)
    capsys.readouterr()
    assert main([*join, "--out", "j.csv"]) == 2
    assert "names an input" in capsys.readouterr().err and _bytes(tmp_path) == before
    mine = tmp_path / "k.unmatched.csv"
    mine.write_text("my notes\n")
    (tmp_path / "tracker.csv").symlink_to(tmp_path / "j.unmatched.csv")
    join[2] = "tracker.csv"
    assert main([*join, "--out", "k.csv"]) == 2
    assert "did not write" in capsys.readouterr().err and mine.read_text() == "my notes\n" and not (tmp_path / "k.csv").exists()
    assert main([*join, "--out", "k.csv", "--force"]) == 0 and mine.read_text() != "my notes\n"


@pytest.mark.parametrize(
    "case, message",
    [
        ("three poses", "3 distinct pose"),
        ("no match", "has a controller row within 0.05 s"),
        ("probe norm", "q0"),
        ("xlsx", "'--out' option must name a .csv or .parquet file"),
        ("huge tolerance", "'--tolerance' option must be a positive duration of at most"),
        ("long tolerance", "'--tolerance' option must be a duration"),
    ],
)
def test_a_join_that_fails_its_checks_leaves_an_earlier_output_as_it_was(tmp_path, capsys, case, message):
    """Every check of a join, those of the joined rows included, comes before ``--out`` is
    replaced (issue 39: a controller log of 3 poses replaced a good earlier join by 10 lines)."""
    import pandas as pd

    from pipeline.cli import main

    _, join = _join_logs(tmp_path)
    out = tmp_path / "good.csv"
    assert main([*join, "--out", str(out)]) == 0
    before = _bytes(tmp_path)
    tracker, controller = pd.read_csv(tmp_path / "tracker.csv"), pd.read_csv(tmp_path / "controller.csv")
    if case == "three poses":
        controller.iloc[:3].to_csv(tmp_path / "controller.csv", index=False)
    elif case == "no match":
        controller.assign(time=controller["time"] + 1e6).to_csv(tmp_path / "controller.csv", index=False)
    elif case == "probe norm":
        tracker.assign(q0=2.0, q1=0.0, q2=0.0, q3=0.0).to_csv(tmp_path / "tracker.csv", index=False)
    before = _bytes(tmp_path)
    args = [*join, "--out", str(tmp_path / "good.xlsx" if case == "xlsx" else out)]
    if case == "huge tolerance":
        args[args.index("--tolerance") + 1] = "1e999"
    elif case == "long tolerance":
        args[args.index("--tolerance") + 1] = "1" * 60000
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and len(err) < 2000
    assert _bytes(tmp_path) == before


def test_identifiability_and_pose_selection_work_for_the_extended_model(case):
    """identifiability(..., setup=) gives the tracker model's rank (27 of 38 with 3 targets, 21 of
    32 with one, 30 of 41 when one of 3 is a probe), base parameters and null space (the 11 named
    symmetries lie in it); select_poses (..., setup=) picks 12 poses that identify all of it, with
    a better O1 than random sets."""
    from ucr3core import identifiability, observability, select_poses

    true, _, setup = case
    nominal = true.nominal()
    pool = Workspace().sample(nominal, 120, rng=np.random.default_rng(6)).lengths
    ide = identifiability(nominal, pool[:30], setup=setup)
    assert ide.rank == 27 and len(ide.base_parameters) == 27 and ide.null_space.shape == (38, 11)
    N, _ = np.linalg.qr(ide.null_space)
    for name, v in known_null_directions(nominal, setup):
        u = v / np.linalg.norm(v)
        assert np.linalg.norm(u - N @ (N.T @ u)) < 1e-6, name
    one = TrackerSetup(setup.rotation, setup.translation, setup.offsets[:1], setup.targets[:1])
    assert identifiability(nominal, pool[:30], setup=one).rank == 21
    sel = select_poses(nominal, pool, 12, setup=setup, rng=0, n_random=10)
    assert len(set(sel.indices.tolist())) == 12 and sel.value > np.median(sel.random_values) > 0
    assert identifiability(nominal, pool[sel.indices], setup=setup).rank == 27
    assert observability(nominal, pool[sel.indices], setup=setup)["O1"] > 0
    probe = probe_setup(setup)  # a probe's orientation rows: 3 more parameters, the same 11 symmetries
    ide = identifiability(nominal, pool[:30], setup=probe)
    assert ide.rank == 30 and ide.null_space.shape == (41, 11) and "T2_rz" in ide.base_parameters
    assert identifiability(nominal, pool[sel.indices], setup=probe).rank == 30
    sel_probe = select_poses(nominal, pool, 12, setup=probe, rng=0, n_random=10)
    assert sel_probe.value > np.median(sel_probe.random_values) > 0


# ------------------------------------------------------------------ 6-DOF probes
def probe_setup(setup=None):
    """The far tracker with its second target a 6-DOF probe, mounted turned 20 degrees."""
    setup = setup or far_tracker()
    mount = rotation_from_vector(np.radians(20) * np.array([0.6, 0.0, 0.8]))[None]
    return TrackerSetup(setup.rotation, setup.translation, setup.offsets, setup.targets, probes=("T2",), mounts=mount)


def orientations_of(geometry, setup, lengths):
    """The extended parameters' function: the probes' orientations (N, Kp, 3, 3)."""
    from ucr3core.calibration.tracker_model import probe_orientations

    def f(d):
        poses = predict_target_points(geometry.perturbed(d[:23]), lengths, setup.stepped(d[23:]))[1]
        return probe_orientations(poses, setup.stepped(d[23:]))

    return f


def test_a_probes_analytic_jacobian_is_the_finite_difference_one(case):
    """Position and orientation rows of a setup with a probe (P = 23 + 6 + 9 + 3 = 41) against
    central differences of the nonlinear model (orientation: the rotation vector of Q(d) Q(0)^T)."""
    from ucr3core.calibration.tracker_model import orientation_residual, probe_jacobian

    true, lengths, _ = case
    setup = probe_setup()
    _, poses, _ = predict_target_points(true, lengths, setup)
    assert setup.n_parameters == 41 and tracker_parameter_names(setup.targets, setup.probes)[-3:] == ("T2_rx", "T2_ry", "T2_rz")
    f, g = points_of(true, setup, lengths), orientations_of(true, setup, lengths)
    h, Q0 = 1e-5, g(np.zeros(41))
    fd = np.stack([(f(h * e) - f(-h * e)) / (2 * h) for e in np.eye(41)], axis=-1)
    fo = np.stack([(orientation_residual(g(h * e), Q0) - orientation_residual(g(-h * e), Q0)) / (2 * h) for e in np.eye(41)], axis=-1)
    np.testing.assert_allclose(tracker_jacobian(true, poses, setup), fd, atol=1e-6 * np.abs(fd).max())
    Jo = probe_jacobian(true, poses, setup)
    assert Jo.shape == (len(lengths), 1, 3, 41)
    np.testing.assert_allclose(Jo, fo, atol=1e-6 * np.abs(fo).max())


def test_a_probes_rank_and_symmetries_are_those_of_the_finite_difference_model(case):
    """With the probe's orientation rows: rank 41 - 11, the finite-difference rank too, and each
    of the 11 named symmetries (the platform's rotations now turn the mount back) moves neither
    a target point nor the probe's orientation."""
    from ucr3core.calibration.tracker_model import orientation_residual, probe_jacobian

    true, lengths, _ = case
    setup = probe_setup()
    _, poses, _ = predict_target_points(true, lengths, setup)
    J = np.concatenate([tracker_jacobian(true, poses, setup).reshape(-1, 41), 100 * probe_jacobian(true, poses, setup).reshape(-1, 41)])
    c = np.linalg.norm(J, axis=0)
    s = np.linalg.svd(J / c, compute_uv=False)
    assert int(np.sum(s > 1e-7 * s[0])) == 41 - 11
    f, g = points_of(true, setup, lengths), orientations_of(true, setup, lengths)
    p0, Q0 = f(np.zeros(41)), g(np.zeros(41))
    known = known_null_directions(true, setup)
    assert len(known) == 11
    for name, v in known:
        d = 1e-3 * v / np.abs(v).max()
        assert np.abs(f(d) - p0).max() < 1e-6 and np.abs(orientation_residual(g(d), Q0)).max() < 1e-8, name


def test_a_noise_free_round_trip_with_a_probe_recovers_its_mount(case):
    """60 poses, 3 targets of which one a probe; the mount starts at the mean of its readings, the
    offsets 1 mm off: the calibration fits positions and orientations exactly (1e-9 mm, 1e-9 deg),
    finds the registration's rotation and the mount that no symmetry moves to 1e-9 rad, and names
    the 11 symmetries with the mount in the platform's rotations."""
    from ucr3core import quaternion_from_matrix
    from ucr3core.calibration.tracker_model import probe_orientations

    true, _, far = case
    setup = probe_setup(far)
    lengths = Workspace().sample(true.nominal(), 60, rng=np.random.default_rng(4)).lengths
    points, poses, _ = predict_target_points(true, lengths, setup)
    pi, ti = every_target(len(lengths), 3)
    q = np.full((len(pi), 4), np.nan)
    probe = ti == 1
    q[probe] = quaternion_from_matrix(probe_orientations(poses, setup)[pi[probe], 0])
    rng = np.random.default_rng(3)
    guess = TrackerSetup(np.eye(3), np.zeros(3), setup.offsets + rng.uniform(-1, 1, (3, 3)), setup.targets, probes=("T2",), mounts=np.eye(3)[None])
    start = register_tracker(true.nominal(), guess, lengths, pi, ti, points[pi, ti], q)
    assert 0 < np.degrees(Rotation.from_matrix(start.mounts[0] @ setup.mounts[0].T).magnitude()) < 1  # the start is close, not exact
    cal = calibrate_tracker(true.nominal(), start, lengths, pi, ti, points[pi, ti], orientations=q)
    assert cal.converged and cal.rank == 41 - 11 and cal.rms_after < 1e-9 and cal.orientation_rms_after < 1e-9 < cal.orientation_rms_before
    assert len(cal.names) == 41 and len(cal.null_combinations) == 11 and not any(c.startswith("other") for c in cal.null_combinations)
    assert any(c.startswith("platform rotation z:") and "T2_rz" in c for c in cal.null_combinations)
    np.testing.assert_allclose(cal.setup.rotation, setup.rotation, atol=1e-10)
    # the platform frame's turn on the body is not identifiable; what is: the probe's orientation relative to the platform joints
    est_turn = Rotation.from_matrix(cal.setup.mounts[0] @ setup.mounts[0].T)
    assert np.degrees(est_turn.magnitude()) < 0.5
    held = Workspace().sample(true.nominal(), 20, rng=np.random.default_rng(5)).lengths
    _, p_cal, _ = predict_target_points(cal.geometry, held, cal.setup)
    _, p_true, _ = predict_target_points(true, held, setup)
    from ucr3core.calibration.tracker_model import orientation_residual

    assert np.abs(orientation_residual(probe_orientations(p_cal, cal.setup), probe_orientations(p_true, setup))).max() < 1e-9
    with pytest.raises(ValueError, match="'orientations' argument is needed"):
        calibrate_tracker(true.nominal(), start, lengths, pi, ti, points[pi, ti])
    bad = q.copy()
    bad[1] *= 1.1
    with pytest.raises(ValueError, match="'orientations' argument must hold unit quaternions .* at index 1$"):
        calibrate_tracker(true.nominal(), start, lengths, pi, ti, points[pi, ti], orientations=bad)


@pytest.fixture(scope="module")
def probe_file(tmp_path_factory):
    """100 poses x 3 targets, the last one a 6-DOF probe (0.01 deg of noise per axis)."""
    from pipeline.io.simulate import simulate_tracker_file

    return simulate_tracker_file(tmp_path_factory.mktemp("probe") / "probe.csv", n_probes=1)


def test_a_probe_file_calibrates_through_the_kind_at_both_noise_floors(tmp_path, probe_file):
    """The shipped config on a file with a 6-DOF probe: rank 30 of 41; the held-out target
    points within 1.5x the position floor, the probe's held-out orientations within 1.5x the
    angle floor (0.01 sqrt 3 deg), against far more before (nominal structure, the registration,
    offsets and mount fitted alone)."""
    import pandas as pd

    from pipeline.cli import main

    cfg = tmp_path / "probe.toml"
    cfg.write_text(SHIPPED.read_text().replace('measurements = "data/tracker_measurements.csv"', f'measurements = "{probe_file}"'))
    assert main(["run", str(cfg), "--logs", str(tmp_path / "logs"), "--quiet"]) == 0
    row = pd.read_parquet(tmp_path / "logs" / "probe" / "results.parquet").iloc[0]
    assert row["status"] == "complete" and row["converged"] and row["rank"] == 30 and row["trustworthy"] and row["n_probes"] == 1
    assert row["after_rms_position"] < 1.5 * 0.015 * np.sqrt(3) and row["before_rms_position"] > 10 * row["after_rms_position"]
    assert row["after_rms_orientation"] < 1.5 * 0.01 * np.sqrt(3) and row["before_rms_orientation"] > 5 * row["after_rms_orientation"]
    assert "T3_rz" in row["notes"]  # the platform's rotations turn the probe's mount back


def test_a_probe_file_round_trips_and_bad_orientations_are_refused_naming_the_row(tmp_path, probe_file):
    import pandas as pd

    from pipeline.io.measurements import MeasurementError, read_tracker_measurements, write_tracker_measurements

    data = read_tracker_measurements(probe_file)
    assert data.probes == ("T3",) and np.isnan(data.orientations[data.target_index != 2]).all()
    for name in ("t.csv", "t.parquet"):
        again = read_tracker_measurements(write_tracker_measurements(tmp_path / name, data))
        assert again.probes == data.probes
        np.testing.assert_allclose(again.orientations, data.orientations, rtol=0, atol=1e-15)  # renormalised on reading
    frame = pd.read_csv(probe_file, keep_default_na=False)
    edits = [  # row 3 is T3's at the first pose, row 1 T1's
        (lambda f: f.assign(q1=f["q1"].astype(object).where(f.index != 2, "")), "row 3 gives ['q0', 'q2', 'q3'] but not ['q1']"),
        (lambda f: f.assign(**{c: f[c].astype(object).where(f.index != 5, "") for c in ("q0", "q1", "q2", "q3")}), "row 6 gives target 'T3' no orientation"),
        (lambda f: f.assign(q0=f["q0"].astype(object).where(f.index != 2, 2.0)), "row 3 has a non-unit quaternion"),
        (lambda f: f.assign(q2=f["q2"].astype(object).where(f.index != 2, "abc")), "column 'q2' row 3 must be a finite number or empty"),
        (lambda f: f.drop(columns="q3"), "not ['q3']; give all of q0..q3"),
    ]
    for edit, message in edits:
        edit(frame).to_csv(tmp_path / "bad.csv", index=False)
        with pytest.raises(MeasurementError, match=__import__("re").escape(message)):
            read_tracker_measurements(tmp_path / "bad.csv")


def test_measurements_join_keeps_a_probes_orientations(tmp_path, probe_file):
    """A tracker log with a 6-DOF probe's q0..q3 (empty on the other targets' rows): the joined
    file has the same probe and the same orientations."""
    import pandas as pd

    from pipeline.io.join import join_logs
    from pipeline.io.measurements import read_tracker_measurements

    source = read_tracker_measurements(probe_file)
    pose_time = 2.0 * np.arange(len(source.lengths))
    pd.DataFrame({"time": pose_time, **{c: source.lengths[:, i] for i, c in enumerate(("r1", "r2", "r3"))}}).to_csv(tmp_path / "c.csv", index=False)
    log = pd.DataFrame({"time": pose_time[source.pose_index] + 0.01, "target": np.asarray(source.targets)[source.target_index]})
    for i, c in enumerate("xyz"):
        log[c] = source.points[:, i]
    for i, c in enumerate(("q0", "q1", "q2", "q3")):
        log[c] = source.orientations[:, i]
    log.to_csv(tmp_path / "t.csv", index=False)
    report = join_logs(tmp_path / "t.csv", tmp_path / "c.csv", tmp_path / "joined.csv", 0.05)
    joined = read_tracker_measurements(report.out)
    assert joined.probes == ("T3",) and report.n_matched == len(source.points)
    np.testing.assert_allclose(joined.orientations, source.orientations, rtol=0, atol=1e-15)


@pytest.mark.parametrize("loss", ["huber", "soft_l1", "cauchy", "arctan"])
def test_the_robust_losses_are_scipys(loss):
    """rho, rho' and rho'' of :func:`robust_loss` against scipy's own (private) implementations,
    which ``least_squares`` uses on the base frame's fit."""
    from scipy.optimize._lsq.least_squares import IMPLEMENTED_LOSSES

    from ucr3core.calibration.robust import robust_loss

    z = np.array([0.0, 0.3, 0.999, 1.0, 1.001, 4.0, 250.0])
    theirs = np.empty((3, len(z)))
    IMPLEMENTED_LOSSES[loss](z, theirs, cost_only=False)
    np.testing.assert_allclose(np.stack(robust_loss(z, loss)), theirs, rtol=1e-14, atol=1e-15)
    with pytest.raises(ValueError, match="'loss'"):
        robust_loss(z, "l1")


def _shipped_fit(moved_mm: float = 0.0):
    """The shipped tracker file's first 80 poses (one observation, row 18, moved by ``moved_mm``
    along x) with its registered start, and the held-out RMS distance of a calibration."""
    import json

    from pipeline.io.measurements import read_tracker_measurements

    data = read_tracker_measurements(ROOT / "experiments" / "data" / "tracker_measurements.csv")
    truth = json.loads((ROOT / "experiments" / "data" / "tracker_measurements.truth.json").read_text())
    nominal = Geometry.paper(1.36)
    fit = data.pose_index < 80
    pi, ti, points = data.pose_index[fit], data.target_index[fit], data.points[fit].copy()
    points[17, 0] += moved_mm
    offsets = np.array([truth["nominal_offsets_mm"][t] for t in data.targets])
    start = register_tracker(nominal, TrackerSetup.identity(offsets, data.targets), data.lengths[:80], pi, ti, points)

    def calibrated(**options):
        cal = calibrate_tracker(nominal, start, data.lengths[:80], pi, ti, points, sigma=0.015, **options)
        predicted = predict_target_points(cal.geometry, data.lengths, cal.setup)[0][data.pose_index[~fit], data.target_index[~fit]]
        return cal, float(np.sqrt(np.mean(np.sum((predicted - data.points[~fit]) ** 2, axis=1))))

    return calibrated


@pytest.mark.parametrize("method", ["paper", "lm", "map"])
def test_a_robust_loss_resists_an_outlier_on_the_tracker_path(method):
    """One of 240 observations moved by 5 mm (issue 40, item 3): the least-squares fit is pulled
    off (held-out RMS distance more than 1.3 x the clean data's), each robust loss holds it within
    1.05 x; on the clean data a robust loss moves it by less than 5 %; every fit converges."""
    clean, moved = _shipped_fit(), _shipped_fit(5.0)
    _, reference = clean()
    plain, pulled = moved()
    assert plain.converged and pulled > 1.3 * reference
    for loss in ("huber", "soft_l1", "cauchy"):
        cal, held = moved(method=method, loss=loss, max_iter=60)
        assert cal.converged and held < 1.05 * reference, (loss, held, reference)
        assert cal.rank == plain.rank and np.isfinite(cal.rms_after)
        cal, held = clean(method=method, loss=loss, max_iter=60)
        assert cal.converged and abs(held - reference) < 0.05 * reference, (loss, held, reference)
    with pytest.raises(ValueError, match="'loss'"):
        moved(method=method, loss="l2")


def test_an_undamped_first_step_that_leaves_the_mechanism_is_halved(tmp_path):
    """A simulated tracker file (128 poses, seed 104) whose first full Gauss-Newton step from the
    rigid registration leaves the mechanism at a few poses near the workspace's edge (the paper's
    and map's fits raised there): the step is halved; the paper's method ends at lm's fit (to
    1e-6 mm), map (with its prior) within 1 % of it."""
    import json

    from pipeline.io.measurements import read_tracker_measurements
    from pipeline.io.simulate import simulate_tracker_file

    path = simulate_tracker_file(tmp_path / "t.csv", 128, seed=104)
    data = read_tracker_measurements(path)
    truth = json.loads(path.with_name("t.truth.json").read_text())
    nominal = Geometry.paper(1.36)
    offsets = np.array([truth["nominal_offsets_mm"][t] for t in data.targets])
    args = (data.lengths, data.pose_index, data.target_index, data.points)
    start = register_tracker(nominal, TrackerSetup.identity(offsets, data.targets), *args)
    from ucr3core.calibration.reduced import truncated_lstsq
    from ucr3core.calibration.tracker import tracker_system

    system = tracker_system(nominal, data.lengths, start, *args[1:], np.full(len(data.points), 0.015))[0]
    step = truncated_lstsq(system.R, system.qtr)[0]  # the full first step
    _, _, ok = predict_target_points(nominal.perturbed(step[:23]), data.lengths, start.stepped(step[23:]))
    assert 0 < np.count_nonzero(~ok) < 10  # leaves the mechanism at a few poses
    lm = calibrate_tracker(nominal, start, *args, sigma=0.015, method="lm")
    for method in ("paper", "map"):
        cal = calibrate_tracker(nominal, start, *args, sigma=0.015, method=method)
        assert cal.converged and abs(cal.rms_after - lm.rms_after) < (1e-6 if method == "paper" else 0.01 * lm.rms_after), (method, cal.rms_after)
