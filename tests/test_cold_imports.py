"""The read-only verbs answer without the numerics' import cost (issue 41, item 3): ``--help``,
``--version``, ``status``, ``table``, ``show``, ``plan`` (of the main job), ``verify`` and
``completion`` leave numba and scipy out of ``sys.modules``, over a logs root with runs of the
tolerance kind and of both calibration frames. Each verb runs in a fresh interpreter (a test
process has imported everything already); the check is what was imported, not a time."""

import json
import pathlib
import subprocess
import sys

import pytest

from pipeline.cli import main

ROOT = pathlib.Path(__file__).resolve().parent.parent

PROBE = """
import json, sys
from pipeline.cli import main
try:
    main(json.loads(sys.argv[1]))
except SystemExit:
    pass
print(json.dumps(sorted({m.split(".")[0] for m in sys.modules} & {"numba", "scipy", "matplotlib", "rerun", "llvmlite"})))
"""

TINY = """
[experiment]
name = "tiny"
kind = "tolerance"
[workspace]
n_poses = 8
[tolerance]
n_samples = 8
batch_size = 8
"""


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """A logs root with a small tolerance run and the shipped robot and tracker calibrations."""
    folder = tmp_path_factory.mktemp("cold")
    (folder / "tiny.toml").write_text(TINY)
    for config in (folder / "tiny.toml", ROOT / "experiments" / "robot_calibration.toml", ROOT / "experiments" / "tracker_calibration.toml"):
        assert main(["run", str(config), "--logs", str(folder / "logs"), "--quiet"]) == 0
    return folder / "logs"


def imported(args: list) -> list:
    out = subprocess.run([sys.executable, "-c", PROBE, json.dumps(args)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_the_read_only_verbs_import_neither_numba_nor_scipy(logs):
    runs = sorted(p.name for p in logs.glob("*/*-*") if p.is_dir())
    assert len(runs) == 3
    verbs = [
        ["--help"],
        ["--version"],
        ["completion", "bash"],
        ["status", "--logs", str(logs)],
        *(["table", campaign, "--logs", str(logs)] for campaign in ("tiny", "robot_calibration", "tracker_calibration")),
        *(["show", run, "--logs", str(logs)] for run in runs),
        ["plan", str(ROOT / "experiments" / "tolerance_sweep.toml"), "--logs", str(logs)],
        ["verify", "--logs", str(logs)],
        ["note", runs[0], "--logs", str(logs)],
        ["tag", runs[0], "--logs", str(logs)],
        ["gc", "--logs", str(logs)],
    ]
    heavy = {" ".join(v[:2]): imported(v) for v in verbs}
    assert heavy == {k: [] for k in heavy}, heavy
    assert "numba" in imported(["run", str(logs.parent / "tiny.toml"), "--logs", str(logs), "--quiet", "--rerun", "all"])  # the probe sees a verb that computes


def test_status_and_table_read_a_result_only_when_it_changed(logs, monkeypatch, capsys):
    """The catalog keeps each complete run's ``result.json`` stamp (size, time, inode), so that
    ``status`` and ``table`` of 1,000 runs are one ``lstat`` a run, not a JSON parse
    (``benchmarks/bench_cli.py``); a file rewritten since, even to the same size, is read again
    and a record that is not the run's reads as damaged."""
    import pipeline.tracking.store as store

    reads = []
    real = store.read_result
    monkeypatch.setattr(store, "read_result", lambda *a, **k: reads.append(a[0]) or real(*a, **k))
    assert main(["status", "tiny", "--logs", str(logs)]) == 0 and "complete" in capsys.readouterr().out
    assert main(["table", "tiny", "--logs", str(logs)]) == 0
    assert reads == []
    (run,) = (logs / "tiny").glob("tiny-*")
    text = (run / "result.json").read_text()
    other = run.name[:-1] + ("0" if run.name[-1] != "0" else "1")  # another id of the same length: the same size
    (run / "result.json").write_text(text.replace(f'"run_id": "{run.name}"', f'"run_id": "{other}"'))
    capsys.readouterr()
    assert main(["status", "tiny", "--logs", str(logs)]) == 0 and "damaged" in capsys.readouterr().out and reads
    assert main(["table", "tiny", "--logs", str(logs)]) == 0 and "damaged" in capsys.readouterr().out
    (run / "result.json").write_text(text)


def test_table_columns_by_commas_or_spaces(logs, capsys):
    """``--columns a,b`` and ``--columns a b`` name the same columns (issue 42: the README's
    ``[--columns ...]`` read as space-separated gave "unrecognized arguments")."""
    capsys.readouterr()
    assert main(["table", "tiny", "--logs", str(logs), "--format", "csv", "--columns", "run_id,seed", "status"]) == 0
    by_both = capsys.readouterr().out
    assert main(["table", "tiny", "--logs", str(logs), "--format", "csv", "--columns", "run_id", "seed", "status"]) == 0
    assert capsys.readouterr().out == by_both and by_both.splitlines()[0] == "run_id,seed,status"


def test_progress_to_a_file_is_lines_not_a_bar(tmp_path):
    """With stderr a file (not a terminal), the campaign's progress is a line per tenth of the
    runs, no carriage returns (issue 42: about 200 updates on one line)."""
    (tmp_path / "c.toml").write_text(TINY + '[sweep]\ngrid = { "geometry.eta" = [1.2, 1.3, 1.4] }\n')
    err = tmp_path / "err.txt"
    with open(err, "w") as f:
        subprocess.run(
            [sys.executable, "-m", "pipeline", "run", str(tmp_path / "c.toml"), "--logs", str(tmp_path / "logs")],
            stderr=f,
            stdout=subprocess.DEVNULL,
            check=True,
            cwd=ROOT,
        )
    text = err.read_text()
    assert "\r" not in text
    assert [line.split(" runs done")[0] for line in text.splitlines() if "runs done" in line] == ["tiny: 1/3", "tiny: 2/3", "tiny: 3/3"]


def test_table_where_and_sort(tmp_path, capsys):
    """``ucr3 table --where EXPR --sort COL`` (issue 42): a condition on metrics, status and swept
    keys as the file names them selects the runs it holds for, in the order asked (``-COL``
    descending); a bad expression or sort column exits 2 naming the option and what it got."""
    (tmp_path / "c.toml").write_text(TINY + '[sweep]\ngrid = { "geometry.eta" = [1.2, 1.3, 1.4] }\n')
    logs = str(tmp_path / "logs")
    assert main(["run", str(tmp_path / "c.toml"), "--logs", logs, "--quiet"]) == 0
    capsys.readouterr()
    csv = ["table", "tiny", "--logs", logs, "--format", "csv", "--columns", "geometry.eta,position_p95"]
    assert main([*csv, "--where", "geometry.eta > 1.25 and status == 'complete'", "--sort=-geometry.eta"]) == 0
    rows = capsys.readouterr().out.splitlines()
    assert rows[0] == "param_geometry.eta,position_p95" and [r.split(",")[0] for r in rows[1:]] == ["1.4", "1.3"]
    assert main([*csv, "--sort", "position_p95"]) == 0
    p95 = [float(r.split(",")[1]) for r in capsys.readouterr().out.splitlines()[1:]]
    assert p95 == sorted(p95) and len(p95) == 3
    for bad, option in (("eta >> 1", "--where"), ("position_p95", "--where"), ("geometry.eta > 'x' +", "--where")):
        assert main([*csv, "--where", bad]) == 2
        err = capsys.readouterr().err
        assert f"The '{option}' option" in err and bad in err, err
    assert main([*csv, "--sort", "nope"]) == 2 and "'--sort' option" in capsys.readouterr().err


def test_a_campaign_reports_this_calls_runs_apart_from_the_whole_table(tmp_path):
    """``run_campaign(...).table`` holds the runs this call made (issue 42: after an override it
    held the earlier runs too, the rows looking like duplicates); ``.all_runs`` keeps every
    complete run, told apart by the override's ``param_`` column (``.latest``: ``.table``)."""
    from pipeline.execution.runner import run_campaign

    (tmp_path / "c.toml").write_text(TINY)
    first = run_campaign(tmp_path / "c.toml", logs_root=tmp_path / "logs", progress=False)
    again = run_campaign(tmp_path / "c.toml", logs_root=tmp_path / "logs", progress=False, overrides=["tolerance.n_samples=12"])
    assert len(first.table) == 1 and len(again.all_runs) == 2 and len(again.table) == 1
    assert again.table["param_tolerance.n_samples"].tolist() == [12]
    assert set(again.all_runs["run_id"]) == set(first.table["run_id"]) | set(again.table["run_id"])
    assert again.latest.equals(again.table)


def test_status_says_what_each_campaign_holds_on_disk(logs, capsys):
    """``ucr3 status`` gives each campaign's size on disk (issue 42: logs/ grew to 153 MB with
    nothing saying where): the bytes of its regular files, in MiB."""
    capsys.readouterr()
    assert main(["status", "--logs", str(logs)]) == 0
    line = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("robot_calibration:"))
    size = sum(p.stat().st_size for p in (logs / "robot_calibration").rglob("*") if p.is_file() and not p.is_symlink())
    shown = float(line.rsplit("; ", 1)[1].split()[0])
    unit = line.rsplit(" ", 3)[-3]
    assert line.endswith("on disk") and shown == pytest.approx(size / {"KiB": 1024, "MiB": 1024**2}[unit], abs=0.051), (line, size)
