"""Issue 22 (reliability, third pass), the classes closed so far: nothing reaches TOML
unparsed (3), options checked before anything runs (4), structure errors in overrides are
messages (2, overrides), and no message echoes a received value or key without a limit (12).
Each is a class: every case of it exits 2 with one line, naming the argument, and writes
nothing."""

import contextlib

import pytest

from pipeline.cli import main
from pipeline.config import ConfigError, load_campaign
from pipeline.config.overrides import parse_override
from tests.test_overrides import tree
from tests.test_pipeline import TOLERANCE, write


@pytest.fixture
def small(tmp_path):
    return write(tmp_path, TOLERANCE.format(name="small", extra=""))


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
    import pathlib
    import shutil

    data = pathlib.Path(__file__).resolve().parents[1] / "experiments" / "data" / "robot_measurements.csv"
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
    from tests.test_reliability import TINY

    small = write(tmp_path, TINY.format(name="small", extra=""))
    assert run_campaign(small, logs_root=tmp_path / "logs", progress=False, n_jobs=1).ok
    with Catalog(tmp_path / "logs" / "catalog.sqlite") as cat:
        ids = sorted(r["run_id"] for r in cat.runs("small"))
        assert cat.run("%") is None and cat.run("small_") is None and cat.run("_mall") is None and cat.run("small%") is None
        assert sorted(cat.run("small-")) == ids  # a real prefix: ambiguous, the candidates
        assert cat.run(ids[0][:14])["run_id"] == ids[0]  # a unique prefix: that run
        assert cat.run(ids[0])["run_id"] == ids[0]
