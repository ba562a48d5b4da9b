"""The folder a comparison is written to (``ucr3 compare --out DIR``), written as ``ucr3 run``
writes: every check first, the files made in a staging folder beside it, then moved in.

A comparison folder lists what it wrote in :data:`MANIFEST_NAME`; a later comparison into it
replaces those files, and removes the ones it no longer makes (an earlier run's figures). A
folder the user named that holds any other file is refused before anything is computed,
unless ``force``; the default folder under the logs root is ucr3's own.
"""

import contextlib
import json
import os
import pathlib
import shutil
import stat
import tempfile
from collections.abc import Iterator

from ..io.files import quoted, write_text

#: The list of the files a comparison wrote into its folder.
MANIFEST_NAME = ".ucr3-compare.json"


def written(folder: pathlib.Path) -> set:
    """The names of the files an earlier comparison wrote into ``folder`` (its manifest), or none."""
    try:
        with open(folder / MANIFEST_NAME, encoding="utf-8") as f:
            names = json.loads(f.read(1024**2)).get("files", [])
    except (OSError, ValueError, AttributeError):
        return set()
    return {n for n in names if isinstance(n, str) and n == pathlib.Path(n).name}


def check_destination(folder: pathlib.Path, named: bool, force: bool) -> None:
    """Before anything is computed: ``folder`` is a folder (or does not exist yet), and, when the
    user ``named`` it, holds only what an earlier comparison wrote (or ``force``). ValueError
    naming ``--out`` otherwise."""
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"The '--out' option names a file ({folder}); expected a folder to write the comparison into")
    if not (named and folder.is_dir()) or force:
        return
    ours = written(folder)
    others = sorted(p.name for p in folder.iterdir() if p.name not in ours and p.name != MANIFEST_NAME)
    if others:
        shown = ", ".join(quoted(n) for n in others[:3]) + (f" and {len(others) - 3} more" if len(others) > 3 else "")
        raise ValueError(
            f"The '--out' option names a folder holding files that ucr3 compare did not write ({shown}): refused, nothing written "
            "(name a new or empty folder, or --force to write into it, replacing the files of the names a comparison writes)"
        )


@contextlib.contextmanager
def staged(folder: pathlib.Path) -> Iterator[pathlib.Path]:
    """A staging folder beside ``folder`` to make a comparison in; removed on the way out."""
    folder.parent.mkdir(parents=True, exist_ok=True)
    stage = pathlib.Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".incoming", dir=folder.parent))
    try:
        yield stage
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def publish(stage: pathlib.Path, folder: pathlib.Path, files: list, named: bool, force: bool) -> list:
    """Move the comparison's ``files`` (paths in ``stage``) into ``folder``; their new paths.

    Checked before the first move: each name is absent, a file an earlier comparison wrote, or
    (``force``, or the default folder) a regular file; never a folder, a FIFO or a device. The
    earlier comparison's files this one does not make are then removed, and the manifest written."""
    folder.mkdir(parents=True, exist_ok=True)
    ours = written(folder)
    names = [pathlib.Path(f).name for f in files]
    for name in names:
        try:
            mode = os.lstat(folder / name).st_mode
        except FileNotFoundError:
            continue
        if not stat.S_ISREG(mode) or (named and not force and name not in ours):
            raise ValueError(f"The '--out' option: {folder / name} is there and not a file an earlier comparison wrote: refused, nothing written")
    for name in names:
        os.replace(stage / name, folder / name)
    for name in sorted(ours - set(names)):
        with contextlib.suppress(FileNotFoundError):
            (folder / name).unlink()
    write_text(folder / MANIFEST_NAME, json.dumps({"files": sorted(names)}, indent=1) + "\n")
    return [folder / name for name in names]
