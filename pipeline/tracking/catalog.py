"""The run catalog: one SQLite database (standard library ``sqlite3``, WAL mode)
at the logs root, one row per run.

Only the parent process of a campaign writes to it, in short transactions;
WAL and a busy timeout make two campaigns running at once safe. SQLite answers
"database is locked" at once, without waiting on the busy timeout, where waiting
could deadlock (two connections switching a new file to WAL, or upgrading a
read lock to a write lock); every such step is therefore retried with backoff.
"""

import json
import os
import pathlib
import random
import socket
import sqlite3
import sys
import threading
import time

from ..io.files import is_regular, quoted, valid_name
from .fingerprint import core_fingerprint

SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    run_id       TEXT PRIMARY KEY,
    campaign     TEXT NOT NULL,
    kind         TEXT NOT NULL,
    config_hash  TEXT NOT NULL,
    run_index    INTEGER,
    params       TEXT NOT NULL,
    seed         INTEGER,
    status       TEXT NOT NULL,
    created      REAL,
    started      REAL,
    finished     REAL,
    duration_s   REAL,
    metrics      TEXT,
    code_version TEXT,
    path         TEXT,
    error        TEXT,
    owner        TEXT,
    worker       TEXT,
    core         TEXT,
    result_stamp TEXT
);
CREATE INDEX IF NOT EXISTS runs_campaign ON runs (campaign);
"""
STATUSES = ("queued", "running", "complete", "failed", "damaged", "interrupted")
#: Columns added after the first release, for catalogs made before them.
ADDED_COLUMNS = {"owner": "TEXT", "worker": "TEXT", "core": "TEXT", "result_stamp": "TEXT"}


def _retry_locked(step, attempts=40):
    """Run ``step()``, retrying with a growing, jittered pause (about 4 s in all)
    while SQLite answers "database is locked" or "busy"; any other error is raised
    at once, and so is the last one."""
    for attempt in range(attempts):
        try:
            return step()
        except sqlite3.OperationalError as exc:
            if not any(word in str(exc) for word in ("locked", "busy")) or attempt == attempts - 1:
                raise
            time.sleep(0.005 * (attempt + 1) * (0.5 + random.random()))


def owner_alive(owner):
    """Whether the ``host:pid`` process of a campaign still runs (on this host; a row
    owned on another host, or with no owner, is taken to be alive)."""
    if not owner or ":" not in owner:
        return False
    host, _, pid = owner.rpartition(":")
    if host != socket.gethostname():
        return True
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, ValueError):
        return True
    return True


class Catalog:
    """Context manager over the catalog database (``<logs>/catalog.sqlite``).

    The catalog is a cache of the run folders: every row can be rebuilt from the
    folders' ``result.json`` / ``config.json`` (:meth:`rebuild`). A catalog that
    cannot be opened or fails SQLite's ``quick_check`` is moved aside
    (``catalog.sqlite.damaged-<time>``) and rebuilt, with a message on stderr.
    ``readonly=True`` (the commands that only read) opens it read-only, so they
    work on a read-only logs root; there a damaged or missing catalog is rebuilt
    in memory.
    """

    def __init__(self, path, readonly=False):
        self.path = str(path)
        self.root = pathlib.Path(path).resolve().parent
        self.readonly = readonly
        self._lock = threading.RLock()
        self._db: sqlite3.Connection | None = None
        try:
            self._open()
        except sqlite3.DatabaseError as exc:
            self.close()
            self._recover(exc)

    def _open(self):
        if os.path.exists(self.path) and not is_regular(self.path):  # a FIFO would block the open
            raise sqlite3.DatabaseError("not a regular file (a FIFO, a device or a folder)")
        if self.readonly:
            if not os.path.exists(self.path):
                raise sqlite3.DatabaseError("no catalog file")
            try:
                self._db = self._connect(f"{_uri(self.path)}?mode=ro")
                self.db.execute("SELECT count(*) FROM runs").fetchone()
            except sqlite3.OperationalError:  # a read-only folder where the WAL's shared memory cannot be made
                self.close()
                self._db = self._connect(f"{_uri(self.path)}?immutable=1")
            _check(self.db)
            return
        # one connection used from the campaign's thread and joblib's dispatch thread, one at a time
        self._db = self._connect(self.path, uri=False)
        _retry_locked(lambda: self.db.execute("PRAGMA journal_mode=WAL"))
        if self.db.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'runs'").fetchone():
            _check_columns(self.db)  # before SCHEMA's index on a column it may not have
        _retry_locked(lambda: self.db.executescript(SCHEMA))
        _check(self.db)
        have = {r["name"] for r in self.db.execute("PRAGMA table_info(runs)")}
        for name, kind in ADDED_COLUMNS.items():
            if name not in have:
                self._add_column(name, kind)

    @staticmethod
    def _connect(target, uri=True):
        db = sqlite3.connect(target, timeout=60.0, isolation_level=None, check_same_thread=False, uri=uri)
        db.row_factory = sqlite3.Row
        return db

    def _recover(self, exc):
        """Rebuild the catalog from the run folders: on disk (the damaged file moved aside),
        or in memory when read-only."""
        missing = not os.path.exists(self.path)
        if self.readonly or not os.access(self.root, os.W_OK):
            self._db = self._connect(":memory:", uri=False)
            self.db.executescript(SCHEMA)
            n = self.rebuild()
            if not missing or n:
                print(
                    f"ucr3: the catalog {self.path} {'is missing' if missing else f'cannot be read ({exc})'}; read {n} runs from the run folders instead",
                    file=sys.stderr,
                )
            return
        kept = None
        if not missing:
            kept = f"{self.path}.damaged-{time.strftime('%Y%m%dT%H%M%S')}"
            for suffix in ("", "-wal", "-shm"):
                if os.path.exists(self.path + suffix):
                    os.replace(self.path + suffix, kept + suffix)
        self._open()
        n = self.rebuild()
        if kept:
            print(
                f"ucr3: the catalog {self.path} could not be opened ({exc}); rebuilt it from the run folders ({n} runs); the damaged file is kept as {kept}",
                file=sys.stderr,
            )

    def rebuild(self):
        """Replace every row by what the run folders under the logs root say; returns the
        number of runs found (complete: ``result.json``; failed: ``error.txt``; else interrupted)."""
        rows = list(_rows_from_folders(self.root))

        def transaction():
            with self._lock, self.db:
                self.db.execute("BEGIN IMMEDIATE")
                self.db.execute("DELETE FROM runs")
                for row in rows:
                    cols = ", ".join(row)
                    self.db.execute(f"INSERT INTO runs ({cols}) VALUES ({', '.join('?' for _ in row)})", list(row.values()))

        _retry_locked(transaction)
        return len(rows)

    def _add_column(self, name, kind):
        """``ALTER TABLE runs ADD COLUMN`` for a catalog made before the column existed
        (another process migrating the same file at once is not an error)."""

        def step():
            try:
                self.db.execute(f"ALTER TABLE runs ADD COLUMN {name} {kind}")
            except sqlite3.OperationalError as exc:
                if "duplicate column" not in str(exc):
                    raise

        _retry_locked(step)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    @property
    def db(self) -> sqlite3.Connection:
        """The open connection (``RuntimeError`` once the catalog is closed)."""
        if self._db is None:
            raise RuntimeError(f"the catalog {self.path} is closed")
        return self._db

    def close(self):
        if self._db is not None:
            self._db.close()
            self._db = None

    def _write(self, sql, args):
        def transaction():
            with self._lock, self.db:
                self.db.execute("BEGIN IMMEDIATE")
                self.db.execute(sql, args)

        _retry_locked(transaction)

    def upsert(self, spec, status, path, code_version, **fields):
        """Insert or update the row of a run (one row per run id, never two)."""
        self.upsert_many([(spec, status, path, code_version, fields)])

    def upsert_many(self, rows):
        """:meth:`upsert` of many runs in one transaction: ``rows`` of
        ``(spec, status, path, code_version, fields)`` (resume records thousands at once)."""
        statements = [self._upsert_sql(*row) for row in rows]

        def transaction():
            with self._lock, self.db:
                self.db.execute("BEGIN IMMEDIATE")
                for sql, args in statements:
                    self.db.execute(sql, args)

        if statements:
            _retry_locked(transaction)

    @staticmethod
    def _upsert_sql(spec, status, path, code_version, fields):
        row = {
            "run_id": spec.run_id,
            "campaign": spec.campaign,
            "kind": spec.config.kind,
            "config_hash": spec.config_hash,
            "run_index": spec.index,
            "params": json.dumps(spec.shown_params, sort_keys=True),
            "seed": spec.seed,
            "status": status,
            "path": str(pathlib.Path(path).resolve()),
            "code_version": code_version,
            "created": time.time(),
            **{k: (json.dumps(v, sort_keys=True) if k == "metrics" else v) for k, v in fields.items()},
        }
        cols = ", ".join(row)
        marks = ", ".join("?" for _ in row)
        updates = ", ".join(f"{k}=excluded.{k}" for k in row if k not in ("run_id", "created"))
        return f"INSERT INTO runs ({cols}) VALUES ({marks}) ON CONFLICT(run_id) DO UPDATE SET {updates}", list(row.values())

    def delete(self, run_ids):
        """Remove the rows of ``run_ids`` in one transaction (``ucr3 gc``, after their folders went)."""
        ids = list(run_ids)

        def transaction():
            with self._lock, self.db:
                self.db.execute("BEGIN IMMEDIATE")
                self.db.executemany("DELETE FROM runs WHERE run_id = ?", [(r,) for r in ids])

        if ids:
            _retry_locked(transaction)

    def set_status(self, run_id, status, error=None, **fields):
        """Change the status of one run (and any other columns given): ``running`` when
        dispatched, ``damaged`` from ``ucr3 verify``."""
        if status not in STATUSES:
            raise ValueError(f"The 'status' argument must be one of {STATUSES}; got {status!r}")
        sets = ", ".join(["status = ?", "error = ?", *(f"{k} = ?" for k in fields)])
        self._write(f"UPDATE runs SET {sets} WHERE run_id = ?", [status, error, *fields.values(), run_id])

    def mark_interrupted(self, alive=None):
        """Rows left ``queued`` or ``running`` by a campaign process that is gone become
        ``interrupted``; returns how many. ``alive(owner)`` tells whether the
        ``host:pid`` owner still runs (default: this host's processes)."""
        alive = alive or owner_alive
        with self._lock:
            rows = self.db.execute("SELECT run_id, owner FROM runs WHERE status IN ('queued', 'running')").fetchall()
        gone = [r["run_id"] for r in rows if not alive(r["owner"])]
        if gone:

            def transaction():
                with self._lock, self.db:
                    self.db.execute("BEGIN IMMEDIATE")
                    self.db.executemany("UPDATE runs SET status = 'interrupted' WHERE run_id = ? AND status IN ('queued', 'running')", [(g,) for g in gone])

            _retry_locked(transaction)
        return len(gone)

    def runs(self, campaign=None, run_id=None, decode=True):
        """Rows as dicts (params and metrics decoded, unless not ``decode``: then as the catalog
        holds them, JSON text), by campaign and index (of ``campaign``, or the one ``run_id``).
        What the run folder says wins over the row: a complete run whose
        ``result.json`` no longer reads as its complete record reads as ``damaged`` (``ucr3
        verify`` then checks it), one made by another numerical core (:mod:`.fingerprint`) as
        ``stale``."""
        from .store import records_complete

        where = [(c, v) for c, v in (("campaign", campaign), ("run_id", run_id)) if v]
        sql = "SELECT * FROM runs" + (" WHERE " + " AND ".join(f"{c} = ?" for c, _ in where) if where else "") + " ORDER BY campaign, run_index"
        with self._lock:
            rows = self.db.execute(sql, tuple(v for _, v in where)).fetchall()
        alive = {}  # a row left queued or running by a campaign process that is gone reads as interrupted
        core = core_fingerprint()
        out = []
        for r in rows:
            d = dict(r)
            path = run_folder(self.root, d["campaign"], d["run_id"])
            if path is None:  # a row that names no folder of this logs root is not a run of it: never read or write through it
                names = f"campaign {quoted(d['campaign'])}, run {quoted(d['run_id'])}"
                _warn_once(f"ucr3: the catalog {self.path} has a row naming no run folder ({names}): ignored")
                continue
            if decode:
                d["params"] = _decoded(d["params"], dict)
                d["metrics"] = _decoded(d["metrics"], dict)
            d["path"] = str(path)  # where it is, wherever `ucr3 run` was started
            if d["status"] == "complete" and not records_complete(path, d["run_id"], d.get("result_stamp")):  # its folder says otherwise
                d["status"] = "damaged"
            if d["status"] == "complete" and d.get("core") != core:  # made by another numerical core
                d["status"] = "stale"
            if d["status"] in ("queued", "running"):
                if d.get("owner") not in alive:
                    alive[d.get("owner")] = owner_alive(d.get("owner"))
                if not alive[d.get("owner")]:
                    d["status"] = "interrupted"
            out.append(d)
        return out

    def run(self, run_id):
        """The row of one run (exact id, or a unique prefix), or None."""
        with self._lock:
            # the prefix as text, case and all (LIKE would match 'A' to 'a', and '%' or '_' to anything)
            rows = self.db.execute("SELECT run_id FROM runs WHERE substr(run_id, 1, ?) = ?", (len(run_id), run_id)).fetchall()
        ids = sorted({r["run_id"] for r in rows})
        if run_id in ids:
            ids = [run_id]
        if len(ids) != 1:
            return None if not ids else ids
        return next(iter(self.runs(run_id=ids[0])), None)  # None: its row names no run folder (runs() says so)

    def campaigns(self):
        """``{campaign: {status: count}}`` (rows of a campaign process that is gone count as interrupted)."""
        out: dict = {}
        for r in self.runs(decode=False):  # counts need no params or metrics
            counts = out.setdefault(r["campaign"], {})
            counts[r["status"]] = counts.get(r["status"], 0) + 1
        return out


def _uri(path) -> str:
    """``path`` as an SQLite ``file:`` URI, escaped: a '#', '?' or '%' in a folder's name is
    part of the name, never the URI's fragment or query (which would open another file)."""
    return pathlib.Path(os.path.abspath(path)).as_uri()


def _tail(path: pathlib.Path, chars: int = 4000) -> str:
    """The last ``chars`` characters (about) of a text file such as a run's ``error.txt``: at
    most 4 ``chars`` bytes read, nothing from what is not a regular file."""
    if not is_regular(path):
        return f"({path.name} is not a regular file)"
    with open(path, "rb") as f:
        f.seek(max(0, os.stat(path).st_size - 4 * chars))
        return f.read().decode("utf-8", errors="replace")[-chars:]


def run_folder(root, campaign, run_id) -> pathlib.Path | None:
    """``<root>/<campaign>/<run_id>`` when both are names (never a path: no '/', no '..'), neither
    folder is a symbolic link (ucr3 makes none: a linked run or campaign folder is not a run of
    this logs root, for every verb) and it is inside the logs root; None otherwise. The logs
    root itself may be a link: the user names it."""
    if not (valid_name(campaign) and valid_name(run_id)):
        return None
    path = pathlib.Path(root) / campaign / run_id
    if path.is_symlink() or path.parent.is_symlink():
        return None
    # two plain names (letters, digits, '-', '_': never '..' or '/') under the root, neither a link:
    # inside it by construction (two lstat calls, not a resolution of both paths per run)
    return path


_warned: set = set()


def _warn_once(text: str) -> None:
    if text not in _warned:
        _warned.add(text)
        print(text, file=sys.stderr)


def _decoded(text, kind):
    """A JSON column (params, metrics) decoded, or an empty ``kind`` when it is not that."""
    try:
        value = json.loads(text) if text else kind()
    except (ValueError, RecursionError):
        return kind()
    return value if isinstance(value, kind) else kind()


#: The columns of the runs table (SCHEMA's), which a catalog must have but for ADDED_COLUMNS.
COLUMNS = tuple(line.split()[0] for line in SCHEMA.split("(", 1)[1].split(");")[0].strip().splitlines())


def _check(db):
    """SQLite's ``quick_check`` and the runs table's columns; DatabaseError when it finds
    damage or a table of another schema (which is then rebuilt like a damaged one)."""
    result = db.execute("PRAGMA quick_check").fetchone()[0]
    if result != "ok":
        raise sqlite3.DatabaseError(f"quick_check: {result}")
    db.execute("SELECT count(*) FROM runs").fetchone()
    _check_columns(db)


def _check_columns(db):
    """DatabaseError when the runs table is of another schema (a column missing, another key)."""
    info = {r[1]: r[5] for r in db.execute("PRAGMA table_info(runs)")}  # column: its place in the primary key
    missing = [c for c in COLUMNS if c not in info and c not in ADDED_COLUMNS]
    if missing or info.get("run_id") != 1:
        raise sqlite3.DatabaseError(f"its runs table is of another schema ({f'no column {missing[0]}' if missing else 'run_id is not its key'})")


def config_problem(cfg, run_id: str) -> str | None:
    """What keeps ``cfg`` (a decoded ``config.json``) from being the record of the run
    ``run_id``, or None: an object naming that run, with an object ``params`` and
    ``config``, an integer ``seed`` and ``point_index`` and a string ``config_hash``."""
    if not isinstance(cfg, dict):
        return "config.json is not a run's config (an object)"
    if cfg.get("run_id") != run_id:
        return f"config.json names the run {quoted(cfg.get('run_id'))}, not its folder's"
    for key, kinds in (("params", dict), ("config", dict), ("config_hash", str), ("seed", int), ("point_index", int)):
        if key in cfg and not (isinstance(cfg[key], kinds) and not isinstance(cfg[key], bool)):
            return f"config.json's {key!r} is not {kinds.__name__}"
    spawn_key = cfg.get("spawn_key") or []
    if not (isinstance(spawn_key, list) and all(isinstance(k, int) for k in spawn_key)):
        return "config.json's 'spawn_key' is not a list of integers"
    return None


def _rows_from_folders(root):
    """Catalog rows (dicts) of the run folders ``<root>/<campaign>/<run id>/``."""
    from ..io.jsonio import read_json
    from .store import read_result, result_damage

    for camp in sorted(p for p in root.iterdir() if p.is_dir() and not p.is_symlink() and valid_name(p.name)):
        found = []
        for run in sorted(p for p in camp.iterdir() if run_folder(root, camp.name, p.name) and p.is_dir() and (p / "config.json").is_file()):
            cfg = read_json(run / "config.json")
            damage = config_problem(cfg, run.name)
            if damage:
                cfg = {}
            damage = damage or result_damage(run)
            res = read_result(run, complete=False) or {}
            complete = res.get("status") == "complete" and not damage
            error = run / "error.txt"
            status = "complete" if complete else "damaged" if damage else "failed" if error.exists() else "interrupted"
            started, finished = res.get("started"), res.get("finished")
            found.append(
                (
                    cfg.get("point_index", (cfg.get("spawn_key") or [0])[-1]),  # the sweep's order (older runs: the spawn key was the point)
                    cfg.get("seed", 0),
                    {
                        "run_id": run.name,
                        "campaign": camp.name,
                        "kind": str(res.get("kind") or (cfg.get("config") or {}).get("kind", "?")),
                        "config_hash": cfg.get("config_hash", ""),
                        "params": json.dumps(cfg.get("params") or {}, sort_keys=True),
                        "seed": cfg.get("seed"),
                        "status": status,
                        "created": time.time(),
                        "started": started,
                        "finished": finished,
                        "duration_s": (finished - started) if complete and started and finished else None,
                        "metrics": json.dumps(res.get("metrics") or {}, sort_keys=True),
                        "code_version": res.get("code_version"),
                        "path": str(run),
                        "error": _tail(error) if status == "failed" else damage,
                        "worker": res.get("worker"),
                        "core": res.get("core"),
                    },
                )
            )
        for index, (_, _, row) in enumerate(sorted(found, key=lambda t: (t[0], str(t[1])))):
            yield {**row, "run_index": index}
