"""Export a campaign's runs to MLflow (``ucr3 export mlflow CAMPAIGN``; the optional
extra ``pip install -e '.[mlflow]' in a clone``).

One MLflow run per complete ucr3 run, in the MLflow experiment named after the
campaign:

* **parameters**: the swept values (``geometry.eta``, ...), ``seed``, ``kind``,
  and every key of the resolved run config as ``config.<section>.<key>``;
* **metrics**: each numeric field of the run's history at its iteration (the
  MLflow step), then the run's final metrics at the last step, unless the last
  history record already holds that value (so MLflow's latest value of a
  metric is the run's final one);
* **tags**: ``ucr3.run_id``, ``ucr3.config_hash``, ``ucr3.code_version``,
  ``ucr3.core``, ``ucr3.campaign``, ``ucr3.kind``, ``ucr3.worker``; the run's own tags
  (``ucr3 tag``) under their keys and its notes (``ucr3 note``) as its description
  (``mlflow.note.content``), updated on every export;
* **artifacts**: the run's files that its ``result.json`` lists (MCAP, rerun recording,
  JSON, arrays) and ``result.json`` itself, each a regular file of the run folder (never
  read through a link: a run folder cannot steer the export to another file).

Exporting again adds no run: a ucr3 run already in the experiment (same
``ucr3.run_id`` tag) is skipped, its tags and notes brought up to date. The logs are only read.
"""

import dataclasses
import json
import math
import pathlib
import time

from ..io.files import PathLike, check_name, quoted
from ..io.jsonio import read_json
from .catalog import run_folder
from .store import CONFIG_NAME, HISTORY_NAME, RESULT_NAME, is_number, read_result

#: MLflow's limits per ``log_batch`` call.
_MAX_METRICS, _MAX_PARAMS = 1000, 100
#: MLflow's limit on a parameter value's length.
_MAX_PARAM_CHARS = 6000


@dataclasses.dataclass
class ExportReport:
    """What :func:`export_mlflow` did: MLflow run ids by ucr3 run id, created and skipped."""

    experiment: str
    tracking_uri: str
    created: dict
    skipped: dict


def export_mlflow(logs_root: PathLike, campaign: str, tracking_uri: str | None = None) -> ExportReport:
    """Export the complete runs of ``campaign`` under ``logs_root`` to the MLflow tracking
    store ``tracking_uri`` (default: MLflow's, ``$MLFLOW_TRACKING_URI`` or ``./mlruns``)."""
    try:
        import mlflow
        import mlflow.exceptions
    except ImportError:
        raise ValueError("Exporting to MLflow needs the mlflow extra: pip install -e '.[mlflow]' in a clone") from None
    camp_dir = pathlib.Path(logs_root) / check_name(campaign)
    if not camp_dir.is_dir():
        raise ValueError(f"no campaign {campaign!r} under {logs_root} (run it first: ucr3 run experiments/{campaign}.toml)")
    folders = [run_folder(camp_dir.parent, campaign, d.name) for d in sorted(camp_dir.iterdir())]
    runs = [(d, read_result(d)) for d in folders if d is not None and d.is_dir()]
    runs = [(d, r) for d, r in runs if r is not None and r["run_id"] == d.name]
    created: dict = {}
    try:
        return _export(mlflow, campaign, runs, tracking_uri, created)
    except mlflow.exceptions.MlflowException as exc:
        first = str(exc).split(". ")[0][:200]
        raise ValueError(
            f"MLflow refused the tracking store {quoted(tracking_uri or mlflow.get_tracking_uri())} (the '--tracking-uri' option): {first}; "
            f"{len(created)} runs were exported before (exporting again skips them)"
        ) from None


def _export(mlflow, campaign: str, runs: list, tracking_uri: str | None, created: dict) -> ExportReport:
    """The body of :func:`export_mlflow`: ``created`` is filled as runs are exported."""
    from mlflow.entities import RunStatus
    from mlflow.tracking import MlflowClient

    if tracking_uri:
        mlflow.set_tracking_uri(tracking_uri)
    client = MlflowClient()
    experiment = client.get_experiment_by_name(campaign)
    experiment_id = experiment.experiment_id if experiment else client.create_experiment(campaign)
    existing = {}
    for r in client.search_runs([experiment_id], max_results=50000):
        if "ucr3.run_id" not in r.data.tags:
            continue
        if r.info.status == RunStatus.to_string(RunStatus.FINISHED):
            existing[r.data.tags["ucr3.run_id"]] = (r.info.run_id, r.data.tags)
        else:  # what an export that failed or was killed left: made again below
            client.delete_run(r.info.run_id)
    skipped: dict = {}
    for run_dir, result in runs:
        run_id = result["run_id"]
        if run_id in existing:
            mid, had = existing[run_id]
            _update_user_tags(client, mid, had, user_tags(run_dir))  # tags and notes given since the last export
            skipped[run_id] = mid
            continue
        made: list = []
        try:
            created[run_id] = _export_run(client, experiment_id, campaign, run_dir, result, made)
        except Exception as exc:
            for mid in made:  # nothing left RUNNING, nothing a next export would count as done
                client.delete_run(mid)
            if isinstance(exc, mlflow.exceptions.MlflowException):
                raise
            raise ValueError(
                f"the run {run_id} could not be exported ({type(exc).__name__}: {str(exc)[:200]}); {len(created)} exported before it, none left unfinished"
            ) from exc
    return ExportReport(campaign, mlflow.get_tracking_uri(), created, skipped)


def _export_run(client, experiment_id: str, campaign: str, run_dir: pathlib.Path, result: dict, made: list) -> str:
    """One ucr3 run as an MLflow run (its id appended to ``made`` as soon as it exists); its MLflow id."""
    from mlflow.entities import Metric, Param, RunStatus, RunTag

    run_id = result["run_id"]
    started, finished = int(1000 * result.get("started", 0)), int(1000 * result.get("finished", 0))
    tags = {
        "ucr3.run_id": run_id,
        "ucr3.config_hash": result.get("config_hash"),
        "ucr3.code_version": result.get("code_version"),
        "ucr3.core": result.get("core"),
        "ucr3.campaign": result.get("campaign"),
        "ucr3.kind": result.get("kind"),
        "ucr3.worker": result.get("worker"),
    }
    mine = user_tags(run_dir)
    tags.update(mine)
    tags[USER_KEYS] = json.dumps(sorted(mine))
    run = client.create_run(experiment_id, start_time=started, tags={k: str(v) for k, v in tags.items() if v is not None}, run_name=run_id)
    mid = run.info.run_id
    made.append(mid)
    given = result.get("params")
    swept: dict = given if isinstance(given, dict) else {}
    params = {**{str(k): v for k, v in swept.items()}, "seed": result.get("seed"), "kind": result.get("kind")}
    config = read_json(run_dir / CONFIG_NAME)
    resolved = config.get("config") if isinstance(config, dict) else None
    params.update(_flatten(resolved if isinstance(resolved, dict) else {}, "config"))
    plist = [Param(k, str(v)[:_MAX_PARAM_CHARS]) for k, v in params.items()]
    history = read_json(run_dir / HISTORY_NAME)
    history = [r for r in history if isinstance(r, dict)] if isinstance(history, list) else []
    metrics: list = []
    last = 0
    for record in history:
        step = record.get("iteration", len(metrics))
        step = int(step) if is_number(step) and math.isfinite(step) else len(metrics)
        last = max(last, step)
        metrics += [Metric(k, v, started, step) for k, v in _scalars(record).items() if k != "iteration"]
    at_last = _scalars(history[-1]) if history else {}
    metrics += [Metric(k, v, finished, last) for k, v in _scalars(result.get("metrics") or {}).items() if at_last.get(k) != v]
    for i in range(0, len(plist), _MAX_PARAMS):
        client.log_batch(mid, params=plist[i : i + _MAX_PARAMS])
    for i in range(0, len(metrics), _MAX_METRICS):
        client.log_batch(mid, metrics=metrics[i : i + _MAX_METRICS])
    client.log_batch(mid, tags=[RunTag("mlflow.source.name", f"ucr3 {campaign}")])
    for name in (*(result.get("files") or {}), RESULT_NAME):
        path = run_dir / name
        if path.is_file() and not path.is_symlink():
            client.log_artifact(mid, str(path))
    client.set_terminated(mid, RunStatus.to_string(RunStatus.FINISHED), end_time=finished)
    return mid


#: The tag that lists which of an exported run's tags came from ``ucr3 tag``/``ucr3 note`` (so that
#: a tag removed since is removed from MLflow at the next export).
USER_KEYS = "ucr3.user_tags"


def user_tags(run_dir: pathlib.Path) -> dict:
    """The run's tags (``ucr3 tag``) and its notes as MLflow's run description
    (``mlflow.note.content``, Markdown: each note with its date), as MLflow tags; none when its
    annotations file cannot be read."""
    from .annotations import read_annotations

    try:
        data = read_annotations(run_dir)
    except ValueError:
        return {}
    tags = dict(data["tags"])
    if data["notes"]:
        tags["mlflow.note.content"] = "\n\n".join(f"**{time.strftime('%Y-%m-%d %H:%M', time.localtime(n['time']))}** {n['text']}" for n in data["notes"])
    return tags


def _update_user_tags(client, mid: str, had: dict, mine: dict) -> None:
    """Set an exported run's user tags to ``mine``, removing those an earlier export set that are gone."""
    try:
        before = set(json.loads(had.get(USER_KEYS, "[]")))
    except (TypeError, ValueError):
        before = set()
    for key in sorted(before - set(mine)):
        if key in had:
            client.delete_tag(mid, key)
    for key, value in mine.items():
        if had.get(key) != value:
            client.set_tag(mid, key, value)
    if had.get(USER_KEYS) != json.dumps(sorted(mine)):
        client.set_tag(mid, USER_KEYS, json.dumps(sorted(mine)))


def _scalars(record: dict) -> dict:
    """The finite numeric scalars of a record (booleans as 0/1)."""
    out = {}
    for k, v in record.items():
        if isinstance(v, bool) or (isinstance(v, (int, float)) and math.isfinite(v)):
            out[k] = float(v)
    return out


def _flatten(d: dict, prefix: str) -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}.{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key))
        else:
            out[key] = v
    return out
