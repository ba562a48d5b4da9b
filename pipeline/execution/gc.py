"""``ucr3 gc``: delete the runs a user no longer needs, as DVC's ``gc`` and MLflow's ``gc`` do,
keeping the catalog and the results tables true.

What it may delete, by category (all three when none is named):

* ``failed``: runs that failed, were interrupted (their campaign process is gone) or are damaged;
* ``stale``: complete runs made by another numerical core (``ucr3 status`` says ``stale``), of
  earlier invocations;
* ``superseded``: complete runs of earlier invocations of the campaign (other overrides, another
  version of the file: the results table's ``latest`` False).

Never a complete run that the campaign's latest invocation produced (the results table's
``latest`` rows), never a run of a campaign that is running (its lock is held throughout), and
never a folder that holds a file ucr3 did not write (it is listed as kept, with the file). It
lists what it would delete with sizes; it deletes only with ``yes``. Each folder is first
renamed aside (``.<run id>.gc``, atomically), then the catalog's rows go in one transaction and
the results table is written again (atomically: a deleted run of the latest invocation reads
``missing``, an earlier one's row goes), then the folders; a kill in between leaves folders named
aside, which the next ``ucr3 gc`` removes.
"""

import os
import pathlib
import shutil
from dataclasses import dataclass

from ..io.files import PathLike, human_size, tree_size
from ..tracking.catalog import Catalog, run_folder
from ..tracking.store import (
    ANNOTATIONS_NAME,
    CATALOG_NAME,
    DAMAGED_NAME,
    ERROR_NAME,
    EXTRA_RUN_FILES,
    RESULT_NAME,
    RUN_FILES,
    write_table,
)

CATEGORIES = ("failed", "stale", "superseded")
#: The files of a run folder that ucr3 writes (and the leftovers of its atomic writes, ``.<name>.*.tmp``).
RUN_FOLDER_FILES = frozenset({*RUN_FILES, *EXTRA_RUN_FILES, RESULT_NAME, ERROR_NAME, DAMAGED_NAME, ANNOTATIONS_NAME})
#: The suffix of a run folder renamed aside to be deleted.
TRASH_SUFFIX = ".gc"


@dataclass(frozen=True)
class Candidate:
    """A run ``gc`` would delete (``why``: its category), or keeps (``kept``: the reason)."""

    campaign: str
    run_id: str
    why: str
    size: int
    folder: pathlib.Path | None
    kept: str = ""


@dataclass(frozen=True)
class GcReport:
    """What :func:`gc` found and did: the runs it deletes (or would), those it keeps and why, and
    whether it deleted them."""

    deleted: list
    kept: list
    done: bool

    @property
    def size(self) -> int:
        return sum(c.size for c in self.deleted)


def _foreign(folder: pathlib.Path) -> list[str]:
    """The names in a run folder that ucr3 did not write (a user's notebook, a copied file, a folder)."""
    out = []
    for p in folder.iterdir():
        ours = p.name in RUN_FOLDER_FILES or (p.name.startswith(".") and p.name.endswith(".tmp"))
        if not ours or p.is_symlink() or not p.is_file():
            out.append(p.name)
    return sorted(out)


def _table_rows(logs_root: pathlib.Path, campaign: str):
    """The campaign's results table (None when it has none) and the ids of its latest invocation."""
    import pandas as pd

    path = logs_root / campaign / "results.parquet"
    if not path.is_file():
        return None, set()
    table = pd.read_parquet(path)
    latest = table["latest"].fillna(True).astype(bool) if "latest" in table.columns else pd.Series(True, index=table.index)
    return table, set(table.loc[latest, "run_id"])


def _why(row: dict, categories, latest: set, earlier: set) -> str | None:
    status = row["status"]
    if "failed" in categories and status in ("failed", "interrupted", "damaged"):
        return "failed" if status == "failed" else status
    if row["run_id"] in latest:
        return None  # a complete (or stale) run of the latest invocation: never
    if "stale" in categories and status == "stale":
        return "stale"
    if "superseded" in categories and status in ("complete", "stale") and row["run_id"] in earlier:
        return "superseded"
    return None


def candidates(logs_root: PathLike, campaign: str | None = None, categories=CATEGORIES) -> GcReport:
    """What :func:`gc` would delete (nothing deleted): the runs of ``campaign`` (default every
    campaign of the catalog) in ``categories`` (module docstring), with their sizes."""
    root = pathlib.Path(logs_root)
    unknown = [c for c in categories if c not in CATEGORIES]
    if unknown:
        raise ValueError(f"The 'categories' argument must hold names of {CATEGORIES}; got {unknown}")
    if not (root / CATALOG_NAME).is_file():
        raise ValueError(f"no catalog under {root}: run a campaign first (ucr3 run experiments/<name>.toml), or name the logs root with --logs")
    deleted, kept = [], []
    with Catalog(root / CATALOG_NAME, readonly=True) as cat:
        names = sorted(cat.campaigns())
        if campaign is not None and campaign not in names:
            raise ValueError(f"no campaign {campaign!r} in the catalog under {root}; its campaigns: {', '.join(names) or 'none'}")
        for name in [campaign] if campaign else names:
            table, latest = _table_rows(root, name)
            earlier = set() if table is None else set(table["run_id"]) - latest
            for row in cat.runs(name, decode=False):
                why = _why(row, categories, latest, earlier)
                if why is None:
                    continue
                folder = run_folder(root, name, row["run_id"])
                folder = folder if folder is not None and folder.is_dir() and not folder.is_symlink() else None
                foreign = _foreign(folder) if folder is not None else []
                c = Candidate(name, row["run_id"], why, tree_size(folder) if folder else 0, folder)
                if foreign:
                    kept.append(Candidate(name, row["run_id"], why, c.size, folder, kept=f"holds files ucr3 did not write: {', '.join(foreign[:3])}"))
                else:
                    deleted.append(c)
    return GcReport(deleted, kept, done=False)


def gc(logs_root: PathLike, campaign: str | None = None, categories=CATEGORIES, *, yes: bool = False) -> GcReport:
    """``ucr3 gc``: the runs of :func:`candidates`, deleted when ``yes`` (module docstring for
    the order of the steps); without ``yes`` only listed. With ``yes`` each campaign's lock is
    held from before its runs are looked at until they are gone: ValueError naming the campaign
    when one is running."""
    import contextlib

    from .runner import campaign_lock

    root = pathlib.Path(logs_root)
    report = candidates(root, campaign, categories)
    if not yes:
        return report
    names = sorted({c.campaign for c in report.deleted} | ({campaign} if campaign else set()))
    with contextlib.ExitStack() as locks:
        for name in names:
            if (root / name).is_dir():
                locks.enter_context(campaign_lock(root / name, name))
        # again, under the locks (the first look chose which campaigns to lock, so that a campaign running with nothing to
        # delete is not refused): what a campaign that ended meanwhile made is seen
        report = candidates(root, campaign, categories)
        for name in names:
            _delete(root, name, [c for c in report.deleted if c.campaign == name])
    return GcReport(report.deleted, report.kept, done=True)


def _delete(root: pathlib.Path, name: str, runs: list) -> None:
    """Delete ``runs`` of one campaign (its lock held): folders aside, catalog rows, results table, folders."""
    camp_dir = root / name
    for left in camp_dir.glob(f".*{TRASH_SUFFIX}"):  # what a killed gc renamed aside
        shutil.rmtree(left, ignore_errors=True)
    trash = []
    for c in runs:
        if c.folder is not None and c.folder.is_dir():
            aside = camp_dir / f".{c.run_id}{TRASH_SUFFIX}"
            os.replace(c.folder, aside)
            trash.append(aside)
    with Catalog(root / CATALOG_NAME) as cat:
        cat.delete(c.run_id for c in runs)
    _rewrite_table(root, name, {c.run_id for c in runs})
    for aside in trash:
        shutil.rmtree(aside)


def _rewrite_table(root: pathlib.Path, campaign: str, gone: set) -> None:
    """The results table without the deleted runs: a row of the latest invocation reads
    ``missing`` (the table lists that invocation's runs in order), an earlier one's goes."""
    table, latest = _table_rows(root, campaign)
    if table is None or not gone & set(table["run_id"]):
        return
    keep = ~table["run_id"].isin(gone - latest)
    table = table[keep].copy()
    table.loc[table["run_id"].isin(gone & latest), "status"] = "missing"
    write_table(table.reset_index(drop=True), root / campaign)


def report_lines(report: GcReport) -> list[str]:
    """``ucr3 gc``'s output: each run it deletes (or would) with its category and size, the
    total, and each run it keeps with the reason."""
    verb = "deleted" if report.done else "would delete"
    lines = [
        f"{verb} {len(report.deleted)} runs, {human_size(report.size)}" + ("" if report.done or not report.deleted else " (ucr3 gc ... --yes deletes them)")
    ]
    for c in report.deleted:
        lines.append(f"  {c.run_id}  {c.why:<11} {human_size(c.size):>9}")
    for c in report.kept:
        lines.append(f"  kept {c.run_id}  {c.why}: {c.kept}")
    return lines
