"""The run store: the layout of the logs root, what makes a run complete, and
the results tables.

Layout under the logs root (``logs/`` by default)::

    catalog.sqlite                 one row per run (all campaigns)
    <campaign>/campaign.toml       the experiment file as run
    <campaign>/results.parquet     one row per run: run_id, status, param_<key>, seed, metrics
    <campaign>/results.csv
    <campaign>/<run_id>/config.json   the resolved config (what the hash covers)
    <campaign>/<run_id>/history.json  one record per iteration
    <campaign>/<run_id>/arrays.npz    arrays of the run
    <campaign>/<run_id>/run.mcap      per-iteration log (MCAP)
    <campaign>/<run_id>/run.rrd       per-iteration log (rerun)
    <campaign>/<run_id>/result.json   metrics and status, written last
    <campaign>/<run_id>/error.txt     the traceback of a failed run

Every file is written to a temporary name and renamed when whole; a run
counts as complete only when ``result.json`` (written last) says so for the
same config hash and every file it lists has the size it records, so a
campaign killed at any moment is completed by running it again. That check
is O(1) per run (one small read and a few ``stat`` calls); the full one
(SHA-256 of every file, ``rerun rrd verify``, the MCAP summary) is
:func:`verify_run`, behind ``ucr3 verify``.
"""

import hashlib
import json
import os
import pathlib
import shutil
import tempfile

import pandas as pd

from ..io.files import atomic_path, check_name, quoted, write_text
from ..io.jsonio import read_json, write_json
from .logger import MCAP_NAME, RRD_NAME, logs_complete

CATALOG_NAME = "catalog.sqlite"
CONFIG_NAME = "config.json"
HISTORY_NAME = "history.json"
ARRAYS_NAME = "arrays.npz"
RESULT_NAME = "result.json"
ERROR_NAME = "error.txt"

#: The files of a complete run that ``result.json`` records (size and SHA-256).
RUN_FILES = (CONFIG_NAME, HISTORY_NAME, ARRAYS_NAME, MCAP_NAME, RRD_NAME)
#: The files a complete run may hold besides (a kind's tables: the rows a calibration's outlier rule dropped), recorded alike.
EXTRA_RUN_FILES = ("outliers.csv",)
#: Where ``ucr3 verify`` moves the ``result.json`` of a damaged run (so that it is redone).
DAMAGED_NAME = "result.damaged.json"
#: The user's tags and notes of a run (:mod:`.annotations`): in its folder, not among its recorded files.
ANNOTATIONS_NAME = "annotations.json"


def sha256_file(path, block=1 << 20):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(block):
            h.update(chunk)
    return h.hexdigest()


def file_record(files):
    """``{name: {"size": bytes, "sha256": hex}}`` of a run's files (``{name: contents}``), for ``result.json``."""
    return {n: {"size": len(data), "sha256": hashlib.sha256(data).hexdigest()} for n, data in files.items()}


def is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def result_problem(result) -> str | None:
    """What keeps ``result`` (a decoded ``result.json``) from being a run record, or None.

    A record is an object with a string ``status``; a complete one also has a string
    ``config_hash`` and ``run_id``, an object ``metrics``, numbers ``started`` and
    ``finished``, metrics that are numbers, flags or texts, and ``files`` (when there) mapping names of :data:`RUN_FILES` (and :data:`EXTRA_RUN_FILES`) to
    ``{"size": bytes, "sha256": hex}``: so no field steers a read outside its folder."""
    if not isinstance(result, dict):
        return f"{RESULT_NAME} holds a {type(result).__name__}, not a run record (an object)"
    if not isinstance(result.get("status"), str):
        return f"{RESULT_NAME} has no status"
    if result["status"] != "complete":
        return None
    for key, ok, expected in (
        ("config_hash", lambda v: isinstance(v, str), "a string"),
        ("run_id", lambda v: isinstance(v, str), "a string"),
        ("metrics", lambda v: isinstance(v, dict), "an object"),
        ("started", is_number, "a number"),
        ("finished", is_number, "a number"),
        ("files", lambda v: v is None or isinstance(v, dict), "an object"),
    ):
        if (key in result or key != "files") and not ok(result.get(key)):
            return f"{RESULT_NAME}'s {key!r} is not {expected}"
    for key, value in result["metrics"].items():
        if not (value is None or isinstance(value, (bool, int, float, str))):
            return f"{RESULT_NAME}'s metric {quoted(key)} is not a number, a flag or a text"
    for name, rec in (result.get("files") or {}).items():
        if name not in RUN_FILES + EXTRA_RUN_FILES:
            return f"{RESULT_NAME} lists {quoted(name)}, not one of a run's files {list(RUN_FILES + EXTRA_RUN_FILES)}"
        if not (isinstance(rec, dict) and isinstance(rec.get("size"), int) and rec["size"] >= 0 and isinstance(rec.get("sha256"), str)):
            return f"{RESULT_NAME}'s record of {name} is not {{size, sha256}}"
    for key in ("core", "code_version", "worker", "campaign", "kind"):
        if result.get(key) is not None and not isinstance(result[key], str):
            return f"{RESULT_NAME}'s {key!r} is not a string"
    return None


def read_result(run_dir, complete: bool = True) -> dict | None:
    """The run's ``result.json`` when it is a run record (:func:`result_problem`), and a
    complete one unless ``complete=False``; None when missing, damaged or (by default)
    not complete. :func:`result_damage` says why a record is damaged."""
    result = read_json(pathlib.Path(run_dir) / RESULT_NAME)
    if result is None or result_problem(result) or (complete and result["status"] != "complete"):
        return None
    return result


def result_damage(run_dir) -> str | None:
    """Why the run's ``result.json`` is damaged (there, but not a readable run record), or None."""
    path = pathlib.Path(run_dir) / RESULT_NAME
    if not path.exists():
        return None
    result = read_json(path)
    if result is None:
        return f"{RESULT_NAME} is not readable JSON (or larger than its limit, or nested too deeply)"
    return result_problem(result)


def result_stamp(run_dir) -> str | None:
    """``size:mtime_ns:inode`` of the folder's ``result.json`` (None when there is none): what the
    catalog keeps of a run it recorded complete, so that a later look at the folder is one
    ``lstat`` while the file is the one it recorded (:func:`records_complete`)."""
    try:
        st = os.lstat(pathlib.Path(run_dir) / RESULT_NAME)
    except OSError:
        return None
    return f"{st.st_size}:{st.st_mtime_ns}:{st.st_ino}"


def records_complete(run_dir, run_id, stamp: str | None = None) -> bool:
    """Whether the folder's ``result.json`` reads as the complete record of run ``run_id``: what
    a catalog row or a results table saying complete must agree with (else the run is damaged).
    With the ``stamp`` the catalog took of that file when it recorded the run (:func:`result_stamp`),
    the same file is taken as read; any change to it (size, time, a new file) reads it again."""
    if stamp is not None and result_stamp(run_dir) == stamp:
        return True
    return (read_result(run_dir) or {}).get("run_id") == run_id


def is_complete(run_dir, spec):
    """A run is complete when its ``result.json`` says so for this config hash and
    every file it records is there with its recorded size (O(1) per run).

    A ``result.json`` written before file records existed falls back to reading
    the logs back (:func:`~pipeline.tracking.logger.logs_complete`).
    """
    result = read_result(run_dir)
    return result is not None and result["config_hash"] == spec.config_hash and intact(run_dir, result)


def intact(run_dir, result: dict | None = None) -> bool:
    """Whether a complete run's folder has every file its ``result.json`` (or ``result``)
    records, at its recorded size and not a link (O(1): a few ``stat`` calls)."""
    run_dir = pathlib.Path(run_dir)
    result = result or read_result(run_dir)
    if result is None:
        return False
    files = result.get("files")
    if files is None:
        return logs_complete(run_dir)
    for name, rec in files.items():
        try:
            if os.lstat(run_dir / name).st_size != rec["size"] or (run_dir / name).is_symlink():
                return False
        except OSError:
            return False
    return True


def verify_run(run_dir):
    """The problems of a complete run's folder: ``[]`` when every recorded file has
    its size and SHA-256 and the logs read back (``rerun rrd verify``, the MCAP summary)."""
    run_dir = pathlib.Path(run_dir)
    result = read_result(run_dir)
    if result is None:
        return [result_damage(run_dir) or f"{RESULT_NAME} missing or not complete"]
    problems = []
    config = read_json(run_dir / CONFIG_NAME)
    for name, record in ((RESULT_NAME, result), (CONFIG_NAME, config)):
        said = record.get("run_id") if isinstance(record, dict) else None
        if said != run_dir.name:  # another run's record, copied or edited into this folder
            problems.append(f"{name} names the run {quoted(said)}, not this folder's {run_dir.name}")
    for name, rec in (result.get("files") or {}).items():
        path = run_dir / name
        if path.is_symlink():
            problems.append(f"{name} is a link, not the run's file")
        elif not path.exists():
            problems.append(f"{name} missing")
        elif path.stat().st_size != rec.get("size"):
            problems.append(f"{name} has {path.stat().st_size} bytes, {rec.get('size')} recorded")
        elif sha256_file(path) != rec.get("sha256"):
            problems.append(f"{name} does not match its recorded SHA-256")
    if not problems and not logs_complete(run_dir):
        problems.append("the logs do not read back (MCAP summary or rerun rrd verify)")
    return problems


def mark_damaged(run_dir):
    """Move ``result.json`` aside (to :data:`DAMAGED_NAME`), so the next ``ucr3 run`` redoes the run."""
    run_dir = pathlib.Path(run_dir)
    os.replace(run_dir / RESULT_NAME, run_dir / DAMAGED_NAME)


def flat_config(config: dict, prefix: str = "") -> dict:
    """A resolved config as ``{dotted key: value}``: tables walked, a list as its JSON text."""
    out: dict = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flat_config(value, f"{name}."))
        else:
            out[name] = json.dumps(list(value)) if isinstance(value, (list, tuple)) else value
    return out


def campaign_table(campaign, camp_dir):
    """The results table: one row per run of this campaign's runs (in expansion order,
    ``latest`` True), then one per other complete run in its folder (``latest`` False: runs
    of earlier invocations, with other overrides or another version of the file, oldest
    first). ``param_<key>`` for each swept key and for every config key whose value differs
    between the rows (an override, an edit; the kind is its own column), so that no two rows
    with different configs look alike."""
    camp_dir = pathlib.Path(camp_dir)
    keys = sorted({k for s in campaign.sweep.grids for k, _ in s})
    rows, configs = [], []

    def add(run_id, status, params, flat, seed, *, latest, metrics):
        row = {"run_id": run_id, "status": status, "kind": flat.get("kind")}
        # a key this campaign sweeps that an earlier run did not: its value in that run's config
        row.update({f"param_{k}": params.get(k, flat.get(k)) for k in keys})
        row.update(seed=seed, latest=latest, **metrics)
        rows.append(row)
        configs.append(flat)

    for spec in campaign.runs():
        run_dir = camp_dir / spec.run_id
        result = read_result(run_dir) or {}
        ok = result.get("config_hash") == spec.config_hash
        status = "complete" if ok else "damaged" if result_damage(run_dir) else "failed" if (run_dir / ERROR_NAME).exists() else "missing"
        add(spec.run_id, status, spec.params_dict, flat_config(spec.config.to_dict()), spec.seed, latest=True, metrics=result["metrics"] if ok else {})
    mine = {r["run_id"] for r in rows}
    earlier = []
    for run_dir in camp_dir.iterdir() if camp_dir.is_dir() else ():
        if run_dir.name in mine or not run_dir.name.startswith(f"{campaign.name}-") or not run_dir.is_dir():
            continue
        found, config = read_result(run_dir), read_json(run_dir / CONFIG_NAME)
        if found is not None and isinstance(config, dict) and found.get("config_hash") == config.get("config_hash") and intact(run_dir, found):
            earlier.append((found.get("started") or 0.0, run_dir.name, found, config))
    for _, name, found, config in sorted(earlier, key=lambda e: (e[0], e[1])):
        add(name, "complete", config.get("params") or {}, flat_config(config.get("config") or {}), config.get("seed"), latest=False, metrics=found["metrics"])
    table = pd.DataFrame(rows)
    shown = {*keys, "kind"}
    differing = sorted(k for k in set().union(*configs) if k not in shown and len({json.dumps(c.get(k), sort_keys=True, default=str) for c in configs}) > 1)
    for k in differing:
        table.insert(table.columns.get_loc("seed"), f"param_{k}", [c.get(k) for c in configs])
    return table


def write_table(table, camp_dir):
    """Write ``results.parquet`` and ``results.csv`` atomically; returns the Parquet path."""
    camp_dir = pathlib.Path(camp_dir)
    table = table.copy()
    for column in [c for c in table.columns if pd.api.types.is_object_dtype(table[c])]:  # a column Parquet cannot type (a record edited by hand): as text
        kinds = {type(v) for v in table[column].dropna()}
        if len(kinds) > 1 and not kinds <= {int, float}:
            table[column] = table[column].map(lambda v: v if v is None or v != v else str(v))
    with atomic_path(camp_dir / "results.parquet") as tmp:
        table.to_parquet(tmp, index=False)
    with atomic_path(camp_dir / "results.csv") as tmp:
        table.to_csv(tmp, index=False)
    return camp_dir / "results.parquet"


def load_table(logs_root, campaign, last: bool = False):
    """The campaign's results table (:func:`campaign_table`): every run; with ``last`` those of
    its latest invocation (``latest``; a table written before that column: all of it)."""
    path = pathlib.Path(logs_root) / check_name(campaign) / "results.parquet"
    if not path.exists():
        raise ValueError(f"no results table for campaign {campaign!r} under {logs_root} (run it first: ucr3 run experiments/{campaign}.toml)")
    table = pd.read_parquet(path)
    if last and "latest" in table.columns:
        table = table[table["latest"].fillna(True).astype(bool)].reset_index(drop=True)
    return table


def commit_run(run_dir, out) -> bool:
    """Write what a worker returned (a :class:`~pipeline.execution.worker.RunReturn`:
    its ``ok``, ``files``, ``result`` and ``error``) into the run folder, the
    parent's job: the store is the only writer of the logs root. Returns whether
    the folder now holds a complete result (this one, or the one a failed redo kept).

    A complete run's files go to a new folder beside ``run_dir``, ``result.json``
    last, which then replaces ``run_dir`` (a kill between the two renames is
    mended by :func:`recover_commits`). A failed run's folder gets its
    ``error.txt``; a failed *redo* of a complete run, or of one ``ucr3 verify`` marked
    damaged (its record moved to :data:`DAMAGED_NAME`), leaves its files as they were, with
    the failure's ``error.txt`` beside them.
    """
    run_dir = pathlib.Path(run_dir)
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    notes = _annotations_of(run_dir)  # the user's tags and notes outlive a redo
    if not out.ok:
        kept = read_result(run_dir) is not None
        if not kept and not (run_dir / DAMAGED_NAME).exists() and run_dir.exists():
            shutil.rmtree(run_dir)  # what an earlier failed or killed attempt left
        run_dir.mkdir(exist_ok=True)
        if notes is not None and not (run_dir / ANNOTATIONS_NAME).exists():
            (run_dir / ANNOTATIONS_NAME).write_bytes(notes)
        write_text(run_dir / ERROR_NAME, out.error or "")
        return kept
    incoming = pathlib.Path(tempfile.mkdtemp(prefix=f".{run_dir.name}.", suffix=INCOMING_SUFFIX, dir=run_dir.parent))
    try:
        for name, data in out.files.items():
            with atomic_path(incoming / name) as tmp:
                tmp.write_bytes(data)
        if notes is not None:
            (incoming / ANNOTATIONS_NAME).write_bytes(notes)
        write_json(incoming / RESULT_NAME, out.result)
        os.chmod(incoming, 0o755)
        old = run_dir.with_name(f".{run_dir.name}{OLD_SUFFIX}")
        if run_dir.exists():
            shutil.rmtree(old, ignore_errors=True)
            os.replace(run_dir, old)
        os.replace(incoming, run_dir)  # a kill before this line: recover_commits moves the new folder in
        shutil.rmtree(old, ignore_errors=True)
    except BaseException as exc:
        shutil.rmtree(incoming, ignore_errors=True)
        if isinstance(exc, OSError) and exc.filename and pathlib.Path(exc.filename).parent == incoming:  # name the run's file, not the scratch copy
            raise type(exc)(exc.errno, exc.strerror, str(run_dir / pathlib.Path(exc.filename).name)) from exc
        raise
    return True


def _annotations_of(run_dir: pathlib.Path) -> bytes | None:
    """The bytes of the run's tags and notes (:mod:`.annotations`), None when it has none (a
    regular file only)."""
    path = run_dir / ANNOTATIONS_NAME
    return path.read_bytes() if path.is_file() and not path.is_symlink() else None


#: The suffixes of a run folder being committed (the new one) and of the one it replaces.
INCOMING_SUFFIX, OLD_SUFFIX = ".incoming", ".old"


def recover_commits(camp_dir) -> None:
    """Mend what a campaign killed while committing runs left (under its lock, before it
    runs again): a run folder moved aside (``.<id>.old``) whose replacement never moved in
    gets the replacement when it is whole (its ``result.json`` is written last), else
    its old folder back; then every leftover scratch folder goes."""
    camp_dir = pathlib.Path(camp_dir)
    for old in camp_dir.glob(f".*{OLD_SUFFIX}"):
        run_dir = camp_dir / old.name[1 : -len(OLD_SUFFIX)]
        if run_dir.exists():
            continue
        whole = [p for p in camp_dir.glob(f".{run_dir.name}.*{INCOMING_SUFFIX}") if read_result(p) is not None]
        os.replace(whole[0] if whole else old, run_dir)
    for stale in (*camp_dir.glob(f".*{INCOMING_SUFFIX}"), *camp_dir.glob(f".*{OLD_SUFFIX}")):
        shutil.rmtree(stale, ignore_errors=True)
