"""Fuzzing the boundary (issue 14): hypothesis writes experiment files (valid shapes with
hostile values, and random mutations of the shipped configs) and measurement files;
``ucr3 run --dry-run`` and ``ucr3 calibrate`` must answer 0, 1 or 2 with no traceback,
and write nothing when they answer 2. CI runs a few hundred examples, ``-m slow`` more."""

import pathlib
import string

import pandas as pd
import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.cli import main
from pipeline.config.schema import valid_keys

ROOT = pathlib.Path(__file__).resolve().parents[1]
SHIPPED = sorted((ROOT / "experiments").glob("*.toml"))
EXAMPLE = ROOT / "experiments" / "data" / "robot_measurements.csv"
KEYS = sorted(valid_keys())

hostile = st.one_of(
    st.integers(min_value=-(10**30), max_value=10**30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -1, 1, 0.5, 1e-300, 1e300, 2**63, "", "normal", "../../etc/passwd", "/dev/zero", "a" * 300]),
    st.text(alphabet=string.printable, max_size=20),
    st.booleans(),
    st.lists(st.one_of(st.integers(-5, 500), st.floats(-1e3, 1e3)), max_size=3),
    st.dictionaries(st.sampled_from(["r1", "A1_z", "x", ""]), st.floats(-20, 20), max_size=2),
)


@st.composite
def documents(draw):
    """An experiment file's contents: the right tables, hostile values at real keys (and a few unknown ones)."""
    doc: dict = {"experiment": {"kind": draw(st.one_of(st.sampled_from(["tolerance", "sensitivity", "calibration"]), hostile))}}
    if draw(st.booleans()):
        doc["experiment"]["name"] = draw(st.one_of(st.text(alphabet=string.ascii_letters + "-_/. ", min_size=0, max_size=120), hostile))
    for key in draw(st.lists(st.sampled_from(["seed", "description", "other"]), max_size=2, unique=True)):
        doc["experiment"][key] = draw(hostile)
    for key in draw(st.lists(st.sampled_from(KEYS), max_size=4, unique=True)):
        section, name = key.split(".", 1)
        doc.setdefault(section, {})[name] = draw(hostile)
    if draw(st.booleans()):
        doc.setdefault("sweep", {})["grid"] = {draw(st.sampled_from([*KEYS[:20], "nope.key"])): draw(st.lists(hostile, max_size=3))}
    if draw(st.booleans()):
        doc.setdefault("execution", {})[draw(st.sampled_from(["n_jobs", "backend", "scheduler", "threads_per_run", "other"]))] = draw(hostile)
    doc.setdefault("workspace", {}).setdefault("n_poses", 4)  # small, so the valid ones stay quick
    return doc


@st.composite
def mutated(draw):
    """A shipped config's text with a few characters deleted, inserted or replaced."""
    text = bytearray(draw(st.sampled_from(SHIPPED)).read_bytes())
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, max(0, len(text) - 1)))
        op = draw(st.sampled_from(["delete", "insert", "replace"]))
        byte = draw(st.integers(0, 255))
        if op == "delete" and text:
            del text[i]
        elif op == "insert":
            text.insert(i, byte)
        elif text:
            text[i] = byte
    return bytes(text)


def _dry_run(tmp_path, data: bytes, capsys):
    cfg = tmp_path / "fuzz.toml"
    cfg.write_bytes(data)
    logs = tmp_path / "fuzz-logs"
    code = main(["run", str(cfg), "--logs", str(logs), "--dry-run"])
    err = capsys.readouterr().err
    assert code in (0, 1, 2), code
    assert "Traceback" not in err, err
    assert not logs.exists()  # a dry run writes nothing, whatever it answers


def _to_toml(doc) -> bytes:
    try:
        return tomli_w.dumps(doc).encode()
    except (TypeError, ValueError):  # a value TOML cannot hold: the raw repr, which the loader must refuse cleanly
        return repr(doc).encode()


def fuzz(n):
    """Settings of a fuzz test of ``n`` examples (no deadline: a dry run may sample a workspace)."""
    return settings(max_examples=n, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow], database=None)


@fuzz(150)
@given(doc=documents())
def test_hostile_documents_get_an_answer_not_a_traceback(tmp_path, capsys, doc):
    _dry_run(tmp_path, _to_toml(doc), capsys)


@fuzz(150)
@given(data=mutated())
def test_mutated_shipped_configs_get_an_answer_not_a_traceback(tmp_path, capsys, data):
    _dry_run(tmp_path, data, capsys)


@pytest.mark.slow
@fuzz(2000)
@given(doc=documents(), data=mutated())
def test_more_hostile_and_mutated_configs(tmp_path, capsys, doc, data):
    _dry_run(tmp_path, _to_toml(doc), capsys)
    _dry_run(tmp_path, data, capsys)


@st.composite
def measurement_files(draw):
    """The shipped example with hostile edits: cells, columns, rows, encodings."""
    frame = pd.read_csv(EXAMPLE).iloc[: draw(st.integers(0, 60))].copy()
    for _ in range(draw(st.integers(0, 3))):
        edit = draw(st.sampled_from(["cell", "drop column", "duplicate rows", "scale column", "text cell"]))
        if frame.empty:
            break
        column = draw(st.sampled_from(list(frame.columns)))
        row = draw(st.integers(0, len(frame) - 1))
        if edit == "cell":
            frame.loc[frame.index[row], column] = draw(st.floats(allow_nan=True, allow_infinity=True))
        elif edit == "drop column":
            frame = frame.drop(columns=[column])
        elif edit == "duplicate rows":
            frame = pd.concat([frame, frame.iloc[: draw(st.integers(1, 5))]])
        elif edit == "scale column":
            factor = draw(st.sampled_from([1e-3, -1.0, 1e3, 0.0]))
            if frame[column].dtype.kind in "fi":  # a column an earlier edit made text stays as it is
                frame[column] = frame[column] * factor
        else:
            frame[column] = frame[column].astype(object)
            frame.loc[frame.index[row], column] = draw(st.text(max_size=5))
    text = frame.to_csv(index=False).encode()
    if draw(st.integers(0, 9)) == 0:
        text = draw(st.binary(max_size=200))
    return text


@fuzz(25)
@given(data=measurement_files())
def test_hostile_measurement_files_get_an_answer_not_a_traceback(tmp_path, capsys, data):
    path = tmp_path / "m.csv"
    path.write_bytes(data)
    logs, out = tmp_path / "cal-logs", tmp_path / "g.json"
    out.unlink(missing_ok=True)  # hypothesis reuses tmp_path across examples
    code = main(["calibrate", str(path), "--logs", str(logs), "--out", str(out)])
    err = capsys.readouterr().err
    assert code in (0, 1, 2), code
    assert "Traceback" not in err, err
    if code == 2:
        assert not out.exists()
