"""Reading rerun recordings back: the ``rerun`` command that ships with the SDK and its ``rrd verify``
and ``rrd compare``, whether a recording was written to its end (its manifest), its scalar
series and columns, and the views of its default blueprint with or without data (what
``ucr3 verify``, the comparisons and the tests read).
"""

import os
import pathlib
import shutil
import subprocess
import sys

import numpy as np


def rerun_executable():
    """The ``rerun`` command that ships with the SDK (beside this Python), or on PATH."""
    here = pathlib.Path(sys.executable).parent / "rerun"
    return str(here) if here.exists() else shutil.which("rerun")


def rerun_cli(*args, timeout=120):
    """Run the rerun CLI (analytics off); returns the CompletedProcess."""
    exe = rerun_executable()
    if not exe:
        raise RuntimeError("the 'rerun' command of rerun-sdk was not found (pip install rerun-sdk)")
    env = {**os.environ, "CI": "1"}  # the rerun CLI sends no analytics on CI
    return subprocess.run([exe, *args], capture_output=True, text=True, timeout=timeout, env=env)


def rrd_complete(path, recording_id: str) -> bool:
    """Whether an ``.rrd`` was written to its end: rerun reads its footer and manifest (a file
    cut short has none, and rerun only warns of it), which list the recording ``recording_id``
    and a blueprint.

    For a recording whose every chunk was already verified where it was first written (a
    comparison's, merged from the runs' own): it reads the manifest only, about a quarter of a
    CPU-second for 54 runs where ``rerun rrd verify`` decodes every chunk in a process of its own (1.1).
    """
    import warnings

    import rerun.chunk as rc
    from rerun.error_utils import RerunWarning

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", RerunWarning)
            reader = rc.RrdReader(str(path))
            return [e.recording_id for e in reader.recordings()] == [recording_id] and len(reader.blueprints()) == 1
    except (RuntimeError, ValueError, OSError, RerunWarning):
        return False


def rrd_verify(path):
    r = rerun_cli("rrd", "verify", str(path))
    return r.returncode == 0


def rrd_compare(a, b, unordered=False):
    """``rerun rrd compare [--unordered] A B``: ``(equal, what rerun printed)``.
    ``unordered`` ignores the order of the chunks, for recordings written by
    other tools whose batcher cut them on a timer."""
    r = rerun_cli("rrd", "compare", *(["--unordered"] if unordered else []), str(a), str(b))
    return r.returncode == 0, (r.stdout + r.stderr).strip()


def read_rrd_scalars(path):
    """``{entity path: (iterations, values)}`` of the scalar series of an ``.rrd`` (``RrdReader``)."""
    import rerun.chunk as rc

    out: dict = {}
    for chunk in rc.RrdReader(str(path)).store().stream():
        batch = chunk.to_record_batch().to_pydict()
        col = next((k for k in batch if k.endswith("Scalars:scalars")), None)
        if col is None or "iteration" not in batch:
            continue
        it, vals = out.setdefault(chunk.entity_path, ([], []))
        it.extend(batch["iteration"])
        vals.extend(v[0] if isinstance(v, list) else v for v in batch[col])
    return {k: (np.array(i), np.array(v)) for k, (i, v) in out.items()}


def blueprint_views(path):
    """``{view name: view class}`` of the default blueprint stored in an ``.rrd``."""
    import rerun.chunk as rc

    reader = rc.RrdReader(str(path))
    views = {}
    for store in reader.blueprints():
        for chunk in reader.stream(store=store):
            batch = chunk.to_record_batch().to_pydict()
            names = batch.get("ViewBlueprint:display_name")
            classes = batch.get("ViewBlueprint:class_identifier")
            if names and classes:
                views[names[-1][0]] = classes[-1][0]
    return views


def views_without_data(path):
    """The names of the views of an ``.rrd``'s default blueprint that no entity of the recording
    falls in (the viewer shows them as "No data available"): a view holds the entities that its
    contents' expressions (``$origin`` substituted; ``path/**`` a subtree, ``path`` one entity)
    match. A recording that passes shows something in every view once it has streamed in."""
    import rerun.chunk as rc

    reader = rc.RrdReader(str(path))
    entities = {c.entity_path for c in reader.store().stream() if not c.entity_path.startswith("/__")}
    views: dict = {}  # view entity -> {"name", "origin", "query"}
    for store in reader.blueprints():
        for chunk in reader.stream(store=store):
            batch = chunk.to_record_batch().to_pydict()
            view = chunk.entity_path.removesuffix("/ViewContents")
            for key, field in (("ViewBlueprint:display_name", "name"), ("ViewBlueprint:space_origin", "origin"), ("ViewContents:query", "query")):
                if batch.get(key):
                    views.setdefault(view, {})[field] = batch[key][-1]

    def matches(expression, origin):
        expression = "/" + expression.replace("$origin", origin.strip("/")).strip("/")
        if expression.endswith("/**"):
            root = expression[: -len("/**")] or "/"
            return any(e == root or e.startswith(root.rstrip("/") + "/") for e in entities)
        return expression in entities

    return [v["name"][0] for v in views.values() if "name" in v and not any(matches(q, (v.get("origin") or ["/"])[0]) for q in v.get("query", ["$origin/**"]))]


def read_rrd_column(path, entity, component):
    """The rows of one component of one entity: ``[(iteration or None, value)]``, in file order."""
    import rerun.chunk as rc

    rows: list = []
    for chunk in rc.RrdReader(str(path)).store().stream():
        if chunk.entity_path != entity:
            continue
        batch = chunk.to_record_batch().to_pydict()
        if component in batch:
            its = batch.get("iteration", [None] * len(batch[component]))
            rows.extend(zip(its, batch[component]))
    return rows
