"""Atomic file writes: every file is written to a temporary name in its folder
and renamed into place when whole, so a reader (or a resumed campaign) never
sees a half-written file."""

import contextlib
import errno
import os
import pathlib
import stat
import tempfile
import unicodedata

#: A file or folder argument: a string or a path.
PathLike = str | os.PathLike[str]


@contextlib.contextmanager
def atomic_path(path, suffix=".tmp"):
    """Yield a temporary path beside ``path`` (ending in ``suffix``); rename it to ``path`` on
    success, so that what is written can be checked in the ``with`` block before it replaces
    anything.

    On an exception the temporary file is removed and ``path`` is untouched; an
    ``OSError`` that names no file (a write on a full disk) is raised naming ``path``.
    """
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        yield pathlib.Path(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; a log file is for reading
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.errno is not None and not exc.filename:
            raise type(exc)(exc.errno, exc.strerror, str(path)) from exc
        raise


def write_text(path, text):
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_frame_csv(path, frame, **kwargs):
    """Write a pandas DataFrame as CSV atomically (full float precision)."""
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, float_format="%.10g", **kwargs)


#: Campaign names: at most this many characters (a run id adds 13, its scratch folder 20 more:
#: well inside the 255 bytes of a file name on every filesystem).
MAX_NAME = 100


#: How many characters of a received value or key a message quotes.
QUOTE_CHARS = 80


def terminal_safe(text: str) -> str:
    """``text`` with every control character but newline and tab written as its escape
    (``\\x1b``, ``\\x9b``): a value read from a file (a target name, a column) never moves the
    terminal's cursor or changes its colours when a message or a table shows it."""
    if text.isprintable():
        return text
    return "".join(ch if ch in "\n\t" or unicodedata.category(ch) != "Cc" else ch.encode("unicode_escape").decode("ascii") for ch in text)


def quoted(value: object) -> str:
    """``repr(value)`` for a message, cut to about QUOTE_CHARS characters with its length
    said (a 10 MB cell or a 3,000-character key is not echoed whole)."""
    text = repr(value)
    if len(text) <= QUOTE_CHARS:
        return text
    return f"{text[: QUOTE_CHARS - 3]}... ({len(text)} characters)"


def check_output(out: "PathLike", inputs, argument: str = "--out", replaceable=None, force: bool = False) -> pathlib.Path:
    """``out`` if a command may write it: not one of its ``inputs`` (the same file however
    spelled: through a symlink, as a hard link, relative or absolute: device and inode are
    compared), not a folder, never a device node or FIFO, and, when it exists, a file
    ``replaceable(out)`` says this program wrote (or ``force``). ``ValueError`` naming ``argument`` otherwise, before anything is
    written."""
    out = pathlib.Path(out)
    for source in inputs:
        if source is None:
            continue
        try:
            same = os.path.samefile(out, source)
        except OSError:  # one of them does not exist: not the same file
            same = False
        if same:
            raise ValueError(f"The '{argument}' option names an input of this command ({out} is {source}): refused, nothing written")
    if out.is_dir():
        raise ValueError(f"The '{argument}' option names a folder ({out}); expected a file to write")
    if out.exists() and not is_regular(out):  # a device node, a FIFO, a socket: never replaced, --force or not
        raise ValueError(f"The '{argument}' option names {out}, which is not a regular file (a device, a FIFO or a socket): refused, nothing written")
    if out.exists() and not force and not (replaceable and replaceable(out)):
        raise ValueError(f"The '{argument}' option names an existing file that ucr3 did not write ({out}): refused (--force replaces it)")
    check_folder(out.parent, argument)
    return out


#: How deeply the tables and arrays of a file the program reads may nest (an experiment file
#: needs 4: a sweep's grid of lists; a geometry file 2).
MAX_DEPTH = 16


def too_deep(value: object, limit: int = MAX_DEPTH, where: str = "") -> str | None:
    """The dotted key at which ``value`` (decoded TOML or JSON) nests deeper than ``limit``
    tables and arrays, or None (iterative: no recursion limit of its own)."""
    stack = [(value, where, 0)]
    while stack:
        item, key, depth = stack.pop()
        if isinstance(item, (dict, list)):
            if depth >= limit:
                return key or "the top level"
            if isinstance(item, dict):
                stack.extend((v, f"{key}.{k}" if key else str(k), depth + 1) for k, v in item.items())
            else:
                stack.extend((v, f"{key}[{i}]", depth + 1) for i, v in enumerate(item))
    return None


def is_regular(path: "PathLike") -> bool:
    """Whether ``path`` (a link followed) is a regular file: the only thing ucr3 opens to read.
    A FIFO blocks the open until some writer comes, a device (``/dev/zero``) never ends, a
    folder is no file; each is told by ``stat``, before opening."""
    try:
        return stat.S_ISREG(os.stat(path).st_mode)
    except (OSError, ValueError):
        return False


def read_bounded(path: "PathLike", limit: int) -> bytes | None:
    """The bytes of ``path``, or None when it holds more than ``limit`` (never reads more than
    ``limit + 1`` bytes: a 2 GB sparse file costs nothing). OSError when it cannot be read or is
    not a regular file (:func:`is_regular`: checked before it is opened)."""
    if not is_regular(path):
        raise OSError(errno.EINVAL, "not a regular file (a FIFO, a device or a folder)", str(path))
    with open(path, "rb") as f:
        data = f.read(limit + 1)
    return None if len(data) > limit else data


def inside(path: "PathLike", folder: "PathLike") -> bool:
    """Whether ``path``, links resolved, is ``folder`` or under it (False for a link loop)."""
    try:
        return pathlib.Path(path).absolute().resolve().is_relative_to(pathlib.Path(folder).resolve())
    except (OSError, RuntimeError):
        return False


def check_folder(folder: "PathLike", argument: str) -> pathlib.Path:
    """``folder`` when a command may write files into it (a folder, or none yet, under a folder
    this process may write); ValueError naming ``argument`` otherwise, before anything is written."""
    folder = pathlib.Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"The '{argument}' option names a file ({folder}); expected a folder to write into (made if missing)")
    there = next(p for p in (folder.absolute(), *folder.absolute().parents) if p.exists())
    try:  # the one sure test (permissions, read-only mounts, root's exemptions): a scratch file made and removed at once
        fd, probe = tempfile.mkstemp(prefix=".ucr3-probe-", dir=there)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        where = f"{folder}: {exc.strerror}" if there == folder.absolute() else f"{folder}: {there}: {exc.strerror}"
        raise ValueError(f"The '{argument}' option names a place that cannot be written ({where})") from None
    return folder


def valid_name(name: object) -> bool:
    """A campaign name: 1 to MAX_NAME ASCII letters, digits, '-' and '_' (so never a path)."""
    return isinstance(name, str) and 0 < len(name) <= MAX_NAME and name.isascii() and all(ch.isalnum() or ch in "-_" for ch in name)


def check_name(name: object, argument: str = "campaign") -> str:
    """``name`` when it is a valid campaign name; ValueError naming the argument otherwise."""
    if not valid_name(name):
        raise ValueError(f"The '{argument}' argument must be a campaign name (1 to {MAX_NAME} ASCII letters, digits, '-' and '_'); got {quoted(name)}")
    return str(name)


def default_logs() -> str:
    """The default logs root: ``$UCR3_LOGS``, else ``logs`` (relative to the current folder)."""
    import os

    return os.environ.get("UCR3_LOGS") or "logs"


def first_line(path: "PathLike") -> str:
    """The first line of a text file (at most 4 kB read; a FIFO or device never opened), '' when
    it cannot be read as text: what tells a file ucr3 wrote (its header) from another."""
    if not is_regular(path):
        return ""
    try:
        with open(path, encoding="utf-8") as f:
            return f.readline(4096).rstrip("\n")
    except (OSError, UnicodeDecodeError):
        return ""


def tree_size(folder: PathLike) -> int:
    """Bytes of the regular files under ``folder`` (a campaign's runs, tables and comparisons), no
    link followed: what deleting it would free (0 when there is no such folder)."""
    total = 0
    for here, _dirs, names in os.walk(folder, followlinks=False):
        for name in names:
            try:
                st = os.lstat(os.path.join(here, name))
            except OSError:
                continue
            total += st.st_size if stat.S_ISREG(st.st_mode) else 0
    return total


def human_size(n: int) -> str:
    """``n`` bytes as ``12.3 MiB`` (powers of 1024)."""
    size, unit = float(n), "B"
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if size < 1024 or unit == "TiB":
            break
        size /= 1024
    return f"{size:.0f} {unit}" if unit == "B" else f"{size:.1f} {unit}"
