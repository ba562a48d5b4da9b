"""The one JSON helper for numpy values: every JSON file the pipeline writes
(configs, results, histories, geometry files, MCAP messages) goes through
:func:`to_builtin`.

* :func:`to_builtin`: the ``default=`` hook of :func:`json.dumps` (arrays to
  lists, numpy scalars to Python, tuples to lists);
* :func:`plain`: the same conversion applied recursively ahead of time, with
  non-finite floats as ``null`` (strict JSON, for MCAP messages and JSON Schema);
* :func:`canonical_json`: deterministic text (sorted keys, no spaces), which
  the run identity hashes;
* :func:`write_json` / :func:`read_json`: files, written atomically.
"""

import json
import math
import os
import pathlib
import stat
from typing import Any

import numpy as np

from .files import write_text


def to_builtin(value: Any) -> Any:
    """A JSON-native form of a numpy value (``json.dumps(default=to_builtin)``)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple):
        return list(value)
    raise TypeError(f"cannot write {type(value).__name__} to JSON")


def plain(value: Any) -> Any:
    """``value`` with every numpy value converted (recursively) and non-finite floats as None."""
    if isinstance(value, (np.ndarray, np.generic, tuple)):
        value = to_builtin(value)
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, list):
        return [plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    return value


def canonical_json(data: Any) -> str:
    """Deterministic JSON (sorted keys, no spaces, floats as repr)."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"), default=to_builtin)


def write_json(path, data: Any) -> None:
    """Write ``data`` as indented JSON, atomically."""
    write_text(path, json.dumps(data, indent=1, sort_keys=True, default=to_builtin) + "\n")


#: The largest JSON file :func:`read_json` reads (a run's files together are at most 256 MiB).
MAX_JSON_BYTES = 256 * 1024**2


def read_json(path, max_bytes: int = MAX_JSON_BYTES) -> Any:
    """The decoded JSON of a file, or None when it is missing, not a regular file (a FIFO, a
    device: told by ``stat`` before opening), larger than ``max_bytes`` (its size is read
    first), not UTF-8 JSON, or nested too deeply to decode."""
    path = pathlib.Path(path)
    try:
        info = os.stat(path)
        if not stat.S_ISREG(info.st_mode) or info.st_size > max_bytes:
            return None
        with open(path, "rb") as f:
            return json.loads(f.read(max_bytes + 1).decode("utf-8"))
    except (OSError, ValueError, RecursionError):  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        return None
