"""``ucr3 export mlflow`` against a local MLflow SQLite store (issue 13, part 6)."""

import json

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.execution.runner import run_campaign
from tests.factory import TOLERANCE, write


@pytest.fixture
def mlflow():
    """MLflow, imported by the tests that read its store (1 s: not at collection, in every
    pytest-xdist worker)."""
    return pytest.importorskip("mlflow")


def test_export_round_trip_and_twice_adds_nothing(tmp_path, capsys, monkeypatch, mlflow):
    monkeypatch.chdir(tmp_path)  # MLflow puts a SQLite store's artifacts under ./mlruns
    small = write(tmp_path, TOLERANCE.format(name="small", extra=""))
    logs = tmp_path / "logs"
    report = run_campaign(small, logs_root=logs, progress=False)
    assert report.n_completed == 4, report.failures
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    assert main(["export", "mlflow", "small", "--tracking-uri", uri, "--logs", str(logs)]) == 0
    assert "4 runs exported, 0 already there" in capsys.readouterr().out
    assert main(["export", "mlflow", "small", "--tracking-uri", uri, "--logs", str(logs)]) == 0
    assert "0 runs exported, 4 already there" in capsys.readouterr().out
    mlflow.set_tracking_uri(uri)
    found = mlflow.search_runs(experiment_names=["small"])
    assert len(found) == 4 and set(found["tags.ucr3.run_id"]) == set(report.table["run_id"])
    client = mlflow.tracking.MlflowClient()
    for _, row in report.table.iterrows():
        ml = found[found["tags.ucr3.run_id"] == row["run_id"]].iloc[0]
        result = json.loads((logs / "small" / row["run_id"] / "result.json").read_text())
        assert ml["params.geometry.eta"] == str(row["param_geometry.eta"]) and ml["params.tolerances.scale"] == str(row["param_tolerances.scale"])
        assert ml["params.seed"] == str(row["seed"]) and ml["params.config.tolerance.n_samples"] == "48"
        assert ml["tags.ucr3.config_hash"] == result["config_hash"] and ml["tags.ucr3.code_version"] == result["code_version"]
        for metric in ("position_p95", "orientation_p95", "p_no_assembly", "share_r1"):
            assert ml[f"metrics.{metric}"] == pytest.approx(result["metrics"][metric], rel=1e-12)
        history = json.loads((logs / "small" / row["run_id"] / "history.json").read_text())
        steps = client.get_metric_history(ml["run_id"], "n_samples")
        assert [m.step for m in steps] == [h["iteration"] for h in history] and [m.value for m in steps] == [16, 32, 48]
        artifacts = {a.path for a in client.list_artifacts(ml["run_id"])}
        assert {"run.mcap", "run.rrd", "result.json", "history.json"} <= artifacts
        assert np.isfinite(ml["metrics.position_p95"])


def test_export_of_a_missing_campaign_exits_2(tmp_path, capsys):
    assert main(["export", "mlflow", "nothing", "--tracking-uri", f"sqlite:///{tmp_path / 'm.db'}", "--logs", str(tmp_path)]) == 2
    assert "no campaign 'nothing'" in capsys.readouterr().err


def test_export_takes_only_the_listed_files_and_never_through_a_link(tmp_path, capsys, monkeypatch, mlflow):
    """Issue 22, class 8: a file a run folder gained (notes.txt, a link to a secret) is not
    exported, and neither is a listed file that became a link."""
    monkeypatch.chdir(tmp_path)
    small = write(tmp_path, TOLERANCE.format(name="small", extra="").replace("[1.2, 1.36]", "[1.2]").replace("[0.5, 1.0]", "[1.0]"))
    logs = tmp_path / "logs"
    assert run_campaign(small, logs_root=logs, progress=False, n_jobs=1).ok
    (run_dir,) = (logs / "small").glob("small-*")
    secret = tmp_path / "secret.txt"
    secret.write_text("not for export")
    (run_dir / "notes.txt").symlink_to(secret)
    (run_dir / "extra.txt").write_text("not a run file")
    (run_dir / "history.json").rename(tmp_path / "history.json")
    (run_dir / "history.json").symlink_to(tmp_path / "history.json")
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    assert main(["export", "mlflow", "small", "--tracking-uri", uri, "--logs", str(logs)]) == 0
    mlflow.set_tracking_uri(uri)
    (ml,) = mlflow.search_runs(experiment_names=["small"])["run_id"]
    names = {a.path for a in mlflow.tracking.MlflowClient().list_artifacts(ml)}
    assert names == {"config.json", "arrays.npz", "run.mcap", "run.rrd", "result.json"}


def test_an_export_that_fails_names_the_run_and_leaves_nothing_running(tmp_path, capsys, monkeypatch, mlflow):
    """A run whose export fails part-way is named, and its MLflow run deleted, so that nothing is
    left RUNNING and the next export makes it whole (issue 39: a NaN iteration failed without
    naming the run, left it RUNNING, and the next export counted it as done); a NaN iteration is
    exported at its place."""
    from mlflow.tracking import MlflowClient

    from tests.factory import TINY

    monkeypatch.chdir(tmp_path)
    small = write(tmp_path, TINY.format(name="small", extra=""))
    logs = tmp_path / "logs"
    assert run_campaign(small, logs_root=logs, progress=False, n_jobs=1).ok
    run = sorted((logs / "small").glob("small-*"))[0]
    history = json.loads((run / "history.json").read_text())
    history[0]["iteration"] = float("nan")
    (run / "history.json").write_text(json.dumps(history))
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    calls = []

    def failing(self, *args, **kwargs):
        calls.append(args)
        raise OSError("the artifact store is full")

    monkeypatch.setattr(MlflowClient, "log_artifact", failing)
    capsys.readouterr()
    assert main(["export", "mlflow", "small", "--tracking-uri", uri, "--logs", str(logs)]) == 2
    err = capsys.readouterr().err
    assert "could not be exported (OSError: the artifact store is full)" in err and "small-" in err and "Traceback" not in err
    mlflow.set_tracking_uri(uri)
    left = mlflow.search_runs(experiment_names=["small"])
    assert len(left) == 0 or set(left["status"]) <= {"FINISHED"}
    monkeypatch.undo()
    monkeypatch.chdir(tmp_path)
    assert main(["export", "mlflow", "small", "--tracking-uri", uri, "--logs", str(logs)]) == 0
    assert "4 runs exported, 0 already there" in capsys.readouterr().out
    found = mlflow.search_runs(experiment_names=["small"])
    assert len(found) == 4 and set(found["status"]) == {"FINISHED"}
