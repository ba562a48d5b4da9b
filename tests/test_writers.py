"""Every verb that writes refuses an output that is one of its inputs, however the path is
spelled (issue 39): a property test over ``ucr3 calibrate --out``, ``ucr3 measurements join
--out`` (and its ``OUT.unmatched.csv``) and ``python -m pipeline.io.simulate``, with outputs
drawn from the inputs spelled as a bare name, ``./name``, ``sub/../name``, an absolute path, a
symbolic link and a hard link, with and without ``--force``: every input stays byte-identical."""

import contextlib
import hashlib
import os
import pathlib
import shutil
import tempfile

import numpy as np
import pandas as pd
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.cli import main

ROOT = pathlib.Path(__file__).resolve().parent.parent
SPELLINGS = ("name", "dot", "dotdot", "absolute", "symlink", "hardlink")


def _inputs(folder: pathlib.Path) -> dict:
    """The inputs of the writing verbs, made in ``folder``: a measurement file, a tracker log, a
    controller log and a tracker log named as a join's list of unmatched rows."""
    shutil.copy(ROOT / "experiments" / "data" / "robot_measurements.csv", folder / "robot.csv")
    times = 2.0 * np.arange(6)
    pd.DataFrame({"time": times, "r1": 300 + times, "r2": 310 - times, "r3": 305.0}).to_csv(folder / "controller.csv", index=False)
    tracker = pd.DataFrame({"time": np.repeat(times, 2) + 0.01, "target": ["T1", "T2"] * 6, "x": 1.0, "y": 2.0, "z": 3.0})
    tracker.to_csv(folder / "tracker.csv", index=False)
    tracker.to_csv(folder / "j.unmatched.csv", index=False)
    (folder / "sub").mkdir()
    return {name: folder / name for name in ("robot.csv", "controller.csv", "tracker.csv", "j.unmatched.csv")}


@contextlib.contextmanager
def _inputs_here():
    """The inputs (:func:`_inputs`) in a fresh temporary folder, made the current one for the
    block (hypothesis runs many examples in one test: no function-scoped fixture)."""
    here = os.getcwd()
    with tempfile.TemporaryDirectory() as tmp:
        inputs = _inputs(pathlib.Path(tmp))
        os.chdir(tmp)
        try:
            yield inputs
        finally:
            os.chdir(here)


def _spelled(path: pathlib.Path, how: str) -> str:
    """``path`` (in the current folder) spelled ``how``; a link is made beside it."""
    if how == "name":
        return path.name
    if how == "dot":
        return f"./{path.name}"
    if how == "dotdot":
        return f"sub/../{path.name}"
    if how == "absolute":
        return str(path.resolve())
    link = path.with_name(f"{how}-{path.name}")
    if not link.exists():
        (os.symlink if how == "symlink" else os.link)(path.name if how == "symlink" else path, link)
    return link.name


def _digests(files) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


#: Each writing verb and its inputs (the outputs drawn from them).
VERBS = {
    "calibrate": ("robot.csv",),
    "join": ("tracker.csv", "controller.csv"),
    "join-sidecar": ("j.unmatched.csv", "controller.csv"),  # the tracker log named as OUT.unmatched.csv of OUT = j.csv
}


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(verb=st.sampled_from(sorted(VERBS)), pick=st.integers(0, 1), how=st.sampled_from(SPELLINGS), force=st.booleans())
def test_no_writing_verb_writes_over_an_input_however_spelled(verb, pick, how, force, capsys):
    """An output (or its sidecar) that is one of the verb's inputs, however spelled, is refused
    before anything is written, ``--force`` or not: every input stays byte-identical."""
    with _inputs_here() as inputs:
        own = VERBS[verb]
        target = inputs[own[pick % len(own)]]
        out = _spelled(target, how)
        before = _digests(inputs.values())
        extra = ["--force"] if force else []
        if verb == "calibrate":
            code = main(["calibrate", "robot.csv", "--out", out, "--logs", "logs", *extra])
        elif verb == "join":
            code = main(["measurements", "join", "tracker.csv", "controller.csv", "--out", out, *extra])
        else:  # OUT whose OUT.unmatched.csv is the tracker log (spelled as drawn), or OUT the controller log
            named = out[: -len(".unmatched.csv")] + ".csv" if out.endswith(".unmatched.csv") else out
            if how in ("symlink", "hardlink") and target.name == "j.unmatched.csv":  # the sidecar of a link's name: that name's
                named = "j.csv"
            code = main(["measurements", "join", out if target.name == "j.unmatched.csv" else "j.unmatched.csv", "controller.csv", "--out", named, *extra])
        assert _digests(inputs.values()) == before, (verb, target.name, how, force)
        assert code == 2 and "names an input" in capsys.readouterr().err


@settings(max_examples=10, deadline=None)
@given(how=st.sampled_from(SPELLINGS), force=st.booleans())
def test_the_simulator_never_writes_over_a_file_it_did_not_write(how, force):
    """``python -m pipeline.io.simulate OUT``: OUT a measurement file the simulator did not make,
    however spelled, is refused without --force; with it, only OUT and OUT.truth.json change."""
    from pipeline.io.simulate import main as simulate

    with _inputs_here() as inputs:
        out = _spelled(inputs["robot.csv"], how)
        others = [p for p in inputs.values() if p.name != "robot.csv"]
        before, mine = _digests(others), _digests([inputs["robot.csv"]])
        with contextlib.suppress(SystemExit):
            simulate([out, "--poses", "8", *(["--force"] if force else [])])
        assert _digests(others) == before
        if not force:
            assert _digests([inputs["robot.csv"]]) == mine
