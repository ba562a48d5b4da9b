"""Which numerical core made a result: a fingerprint of the source of :mod:`ucr3core`.

A complete run made by another core is *stale* (``docs/configs.md``): the CLI,
the docs and the pipeline's own code play no part, only the files of the
``ucr3core`` package (``*.py``, ``*.pyi``), names and contents.
"""

import functools
import hashlib
import os
import pathlib

#: Test hook: when set, its value is the fingerprint (so a test can play "another
#: core" without editing the source).
ENV = "UCR3_CORE_FINGERPRINT"


def core_fingerprint() -> str:
    """``core-<16 hex digits>`` of the source of the installed ``ucr3core``."""
    return os.environ.get(ENV) or _source_hash()


@functools.cache
def _source_hash() -> str:
    import ucr3core

    root = pathlib.Path(ucr3core.__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted([*root.rglob("*.py"), *root.rglob("*.pyi")]):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return f"core-{digest.hexdigest()[:16]}"
