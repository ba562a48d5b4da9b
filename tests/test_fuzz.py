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


def test_a_calibration_that_leaves_the_mechanism_fails_in_one_line(tmp_path, capsys):
    """Found by the test above: 4 poses (24 residuals for 23 parameters) let the fit move the
    structure until it does not assemble at a fitted pose; the run fails, and ucr3 calibrate says
    why in one line and exits 1 (it raised a traceback: no Jacobian at a pose that is not one)."""
    rows = [
        "385.5954095723492,303.948387674008,308.5904048367484,10.737765278002698,0.0,382.44181163283037,0.7870648564087219,0.6157075570134036,0.037855994529007106,-0.0001993015911056567",
        "353.4368769858829,274.84910051026435,318.926905892609,113.22217912880032,-173.25063886145273,362.49657068207756,0.783998649554723,0.488852345497907,0.3825826307643191,-0.0001800972468139719",
        "299.1721080259325,320.94549411555994,387.1217448895091,170.87076606502748,157.5543887466812,360.9212904468327,0.7519383099591967,-0.48051979034808545,0.45131959014038503,0.000369668843708571",
        "353.9722969446064,277.6544431633429,277.02153561061954,-1.4278520316901833,-224.13019680684513,373.42924522304645,0.8162512773693665,0.5776779310133949,-0.004693920969835768,-0.0001652842693432671",
    ]
    path = tmp_path / "m.csv"
    path.write_text("r1,r2,r3,x_E,y_E,z_E,q0,q1,q2,q3\n" + "\n".join(rows) + "\n")
    out = tmp_path / "g.json"
    code = main(["calibrate", str(path), "--logs", str(tmp_path / "logs"), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "does not assemble at the commanded lengths of 1 of the 4 fitted poses" in err and "measure more poses" in err
    assert not out.exists()
