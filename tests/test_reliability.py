"""Reliability and security (issue 14): one writer per campaign, identity of every input,
bad input refused before anything runs."""

import json
import threading

import pytest

from pipeline.cli import main
from pipeline.config import ConfigError, load_campaign
from pipeline.execution.runner import campaign_lock, run_campaign
from pipeline.io.measurements import write_geometry
from pipeline.tracking.catalog import Catalog
from tests.test_pipeline import TOLERANCE, write
from ucr3core import Geometry

TINY = TOLERANCE.replace("n_poses = 16", "n_poses = 6").replace("n_samples = 48", "n_samples = 16").replace("batch_size = 16", "batch_size = 8")


def test_a_second_run_of_a_running_campaign_exits_2_naming_the_holder(tmp_path, capsys):
    small = write(tmp_path, TINY.format(name="small", extra=""))
    camp = tmp_path / "logs" / "small"
    camp.mkdir(parents=True)
    with campaign_lock(camp, "small"):
        assert main(["run", str(small), "--logs", str(tmp_path / "logs"), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert "campaign small is running" in err and "pid" in err
        other = write(tmp_path, TINY.format(name="other", extra=""), name="other.toml")
        assert main(["run", str(other), "--logs", str(tmp_path / "logs"), "--quiet"]) == 0  # another campaign does not wait
    assert not any((camp).glob("small-*"))  # the refused run wrote nothing
    assert main(["run", str(small), "--logs", str(tmp_path / "logs"), "--quiet"]) == 0  # the lock went with its holder


def test_the_same_campaign_started_twice_at_once_20_times(tmp_path):
    """Two `run`s of one campaign released at the same instant: one computes, the other is
    refused (or finds everything complete); each point has one run folder, the catalog and the
    table agree, and no complete run holds an error.txt."""
    small = write(tmp_path, TINY.format(name="small", extra=""))
    n_runs = len(load_campaign(small).runs())
    for trial in range(20):
        logs = tmp_path / f"logs{trial}"
        barrier = threading.Barrier(2)
        outcomes = []

        def go():
            barrier.wait()
            try:
                outcomes.append(run_campaign(small, logs_root=logs, n_jobs=1, progress=False))
            except ValueError as exc:
                outcomes.append(str(exc))

        threads = [threading.Thread(target=go) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        reports = [o for o in outcomes if not isinstance(o, str)]
        refused = [o for o in outcomes if isinstance(o, str)]
        assert all("is running" in r for r in refused) and len(reports) >= 1
        assert sum(r.n_completed for r in reports) == n_runs and all(r.n_failed == 0 for r in reports)
        folders = sorted(p.name for p in (logs / "small").glob("small-*"))
        assert len(folders) == n_runs and not list((logs / "small").glob("small-*/error.txt"))
        with Catalog(logs / "catalog.sqlite") as cat:
            assert {r["run_id"]: r["status"] for r in cat.runs("small")} == {f: "complete" for f in folders}


def test_a_geometry_file_is_part_of_the_identity(tmp_path):
    geo = tmp_path / "robot.geometry.json"
    write_geometry(geo, Geometry.paper(1.36))
    cfg = write(tmp_path, TINY.format(name="g", extra="").replace("[sweep]", '[geometry]\nfile = "robot.geometry.json"\n\n[sweep]')
                .replace('"geometry.eta" = [1.2, 1.36], ', ""))
    first = {s.run_id for s in load_campaign(cfg).runs()}
    write_geometry(geo, Geometry.paper(1.8))
    assert {s.run_id for s in load_campaign(cfg).runs()}.isdisjoint(first)


@pytest.mark.parametrize("content, expected", [
    ("{not json", "not a JSON geometry file"),
    ('{"wrong": 1}', "not a valid geometry"),
    ("[1, 2]", "expected an object"),
    (None, "not a regular file"),
])
def test_a_bad_geometry_file_is_refused_when_loaded(tmp_path, content, expected):
    geo = tmp_path / "robot.geometry.json"
    if content is None:
        geo.mkdir()
    else:
        geo.write_text(content)
    cfg = write(tmp_path, TINY.format(name="g", extra="").replace("[sweep]", '[geometry]\nfile = "robot.geometry.json"\n\n[sweep]'))
    with pytest.raises(ConfigError, match=f"geometry.file.*{expected}"):
        load_campaign(cfg)


def test_a_geometry_file_with_nan_is_refused(tmp_path):
    geo = tmp_path / "robot.geometry.json"
    write_geometry(geo, Geometry.paper(1.36))
    data = json.loads(geo.read_text())
    data["eta"] = float("nan")
    geo.write_text(json.dumps(data))
    cfg = write(tmp_path, TINY.format(name="g", extra="").replace("[sweep]", '[geometry]\nfile = "robot.geometry.json"\n\n[sweep]'))
    with pytest.raises(ConfigError, match="geometry.file"):
        load_campaign(cfg)
