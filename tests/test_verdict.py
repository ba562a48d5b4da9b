"""A calibration's verdict comes from its predicted accuracy where the robot will work (issue 40,
item 1): poses from a small region fit to the noise floor and still leave the robot millimetres
off over the workspace, and the verdict says so; good data stay trustworthy."""

import json
import pathlib

import numpy as np
import pandas as pd
import pytest

from pipeline.cli import main
from pipeline.tracking.rrd import read_rrd_column
from ucr3core import Geometry, Workspace, calibrate, forward_kinematics, predict_accuracy, simulate_measurements

ROOT = pathlib.Path(__file__).resolve().parent.parent


def _small_region(n=120, seed=3):
    """A robot built to Table 1 tolerances measured (0.01 mm, 1e-5) at the ``n`` poses of a large
    workspace sample nearest to one of them in (z_E, q1, q2): ``(true, lengths, measured)``."""
    nominal = Geometry.paper(1.36)
    true = nominal.perturbed(nominal.tolerances * np.random.default_rng(seed).uniform(-1, 1, 23))
    big = Workspace().sample(nominal, 20000, rng=seed + 1)
    x = big.poses[:, [2, 4, 5]]
    x = (x - x.mean(0)) / x.std(0)
    near = np.argsort(np.linalg.norm(x - x[0], axis=1))[:n]
    measured, ok = simulate_measurements(true, big.lengths[near], 0.01, 1e-5, rng=np.random.default_rng(seed + 2), guess=big.poses[near])
    assert ok.all()
    return true, big.lengths[near], measured


def test_the_prediction_covers_the_error_on_fresh_workspace_poses():
    """On the small region the prediction is large, and the error on fresh workspace poses (the
    truth known) lies below about twice it; on poses spread over the workspace both are small."""
    true, lengths, measured = _small_region()
    nominal = Geometry.paper(1.36)
    fresh = Workspace().sample(nominal, 512, rng=9)
    truth, _ = forward_kinematics(true, fresh.lengths, fresh.poses)
    for method in ("paper", "lm", "map"):
        result = calibrate(nominal, lengths, measured, method=method)
        poses, ok = forward_kinematics(result.geometry, fresh.lengths, fresh.poses)
        predicted = predict_accuracy(result.geometry, result.covariance, poses[ok], result.dE - nominal.errors)
        actual = np.sqrt(np.mean(np.sum((poses[ok, :3] - truth[ok, :3]) ** 2, axis=1)))
        assert result.fit.rms_position < 0.03 and predicted.rms_position > 0.1 and actual < 3 * predicted.rms_position, method
    spread = Workspace().sample(nominal, 120, rng=5)
    measured, _ = simulate_measurements(true, spread.lengths, 0.01, 1e-5, rng=np.random.default_rng(6), guess=spread.poses)
    result = calibrate(nominal, spread.lengths, measured, method="lm")
    poses, ok = forward_kinematics(result.geometry, fresh.lengths, fresh.poses)
    predicted = predict_accuracy(result.geometry, result.covariance, poses[ok], result.dE - nominal.errors)
    actual = np.sqrt(np.mean(np.sum((poses[ok, :3] - truth[ok, :3]) ** 2, axis=1)))
    assert predicted.rms_position < 0.01 and actual < 0.01 and predicted.correction_rms_position > 100 * predicted.rms_position


@pytest.mark.parametrize("method", ["paper", "lm", "map"])
def test_a_calibration_from_a_small_region_is_not_trustworthy_with_the_reason(tmp_path, capsys, method):
    """Every method ends NOT TRUSTWORTHY on the small region, first line and notes, with the
    predicted workspace error and the poses' coverage; ucr3 calibrate exits 1 (issue 40: map ended
    trustworthy = true, worse than not calibrating)."""
    _, lengths, measured = _small_region()
    frame = pd.DataFrame(np.column_stack([lengths, measured]), columns=["r1", "r2", "r3", "x_E", "y_E", "z_E", "q0", "q1", "q2", "q3"])
    path = tmp_path / "region.csv"
    frame.to_csv(path, index=False, float_format="%.17g")
    capsys.readouterr()
    assert main(["calibrate", str(path), "--method", method, "--logs", str(tmp_path / "logs")]) == 1
    out = capsys.readouterr().out
    first = out.splitlines()[0]
    assert first.startswith("NOT TRUSTWORTHY") and "over the workspace the calibrated robot is predicted to be off by" in out
    assert "predicted over the workspace (" in out and "cover" in out
    (rrd,) = (tmp_path / "logs").glob("calibrate_region/*/run.rrd")  # the recording's final view opens with the verdict
    (_, (notes,)), *_ = read_rrd_column(rrd, "/notes", "TextDocument:text")
    assert notes.startswith("**Verdict: NOT TRUSTWORTHY**") and "\n- over the workspace the calibrated robot is predicted to be off by" in notes
    if method == "paper":  # its errors wander far beyond the tolerances: the pose set named as the cause, not the data (issue 40, item 2)
        assert "far beyond the tolerances but not determined by these poses" in out and "cannot be told apart by these poses (correlation" in out
        assert "wrong units" not in out


def test_good_data_stay_trustworthy(tmp_path, capsys):
    """The shipped measurement file: the prediction is a fraction of the noise floor and the
    verdict trustworthy (exit 0), for each method."""
    data = ROOT / "experiments" / "data" / "robot_measurements.csv"
    for method in ("paper", "lm", "map"):
        capsys.readouterr()
        assert main(["calibrate", str(data), "--method", method, "--logs", str(tmp_path / method)]) == 0, capsys.readouterr().out
        out = capsys.readouterr().out
        assert not out.startswith("NOT TRUSTWORTHY") and "predicted over the workspace" in out
        (rrd,) = (tmp_path / method).glob("calibrate_robot_measurements/*/run.rrd")
        assert read_rrd_column(rrd, "/notes", "TextDocument:text")[0][1][0].startswith("**Verdict: TRUSTWORTHY**: predicted over the workspace")


@pytest.mark.parametrize("experiment", ["robot_calibration", "tracker_calibration"])
def test_a_calibration_exports_the_calibrated_robot_and_it_round_trips(tmp_path, capsys, experiment):
    """``ucr3 show RUN --export DIR`` of a calibration run (issue 40, item 5; it exited 2): the
    calibrated geometry file loads back to the run's identified errors exactly and reproduces the
    run's figures from the exported files alone (the fit residual; a tracker run's held-out
    target points, with its exported registration and target offsets); parameters.csv holds
    them with their standard errors and those of their identifiable parts; compensation.csv's
    corrected commands reach its targets; ``ucr3 show`` prints the parameters; a second export
    replaces the first, a user's file of those names is refused."""
    import json

    from pipeline.io.measurements import load_geometry

    logs, out = tmp_path / "logs", tmp_path / "out"
    assert main(["run", str(ROOT / "experiments" / f"{experiment}.toml"), "--logs", str(logs), "--quiet"]) == 0
    (run,) = (logs / experiment).glob(f"{experiment}-*")
    capsys.readouterr()
    assert main(["show", run.name, "--logs", str(logs), "--export", str(out)]) == 0
    shown = capsys.readouterr().out
    assert "identified parameters" in shown and "wrote" in shown
    with np.load(run / "arrays.npz") as f:
        dE, lengths = f["dE"], f["lengths"]
    geometry = load_geometry(out / "calibrated.geometry.json")
    np.testing.assert_array_equal(geometry.errors, dE)
    table = pd.read_csv(out / "parameters.csv")
    np.testing.assert_array_equal(table["identified_mm"].to_numpy(), dE)
    assert np.isfinite(table["identifiable_part_standard_error_mm"]).all()  # every parameter's identifiable part has one
    identified = table["standard_error_mm"].notna()
    np.testing.assert_allclose(table["identifiable_part_standard_error_mm"][identified], table["standard_error_mm"][identified], rtol=1e-9)
    metrics = json.loads((run / "result.json").read_text())["metrics"]
    if experiment == "tracker_calibration":  # the run's held-out prediction, from the exported files alone
        from pipeline.io.measurements import read_tracker_measurements
        from ucr3core import TrackerSetup, matrix_from_quaternion, predict_target_points, split_holdout

        reg = json.loads((out / "registration.json").read_text())
        with np.load(run / "arrays.npz") as f:
            np.testing.assert_allclose(np.array(reg["registration"]["matrix"])[:3, 3], f["registration_translation"], rtol=0, atol=1e-12)
        assert sorted(reg["target_offsets_mm"]) == ["T1", "T2", "T3"]
        assert len(reg["standard_errors_of_identifiable_parts"]["target_offsets_mm"]["T1"]) == 3
        data = read_tracker_measurements(ROOT / "experiments" / "data" / "tracker_measurements.csv")
        setup = TrackerSetup(
            matrix_from_quaternion(np.array(reg["registration"]["quaternion_q0_q3"])),
            np.array(reg["registration"]["translation_mm"]),
            np.array([reg["target_offsets_mm"][t] for t in data.targets]),
            data.targets,
        )
        held = ~np.isin(data.pose_index, split_holdout(100, 0.2, 0)[0])
        predicted = predict_target_points(geometry, data.lengths, setup)[0][data.pose_index[held], data.target_index[held]]
        rms = np.sqrt(np.mean(np.sum((predicted - data.points[held]) ** 2, axis=1)))
        assert rms == pytest.approx(metrics["after_rms_position"], rel=1e-6)
    else:  # the run's fit residual, from the exported geometry alone
        with np.load(run / "arrays.npz") as f:
            measured = f["measured"]
        poses, ok = forward_kinematics(geometry, lengths, measured)
        assert ok.all()
        rms = np.sqrt(np.mean(np.sum((poses[:, :3] - measured[:, :3]) ** 2, axis=1)))
        assert rms == pytest.approx(metrics["fit_rms_position"], rel=1e-6)
    compensation = pd.read_csv(out / "compensation.csv")  # over the run's workspace: the corrected commands reach the targets
    assert len(compensation) == 512 and compensation["corrected_error_mm"].max() < 1e-6
    assert compensation["uncorrected_error_mm"].median() > 100 * compensation["corrected_error_mm"].max()
    assert main(["show", run.name, "--logs", str(logs), "--export", str(out)]) == 0  # its own export again
    (out / "parameters.csv").write_text("my own table\n")
    assert main(["show", run.name, "--logs", str(logs), "--export", str(out)]) == 2
    assert "did not write" in capsys.readouterr().err and (out / "parameters.csv").read_text() == "my own table\n"


def test_ucr3_calibrate_takes_a_tracker_file(tmp_path, capsys):
    """``ucr3 calibrate TRACKER_FILE`` (issue 40, item 5: it refused the file): without the targets'
    offsets it exits 2 naming ``--targets`` and the file's targets; with them it calibrates the
    structure, the registration and the offsets (trustworthy on the shipped file, held-out error
    within 1.5 x the noise floor), writes the geometry and the registration beside it, and names
    both; ``--targets`` on a base-frame file exits 2."""
    from pipeline.io.measurements import load_geometry

    data = ROOT / "experiments" / "data" / "tracker_measurements.csv"
    logs = tmp_path / "logs"
    capsys.readouterr()
    assert main(["calibrate", str(data), "--logs", str(logs)]) == 2
    err = capsys.readouterr().err
    assert "is a tracker file (targets T1, T2, T3)" in err and "--targets T1=X,Y,Z" in err
    targets = ["--targets", "T1=40,0,10", "--targets", "T2=-20,34.641,10", "--targets", "T3=-20,-34.641,10"]
    assert main(["calibrate", str(data), "--logs", str(logs), *targets]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith("tracker calibration: converged") and "identified parameters" in printed and "registration (base to tracker)" in printed
    folder = logs / "calibrate_tracker_measurements"
    geometry, registration = folder / "tracker_measurements.geometry.json", folder / "tracker_measurements.registration.json"
    assert f"wrote {geometry}" in printed and f"wrote {registration}" in printed
    (run,) = folder.glob("calibrate_tracker_measurements-*")
    metrics = json.loads((run / "result.json").read_text())["metrics"]
    assert metrics["trustworthy"] and metrics["after_rms_position"] < 1.5 * 0.015 * np.sqrt(3)
    with np.load(run / "arrays.npz") as f:
        np.testing.assert_array_equal(load_geometry(geometry).errors, f["dE"])
        np.testing.assert_array_equal(json.loads(registration.read_text())["registration"]["translation_mm"], f["registration_translation"])
    assert main(["calibrate", str(data), "--logs", str(logs), *targets]) == 0  # its own files again
    base = ROOT / "experiments" / "data" / "robot_measurements.csv"
    assert main(["calibrate", str(base), "--logs", str(logs), "--targets", "T1=1,2,3"]) == 2
    assert "apply to a tracker file" in capsys.readouterr().err


def test_measurements_plan_beats_random_poses_and_its_poses_calibrate(tmp_path, capsys):
    """``ucr3 measurements plan CONFIG --poses 12``: the planned poses' predicted workspace error
    is at most 0.7 x that of 12 random poses of the same workspace (issue 40, item 4); the file
    holds reachable poses whose simulated measurement calibrates trustworthy; an existing file
    that is no plan is refused, a plan replaced."""
    out = tmp_path / "plan.csv"
    args = ["measurements", "plan", str(ROOT / "experiments" / "robot_calibration.toml"), "--poses", "12", "--out", str(out)]
    capsys.readouterr()
    assert main(args) == 0
    printed = capsys.readouterr().out
    ratio = float(printed.rsplit("(ratio ", 1)[1].split(")")[0])
    assert ratio <= 0.7, printed
    plan = pd.read_csv(out)
    nominal = Geometry.paper(1.36)
    lengths = plan[["r1", "r2", "r3"]].to_numpy()
    poses, ok = forward_kinematics(nominal, lengths)
    assert ok.all() and len(plan) == 12
    np.testing.assert_allclose(poses, plan[["x_E", "y_E", "z_E", "q0", "q1", "q2", "q3"]].to_numpy(), atol=1e-6)
    true = nominal.perturbed(nominal.tolerances * np.random.default_rng(1).uniform(-1, 1, 23))
    measured, ok = simulate_measurements(true, lengths, 0.01, 1e-5, rng=np.random.default_rng(2), guess=poses)
    frame = pd.DataFrame(np.column_stack([lengths, measured]), columns=["r1", "r2", "r3", "x_E", "y_E", "z_E", "q0", "q1", "q2", "q3"])
    frame.to_csv(tmp_path / "measured.csv", index=False, float_format="%.17g")
    assert main(["calibrate", str(tmp_path / "measured.csv"), "--holdout", "0", "--logs", str(tmp_path / "logs")]) == 0, capsys.readouterr().out
    assert main(args) == 0  # its own plan again
    out.write_text("r1,r2\n1,2\n")
    assert main(args) == 2 and "did not write" in capsys.readouterr().err
    data = ROOT / "experiments" / "data" / "robot_measurements.csv"  # a file the config names is an input: never replaced, --force or not
    before = data.read_bytes()
    assert main([*args[:-1], str(data), "--force"]) == 2 and "names an input" in capsys.readouterr().err and data.read_bytes() == before


def test_a_tracker_plan_beats_random_poses_and_its_poses_calibrate(tmp_path, capsys):
    """``ucr3 measurements plan`` of a tracker calibration (``frame = "tracker"``; it was refused):
    20 poses for the targets' points, predicted at most 0.7 x the target-point error of 20
    random poses; a tracker file simulated at those poses (a robot built to Table 1
    tolerances, the tracker 2 m away, 0.015 mm) calibrates trustworthy through the same config."""
    from pipeline.io.measurements import TrackerData, write_tracker_measurements
    from ucr3core import TrackerSetup, predict_target_points, rotation_from_vector

    config = ROOT / "experiments" / "tracker_calibration.toml"
    out = tmp_path / "plan.csv"
    capsys.readouterr()
    assert main(["measurements", "plan", str(config), "--poses", "20", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "error of the target points (T1, T2, T3" in printed and float(printed.rsplit("(ratio ", 1)[1].split(")")[0]) <= 0.7, printed
    plan = pd.read_csv(out)
    nominal = Geometry.paper(1.36)
    rng = np.random.default_rng(4)
    true = nominal.perturbed(nominal.tolerances * rng.uniform(-1, 1, 23))
    offsets = np.array([[40.0, 0.0, 10.0], [-20.0, 34.641, 10.0], [-20.0, -34.641, 10.0]]) + rng.uniform(-1, 1, (3, 3))
    setup = TrackerSetup(rotation_from_vector(np.array([0.2, -0.3, 0.4])), np.array([1500.0, -900.0, 800.0]), offsets, ("T1", "T2", "T3"))
    lengths = plan[["r1", "r2", "r3"]].to_numpy()
    points, _, ok = predict_target_points(true, lengths, setup, guess=plan[["x_E", "y_E", "z_E", "q0", "q1", "q2", "q3"]].to_numpy())
    assert ok.all()
    pi, ti = np.repeat(np.arange(20), 3), np.tile(np.arange(3), 20)
    data = TrackerData(lengths, tuple(plan["pose"]), setup.targets, pi, ti, points[pi, ti] + rng.normal(0, 0.015, (60, 3)), (), None)
    write_tracker_measurements(tmp_path / "measured.csv", data)
    text = config.read_text().replace('measurements = "data/tracker_measurements.csv"', f'measurements = "{tmp_path / "measured.csv"}"')
    (tmp_path / "c.toml").write_text(text.replace("holdout = 0.2", "holdout = 0.0").replace("[experiment]\n", '[experiment]\nname = "t"\n'))
    assert main(["run", str(tmp_path / "c.toml"), "--logs", str(tmp_path / "logs"), "--quiet"]) == 0
    row = pd.read_parquet(tmp_path / "logs" / "t" / "results.parquet").iloc[0]
    assert row["trustworthy"] and row["n_poses"] == 20, row["notes"]


def test_an_outlier_is_named_and_dropped_by_the_outlier_rule(tmp_path, capsys):
    """One pose of the shipped file moved by 2 mm (issue 40, item 3): without the rule the fit is
    pulled off (its RMS residual several times the floor); with calibration.outlier_threshold = 5
    the pose is dropped by its file row, counted, and the fit is back at the floor."""
    frame = pd.read_csv(ROOT / "experiments" / "data" / "robot_measurements.csv")
    frame.loc[7, "z_E"] += 2.0  # file row 8
    data = tmp_path / "m.csv"
    frame.to_csv(data, index=False, float_format="%.17g")
    base = f'[experiment]\nname = "out"\nkind = "calibration"\n[calibration]\nmeasurements = "{data}"\nholdout = 0.0\n'
    results = {}
    for rule in ("", "outlier_threshold = 5.0\n"):
        cfg = tmp_path / f"c{bool(rule)}.toml"
        cfg.write_text(base + rule)
        logs = tmp_path / f"logs{bool(rule)}"
        assert main(["run", str(cfg), "--logs", str(logs), "--quiet"]) in (0, 1)
        results[rule] = pd.read_parquet(logs / "out" / "results.parquet").iloc[0]
    plain, ruled = results[""], results["outlier_threshold = 5.0\n"]
    assert plain["n_outliers"] == 0 and plain["fit_rms_position"] > 3 * ruled["fit_rms_position"]
    assert ruled["n_outliers"] == 1 and "rows 8 of" in ruled["notes"] and ruled["fit_rms_position"] < 0.02
    run = next((tmp_path / "logsTrue" / "out").glob("out-*"))
    with np.load(run / "arrays.npz") as f:
        assert f["outlier_rows"].tolist() == [8]
    table = pd.read_csv(run / "outliers.csv")  # beside the run, recorded in its result
    assert table["row"].tolist() == [8] and table["residual_mm"].iloc[0] == pytest.approx(2.0, abs=0.1) and table["robust_sd"].iloc[0] > 5
    assert "outliers.csv" in json.loads((run / "result.json").read_text())["files"]
    assert not list((tmp_path / "logsFalse" / "out").glob("out-*/outliers.csv"))  # none dropped: no table


def test_the_tracker_path_takes_a_robust_loss_and_the_outlier_rule(tmp_path):
    """The shipped tracker file with one fitted observation moved 5 mm (issue 40, item 3): the
    plain fit's held-out error is pulled off; ``loss = "huber"`` (with lm, and with the paper's
    method) and ``outlier_threshold = 5`` each bring it back to within 1.05 x the clean data's;
    the rule names its file row (notes, ``n_outliers``, ``outliers.csv``) and drops nothing else."""
    from ucr3core import split_holdout

    shipped = ROOT / "experiments" / "tracker_calibration.toml"
    frame = pd.read_csv(ROOT / "experiments" / "data" / "tracker_measurements.csv")
    fitted_poses = pd.unique(frame["pose"])[split_holdout(100, 0.2, 0)[0]]  # the shipped config's split
    index = int(np.flatnonzero(frame["pose"].isin(fitted_poses))[5])
    moved = frame.copy()
    moved.loc[index, "x"] += 5.0
    for name, f in (("clean", frame), ("moved", moved)):
        f.to_csv(tmp_path / f"{name}.csv", index=False, float_format="%.17g")
    results = {}
    cases = {"clean": ("clean", ""), "plain": ("moved", ""), "huber": ("moved", 'loss = "huber"\nmethod = "lm"\n')}
    cases |= {"paper huber": ("moved", 'loss = "huber"\nmax_iter = 60\n'), "rule": ("moved", "outlier_threshold = 5.0\n")}
    for case, (data, extra) in cases.items():
        text = shipped.read_text().replace('measurements = "data/tracker_measurements.csv"', f'measurements = "{tmp_path / data}.csv"')
        text = text.replace('method = "paper"\n', "").replace("[calibration]\n", "[calibration]\n" + extra, 1)
        cfg = tmp_path / f"{case.replace(' ', '_')}.toml"
        cfg.write_text(text.replace("[experiment]\n", '[experiment]\nname = "t"\n'))
        logs = tmp_path / f"logs_{case.replace(' ', '_')}"
        assert main(["run", str(cfg), "--logs", str(logs), "--quiet"]) in (0, 1)
        results[case] = (pd.read_parquet(logs / "t" / "results.parquet").iloc[0], next((logs / "t").glob("t-*")))
    reference = results["clean"][0]["after_rms_position"]
    assert results["plain"][0]["after_rms_position"] > 1.2 * reference
    for case in ("huber", "paper huber", "rule"):
        row = results[case][0]
        assert row["status"] == "complete" and row["converged"] and row["after_rms_position"] < 1.05 * reference, (case, row["after_rms_position"], reference)
    row, run = results["rule"]
    assert row["n_outliers"] == 1 and row["n_observations"] == 239 and f"rows {index + 1} of" in row["notes"]
    table = pd.read_csv(run / "outliers.csv")
    assert table[["row", "pose", "target"]].values.tolist() == [[index + 1, frame["pose"][index], frame["target"][index]]]
    assert table["residual_mm"].iloc[0] == pytest.approx(5.0, abs=0.2)
    assert results["huber"][0]["n_outliers"] == 0


def test_the_prediction_and_its_interval_halve_with_four_times_the_poses():
    """Measured at 4 x the poses (Sobol, the default sampling), the predicted workspace RMS and
    the width of its interval fall as 1 / sqrt(N): by about half."""
    nominal = Geometry.paper(1.36)
    true = nominal.perturbed(nominal.tolerances * np.random.default_rng(3).uniform(-1, 1, 23))
    workspace = Workspace().sample(nominal, 512, rng=20110)
    got = []
    for n in (60, 240):
        s = Workspace().sample(nominal, n, rng=5)
        measured, ok = simulate_measurements(true, s.lengths, 0.01, 1e-5, rng=np.random.default_rng(6), guess=s.poses)
        result = calibrate(nominal, s.lengths[ok], measured[ok], method="lm")
        poses, fine = forward_kinematics(result.geometry, workspace.lengths, workspace.poses)
        p = predict_accuracy(result.geometry, result.covariance, poses[fine], result.dE - nominal.errors)
        got.append((p.rms_position, p.rms_position_ci[1] - p.rms_position_ci[0]))
    (rms_a, width_a), (rms_b, width_b) = got
    assert 0.4 < rms_b / rms_a < 0.6 and 0.4 < width_b / width_a < 0.6


def test_the_unweighted_papers_covariance_is_its_spread_over_noise_draws():
    """The paper's method weights nothing (mm and quaternion units alike), so one residual variance
    cannot give its covariance; the sandwich with each kind of row's own variance can. Over 60
    noise draws at the same 60 poses, the mean of the workspace-squared error ``d^T A d`` of the
    estimates (``d`` the estimate minus the mean estimate) matches ``trace(A C)`` of one fit's
    covariance within 30 % (the mean of 60 draws of a sum of about 10 weighted chi-squares has a
    relative sd near 6 %); a single variance under-predicted by a third."""
    from ucr3core.mechanism.error_model import error_jacobian

    nominal = Geometry.paper(1.36)
    true = nominal.perturbed(nominal.tolerances * np.random.default_rng(11).uniform(-1, 1, 23))
    s = Workspace().sample(nominal, 60, rng=13)
    Tw = error_jacobian(true, Workspace().sample(nominal, 512, rng=20110).poses)[:, :3]
    A = np.einsum("kip,kiq->pq", Tw, Tw) / len(Tw)
    estimates, predicted = [], []
    for k in range(60):
        measured, ok = simulate_measurements(true, s.lengths, 0.01, 1e-5, rng=np.random.default_rng(100 + k), guess=s.poses)
        result = calibrate(nominal, s.lengths[ok], measured[ok], method="paper")
        estimates.append(result.dE)
        predicted.append(np.trace(A @ result.covariance))
    d = np.array(estimates) - np.mean(estimates, axis=0)
    spread = np.mean(np.einsum("kp,pq,kq->k", d, A, d)) * 60 / 59
    assert 0.7 < spread / np.median(predicted) < 1.3, (spread, np.median(predicted))
