import json

import numpy as np
import pandas as pd
import pytest

from pipeline.cli import main
from pipeline.io.measurements import MeasurementError, load_geometry, read_measurements, write_geometry, write_measurements
from ucr3core import Geometry, Workspace, forward_kinematics, simulate_measurements

NOMINAL = Geometry.paper()


@pytest.fixture(scope="module")
def measured():
    rng = np.random.default_rng(0)
    true = NOMINAL.perturbed(NOMINAL.tolerances * rng.uniform(-1, 1, 23))
    lengths = Workspace(min_conditioning=0.15).sample(NOMINAL, 50, rng=1).lengths
    poses, _ = simulate_measurements(true, lengths, 0.005, 5e-6, rng=2)
    return true, lengths, poses


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_round_trip(tmp_path, measured, suffix):
    _, lengths, poses = measured
    path = write_measurements(tmp_path / f"m{suffix}", lengths, poses, extra={"operator": "a"})
    L, P, frame = read_measurements(path)
    np.testing.assert_array_equal(L, lengths)
    np.testing.assert_allclose(P, poses, rtol=0, atol=1e-15)
    assert "operator" in frame


def test_missing_column_is_named(tmp_path, measured):
    _, lengths, poses = measured
    path = write_measurements(tmp_path / "m.csv", lengths, poses)
    pd.read_csv(path).drop(columns=["q2"]).to_csv(path, index=False)
    with pytest.raises(MeasurementError, match=r"m\.csv: missing column\(s\) \['q2'\]"):
        read_measurements(path)


def test_non_unit_quaternion_is_named(tmp_path, measured):
    _, lengths, poses = measured
    bad = poses.copy()
    bad[3, 3] *= 1.01
    path = write_measurements(tmp_path / "m.csv", lengths, bad)
    with pytest.raises(MeasurementError, match=r"m\.csv: row 4 has a non-unit quaternion"):
        read_measurements(path)


def test_non_numeric_and_unknown_format(tmp_path, measured):
    _, lengths, poses = measured
    path = write_measurements(tmp_path / "m.csv", lengths, poses)
    frame = pd.read_csv(path)
    frame["r2"] = frame["r2"].astype(object)
    frame.loc[2, "r2"] = "12,5"
    frame.to_csv(path, index=False)
    with pytest.raises(MeasurementError, match=r"column 'r2' row 3 must be a finite number; got '12,5'"):
        read_measurements(path)
    (tmp_path / "m.xlsx").write_text("x")
    with pytest.raises(MeasurementError, match="unknown measurement format '.xlsx'"):
        read_measurements(tmp_path / "m.xlsx")


def test_geometry_file_round_trip(tmp_path, measured):
    true, _, _ = measured
    path = write_geometry(tmp_path / "g.json", true, {"method": "lm"})
    assert load_geometry(path) == true
    assert json.loads(path.read_text())["calibration"]["method"] == "lm"
    path.write_text("{not json")
    with pytest.raises(MeasurementError, match="not a JSON geometry file"):
        load_geometry(path)


def test_ucr3_calibrate_end_to_end(tmp_path, measured, capsys):
    true, lengths, poses = measured
    path = write_measurements(tmp_path / "robot.csv", lengths, poses)
    assert main(["calibrate", str(path), "--method", "lm", "--logs", str(tmp_path / "logs")]) == 0
    out = capsys.readouterr().out
    written = tmp_path / "logs" / "calibrate_robot" / "robot.geometry.json"  # beside the campaign's runs, not the measurements
    assert "held-out (10 poses)" in out and f"wrote {written}" in out and not (tmp_path / "robot.geometry.json").exists()
    calibrated = load_geometry(written)
    # the calibrated geometry predicts the true robot far better than the nominal one
    check = Workspace(min_conditioning=0.15).sample(NOMINAL, 30, rng=9).lengths
    truth, _ = forward_kinematics(true, check)
    err_cal = np.abs(forward_kinematics(calibrated, check, truth, branch="any")[0] - truth)[:, :3].max()
    err_nom = np.abs(forward_kinematics(NOMINAL, check, truth)[0] - truth)[:, :3].max()
    assert err_cal < 0.05 * err_nom


def test_ucr3_calibrate_bad_file_exit_2(tmp_path, capsys):
    (tmp_path / "bad.csv").write_text("r1,r2\n1,2\n")
    assert main(["calibrate", str(tmp_path / "bad.csv")]) == 2
    err = capsys.readouterr().err
    assert "bad.csv: missing column(s)" in err
    assert not (tmp_path / "bad.geometry.json").exists()
