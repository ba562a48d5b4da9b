"""Finding and pruning runs (issue 42, part 1): tags and notes kept with a run (not in its
identity), shown by ``show`` and ``table``, exported to MLflow; ``ucr3 gc`` that lists before it
deletes, never deletes a complete run of the latest invocation, and leaves the catalog, the
results table and ``ucr3 verify`` agreeing."""

import pandas as pd
import pytest

from pipeline.cli import main
from pipeline.execution.runner import run_campaign
from pipeline.tracking.annotations import ANNOTATIONS_NAME, annotate, read_annotations
from tests.factory import TINY, write


@pytest.fixture
def two_invocations(tmp_path):
    """A 4-run campaign run twice: as written, then with an override (4 superseded runs, 4 latest)."""
    path = write(tmp_path, TINY.format(name="small", extra=""))
    logs = tmp_path / "logs"
    first = run_campaign(path, logs_root=logs, progress=False)
    again = run_campaign(path, logs_root=logs, progress=False, overrides=["tolerance.n_samples=24"])
    assert first.n_completed == again.n_completed == 4
    return path, logs, first, again


def _csv(capsys) -> pd.DataFrame:
    import io

    return pd.read_csv(io.StringIO(capsys.readouterr().out))


def test_tags_and_notes_are_shown_filtered_on_and_change_no_run_id(two_invocations, capsys):
    path, logs, first, again = two_invocations
    run = again.table["run_id"][0]
    assert main(["tag", run[:14], "reviewed=yes", "bench=B2", "--logs", str(logs)]) == 0
    assert capsys.readouterr().out.strip() == f"{run}: tags bench=B2, reviewed=yes"
    assert main(["note", run, "the", "encoder", "of", "limb", "2", "was", "replaced", "--logs", str(logs)]) == 0
    assert "the encoder of limb 2 was replaced" in capsys.readouterr().out
    assert main(["show", run, "--logs", str(logs)]) == 0
    shown = capsys.readouterr().out
    assert "  tags bench=B2, reviewed=yes" in shown and "the encoder of limb 2 was replaced" in shown
    assert main(["table", "small", "--last", "--format", "csv", "--where", "tag_reviewed == 'yes'", "--logs", str(logs)]) == 0
    rows = _csv(capsys)
    assert rows["run_id"].tolist() == [run] and rows["tag_bench"].tolist() == ["B2"] and rows["note"].tolist() == ["the encoder of limb 2 was replaced"]
    # not the run's identity: the same campaign plans the same ids, and nothing is redone
    rerun = run_campaign(path, logs_root=logs, progress=False, overrides=["tolerance.n_samples=24"])
    assert rerun.n_skipped == 4 and rerun.table["run_id"].tolist() == again.table["run_id"].tolist()
    assert main(["verify", "--logs", str(logs)]) == 0
    capsys.readouterr()
    assert main(["tag", run, "--remove", "bench", "--logs", str(logs)]) == 0
    assert read_annotations(logs / "small" / run)["tags"] == {"reviewed": "yes"}


@pytest.mark.parametrize(
    "argv, says",
    [
        (["tag", "RUN", "reviewed"], "KEY=VALUE"),
        (["tag", "RUN", "mlflow.note=x"], "may not begin with"),
        (["tag", "RUN", "2nd=x"], "a letter then"),
        (["tag", "RUN", "--remove", "absent"], "'--remove' option names a tag the run does not have"),
        (["tag", "nosuchrun", "a=b"], "no run 'nosuchrun'"),
    ],
)
def test_a_bad_tag_exits_2_naming_it_and_writes_nothing(two_invocations, capsys, argv, says):
    _, logs, _, again = two_invocations
    run = again.table["run_id"][0]
    argv = [run if a == "RUN" else a for a in argv]
    assert main([*argv, "--logs", str(logs)]) == 2
    assert says in capsys.readouterr().err
    assert not (logs / "small" / run / ANNOTATIONS_NAME).exists()


def test_a_foreign_annotations_file_is_named_and_kept(two_invocations, capsys):
    _, logs, _, again = two_invocations
    run = again.table["run_id"][0]
    target = logs / "small" / run / ANNOTATIONS_NAME
    target.write_text("my own notes\n")
    assert main(["tag", run, "a=b", "--logs", str(logs)]) == 2
    assert str(target) in capsys.readouterr().err and target.read_text() == "my own notes\n"
    assert main(["table", "small", "--logs", str(logs)]) == 0  # the table is still shown


def test_two_writers_at_once_lose_nothing(two_invocations):
    from concurrent.futures import ThreadPoolExecutor

    _, logs, _, again = two_invocations
    folder = logs / "small" / again.table["run_id"][0]
    with ThreadPoolExecutor(4) as pool:
        list(pool.map(lambda k: annotate(folder, tags={f"k{k}": str(k)}, note=f"note {k}"), range(16)))
    data = read_annotations(folder)
    assert data["tags"] == {f"k{k}": str(k) for k in range(16)} and sorted(n["text"] for n in data["notes"]) == sorted(f"note {k}" for k in range(16))


def test_gc_lists_before_it_deletes_and_keeps_the_latest_runs(two_invocations, capsys):
    _, logs, first, again = two_invocations
    old, latest = set(first.table["run_id"]), set(again.table["run_id"])
    (logs / "small" / sorted(old)[0] / "mine.ipynb").write_text("{}")  # a user's file in an old run's folder
    assert main(["gc", "--dry-run", "--logs", str(logs)]) == 0
    listed = capsys.readouterr().out
    assert listed.startswith("would delete 3 runs") and all(r in listed for r in old)
    assert f"kept {sorted(old)[0]}" in listed and "mine.ipynb" in listed
    assert main(["gc", "--logs", str(logs)]) == 0  # without --yes: only listed
    capsys.readouterr()
    assert all((logs / "small" / r).is_dir() for r in old | latest)
    assert main(["gc", "small", "--superseded", "--yes", "--logs", str(logs)]) == 0
    assert capsys.readouterr().out.startswith("deleted 3 runs")
    gone = old - {sorted(old)[0]}
    assert not any((logs / "small" / r).exists() for r in gone) and all((logs / "small" / r).is_dir() for r in latest)
    assert not list((logs / "small").glob(".*.gc"))
    assert main(["status", "small", "--logs", str(logs)]) == 0
    status = capsys.readouterr().out
    assert "5 runs" in status and not any(r in status for r in gone)
    table = pd.read_parquet(logs / "small" / "results.parquet")
    assert set(table["run_id"]) == latest | {sorted(old)[0]} and table["latest"].sum() == 4
    assert main(["verify", "--logs", str(logs)]) == 0 and "0 damaged" in capsys.readouterr().out
    assert main(["gc", "--yes", "--logs", str(logs)]) == 0
    assert capsys.readouterr().out.startswith("deleted 0 runs")


def test_gc_of_a_failed_run_of_the_latest_invocation_leaves_it_missing(two_invocations, capsys):
    path, logs, _, again = two_invocations
    run = again.table["run_id"][1]
    (logs / "small" / run / "result.json").unlink()  # made damaged: its record gone
    assert main(["verify", "--logs", str(logs)]) in (0, 1)
    capsys.readouterr()
    assert main(["gc", "small", "--failed", "--yes", "--logs", str(logs)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("deleted 1 runs") and run in out
    table = pd.read_parquet(logs / "small" / "results.parquet").set_index("run_id")
    assert table.loc[run, "status"] == "missing"
    redo = run_campaign(path, logs_root=logs, progress=False, overrides=["tolerance.n_samples=24"])
    assert redo.n_completed == 1 and redo.n_skipped == 3


def test_gc_refuses_a_running_campaign(two_invocations, capsys):
    from pipeline.execution.runner import campaign_lock

    _, logs, _, _ = two_invocations
    with campaign_lock(logs / "small", "small"):
        assert main(["gc", "--yes", "--logs", str(logs)]) == 2
    assert "campaign small is running" in capsys.readouterr().err
    assert len([p for p in (logs / "small").iterdir() if p.name.startswith("small-")]) == 8  # nothing deleted


def test_export_carries_tags_and_notes_and_brings_them_up_to_date(two_invocations, tmp_path, monkeypatch, capsys):
    mlflow = pytest.importorskip("mlflow")
    monkeypatch.chdir(tmp_path)
    _, logs, _, again = two_invocations
    run = again.table["run_id"][0]
    annotate(logs / "small" / run, tags={"reviewed": "yes", "bench": "B2"}, note="first note")
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    assert main(["export", "mlflow", "small", "--tracking-uri", uri, "--logs", str(logs)]) == 0
    mlflow.set_tracking_uri(uri)

    def tags_of():
        found = mlflow.search_runs(experiment_names=["small"])
        return found[found["tags.ucr3.run_id"] == run].iloc[0]

    row = tags_of()
    assert row["tags.reviewed"] == "yes" and row["tags.bench"] == "B2" and "first note" in row["tags.mlflow.note.content"]
    annotate(logs / "small" / run, remove=["bench"], tags={"reviewed": "no"}, note="second note")
    assert main(["export", "mlflow", "small", "--tracking-uri", uri, "--logs", str(logs)]) == 0
    row = tags_of()
    assert row["tags.reviewed"] == "no" and pd.isna(row.get("tags.bench")) and "second note" in row["tags.mlflow.note.content"]
