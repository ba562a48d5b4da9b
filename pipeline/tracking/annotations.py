"""Tags and notes of a run (``ucr3 tag``, ``ucr3 note``): what a user says about a run, kept in
its folder as ``annotations.json``, never in its identity (the run id hashes the resolved config
and the code; a tag changes neither) and never among the files its ``result.json`` records (so
``ucr3 verify`` does not count them as the run's results).

The file::

    {"tags": {"reviewed": "yes", "bench": "B2"},
     "notes": [{"time": 1766650000.0, "text": "the encoder of limb 2 was replaced"}]}

A redo of the run (``ucr3 run`` after ``ucr3 verify`` marked it damaged) keeps it
(:func:`pipeline.tracking.store.commit_run`). ``ucr3 show`` prints them, ``ucr3 table`` adds a
``tag_<key>`` column per key and ``note`` (the latest note), and ``ucr3 export mlflow`` sets them
as MLflow tags and the run's description (``mlflow.note.content``).
"""

import contextlib
import json
import os
import pathlib
import re
import time

from ..io.files import quoted
from ..io.jsonio import write_json
from .store import ANNOTATIONS_NAME

#: A tag's key: a letter, then letters, digits, ``_``, ``.`` and ``-`` (a column ``tag_<key>`` of ``ucr3 table``).
TAG_KEY = re.compile(r"[A-Za-z][A-Za-z0-9_.-]{0,63}")
#: Prefixes a tag may not take: MLflow's and ucr3's own tags in an export.
RESERVED_PREFIXES = ("mlflow.", "ucr3.")
MAX_TAG_VALUE = 500
MAX_NOTE = 10_000
#: The lock file beside the runs of a campaign that a tag or note holds while it writes.
LOCK_NAME = ".annotations.lock"


def empty() -> dict:
    return {"tags": {}, "notes": []}


def read_annotations(run_dir) -> dict:
    """The run's tags and notes (:data:`ANNOTATIONS_NAME`; none when it has no such file).
    ValueError naming the file when it is not one that ucr3 wrote."""
    path = pathlib.Path(run_dir) / ANNOTATIONS_NAME
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return empty()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"the annotations of the run in {run_dir} ({path}) cannot be read: {exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError:
        data = None
    problem = _problem(data)
    if problem:
        raise ValueError(f"{path} is not a file of ucr3's tags and notes ({problem}): move it aside, then tag the run again")
    return {"tags": dict(data.get("tags", {})), "notes": list(data.get("notes", []))}


def _problem(data) -> str | None:
    if not isinstance(data, dict) or set(data) - {"tags", "notes"}:
        return "expected an object with 'tags' and 'notes'"
    tags, notes = data.get("tags", {}), data.get("notes", [])
    if not isinstance(tags, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in tags.items()):
        return "'tags' must map texts to texts"
    if not isinstance(notes, list) or not all(
        isinstance(n, dict) and isinstance(n.get("text"), str) and isinstance(n.get("time"), (int, float)) for n in notes
    ):
        return "'notes' must be a list of {time, text}"
    return None


def parse_tags(items) -> dict:
    """``{key: value}`` of ``KEY=VALUE`` texts (``ucr3 tag RUN KEY=VALUE ...``), each checked:
    ValueError naming the item otherwise."""
    out = {}
    for item in items:
        key, eq, value = str(item).partition("=")
        if not eq:
            raise ValueError(f"A tag must be KEY=VALUE (e.g. reviewed=yes); got {quoted(item)}")
        out[check_key(key)] = check_value(key, value)
    return out


def check_key(key: str) -> str:
    if not TAG_KEY.fullmatch(key):
        raise ValueError(f"A tag's key must be a letter then up to 63 letters, digits, '_', '.' or '-'; got {quoted(key)}")
    if key.startswith(RESERVED_PREFIXES):
        raise ValueError(f"A tag's key may not begin with {' or '.join(RESERVED_PREFIXES)} (MLflow's and ucr3's own tags); got {quoted(key)}")
    return key


def check_value(key: str, value: str) -> str:
    if len(value) > MAX_TAG_VALUE or any(ord(c) < 32 for c in value):
        raise ValueError(f"The value of tag {key!r} must be at most {MAX_TAG_VALUE} characters on one line; got {quoted(value[:60])}")
    return value


@contextlib.contextmanager
def _locked(camp_dir: pathlib.Path):
    """Hold the campaign's annotations lock (``fcntl.flock``, blocking: a tag or note takes milliseconds)."""
    import fcntl

    fd = os.open(camp_dir / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def annotate(run_dir, *, tags: dict | None = None, remove=(), note: str | None = None, now: float | None = None) -> dict:
    """Set ``tags``, remove the tags ``remove`` and add ``note`` to the run in ``run_dir``,
    everything checked before the file is replaced (atomically, under the campaign's lock:
    two at once lose nothing). Returns the run's annotations after.

    Parameters
    ----------
    run_dir : path
        The run's folder.
    tags : dict of str to str, optional
        Tags to set (a key already set takes the new value).
    remove : iterable of str
        Keys of tags to remove; ValueError naming one the run does not have.
    note : str, optional
        A note to add, stamped with ``now`` (seconds since the epoch; default the time now).
    """
    run_dir = pathlib.Path(run_dir)
    given = {check_key(k): check_value(k, v) for k, v in (tags or {}).items()}
    remove = [check_key(k) for k in remove]
    if note is not None and (not note.strip() or len(note) > MAX_NOTE):
        raise ValueError(f"A note must be a text of 1 to {MAX_NOTE} characters; got {quoted(note[:60])}")
    with _locked(run_dir.parent):
        before = read_annotations(run_dir)
        tags, notes = dict(before["tags"]), list(before["notes"])
        unknown = [k for k in remove if k not in tags]
        if unknown:
            raise ValueError(f"The '--remove' option names a tag the run does not have ({unknown[0]!r}); its tags: {sorted(tags) or 'none'}")
        for k in remove:
            del tags[k]
        tags.update(given)
        if note is not None:
            notes.append({"time": time.time() if now is None else float(now), "text": note.strip()})
        data = {"tags": tags, "notes": notes}
        if data != before:
            write_json(run_dir / ANNOTATIONS_NAME, data)
    return data


def annotation_rows(folders: dict) -> dict:
    """``{run id: {"tag_<key>": value, ..., "note": latest note}}`` of the runs in ``folders``
    (run id to its folder) that have tags or notes; a file ucr3 cannot read is left out (the
    table is still shown: ``ucr3 show`` names the file)."""
    out = {}
    for run_id, folder in folders.items():
        if folder is None or not (pathlib.Path(folder) / ANNOTATIONS_NAME).exists():
            continue
        try:
            data = read_annotations(folder)
        except ValueError:
            continue
        row = {f"tag_{k}": v for k, v in sorted(data["tags"].items())}
        if data["notes"]:
            row["note"] = data["notes"][-1]["text"]
        if row:
            out[run_id] = row
    return out


def note_lines(data: dict) -> list[str]:
    """``ucr3 show``'s lines of a run's tags and notes (none when it has neither)."""
    lines = []
    if data["tags"]:
        lines.append("  tags " + ", ".join(f"{k}={v}" for k, v in sorted(data["tags"].items())))
    if data["notes"]:
        lines.append("  notes")
        for n in data["notes"]:
            text = n["text"].replace("\n", "\n" + " " * 22)
            lines.append(f"    {time.strftime('%Y-%m-%d %H:%M', time.localtime(n['time']))}  {text}")
    return lines
