"""``ucr3 verify [CAMPAIGN]``: the full check of complete runs, which resume skips.

Resume trusts a run whose ``result.json`` matches its config hash and whose
files have their recorded sizes (:func:`pipeline.tracking.store.is_complete`,
O(1) per run). ``verify`` reads every file: SHA-256 against ``result.json``,
``rerun rrd verify`` and the MCAP summary. A damaged run has its
``result.json`` moved aside and its catalog row marked ``damaged``, so the
next ``ucr3 run`` of its campaign redoes it; nothing else is touched.
"""

import pathlib
from dataclasses import dataclass, field

from ..io.files import PathLike
from ..tracking.catalog import Catalog
from ..tracking.store import CATALOG_NAME, RESULT_NAME, mark_damaged, verify_run


@dataclass
class VerifyReport:
    """What :func:`verify` found: ``checked`` runs, ``damaged`` as ``(run id, problems)``."""

    checked: int = 0
    damaged: list = field(default_factory=list)
    rebuilt: int | None = None  # runs read from the folders by --rebuild-catalog

    @property
    def ok(self) -> bool:
        return not self.damaged


def _has_result(run_dir) -> bool:
    return (pathlib.Path(run_dir) / RESULT_NAME).is_file()


def verify(logs_root: PathLike, campaign: str | None = None, rebuild_catalog: bool = False) -> VerifyReport:
    """Check every complete run (of ``campaign``, or of all); mark the damaged ones for redoing.
    ``rebuild_catalog``: first replace the catalog's rows by what the run folders say
    (:meth:`~pipeline.tracking.catalog.Catalog.rebuild`)."""
    path = pathlib.Path(logs_root) / CATALOG_NAME
    if not path.exists() and not rebuild_catalog:
        raise ValueError(
            f"no catalog under {logs_root!s}: run a campaign first (ucr3 run experiments/<name>.toml), or rebuild it "
            "from the run folders (ucr3 verify --rebuild-catalog)"
        )
    report = VerifyReport()
    with Catalog(path) as cat:
        if rebuild_catalog:
            report.rebuilt = cat.rebuild()
        rows = [r for r in cat.runs(campaign) if r["status"] in ("complete", "stale") or r["status"] == "damaged" and _has_result(r["path"])]
        if campaign and not cat.runs(campaign):
            raise ValueError(f"no campaign {campaign!r} in the catalog under {logs_root!s}")
        for row in rows:  # each row's path is inside the logs root (Catalog.runs)
            report.checked += 1
            problems = verify_run(row["path"])
            if problems:
                if (pathlib.Path(row["path"]) / RESULT_NAME).is_file():
                    mark_damaged(row["path"])
                cat.set_status(row["run_id"], "damaged", error="; ".join(problems))
                report.damaged.append((row["run_id"], problems))
    return report
