"""Issue 22: hypothesis generates *structures*, not values: nesting far past any limit, and the
wrong JSON or TOML type at every level of an experiment file, a geometry file and a run's own
``result.json`` and ``config.json``. Every command that reads them must answer 0, 1 or 2, with no
traceback, one line on stderr when it refuses (2), and write nothing then; a run record of the
wrong shape is a damaged run that ``status``, ``plan`` and ``verify`` name and ``run`` redoes."""

import copy
import json
import shutil

import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.cli import main
from tests.factory import TINY, tree, write

BASE = {
    "experiment": {"name": "shape", "kind": "tolerance", "seed": 5},
    "workspace": {"n_poses": 4, "min_conditioning": 0.15},
    "tolerance": {"n_samples": 16, "batch_size": 8, "sobol_samples": 0},
    "geometry": {"eta": 1.36},
    "sweep": {"grid": {"tolerances.scale": [0.5, 1.0]}},
}


def _values(leaf):
    """Any value built from ``leaf``, a few levels of lists and tables deep."""
    return st.recursive(leaf, lambda inner: st.one_of(st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=6), inner, max_size=3)), max_leaves=8)


_scalars = st.one_of(st.booleans(), st.integers(-3, 10**20), st.floats(allow_nan=False), st.text(max_size=8))
toml_values = _values(_scalars)  # TOML has no null
json_values = _values(st.one_of(st.none(), _scalars))


def _nested(depth: int, table: bool) -> str:
    """TOML / JSON text of an inline table or array nested ``depth`` deep."""
    return ("{a=" * depth + "1" + "}" * depth) if table else ("[" * depth + "]" * depth)


def _paths(doc, prefix=()):
    """Every path (tuple of keys / indices) into ``doc``, the root included."""
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _paths(v, (*prefix, i))


def _replace(doc, path, value):
    if not path:
        return value
    doc = copy.deepcopy(doc)
    node = doc
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return doc


def _answer(args, capsys, root):
    """Run the CLI; the exit code and stderr, checking the contract: 0, 1 or 2, no traceback, one line
    when refused, nothing written under ``root`` when refused."""
    before = tree(root)
    code = main(args)  # an exception here is the traceback the contract forbids
    err = capsys.readouterr().err
    assert code in (0, 1, 2) and "Traceback" not in err, (code, err)
    if code == 2:
        lines = [line for line in err.splitlines() if not line.startswith("ucr3: the catalog")]
        assert len(lines) == 1, err
        assert tree(root) == before, "a refused command wrote something"
    return code, err


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_experiment_files_of_any_structure(tmp_path_factory, capsys, data):
    root = tmp_path_factory.mktemp("exp")
    path = data.draw(st.sampled_from(list(_paths(BASE))), label="where")
    if data.draw(st.booleans(), label="deep"):
        depth = data.draw(st.sampled_from([17, 40, 1000, 5000]), label="depth")
        key = ".".join(str(p) for p in path if isinstance(p, str)) or "geometry.eta"
        if "." not in key:
            key = f"{key}.x"
        section, _, name = key.rpartition(".")
        text = tomli_w.dumps({k: v for k, v in BASE.items() if k != section.split(".")[0]})
        text += f'\n[{section}]\n"{name}" = {_nested(depth, data.draw(st.booleans(), label="table"))}\n'
    else:
        doc = _replace(BASE, path, data.draw(toml_values, label="value"))
        text = tomli_w.dumps(doc if isinstance(doc, dict) else {"experiment": doc})
    cfg = root / "shape.toml"
    cfg.write_text(text)
    _answer(["run", str(cfg), "--dry-run", "--logs", str(root / "logs")], capsys, root)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_geometry_files_of_any_structure(tmp_path_factory, capsys, data):
    root = tmp_path_factory.mktemp("geo")
    good = {"eta": 1.36, "errors": {"r1": 0.01}}
    if data.draw(st.booleans(), label="deep"):
        text = '{"eta": 1.36, "errors": ' + _nested(data.draw(st.sampled_from([17, 1000, 5000]), label="depth"), False) + "}"
    else:
        text = json.dumps(_replace(good, data.draw(st.sampled_from(list(_paths(good))), label="where"), data.draw(json_values, label="value")))
    (root / "g.json").write_text(text)
    cfg = write(root, tomli_w.dumps({**BASE, "geometry": {"file": str(root / "g.json")}}), name="shape.toml")
    _answer(["run", str(cfg), "--dry-run", "--logs", str(root / "logs")], capsys, root)


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A complete campaign of 4 tiny runs, copied for each example."""
    from pipeline.execution.runner import run_campaign

    root = tmp_path_factory.mktemp("finished")
    cfg = write(root, TINY.format(name="small", extra=""), name="small.toml")
    assert run_campaign(cfg, logs_root=root / "logs", progress=False, n_jobs=1).ok
    return cfg, root / "logs"


RECORDS = settings(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@settings(RECORDS, max_examples=8)
@given(data=st.data())
def test_run_records_of_any_structure_are_damaged_runs(finished, tmp_path_factory, capsys, data):
    _records(finished, tmp_path_factory, capsys, data)


@pytest.mark.slow
@settings(RECORDS, max_examples=300)
@given(data=st.data())
def test_run_records_of_any_structure_are_damaged_runs_many(finished, tmp_path_factory, capsys, data):
    _records(finished, tmp_path_factory, capsys, data)


def _records(finished, tmp_path_factory, capsys, data):
    """One run's ``result.json`` or ``config.json`` replaced by another structure; the read commands
    answer within the contract, and (drawn) ``run`` redoes the run whole."""
    cfg, pristine = finished
    logs = tmp_path_factory.mktemp("records") / "logs"
    shutil.copytree(pristine, logs, symlinks=True)
    run = sorted((logs / "small").glob("small-*"))[data.draw(st.integers(0, 3), label="run")]
    name = data.draw(st.sampled_from(["result.json", "config.json"]), label="record")
    record = json.loads((run / name).read_text())
    if data.draw(st.booleans(), label="deep"):
        text = _nested(data.draw(st.sampled_from([17, 1000, 5000]), label="depth"), data.draw(st.booleans(), label="table"))
    else:
        where = data.draw(st.sampled_from(list(_paths(record))), label="where")
        text = json.dumps(_replace(record, where, data.draw(json_values, label="value")))
    (run / name).write_text(text)
    for args in (["status"], ["status", "small"], ["plan", str(cfg)], ["verify"], ["verify", "--rebuild-catalog"], ["table", "small"]):
        _answer([*args, "--logs", str(logs)], capsys, logs)
    if data.draw(st.booleans(), label="run again"):
        code, _ = _answer(["run", str(cfg), "--logs", str(logs), "--quiet", "--jobs", "1"], capsys, logs)
        assert code == 0
        assert main(["verify", "--logs", str(logs)]) == 0  # every run complete and whole again
        capsys.readouterr()


def test_a_record_of_the_wrong_shape_is_named_damaged_and_redone(finished, tmp_path, capsys):
    """The cases the probe found: `result.json` holding a list, a string, `"files": "x"`."""
    cfg, pristine = finished
    for i, bad in enumerate(("[1, 2]", '"text"', None)):
        logs = tmp_path / f"logs{i}"
        shutil.copytree(pristine, logs)
        run = sorted((logs / "small").glob("small-*"))[0]
        if bad is None:
            bad = json.dumps({**json.loads((run / "result.json").read_text()), "files": "x"})
        (run / "result.json").write_text(bad)
        assert main(["plan", str(cfg), "--logs", str(logs)]) == 0
        assert f"{run.name}" in (out := capsys.readouterr().out) and "damaged" in out
        assert main(["verify", "--rebuild-catalog", "--logs", str(logs)]) == 1
        assert f"damaged: {run.name}: result.json" in capsys.readouterr().out
        assert main(["status", "small", "--logs", str(logs)]) == 0
        assert main(["run", str(cfg), "--logs", str(logs), "--quiet", "--jobs", "1"]) == 0
        assert "1 completed now" in capsys.readouterr().out
        assert json.loads((run / "result.json").read_text())["status"] == "complete"
