"""Issue 22 (reliability, third pass), the classes closed so far: nothing reaches TOML
unparsed (3), options checked before anything runs (4), structure errors in overrides are
messages (2, overrides), and no message echoes a received value or key without a limit (12).
Each is a class: every case of it exits 2 with one line, naming the argument, and writes
nothing."""

import contextlib
import json
import pathlib

import pytest

from pipeline.cli import main
from pipeline.config import ConfigError, load_campaign
from pipeline.config.overrides import parse_override
from tests.factory import TOLERANCE, tree, write
from ucr3core import PARAM_NAMES

#: The shipped example measurement file.
EXAMPLE = pathlib.Path(__file__).resolve().parents[1] / "experiments" / "data" / "robot_measurements.csv"


@pytest.mark.parametrize(
    "text, message",
    [
        ('tolerance.n_samples=40\nfoo = "bar"', "a control character .* in an override is refused"),
        ("tolerance.n_samples=40\r", "a control character"),
        ("tolerance.n_samples=40\x00", "a control character"),
        ("tolerance.n_samples=40 foo = 1", "is not a TOML value"),
        ("tolerance.n_samples=40\n[execution]\nn_jobs = 9", "a control character"),
        ("geometry.eta=[1.0]\nx=1", "a control character"),
    ],
)
def test_an_override_sets_its_own_key_and_nothing_else(text, message):
    with pytest.raises(ConfigError, match=message):
        parse_override(text)


def test_what_passes_the_check_is_one_value():
    # on one line, TOML can only give the one value: an inline table is one value, a comment is nothing
    assert parse_override("geometry.errors={ r1 = 0.01 }").values == ({"r1": 0.01},)
    assert parse_override('tolerance.n_samples=40 # foo = "bar"').values == (40,)


def test_an_override_below_a_value_is_a_message_not_a_traceback(small, capsys, tmp_path):
    before = tree(tmp_path)
    assert main(["run", str(small), "tolerance.n_samples.x=1", "--logs", str(tmp_path / "logs")]) == 2
    err = capsys.readouterr().err
    assert "'tolerance.n_samples' is a value (48), not a table" in err and "Traceback" not in err
    assert tree(tmp_path) == before
    with pytest.raises(ConfigError, match="'tolerance.n_samples' is a value"):
        load_campaign(small, ["tolerance.n_samples.deeper.still=1"])


@pytest.mark.parametrize(
    "args, message",
    [
        (["--live", "70000"], "'--live' option must be a port (1 to 65535)"),
        (["--live", "localhost:0"], "'--live' option must be a port (1 to 65535)"),
        (["--live", "rerun+http://h:99999/proxy"], "'--live' option must be"),
        (["--live", "127.0.0.1:1"], "'--live' option names 127.0.0.1:1, where no viewer answers"),  # issue 39: computed, then failed
        (["--jobs", "5000"], "argument --jobs: must be an integer in [1, 1024]; got '5000'"),
        (["--jobs", "0"], "argument --jobs: must be an integer in [1, 1024]"),
    ],
)
def test_options_are_checked_before_anything_runs_or_is_written(small, tmp_path, capsys, args, message):
    before = tree(tmp_path)
    with pytest.raises(SystemExit) if args[0] == "--jobs" else contextlib.nullcontext():  # argparse exits for --jobs
        assert main(["run", str(small), "--logs", str(tmp_path / "logs"), *args]) == 2
    assert message in capsys.readouterr().err
    assert tree(tmp_path) == before


@pytest.mark.parametrize("value", ["0", "10001", "many"])
def test_calibrate_max_iter_is_checked_before_anything_runs_or_is_written(tmp_path, capsys, value):
    before = tree(tmp_path)
    with pytest.raises(SystemExit) as exit_:
        main(["calibrate", str(EXAMPLE), "--max-iter", value, "--out", str(tmp_path / "g.json"), "--logs", str(tmp_path / "logs")])
    assert exit_.value.code == 2
    assert f"argument --max-iter: must be an integer in [1, 10000]; got '{value}'" in capsys.readouterr().err
    assert tree(tmp_path) == before


def test_messages_quote_at_most_80_characters_of_a_value_or_key(small, tmp_path, capsys):
    long_value = "9" * 3000
    long_key = "k" * 3000
    for override in (f"geometry.eta={long_value}", f"geometry.{long_key}=1", f"tolerance.n_samples=[{'1,' * 2000}1]"):
        assert main(["run", str(small), override, "--logs", str(tmp_path / "logs")]) == 2
        err = capsys.readouterr().err
        assert len(err) < 600, (override[:40], len(err), err[:300])
        assert "characters)" in err
    cell = write(tmp_path, TOLERANCE.format(name="small", extra="").replace("n_samples = 48", f'n_samples = "{"x" * 100000}"'), name="cell.toml")
    assert main(["run", str(cell), "--logs", str(tmp_path / "logs")]) == 2
    err = capsys.readouterr().err
    assert len(err) < 600 and "(100002 characters)" in err


def _sha(path):
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_calibrate_never_writes_over_one_of_its_inputs(tmp_path, capsys, monkeypatch):
    """Class 1: an output that resolves to an input (the same path spelled three ways, a
    symlink, a hard link) is refused with exit 2 and nothing written; an existing file ucr3 did
    not write is refused unless --force; its own geometry file it replaces."""
    import os
    import shutil

    data = EXAMPLE
    m = tmp_path / "m.csv"
    shutil.copy(data, m)
    (tmp_path / "link.csv").symlink_to(m)
    os.link(m, tmp_path / "hard.csv")
    digest = _sha(m)
    monkeypatch.chdir(tmp_path)
    logs = tmp_path / "logs"
    for out in ("m.csv", "./m.csv", str(tmp_path / ".." / tmp_path.name / "m.csv"), "link.csv", "hard.csv"):
        assert main(["calibrate", "m.csv", "--out", out, "--logs", str(logs)]) == 2, out
        assert "names an input of this command" in capsys.readouterr().err
    start = tmp_path / "start.json"
    start.write_text('{"eta": 1.36}')
    assert main(["calibrate", "m.csv", "--geometry", "start.json", "--out", "start.json", "--logs", str(logs)]) == 2
    assert "names an input of this command" in capsys.readouterr().err
    assert _sha(m) == digest and not logs.exists()
    foreign = tmp_path / "notes.json"
    foreign.write_text('{"mine": true}')
    assert main(["calibrate", "m.csv", "--out", "notes.json", "--logs", str(logs)]) == 2
    assert "existing file that ucr3 did not write" in capsys.readouterr().err and foreign.read_text() == '{"mine": true}'
    assert main(["calibrate", "m.csv", "--out", "notes.json", "--force", "--logs", str(logs)]) == 0
    assert '"calibration"' in foreign.read_text()
    assert main(["calibrate", "m.csv", "--out", "notes.json", "--logs", str(logs)]) == 0  # its own file: replaced
    capsys.readouterr()
    assert _sha(m) == digest


def test_a_run_id_prefix_is_text_not_a_pattern(tmp_path):
    """Class 9: '%' and '_' in a run-id prefix match themselves, not any characters."""
    from pipeline.execution.runner import run_campaign
    from pipeline.tracking.catalog import Catalog
    from tests.factory import TINY

    small = write(tmp_path, TINY.format(name="small", extra=""))
    assert run_campaign(small, logs_root=tmp_path / "logs", progress=False, n_jobs=1).ok
    with Catalog(tmp_path / "logs" / "catalog.sqlite") as cat:
        ids = sorted(r["run_id"] for r in cat.runs("small"))
        assert cat.run("%") is None and cat.run("small_") is None and cat.run("_mall") is None and cat.run("small%") is None
        assert sorted(cat.run("small-")) == ids  # a real prefix: ambiguous, the candidates
        assert cat.run(ids[0][:14])["run_id"] == ids[0]  # a unique prefix: that run
        assert cat.run(ids[0])["run_id"] == ids[0]


def _hashes(root):
    """SHA-256 of every file under ``root`` (a result kept intact has the same)."""
    import hashlib

    return {p.relative_to(root): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*")) if p.is_file()}


def _tiny_campaign(tmp_path):
    from pipeline.execution.runner import run_campaign
    from tests.factory import TINY

    small = write(tmp_path, TINY.format(name="small", extra=""))
    logs = tmp_path / "logs"
    assert run_campaign(small, logs_root=logs, progress=False, n_jobs=1).ok
    return small, logs


@pytest.mark.parametrize("redo", ["all", "stale"])
def test_a_redo_whose_every_attempt_fails_keeps_every_complete_result(tmp_path, capsys, monkeypatch, redo):
    """Class 7: `--rerun all`, and a stale redo, whose every attempt fails leave each previously
    complete run as it was (hash for hash), report the failures and exit 1."""
    from pipeline.execution import runner
    from pipeline.kinds import registry

    small, logs = _tiny_campaign(tmp_path)
    runs = sorted((logs / "small").glob("small-*"))
    before = {r.name: _hashes(r) for r in runs}
    if redo == "stale":
        monkeypatch.setattr(runner, "core_fingerprint", lambda: "another core")
    kind = registry.get("tolerance")

    def broken(*args, **kwargs):
        raise RuntimeError("this attempt fails")

    monkeypatch.setattr(type(kind), "run", broken)
    args = ["run", str(small), "--logs", str(logs), "--quiet", "--jobs", "1"] + (["--rerun", "all"] if redo == "all" else [])
    assert main(args) == 1
    out = capsys.readouterr().out
    assert out.count("its previous complete result is kept") == len(runs) == 4 and "RuntimeError: this attempt fails" in out
    for r in runs:
        after = _hashes(r)
        assert {k: v for k, v in after.items() if k.name != "error.txt"} == before[r.name]  # every file of the result as it was
        assert "this attempt fails" in (r / "error.txt").read_text()
    monkeypatch.undo()
    table = __import__("pandas").read_parquet(logs / "small" / "results.parquet")
    assert (table["status"] == "complete").all()
    assert main(["status", "small", "--logs", str(logs)]) == 0 and capsys.readouterr().out.count("complete") == 4


def test_a_kill_between_the_two_renames_of_a_commit_is_mended_on_resume(tmp_path):
    """Class 7, the commit's window: the old folder moved aside and the new one not yet in.
    The next run moves the whole new folder in (or the old one back) and redoes nothing."""
    from pipeline.execution.runner import run_campaign

    small, logs = _tiny_campaign(tmp_path)
    camp = logs / "small"
    first, second = sorted(camp.glob("small-*"))[:2]
    hashes = {first.name: _hashes(first), second.name: _hashes(second)}
    # the state a SIGKILL leaves: `first` moved aside with its replacement whole beside it; `second` moved aside, its replacement half-written
    first.rename(camp / f".{first.name}.old")
    __import__("shutil").copytree(camp / f".{first.name}.old", camp / f".{first.name}.abc123.incoming")
    second.rename(camp / f".{second.name}.old")
    (camp / f".{second.name}.def456.incoming").mkdir()
    report = run_campaign(small, logs_root=logs, progress=False, n_jobs=1)
    assert report.ok and report.n_skipped == 4 and report.n_completed == 0
    assert _hashes(first) == hashes[first.name] and _hashes(second) == hashes[second.name]
    assert not list(camp.glob(".*.old")) and not list(camp.glob(".*.incoming"))


def test_records_never_steer_a_read_or_write_outside_the_logs_root(tmp_path, capsys):
    """Class 8: a catalog row naming campaign '../victim', a config.json naming run '../victim2'
    and a result.json listing '../../victim3/result.json': `verify --rebuild-catalog`, `verify`,
    `status`, `show` and `run` read and write nothing outside the logs root (a sibling folder is watched)."""
    import json
    import sqlite3

    small, logs = _tiny_campaign(tmp_path)
    victims = tmp_path / "victims"
    for name in ("victim", "victim2", "victim3"):
        (victims / name).mkdir(parents=True)
        (victims / name / "result.json").write_text('{"status": "complete", "files": {}}')
    (logs / "victim").symlink_to(victims / "victim")  # a campaign folder that is a link out
    camp = logs / "small"
    runs = sorted(camp.glob("small-*"))
    cfg = json.loads((runs[0] / "config.json").read_text())
    (runs[0] / "config.json").write_text(json.dumps({**cfg, "run_id": "../../victims/victim2"}))
    result = json.loads((runs[1] / "result.json").read_text())
    (runs[1] / "result.json").write_text(json.dumps({**result, "files": {"../../../victims/victim3/result.json": {"size": 1, "sha256": "0"}}}))
    (runs[2] / "arrays.npz").unlink()
    (runs[2] / "arrays.npz").symlink_to(victims / "victim" / "result.json")
    with sqlite3.connect(logs / "catalog.sqlite") as db:
        db.execute("UPDATE runs SET campaign = '../victims/victim' WHERE run_id = ?", (runs[3].name,))
    watched = _hashes(victims)
    listing = sorted(victims.rglob("*"))
    assert main(["status", "--logs", str(logs)]) == 0
    assert main(["verify", "--logs", str(logs)]) == 1
    out = capsys.readouterr()
    assert "naming no run folder (campaign '../victims/victim'" in out.err
    assert "lists '../../../victims/victim3/result.json', not one of a run's files" in out.out and "arrays.npz is a link" in out.out
    (runs[1] / "result.damaged.json").rename(runs[1] / "result.json")  # damaged again, for the rebuild
    assert main(["verify", "--rebuild-catalog", "--logs", str(logs)]) == 1
    out = capsys.readouterr()
    assert "Traceback" not in out.err and "rebuilt the catalog from the run folders: 4 runs" in out.out
    assert main(["status", "small", "--logs", str(logs)]) == 0
    out = capsys.readouterr().out
    assert out.count("damaged") >= 1 and "complete" in out
    assert main(["run", str(small), "--logs", str(logs), "--quiet", "--jobs", "1"]) == 0  # the damaged runs redone
    assert _hashes(victims) == watched and sorted(victims.rglob("*")) == listing
    assert main(["verify", "--logs", str(logs)]) == 0


def test_one_computation_is_one_run_however_its_numbers_are_written(tmp_path):
    """Class 9: `eta = [2, 2.0]` is one point, and `tolerances.scale=0.5,1` on the command line
    gives the runs of a file's `[0.5, 1.0]`, ids and all; `48.0` for an integer key is `48`."""
    text = TOLERANCE.format(name="small", extra="")
    floats = load_campaign(write(tmp_path, text, name="floats.toml"))
    mixed = load_campaign(write(tmp_path, text.replace("[1.2, 1.36]", "[1.2, 1.36, 1.2]").replace("[0.5, 1.0]", "[0.5, 1, 1.0]"), name="mixed.toml"))
    assert [s.run_id for s in mixed.runs()] == [s.run_id for s in floats.runs()]
    by_override = load_campaign(write(tmp_path, text, name="floats.toml"), ["tolerances.scale=0.5,1"])
    assert [s.run_id for s in by_override.runs()] == [s.run_id for s in floats.runs()]
    assert all(type(v) is float for s in by_override.runs() for v in s.params_dict.values())
    two = load_campaign(write(tmp_path, text.replace("[1.2, 1.36]", "[2, 2.0]"), name="two.toml"))
    assert len(two.runs()) == 2 and {s.params_dict["geometry.eta"] for s in two.runs()} == {2.0}


def test_a_table_override_over_a_swept_key_is_refused_not_ignored(small, tmp_path, capsys):
    """Class 9: `geometry={eta=1.7}` with geometry.eta swept would have no effect: refused, naming the key to set."""
    before = tree(tmp_path)
    assert main(["run", str(small), "geometry={eta=1.7}", "--logs", str(tmp_path / "logs")]) == 2
    err = capsys.readouterr().err
    assert "the sweep varies geometry.eta, inside geometry: set it by its own key (geometry.eta=VALUE" in err
    assert tree(tmp_path) == before
    assert {s.params_dict.get("geometry.eta") for s in load_campaign(small, ["geometry.eta=1.7"]).runs()} == {None}


def test_a_dask_address_is_checked_as_dask_reads_it():
    """Class 8: `tcp://10.255.255.1:8786@127.0.0.1:8786` is not a loopback address to Dask's parser
    (urllib read it as 127.0.0.1): refused before anything connects."""
    pytest.importorskip("distributed")
    from pipeline.execution.launchers import check_scheduler, dask_address

    assert dask_address("tcp://[::1]:8786") == ("tcp", "::1", 8786) and dask_address("127.0.0.1") == ("tcp", "127.0.0.1", 8786)
    with pytest.raises(ValueError, match="is not one Dask reads"):
        check_scheduler("tcp://10.255.255.1:8786@127.0.0.1:8786", explicit=False)


def test_files_are_checked_before_they_are_read_and_outputs_before_anything_runs(tmp_path, capsys, monkeypatch):
    """Class 10: a 2 GB sparse experiment file is refused unread; a catalog of another schema is
    rebuilt; a truncated MCAP (replay --mcap) and a truncated recording (compare) are one line
    naming the file; an --out that cannot be written is refused before the calibration runs,
    and compare's --out naming a file exits 2."""
    import resource
    import sqlite3

    sparse = tmp_path / "huge.toml"
    with open(sparse, "wb") as f:
        f.truncate(2 * 1024**3)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(ConfigError, match="more than 16777216 bytes"):
        load_campaign(sparse)
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - peak < 64 * 1024  # KiB: never read whole
    small, logs = _tiny_campaign(tmp_path)
    with sqlite3.connect(logs / "catalog.sqlite") as db:
        db.execute("DROP TABLE runs")
        db.execute("CREATE TABLE runs (run_id TEXT, x INTEGER)")
    assert main(["status", "--logs", str(logs)]) == 0
    captured = capsys.readouterr()
    assert "small: 4 complete" in captured.out and "another schema" in captured.err  # read-only: rebuilt in memory
    assert main(["run", str(small), "--logs", str(logs), "--quiet"]) == 0  # rebuilt on disk, the other kept aside
    assert "another schema" in capsys.readouterr().err and list(logs.glob("catalog.sqlite.damaged-*"))
    run = sorted((logs / "small").glob("small-*"))[0]
    for name, args in (("run.mcap", ["replay", run.name, "--mcap"]), ("run.rrd", ["compare", "--campaign", "small", "--by", "geometry.eta"])):
        data = (run / name).read_bytes()
        (run / name).write_bytes(data[: len(data) // 2])
        assert main([*args, "--logs", str(logs)]) == 2
        err = capsys.readouterr().err
        assert "Traceback" not in err and len(err.strip().splitlines()) == 1 and ("damaged or truncated" in err or "not as their result.json records" in err)
        (run / name).write_bytes(data)
    folder_file = tmp_path / "a_file"
    folder_file.write_text("x")
    assert main(["compare", "--campaign", "small", "--by", "geometry.eta", "--out", str(folder_file), "--logs", str(logs)]) == 2
    assert "names a file" in capsys.readouterr().err and folder_file.read_text() == "x"
    measurements = EXAMPLE
    before = tree(logs)
    for out, message in ((folder_file / "x.json", "names a file"), (pathlib.Path("/sys/x.json"), "cannot be written")):
        if out.parent == pathlib.Path("/sys") and not pathlib.Path("/sys").is_dir():
            continue
        assert main(["calibrate", str(measurements), "--out", str(out), "--logs", str(logs)]) == 2
        assert message in capsys.readouterr().err
    assert tree(logs) == before  # nothing ran, nothing logged


def test_a_measurement_file_that_cannot_be_trusted_is_refused_or_flagged(tmp_path, capsys):
    """Class 5: a column named twice, a column with no name and one pose on every row are refused
    (exit 2, nothing logged); poses that calibrate below the rank of 21 (all on the vertical axis:
    rank 12 at the nominal geometry) say NOT TRUSTWORTHY in the summary's first line and exit 1."""
    import numpy as np
    import pandas as pd

    from ucr3core import Geometry, simulate_measurements

    data = EXAMPLE
    frame = pd.read_csv(data)
    twice = tmp_path / "twice.csv"
    frame.assign(x_E_again=frame["x_E"] + 1).to_csv(twice, index=False)
    twice.write_text(twice.read_text().replace("x_E_again", "x_E", 1))
    frame.to_csv(tmp_path / "index.csv")  # pandas' index as a first column with no name
    pd.concat([frame.iloc[[3]]] * 50).to_csv(tmp_path / "one_pose.csv", index=False)
    logs = tmp_path / "logs"
    for name, message in (
        ("twice.csv", "the column 'x_E' appears twice (columns 4 and 11)"),
        ("index.csv", "column 1 has no name"),
        ("one_pose.csv", "50 measured rows of 1 distinct pose (r1, r2, r3); a calibration needs at least 4 distinct poses"),
    ):
        assert main(["calibrate", str(tmp_path / name), "--out", str(tmp_path / "g.json"), "--logs", str(logs)]) == 2, name
        assert message in capsys.readouterr().err, name
    assert not logs.exists() and not (tmp_path / "g.json").exists()
    geometry = Geometry.paper(1.36)
    level = float(frame[["r1", "r2", "r3"]].to_numpy().mean())
    lengths = np.array([[level + k] * 3 for k in np.linspace(-25, 25, 12)])
    measured, ok = simulate_measurements(geometry.perturbed(geometry.tolerances * 0.5), lengths, 0.01, 1e-5, rng=np.random.default_rng(0))
    assert ok.all()
    from pipeline.io.measurements import write_measurements

    write_measurements(tmp_path / "vertical.csv", lengths, measured)
    # --max-iter 3: the rank is the verdict, whether or not the solver converges (it does not, in 50)
    args = ["calibrate", str(tmp_path / "vertical.csv"), "--holdout", "0", "--max-iter", "3", "--out", str(tmp_path / "g.json"), "--logs", str(logs)]
    assert main(args) == 1
    out = capsys.readouterr().out.splitlines()
    import re

    found = re.search(r"rank (\d+) of 23 \((\d+) below the 21 that poses can identify\)", out[0])
    assert out[0].startswith("NOT TRUSTWORTHY: method lm:") and found and int(found[1]) + int(found[2]) == 21 and int(found[1]) < 21
    assert f"NOT converged (no convergence in {3 * (len(PARAM_NAMES) + 1) * 4} evaluations" in out[0]  # lm: 4 (23 + 1) a step
    (record,) = (logs / "calibrate_vertical").glob("*/config.json")
    assert json.loads(record.read_text())["config"]["calibration"]["max_iter"] == 3
    assert any(f"{found[2]} more parameter combinations are not told apart by these poses" in line for line in out)


def test_no_command_writes_into_what_it_reads(tmp_path, capsys, monkeypatch):
    """Class 1 beyond calibrate: `compare --out` inside the folder of a run it compares, and `run`
    with overrides of the campaign's own record `logs/<campaign>/campaign.toml`, each spelled three
    ways (relative, absolute through '..', a symlink): refused with exit 2, the inputs intact."""
    import os

    small, logs = _tiny_campaign(tmp_path)
    monkeypatch.chdir(tmp_path)
    camp = logs / "small"
    run = sorted(camp.glob("small-*"))[0]
    (tmp_path / "link").symlink_to(run)
    (tmp_path / "record.toml").symlink_to(camp / "campaign.toml")
    before = _hashes(logs)
    for out in (os.path.relpath(run, tmp_path), str(run / ".." / run.name / "figures"), "link"):
        assert main(["compare", "--campaign", "small", "--by", "geometry.eta", "--out", out, "--logs", str(logs)]) == 2, out
        assert "inside the folder of a run it compares" in capsys.readouterr().err
    for record in ("logs/small/campaign.toml", str(camp / ".." / "small" / "campaign.toml"), "record.toml"):
        assert main(["run", record, "tolerance.n_samples=8", "--logs", str(logs), "--quiet"]) == 2, record
        assert "is the campaign's own record" in capsys.readouterr().err
    assert _hashes(logs) == before
    assert main(["run", "logs/small/campaign.toml", "--logs", str(logs), "--quiet"]) == 0  # without overrides it is read, not replaced
    assert _hashes(logs)[pathlib.Path("small/campaign.toml")] == before[pathlib.Path("small/campaign.toml")]


@pytest.mark.parametrize("key", ["\r", "a\nb", "\u2028"])
def test_a_key_with_a_line_break_is_refused_on_one_line(tmp_path, capsys, key):
    """(Found by tests/test_structures.py.) A table named by a carriage return, a newline or a
    line separator is quoted in the message, which stays one line."""
    cfg = tmp_path / "s.toml"
    cfg.write_text(f'["{key.encode("unicode_escape").decode()}"]\nx = 1\n[experiment]\nkind = "tolerance"\n')
    assert main(["run", str(cfg), "--dry-run", "--logs", str(tmp_path / "logs")]) == 2
    assert len(capsys.readouterr().err.splitlines()) == 1


@pytest.mark.parametrize("mark", ["#", "?", "%23"])
@pytest.mark.parametrize("decoy", [True, False])
def test_the_read_only_catalog_is_opened_by_an_escaped_uri(tmp_path, capsys, monkeypatch, mark, decoy):
    """A logs root whose name holds '#', '?' or '%' is read as named: its own catalog, not a
    file cut at the mark (before the fix, ``file:<root>/catalog.sqlite`` showed the rows of a
    catalog ``L`` beside the root, or made an empty file ``L``)."""
    import shutil
    import sqlite3

    _, logs = _tiny_campaign(tmp_path)
    marked = tmp_path / f"L{mark}x"
    logs.rename(marked)
    cut = tmp_path / "L"
    if decoy:  # another catalog where the unescaped URI is cut
        shutil.copy(marked / "catalog.sqlite", cut)
        with contextlib.closing(sqlite3.connect(cut)) as db, db:
            db.execute("UPDATE runs SET campaign = 'decoy'")
    before = cut.read_bytes() if decoy else None
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    assert main(["status", "--logs", str(marked)]) == 0
    out = capsys.readouterr().out
    assert "small: 4 complete" in out and "decoy" not in out
    assert (cut.read_bytes() == before) if decoy else not cut.exists()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--poses", "0"], "argument --poses: must be a number in [1, 100000]; got 0"),
        (["--poses", "-3"], "argument --poses"),
        (["--eta", "100"], "argument --eta: must be a number in [0.5, 4]"),
        (["--position-noise", "nan"], "argument --position-noise"),
        (["--tracker", "--targets", "0"], "argument --targets"),
        (["--tracker", "--probes", "4"], "argument --probes: must be at most --targets (3)"),
    ],
)
def test_the_simulator_checks_its_arguments_before_writing(tmp_path, capsys, args, message):
    """``python -m pipeline.io.simulate``: each number outside its range is refused naming the
    option, exit 2 and nothing written (issue 39: --poses 0 became 60, --position-noise nan wrote
    empty positions, --targets 0 an empty file, --poses -3 and --eta 100 tracebacks)."""
    from pipeline.io.simulate import main as simulate

    with pytest.raises(SystemExit) as exit_:
        simulate([str(tmp_path / "m.csv"), *args])
    assert exit_.value.code == 2 and message in capsys.readouterr().err and not any(tmp_path.iterdir())


def test_the_simulator_replaces_only_what_it_wrote(tmp_path, capsys):
    """The simulator replaces its own file and truth file, but not an experiment file, a file
    whose truth file it did not write, or a folder (unless --force, never a folder)."""
    from pipeline.io.simulate import main as simulate

    out = tmp_path / "m.csv"
    simulate([str(out), "--poses", "12"])
    simulate([str(out), "--poses", "13"])  # its own pair
    assert len(out.read_text().splitlines()) == 14
    toml = tmp_path / "e.toml"
    toml.write_text('[experiment]\nkind = "tolerance"\n')
    mine = tmp_path / "mine.csv"
    mine.write_text("r1,r2,r3\n")
    (tmp_path / "folder.csv").mkdir()
    for target, message in ((toml, "must name a .csv or .parquet file"), (mine, "did not write"), (tmp_path / "folder.csv", "names a folder")):
        before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
        with pytest.raises(SystemExit) as exit_:
            simulate([str(target), "--poses", "12"])
        assert exit_.value.code == 2 and message in capsys.readouterr().err
        assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()} == before
    simulate([str(mine), "--poses", "12", "--force"])
    assert len(mine.read_text().splitlines()) == 13


def test_a_failed_redo_of_a_damaged_run_keeps_its_files(tmp_path, capsys, monkeypatch):
    """A run that ``ucr3 verify`` marked damaged keeps its files through a redo that fails, as a
    complete run's are kept: only ``error.txt`` is added (issue 39: the folder then held
    ``error.txt`` alone; docs/tracking.md)."""
    from pipeline.kinds import registry

    small, logs = _tiny_campaign(tmp_path)
    run = sorted((logs / "small").glob("small-*"))[0]
    rrd = run / "run.rrd"
    data = bytearray(rrd.read_bytes())
    data[len(data) // 2] ^= 0xFF
    rrd.write_bytes(bytes(data))
    assert main(["verify", "small", "--logs", str(logs)]) == 1
    assert (run / "result.damaged.json").exists()
    before = _hashes(run)

    def broken(*args, **kwargs):
        raise RuntimeError("this attempt fails")

    monkeypatch.setattr(type(registry.get("tolerance")), "run", broken)
    capsys.readouterr()
    assert main(["run", str(small), "--logs", str(logs), "--quiet", "--jobs", "1"]) == 1
    after = _hashes(run)
    assert {k: v for k, v in after.items() if k.name != "error.txt"} == before and "this attempt fails" in (run / "error.txt").read_text()
    monkeypatch.undo()
    assert main(["run", str(small), "--logs", str(logs), "--quiet", "--jobs", "1"]) == 0  # the next redo mends it
    assert not (run / "result.damaged.json").exists() and (run / "result.json").exists() and not (run / "error.txt").exists()


def test_compare_writes_into_a_folder_only_what_it_may_and_all_at_once(tmp_path, capsys):
    """``compare --out DIR``: a folder holding a user's files is refused before anything is
    computed, unless --force (issue 39: mine/runs.csv was replaced); a comparison folder is
    replaced whole, the earlier comparison's files it no longer makes removed; a refused
    --baseline leaves an earlier comparison as it was."""
    _, logs = _tiny_campaign(tmp_path)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "runs.csv").write_text("my,table\n")
    args = ["compare", "--campaign", "small", "--by", "geometry.eta", "--logs", str(logs), "--out", str(mine)]
    capsys.readouterr()
    assert main(args) == 2
    assert "holding files that ucr3 compare did not write ('runs.csv')" in capsys.readouterr().err
    assert sorted(p.name for p in mine.iterdir()) == ["runs.csv"] and (mine / "runs.csv").read_text() == "my,table\n"
    assert main([*args, "--force"]) == 0 and (mine / "runs.csv").read_text().startswith("run_id,")
    prev = tmp_path / "prev"
    by_eta = ["compare", "--campaign", "small", "--by", "geometry.eta", "--logs", str(logs), "--out", str(prev)]
    assert main(by_eta) == 0
    before = _hashes(prev)
    assert main([*by_eta, "--baseline", "9.9"]) == 2 and _hashes(prev) == before
    manifest = prev / ".ucr3-compare.json"
    listed = json.loads(manifest.read_text())["files"]
    assert sorted(listed) == sorted(p.name for p in prev.iterdir() if p != manifest)
    (prev / "old_figure.png").write_bytes(b"an earlier comparison's figure")
    manifest.write_text(json.dumps({"files": [*listed, "old_figure.png"]}))
    assert main([*by_eta[:4], "tolerances.scale", *by_eta[5:]]) == 0  # the same folder, by another key
    assert not (prev / "old_figure.png").exists() and sorted(json.loads(manifest.read_text())["files"]) == sorted(listed)
    assert not list(tmp_path.glob(".prev.*"))  # no staging folder left


def test_no_verb_reads_or_writes_through_a_linked_run_folder_or_a_run_id_that_is_a_path(tmp_path, capsys):
    """Run ids in results.parquet are names checked against the logs root (issue 39: a run id
    '../../../../outside/fake' or an absolute path was read and plotted); a run folder that is a
    symbolic link is no run for any verb: compare and show leave it out naming it, run refuses
    to write through it."""
    import shutil

    import pandas as pd

    small, logs = _tiny_campaign(tmp_path)
    camp = logs / "small"
    table_path = camp / "results.parquet"
    table = pd.read_parquet(table_path)
    outside = tmp_path / "outside" / "fake"
    shutil.copytree(camp / table["run_id"].iloc[0], outside)
    for bad in ("../../../../outside/fake", str(outside)):
        table.assign(run_id=[bad, *table["run_id"].iloc[1:]]).to_parquet(table_path)
        capsys.readouterr()
        assert main(["compare", "--campaign", "small", "--by", "geometry.eta", "--logs", str(logs)]) == 2
        assert "is no run folder of" in capsys.readouterr().err
    table.drop(columns="status").to_parquet(table_path)
    assert main(["compare", "--campaign", "small", "--by", "geometry.eta", "--logs", str(logs)]) == 2
    err = capsys.readouterr().err
    assert "has no column 'status'" in err and "Traceback" not in err
    table.to_parquet(table_path)
    run = camp / table["run_id"].iloc[0]
    shutil.rmtree(outside)
    run.rename(outside)
    run.symlink_to(outside)
    assert main(["compare", "--campaign", "small", "--by", "geometry.eta", "--logs", str(logs)]) == 2
    assert "is no run folder of" in capsys.readouterr().err
    assert main(["show", run.name, "--logs", str(logs)]) == 2
    err = capsys.readouterr().err
    assert f"no run '{run.name}'" in err and "Traceback" not in err
    before = _hashes(outside)
    assert main(["run", str(small), "--logs", str(logs), "--quiet", "--jobs", "1", "--rerun", "all"]) == 2
    assert "is a symbolic link, not a folder ucr3 made" in capsys.readouterr().err and _hashes(outside) == before
    ids = table["run_id"].iloc[1]
    assert main(["compare", ids, ids, "--logs", str(logs)]) == 2 and "twice" in capsys.readouterr().err


def _cli_within(args, timeout=120):
    """``ucr3 ARGS`` in a process of its own: ``(exit code, stderr)``; a process still running
    after ``timeout`` s (a hang: it would wait forever) is ended, with its group, and fails the test."""
    import os
    import signal
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "pipeline", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        _, err = proc.communicate(timeout=timeout)
        return proc.returncode, err
    except subprocess.TimeoutExpired:
        pytest.fail(f"ucr3 {' '.join(args)} still waits after {timeout} s")
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def test_what_is_not_a_regular_file_is_never_opened_to_be_read(tmp_path):
    """A FIFO where a run's result.json, error.txt or the catalog is expected, a FIFO or a link to
    /dev/zero as a join's input, and a 3 GB sparse tracker log: each command answers, without
    waiting for a writer or reading without end (issue 39: plan, verify, status and join hung,
    /dev/zero was read until the machine ran out of memory)."""
    import os
    import shutil

    small, logs = _tiny_campaign(tmp_path)
    runs = sorted((logs / "small").glob("small-*"))
    (runs[0] / "result.json").unlink()
    os.mkfifo(runs[0] / "result.json")
    for args in (["plan", str(small)], ["verify", "small"]):
        code, err = _cli_within([*args, "--logs", str(logs)])
        assert code in (0, 1) and "Traceback" not in err, err
    shutil.rmtree(runs[0])
    (runs[1] / "result.json").unlink()
    os.mkfifo(runs[1] / "error.txt")
    code, err = _cli_within(["verify", "--rebuild-catalog", "--logs", str(logs)])
    assert "Traceback" not in err, err
    (logs / "catalog.sqlite").unlink()
    os.mkfifo(logs / "catalog.sqlite")
    code, err = _cli_within(["status", "--logs", str(logs)])
    assert code == 0 and "not a regular file" in err, err
    controller = tmp_path / "controller.csv"
    controller.write_text("time,r1,r2,r3\n0,300,300,300\n")
    os.mkfifo(tmp_path / "tracker.csv")
    (tmp_path / "zero.csv").symlink_to("/dev/zero")
    with open(tmp_path / "sparse.csv", "wb") as f:
        f.truncate(3 * 1024**3)
    for tracker in ("tracker.csv", "zero.csv", "sparse.csv"):
        code, err = _cli_within(["measurements", "join", str(tmp_path / tracker), str(controller), "--out", str(tmp_path / "j.csv")])
        assert code == 2 and ("not a regular file" in err or "more than the 2 GiB" in err) and "Traceback" not in err, err
    assert not (tmp_path / "j.csv").exists()


def test_status_show_and_table_say_what_the_run_folder_says(tmp_path, capsys):
    """A complete run whose result.json became ``[]`` reads as damaged in status, show and table
    (issue 39: only plan and verify saw it); a config.json naming another run fails verify; a
    run-id prefix matches as typed (case and all)."""
    import json

    small, logs = _tiny_campaign(tmp_path)
    runs = sorted((logs / "small").glob("small-*"))
    (runs[0] / "result.json").write_text("[]")
    capsys.readouterr()
    assert main(["status", "small", "--logs", str(logs)]) == 0
    line = next(row for row in capsys.readouterr().out.splitlines() if runs[0].name in row)
    assert "damaged" in line
    assert main(["show", runs[0].name, "--logs", str(logs)]) == 0 and "status damaged" in capsys.readouterr().out
    assert main(["table", "small", "--logs", str(logs), "--columns", "run_id,status", "--format", "csv"]) == 0
    assert f"{runs[0].name},damaged" in capsys.readouterr().out
    cfg = json.loads((runs[1] / "config.json").read_text())
    (runs[1] / "config.json").write_text(json.dumps({**cfg, "run_id": runs[2].name}))
    assert main(["verify", "small", "--logs", str(logs)]) == 1
    out = capsys.readouterr().out
    assert f"config.json names the run '{runs[2].name}', not this folder's {runs[1].name}" in out
    assert main(["show", runs[3].name.upper(), "--logs", str(logs)]) == 2
    assert main(["show", runs[3].name[:-4], "--logs", str(logs)]) == 0


@pytest.mark.parametrize("factor", [1000.0, 10.0])
def test_measurements_in_other_units_are_refused_naming_the_units(tmp_path, capsys, factor):
    """Positions in micrometres (x 1000) or cm-as-mm (x 10) are refused before anything is
    fitted, the units named (issue 39: x 1000 ended in 'RuntimeError: the calibration run
    failed')."""
    import pandas as pd

    frame = pd.read_csv(pathlib.Path(__file__).parent.parent / "experiments" / "data" / "robot_measurements.csv")
    frame[["x_E", "y_E", "z_E"]] *= factor
    path = tmp_path / "scaled.csv"
    frame.to_csv(path, index=False)
    capsys.readouterr()
    assert main(["calibrate", str(path), "--logs", str(tmp_path / "logs")]) == 2
    err = capsys.readouterr().err
    assert "times as far from the base origin as the start model's" in err
    assert "wrong units?" in err and "Traceback" not in err and not (tmp_path / "logs").exists()


def test_long_inputs_are_quoted_short_and_damaged_records_are_said_not_raised(tmp_path, capsys):
    """A 60,000-digit override, a --columns of 60,000 characters and a tracker file with a 1 MB
    target name each give a message of a few hundred characters naming the key (issue 39: 63 KB
    and 600 KB echoes, an override that named no key); a truncated arrays.npz in show and a text
    duration in a catalog row are said, not tracebacks."""
    import sqlite3

    import pandas as pd

    small, logs = _tiny_campaign(tmp_path)
    capsys.readouterr()
    assert main(["plan", str(small), "--logs", str(logs), "tolerance.n_samples=" + "1" * 60000]) == 2
    err = capsys.readouterr().err
    assert "'tolerance.n_samples'" in err and len(err) < 600
    assert main(["plan", str(small), "--logs", str(logs), "tolerance.n_samples=" + "1" * 6000]) == 2
    err = capsys.readouterr().err
    assert "the value of 'tolerance.n_samples' is not a number Python can hold" in err and len(err) < 600
    assert main(["table", "small", "--logs", str(logs), "--columns", "x" * 60000]) == 2
    err = capsys.readouterr().err
    assert "'--columns' option names unknown columns" in err and len(err) < 2000
    tracker = pd.read_csv(pathlib.Path(__file__).parent.parent / "experiments" / "data" / "tracker_measurements.csv")
    tracker.loc[0, "target"] = "A" * 1_000_000
    tracker.to_csv(tmp_path / "big.csv", index=False)
    shipped = (pathlib.Path(__file__).parent.parent / "experiments" / "tracker_calibration.toml").read_text()
    cal = write(tmp_path, shipped.replace('"data/tracker_measurements.csv"', f'"{tmp_path / "big.csv"}"'), "cal.toml")
    assert main(["plan", str(cal), "--logs", str(logs)]) == 2
    err = capsys.readouterr().err
    assert "column 'target' row 1 is a name of 1000000 characters" in err and len(err) < 1000
    run = sorted((logs / "small").glob("small-*"))[0]
    data = (run / "arrays.npz").read_bytes()
    (run / "arrays.npz").write_bytes(data[: len(data) // 2])
    assert main(["show", run.name, "--logs", str(logs)]) == 0
    assert "its files are not as its result.json records" in capsys.readouterr().out
    with contextlib.closing(sqlite3.connect(logs / "catalog.sqlite")) as db, db:
        db.execute("UPDATE runs SET duration_s = 'soon'")
    assert main(["status", "small", "--logs", str(logs)]) == 0
    assert "Traceback" not in capsys.readouterr().err


def test_the_last_edges_of_the_inputs(tmp_path, capsys):
    """The documented largest seed (2**63 - 1) is taken (it was refused by a message saying its
    range holds it); a task pose file of more rows than workspace.n_poses may ask for is refused;
    a FIFO is never replaced, --force or not; a control character from a file reaches the
    terminal escaped (issue 39)."""
    import os

    import pandas as pd

    seed = write(tmp_path, '[experiment]\nkind = "sensitivity"\nseed = 9223372036854775807\n', "seed.toml")
    assert load_campaign(seed).seed == 2**63 - 1
    poses = pd.DataFrame({"x_E": [0.0] * 100_001, "y_E": 0.0, "z_E": 400.0, "q0": 1.0, "q1": 0.0, "q2": 0.0, "q3": 0.0})
    poses.to_csv(tmp_path / "task.csv", index=False)
    task = write(tmp_path, f'[experiment]\nkind = "sensitivity"\n[workspace]\nposes = "{tmp_path / "task.csv"}"\n', "task.toml")
    with pytest.raises(ConfigError, match="100001 task poses, more than the 100000"):
        load_campaign(task)
    os.mkfifo(tmp_path / "out.geometry.json")
    data = pathlib.Path(__file__).parent.parent / "experiments" / "data" / "robot_measurements.csv"
    capsys.readouterr()
    assert main(["calibrate", str(data), "--out", str(tmp_path / "out.geometry.json"), "--force", "--logs", str(tmp_path / "logs")]) == 2
    assert "not a regular file" in capsys.readouterr().err and not (tmp_path / "logs").exists()
    named = tmp_path / "ctl\x1b[2J\x9b.csv"  # a file name with control characters, echoed in the message
    pd.read_csv(data).iloc[:3].to_csv(named, index=False)
    assert main(["calibrate", str(named), "--logs", str(tmp_path / "logs")]) == 2
    err = capsys.readouterr().err
    assert "\x1b" not in err and "\x9b" not in err and "\\x1b[2J" in err
