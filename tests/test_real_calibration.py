"""Real-data calibration as a tracked run (issue 13, part 5): the shipped example file
through ``ucr3 calibrate`` and through a campaign, to the same geometry."""

import json
import pathlib

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.config import ConfigError, load_campaign
from pipeline.execution.runner import run_campaign
from pipeline.io.measurements import load_geometry, read_measurements
from pipeline.io.simulate import simulate_file
from pipeline.tracking.rrd import views_without_data
from ucr3core import PARAM_NAMES
from ucr3core.calibration.measurement import structural_null_space

ROOT = pathlib.Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "experiments" / "data" / "robot_measurements.csv"
CONFIG = ROOT / "experiments" / "robot_calibration.toml"


def test_the_shipped_example_is_what_its_command_makes(tmp_path):
    truth = json.loads(EXAMPLE.with_name("robot_measurements.truth.json").read_text())
    assert truth["made_by"].startswith("python -m pipeline.io.simulate robot_measurements.csv")
    again = simulate_file(tmp_path / "robot_measurements.csv")  # the defaults are the shipped file's
    a, b = read_measurements(EXAMPLE), read_measurements(again)
    np.testing.assert_allclose(a[0], b[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(a[1], b[1], rtol=0, atol=1e-9)


def test_the_example_calibrates_the_same_through_ucr3_calibrate_and_a_campaign(tmp_path, capsys):
    geo = tmp_path / "robot.geometry.json"
    assert main(["calibrate", str(EXAMPLE), "--out", str(geo), "--logs", str(tmp_path / "logs")]) == 0
    out = capsys.readouterr().out
    assert "not identifiable" in out and "L_OE" in out and "inf" not in out
    by_cli = load_geometry(geo)
    report = run_campaign(CONFIG, logs_root=tmp_path / "campaign", progress=False)
    assert report.ok and report.n_runs == 1
    run_dir = tmp_path / "campaign" / "robot_calibration" / load_campaign(CONFIG).runs()[0].run_id
    with np.load(run_dir / "arrays.npz") as arrays:
        dE = arrays["dE"]
    np.testing.assert_allclose(by_cli.errors, dE, rtol=0, atol=1e-12)
    assert views_without_data(run_dir / "run.rrd") == []  # real data: the identified errors' bars, no true errors to show
    # against the truth the file was made from: held-out poses to the noise level (0.01 mm per axis: sqrt(3) x 0.01 as a norm),
    # the identifiable part of the errors more than halved (48 noisy poses pin some of them only to their standard errors)
    truth = json.loads(EXAMPLE.with_name("robot_measurements.truth.json").read_text())
    true = np.array([truth["true_errors_mm"][n] for n in PARAM_NAMES])
    N = structural_null_space()
    ident = lambda e: e - N @ (N.T @ e)
    metrics = report.table.iloc[0]
    assert metrics["after_rms_position"] < 1.5 * np.sqrt(3) * truth["position_noise_mm"] < 0.05 * metrics["before_rms_position"]
    assert np.sqrt(np.mean(ident(true - dE) ** 2)) < 0.5 * np.sqrt(np.mean(ident(true) ** 2))
    provenance = json.loads(geo.read_text())["calibration"]
    assert set(provenance["not_identifiable"]["parameters"]) >= {"L_OE", "L_m"} and len(provenance["not_identifiable"]["null_combinations"]) == 2
    assert provenance["standard_errors"]["L_OE"] is None and provenance["standard_errors"]["r1"] > 0
    # the run is a run: catalog row, replay of its iterations from MCAP
    assert main(["replay", report.table["run_id"][0], "--mcap", "--logs", str(tmp_path / "campaign")]) == 0
    iterations = capsys.readouterr().out
    assert int(report.table["iterations"][0]) >= 2 and "residual_norm" in iterations


def test_the_measurement_file_is_part_of_the_identity_and_checked_when_loaded(tmp_path):
    data = tmp_path / "m.csv"
    data.write_bytes(EXAMPLE.read_bytes())
    cfg = tmp_path / "c.toml"
    cfg.write_text('[experiment]\nkind = "calibration"\n[calibration]\nmeasurements = "m.csv"\n')
    first = load_campaign(cfg).runs()[0].run_id
    lines = data.read_text().splitlines()
    data.write_text("\n".join(lines[:-1]) + "\n")  # one pose less: another run
    assert load_campaign(cfg).runs()[0].run_id != first
    data.write_text("r1,r2\n1,2\n")
    with pytest.raises(ConfigError, match="calibration.measurements"):
        load_campaign(cfg)
    cfg.write_text('[experiment]\nkind = "calibration"\n[calibration]\nmeasurements = "nothing.csv"\n')
    with pytest.raises(ConfigError, match="calibration.measurements.*no such measurement file"):
        load_campaign(cfg)


@pytest.fixture
def frame():
    import pandas as pd

    return pd.read_csv(EXAMPLE)


def _calibrate(tmp_path, frame, capsys, name="m.csv"):
    path = tmp_path / name
    frame.to_csv(path, index=False)
    code = main(["calibrate", str(path), "--logs", str(tmp_path / "logs"), "--out", str(tmp_path / "g.json")])
    out, err = capsys.readouterr()
    return code, out, err


def test_suspicious_measurements_calibrate_with_notes(tmp_path, frame, capsys):
    import pandas as pd

    code, out, _ = _calibrate(tmp_path, pd.concat([frame.iloc[:6]] * 8), capsys)  # 6 distinct poses, each measured 8 times
    assert "42 duplicates" in out and "held-out rows" in out and "not independent" in out
    shifted = frame.copy()
    shifted["z_E"] += 50.0
    code, out, _ = _calibrate(tmp_path, shifted, capsys, name="offset.csv")
    assert code == 0 and "measured z_E is +49" in out and "systematic" in out and "far beyond the tolerances and well determined (A1_z +50" in out


@pytest.mark.parametrize(
    "change, expected",
    [
        (lambda f: f.iloc[:3], "3 measured poses; a calibration needs at least 4"),
        (lambda f: f.assign(r1=[*f["r1"][:55], 5000.0, *f["r1"][56:]]), "does not assemble at row 56 ("),
        (lambda f: f.assign(x_E=f["x_E"] / 1000, y_E=f["y_E"] / 1000, z_E=f["z_E"] / 1000), "the positions look like metres"),
        (lambda f: f.assign(q0=f["q1"], q1=f["q2"], q2=f["q3"], q3=f["q0"]), "the quaternions look scalar-last"),
    ],
)
def test_measurements_that_cannot_calibrate_exit_2_naming_the_row(tmp_path, frame, capsys, change, expected):
    code, _, err = _calibrate(tmp_path, change(frame), capsys)
    assert code == 2 and expected in err and "Traceback" not in err
    assert not (tmp_path / "logs").exists() and not (tmp_path / "g.json").exists()


def test_the_core_check_finds_what_the_kinds_messages_name():
    """``ucr3core.check_measured_poses`` (numerics, no file) finds the repeated rows, the held-out
    row equal to a fitted one, a 5 mm offset in x_E, poses in metres, and too few poses; the
    calibration kind words them with the file's rows (the test above)."""
    from ucr3core import Geometry, check_measured_poses, split_holdout

    lengths, poses, _ = read_measurements(EXAMPLE)
    shifted = poses.copy()
    shifted[:, 0] += 5.0
    L, P = np.vstack([lengths, lengths[:1]]), np.vstack([shifted, shifted[:1]])
    n = len(L)
    found = check_measured_poses(Geometry(), L, P, fit=np.arange(n - 1), held=np.array([n - 1]))
    assert not found.too_few and not len(found.not_assembled)
    assert list(found.repeated) == [0, n - 1] and found.n_duplicates == 1 and list(found.held_equal_fitted) == [n - 1]
    assert [axis for axis, _, _ in found.offsets] == ["x_E"] and found.offsets[0][1] == pytest.approx(5.0, abs=0.5)
    assert not check_measured_poses(Geometry(), lengths, poses).offsets  # the file as made: no offset
    metres = check_measured_poses(Geometry(), lengths, np.column_stack([poses[:, :3] / 1000, poses[:, 3:]]))
    assert metres.looks_like_metres and not metres.looks_scalar_last
    few = check_measured_poses(Geometry(), lengths[:3], poses[:3])
    assert few.too_few and few.n_distinct == 3
    fit, held = split_holdout(60, 0.2, 0)
    assert len(held) == 12 and sorted([*fit, *held]) == list(range(60))
    assert len(split_holdout(9, 0.5, 0)[1]) == 0  # below 10 poses nothing is held out
    with pytest.raises(ValueError, match=r"'fraction' argument must be in \[0, 1\); got 1.0"):
        split_holdout(60, 1.0, 0)
