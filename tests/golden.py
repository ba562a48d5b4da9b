"""Golden outputs for a refactoring: capture what a set of small campaigns writes
and prints, then check that a later checkout writes and prints the same bytes.

    python -m tests.golden capture DIR    # before the first move
    python -m tests.golden check DIR      # after each step: exit 1 on any difference

The campaigns are small copies of the shipped ones (one of each kind, the
shipped calibrations from measurement files, a sweep to compare). The code
version and the core fingerprint are pinned, so that a moved line of code
changes no byte. Compared byte for byte: each run's ``run.mcap``,
``history.json``, ``config.json`` and the arrays (each array's bytes: the
``.npz`` zip stamps the time), what each ``run.rrd`` and the comparison's
``runs.rrd`` hold (entities, columns and values, the blueprint's views; rerun
gives every row a fresh id), ``result.json`` without its times, the results
tables, the output of ``ucr3 status``/``table``/``show``/``replay --mcap``/``plan``,
and every CSV and PNG of ``ucr3 compare``. Wall-clock fields (times, durations,
worker names) are masked. Not a test: it takes a minute and needs two checkouts.
"""

import contextlib
import hashlib
import io
import json
import os
import pathlib
import re
import sys
import tempfile

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
PINNED_CODE = "ucr3 golden"

CAMPAIGNS = {
    "g_tolerance": """
[experiment]
kind = "tolerance"
seed = 7
[workspace]
n_poses = 24
[tolerance]
n_samples = 120
batch_size = 40
sobol_samples = 16
sobol_poses = 4
[sweep]
grid = { "geometry.eta" = [1.1, 1.36], "tolerances.scale" = [0.5, 1.0] }
seeds = [0, 1]
""",
    "g_sensitivity": """
[experiment]
kind = "sensitivity"
[workspace]
n_poses = 64
[sensitivity]
chunks = 4
[sweep]
grid = { "geometry.eta" = [1.0, 1.36, 2.0] }
""",
    "g_calibration": """
[experiment]
kind = "calibration"
seed = 3
[calibration]
n_poses = 20
n_validation = 20
[sweep]
grid = { "calibration.method" = ["paper", "lm", "map"] }
""",
    "g_mixed": """
[experiment]
kind = "sensitivity"
[workspace]
n_poses = 32
[tolerance]
n_samples = 60
batch_size = 30
sobol_samples = 0
[sweep]
grids = [
  { "geometry.eta" = [1.2, 1.6], "experiment.kind" = ["sensitivity"] },
  { "geometry.eta" = [1.2, 1.6], "experiment.kind" = ["tolerance"] },
]
""",
}
CAMPAIGNS["g_design"] = """
[experiment]
kind = "design"
seed = 2
[workspace]
n_poses = 24
[tolerance]
n_samples = 200
batch_size = 100
[design]
target = 0.5
[sweep]
grid = { "geometry.eta" = [1.2, 1.6] }
"""
COMPARES = [
    ("g_tolerance", "geometry.eta"),
    ("g_sensitivity", "geometry.eta"),
    ("g_calibration", "calibration.method"),
    ("g_mixed", "geometry.eta"),
    ("g_design", "geometry.eta"),
]
MASK = re.compile(r'("(started|finished|duration_s|compile_s|worker|owner|path|created|updated)": )("[^"]*"|[0-9.e+-]+)')
TIMES = re.compile(r"\b\d+(\.\d+)? ?s\b|\d{4}-\d\d-\d\d[ T][0-9:.]+|\b[a-z0-9-]+:\d{3,7}\b")


def _masked(text: str, logs: pathlib.Path) -> str:
    text = text.replace(str(logs), "<logs>").replace(str(logs.parent), "<out>")
    return TIMES.sub("<t>", MASK.sub(r"\1<masked>", text))


def rrd_digest(path: pathlib.Path) -> str:
    """What a recording holds, without rerun's fresh ids: per entity (static or not) its columns
    and values, sorted, and the views of its default blueprint; as a SHA-256."""
    import rerun.chunk as rc

    from pipeline.tracking.rrd import blueprint_views

    rows = []
    for chunk in rc.RrdReader(str(path)).store().stream():
        batch = chunk.to_record_batch().to_pydict()
        batch.pop("rerun.controls.RowId", None)
        rows.append(json.dumps([chunk.entity_path, chunk.is_static, batch], sort_keys=True, default=repr))
    views = json.dumps(blueprint_views(path), sort_keys=True)
    return hashlib.sha256(("\n".join(sorted(rows)) + views).encode()).hexdigest()


def _cli(*argv) -> str:
    from pipeline.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(argv))
        except SystemExit as exc:
            code = exc.code
    return f"$ ucr3 {' '.join(argv)}\n{out.getvalue()}exit {code}\n"


def produce(out: pathlib.Path) -> dict:
    """Run the campaigns into ``out/logs``; ``{name: sha256 or text}`` of what they wrote and printed."""
    os.environ["UCR3_CORE_FINGERPRINT"] = "golden"
    import pipeline.execution.runner as runner

    runner.code_version.cache_clear()
    runner.code_version = lambda: PINNED_CODE  # type: ignore[assignment]
    logs = out / "logs"
    configs = out / "configs"
    configs.mkdir(parents=True, exist_ok=True)
    found: dict = {}
    for name, text in CAMPAIGNS.items():
        path = configs / f"{name}.toml"
        path.write_text(text)
        found[f"cli/plan_{name}"] = _masked(_cli("plan", str(path), "--logs", str(logs)), logs)
        _cli("run", str(path), "--logs", str(logs), "--jobs", "2")
    shipped = ("robot_calibration", "tracker_calibration")
    for name in shipped:
        _cli("run", str(ROOT / "experiments" / f"{name}.toml"), "--logs", str(logs), "--jobs", "1")
    for name in [*CAMPAIGNS, *shipped]:
        found[f"cli/status_{name}"] = _masked(_cli("status", name, "--logs", str(logs)), logs)
        found[f"cli/table_{name}"] = _masked(_cli("table", name, "--logs", str(logs)), logs)
        found[f"cli/table_md_{name}"] = _masked(_cli("table", name, "--format", "markdown", "--logs", str(logs)), logs)
        for run in sorted(p for p in (logs / name).iterdir() if p.is_dir() and (p / "result.json").exists()):
            key = f"{name}/{run.name}"
            found[f"cli/show_{key}"] = _masked(_cli("show", run.name, "--logs", str(logs)), logs)
            found[f"cli/replay_{key}"] = _masked(_cli("replay", run.name, "--mcap", "--logs", str(logs)), logs)
            for f in ("run.mcap", "history.json", "config.json"):
                found[f"{key}/{f}"] = hashlib.sha256((run / f).read_bytes()).hexdigest()
            found[f"{key}/run.rrd"] = rrd_digest(run / "run.rrd")
            with np.load(run / "arrays.npz") as npz:
                for a in sorted(npz.files):
                    arr = npz[a]
                    found[f"{key}/arrays/{a}"] = f"{arr.dtype} {arr.shape} " + hashlib.sha256(np.ascontiguousarray(arr).tobytes()).hexdigest()
            result = json.loads((run / "result.json").read_text())
            result.pop("files", None)
            found[f"{key}/result.json"] = _masked(json.dumps(result, sort_keys=True, indent=1), logs)
        csv = logs / name / "results.csv"
        found[f"{name}/results.csv"] = _masked(csv.read_text(), logs) if csv.exists() else "missing"
    for name, by in COMPARES:
        found[f"cli/compare_{name}"] = _masked(_cli("compare", "--campaign", name, "--by", by, "--logs", str(logs)), logs)
        folder = logs / name / "compare"
        for f in sorted(folder.rglob("*")):
            if f.suffix in (".csv", ".png"):
                found[f"compare/{f.relative_to(logs)}"] = hashlib.sha256(f.read_bytes()).hexdigest()
            elif f.suffix == ".rrd":
                found[f"compare/{f.relative_to(logs)}"] = rrd_digest(f)
    return found


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2 or argv[0] not in ("capture", "check"):
        print(__doc__)
        return 2
    what, folder = argv[0], pathlib.Path(argv[1]).resolve()
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="ucr3-golden-") as tmp:
        found = produce(pathlib.Path(tmp))
    golden = folder / "golden.json"
    if what == "capture":
        golden.write_text(json.dumps(found, indent=1, sort_keys=True))
        print(f"captured {len(found)} outputs in {golden}")
        return 0
    expected = json.loads(golden.read_text())
    bad = [k for k in sorted(set(expected) | set(found)) if expected.get(k) != found.get(k)]
    (folder / "last.json").write_text(json.dumps(found, indent=1, sort_keys=True))
    for k in bad:
        print(f"differs: {k}")
        if isinstance(expected.get(k), str) and isinstance(found.get(k), str) and "\n" in (expected.get(k) or "") + (found.get(k) or ""):
            import difflib

            sys.stdout.writelines(list(difflib.unified_diff(expected.get(k, "").splitlines(True), found.get(k, "").splitlines(True), "before", "after"))[:40])
    print(f"{len(found) - len(bad)} of {len(set(expected) | set(found))} outputs identical" + ("" if bad else ": all"))
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
