"""Read-only views of the logs root for the CLI: status, one run, a campaign table."""

import json
import pathlib
import sqlite3
from dataclasses import dataclass, fields

import numpy as np
import pandas as pd

from ..io.files import PathLike, human_size, quoted, tree_size
from ..io.units import interval_of
from ..kinds import registry
from ..tracking.catalog import Catalog
from ..tracking.store import CATALOG_NAME, intact, load_table
from . import TABLE_FORMATS


def main_metrics() -> tuple[str, ...]:
    """The metrics a table shows by default: each kind's ``columns``, in the registry's order."""
    return tuple(dict.fromkeys(c for kind in registry.all_kinds() for c in kind.columns))


def _catalog(logs_root):
    """The catalog, opened read-only (these views never write; a damaged or missing one is
    read from the run folders instead)."""
    root = pathlib.Path(logs_root)
    if root.exists() and not root.is_dir():
        raise ValueError(f"The '--logs' option names a file ({root}); expected the logs root folder")
    if not root.is_dir():
        raise ValueError(f"no logs root {logs_root!s}: run a campaign first (ucr3 run experiments/<name>.toml), or name it with --logs or $UCR3_LOGS")
    return Catalog(root / CATALOG_NAME, readonly=True)


def status(logs_root: PathLike, campaign: str | None = None) -> list[str]:
    """Lines of text: per campaign the count of runs by status, or one campaign's runs."""
    with _catalog(logs_root) as cat:
        if campaign is None:
            camps = cat.campaigns()
            if not camps:
                return ["no runs in the catalog"]
            root = pathlib.Path(logs_root)
            return [
                f"{name}: " + ", ".join(f"{n} {s}" for s, n in sorted(counts.items())) + f"; {human_size(tree_size(root / name))} on disk"
                for name, counts in sorted(camps.items())
            ]
        rows = cat.runs(campaign)
        if not rows:
            raise ValueError(f"no campaign {campaign!r} in the catalog under {logs_root!s}")
        lines = [f"{campaign}: {len(rows)} runs"]
        for r in rows:
            dur = f"{r['duration_s']:.2f} s" if isinstance(r["duration_s"], (int, float)) and r["duration_s"] else "-"  # a row's text is no duration
            lines.append(f"  {r['run_id']}  {r['status']:<8} {dur:>9}  {json.dumps(r['params'], sort_keys=True)} seed={r['seed']}")
        return lines


@dataclass(frozen=True)
class RunRow:
    """One run as the catalog holds it (:func:`find_run`): its id, campaign and kind, its
    status (a complete run of another numerical core reads ``stale``, a queued or running one
    whose campaign process is gone ``interrupted``), its swept values ``params`` and ``seed``,
    its ``metrics`` (name to value), its folder ``path`` under the logs root, and what the
    catalog recorded of its making (seconds since the epoch; ``worker`` and ``owner`` as host:pid)."""

    run_id: str
    campaign: str
    kind: str
    status: str
    config_hash: str
    params: dict
    seed: int | None
    metrics: dict
    path: pathlib.Path
    code_version: str | None = None
    duration_s: float | None = None
    error: str | None = None
    worker: str | None = None
    owner: str | None = None
    run_index: int | None = None
    created: float | None = None
    started: float | None = None
    finished: float | None = None
    core: str | None = None

    @classmethod
    def of(cls, row: dict) -> "RunRow":
        """From a catalog row (:meth:`pipeline.tracking.catalog.Catalog.runs`)."""
        known = {f.name for f in fields(cls)}
        return cls(**{**{k: v for k, v in row.items() if k in known}, "path": pathlib.Path(row["path"])})


def find_run(logs_root, run_id) -> RunRow:
    """The run of the catalog by id or unique prefix; ``ValueError`` otherwise."""
    with _catalog(logs_root) as cat:
        row = cat.run(run_id)
    if row is None:
        raise ValueError(f"no run {run_id!r} in the catalog under {logs_root!s}")
    if isinstance(row, list):
        raise ValueError(f"the run id prefix {run_id!r} is ambiguous: {', '.join(row[:5])}")
    return RunRow.of(row)


def show(logs_root: PathLike, run_id: str) -> str:
    """A text report of one run."""
    row = find_run(logs_root, run_id)
    lines = [
        f"run {row.run_id}",
        f"  campaign {row.campaign}, kind {row.kind}, status {row.status}",
        f"  config hash {row.config_hash}",
        f"  code {row.code_version}",
        f"  parameters {json.dumps(row.params, sort_keys=True)}, seed {row.seed}",
    ]
    if row.duration_s:
        lines.append(f"  duration {row.duration_s:.3f} s")
    if row.worker:
        lines.append(f"  computed by {row.worker} (host:pid) for the campaign process {row.owner or '?'}")
    path = row.path
    lines.append(f"  folder {path}")
    if path.exists():
        lines.append("  files " + ", ".join(sorted(p.name for p in path.iterdir() if not p.name.startswith("."))))
    if path.is_dir():
        from ..tracking.annotations import note_lines, read_annotations

        try:
            lines.extend(note_lines(read_annotations(path)))
        except ValueError as exc:  # not a file ucr3 wrote: said, and the rest shown
            lines.append(f"  tags and notes: {exc}")
    if row.metrics:
        lines.append("  metrics")
        for k, v in row.metrics.items():
            lines.append(f"    {k:<28} {shown(k, v)}")
    if row.status in ("complete", "stale") and path.exists():
        if intact(path):
            lines.extend(registry.get(row.kind).report(path))
        else:  # a file cut short or replaced since: reading it could only fail
            lines.append("  its files are not as its result.json records (sizes): damaged; ucr3 verify marks it, ucr3 run then redoes it")
    if row.error:
        lines.append("  error")
        lines.extend("    " + line for line in row.error.strip().splitlines()[-6:])
    return "\n".join(lines)


def export_run(logs_root: PathLike, run_id: str, folder: PathLike, *, force: bool = False) -> list:
    """``ucr3 show RUN --export DIR``: what the run's kind exports of a complete run, into
    ``folder`` (an existing file that ucr3 did not write is replaced only with ``force``)."""
    from ..io.files import check_folder, inside

    row = find_run(logs_root, run_id)
    folder = check_folder(folder, "--export")
    if row.status not in ("complete", "stale"):
        raise ValueError(f"run {row.run_id} is {row.status}, not complete: nothing to export")
    if inside(folder, row.path):
        raise ValueError(f"The '--export' option names a place inside the run's own folder ({row.path}): refused, nothing written")
    return registry.get(row.kind).export(row.path, folder, force=force)


def default_columns(table):
    params = [c for c in table.columns if c.startswith("param_")]
    metrics = [c for c in main_metrics() if c in table.columns]
    notes = [c for c in table.columns if c.startswith("tag_")] + (["note"] if "note" in table.columns else [])
    return ["run_id", *params, "seed", "status", *metrics, *notes]


def with_annotations(table: pd.DataFrame, logs_root: PathLike, campaign: str) -> pd.DataFrame:
    """The table with each run's tags (a column ``tag_<key>`` per key that some run has) and its
    latest note (``note``), from the run folders (:mod:`~pipeline.tracking.annotations`)."""
    from ..tracking.annotations import annotation_rows
    from ..tracking.catalog import run_folder

    if "run_id" not in table.columns:
        return table
    rows = annotation_rows({r: run_folder(logs_root, campaign, r) for r in table["run_id"]})
    if not rows:
        return table
    extra = pd.DataFrame.from_dict(rows, orient="index")
    extra = extra[sorted(extra.columns, key=lambda c: (c == "note", c))]
    return table.join(extra, on="run_id")


def table_text(
    logs_root: PathLike,
    campaign: str,
    fmt: str = TABLE_FORMATS[0],
    columns: str | None = None,
    *,
    last: bool = False,
    where: str | None = None,
    sort: str | None = None,
) -> str:
    """``ucr3 table``: every run of the campaign's table (``last``: those of its latest
    invocation), those for which ``where`` holds (:func:`select_rows`), ordered by ``sort`` (a
    column or a swept key; a leading ``-``: descending)."""
    table = load_table(logs_root, campaign, last=last)
    if {"run_id", "status"} <= set(table.columns):  # what each run's folder says wins over the table's record
        stamps = _result_stamps(logs_root, campaign)
        table = table.assign(status=[_folder_status(logs_root, campaign, r, st, stamps.get(r)) for r, st in zip(table["run_id"], table["status"])])
    table = with_annotations(table, logs_root, campaign)
    if where:
        table = select_rows(table, where)
    if sort:
        descending = sort.startswith("-")
        name = _column_of(table, sort.removeprefix("-"))
        if name is None:
            raise ValueError(f"The '--sort' option must name a column or a swept key of the table; got {quoted(sort)}")
        table = table.sort_values(name, ascending=not descending, kind="stable", na_position="last")
    cols = (
        default_columns(table) if not columns else [_column_of(table, c.strip()) or c.strip() for c in columns.split(",")]
    )  # a swept key as the file names it too
    missing = [c for c in cols if c not in table.columns]
    if missing:
        shown = ", ".join(quoted(c) for c in missing[:5]) + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
        have = list(table.columns)
        listed = ", ".join(have[:30]) + (f", ... ({len(have)} in all: ucr3 table {campaign} --format csv | head -1)" if len(have) > 30 else "")
        raise ValueError(f"The '--columns' option names unknown columns ({shown}); the table has {listed}")
    t = table[cols]
    if fmt == "csv":  # machine-readable: the stored values under their names (units in docs/tracking.md)
        return t.to_csv(index=False).rstrip()
    t = with_units(t, intervals=table, rules=_run_rules(table, logs_root, campaign))
    if fmt == "markdown":
        return t.to_markdown(index=False, floatfmt=".5g")
    with pd.option_context("display.width", 200, "display.max_columns", 50, "display.float_format", "{:.5g}".format):
        return t.to_string(index=False)


def _run_rules(table: pd.DataFrame, logs_root: PathLike, campaign: str) -> tuple:
    """The unit rules the runs of a one-kind table decide (a design's statistic: mm or deg)."""
    from ..io.units import run_unit_rules
    from ..tracking.catalog import run_folder

    kinds = table["kind"].dropna().unique() if "kind" in table.columns else []
    known = registry.lookup(kinds[0]) if len(kinds) == 1 else None
    if known is None or not hasattr(known, "units_of_config"):
        return ()
    return run_unit_rules(known, [f for f in (run_folder(logs_root, campaign, r) for r in table["run_id"]) if f is not None])


def _column_of(table: pd.DataFrame, name: str) -> str | None:
    """The table's column ``name``, or ``param_<name>`` (a swept key as the file names it), or
    ``param_defaults.<name>`` (a config group, as the command line chooses it), or None."""
    for column in (name, f"param_{name}", f"param_defaults.{name}"):
        if column in table.columns:
            return column
    return None


def select_rows(table: pd.DataFrame, where: str) -> pd.DataFrame:
    """The rows of ``table`` for which the expression ``where`` holds (``ucr3 table --where``):
    comparisons and ``and``/``or``/``not`` of columns, swept keys as the file names them
    (``geometry.eta > 1.5 and position_p95 < 5``, ``status == 'complete'``), numbers and quoted
    texts (``pandas.DataFrame.query``). ValueError naming ``--where`` and the expression
    otherwise (an unknown name, a syntax error, an expression that is not true or false per row)."""
    import re

    names = {c: c for c in table.columns} | {c[len("param_") :]: c for c in table.columns if c.startswith("param_")}
    alternatives = "|".join(re.escape(n) for n in sorted(names, key=len, reverse=True))
    pattern = re.compile(rf"(?<![\w.`])(?:{alternatives})(?![\w.`])|'[^']*'|\"[^\"]*\"")  # whole names only, not inside texts

    def quote(m: re.Match) -> str:  # each name in backticks (dots and all), texts as they are
        return m.group(0) if m.group(0)[0] in "'\"" else f"`{names[m.group(0)]}`"

    try:
        mask = table.eval(pattern.sub(quote, where), engine="python")
        if not (isinstance(mask, pd.Series) and mask.dtype == bool):
            raise ValueError("not true or false for each run")
    except Exception as exc:  # pandas raises many kinds: all are this one bad expression
        known = ", ".join(sorted(names)[:12]) + (", ..." if len(names) > 12 else "")
        raise ValueError(f"The '--where' option must be a condition on the table's columns ({known}); got {quoted(where)}: {exc}") from None
    return table[mask]


def _result_stamps(logs_root: PathLike, campaign: str) -> dict:
    """``{run id: result_stamp}`` of the campaign's catalog rows (none without a catalog or the column)."""
    path = pathlib.Path(logs_root) / CATALOG_NAME
    if not path.is_file():
        return {}
    try:
        with _catalog(logs_root) as cat:
            rows = cat.db.execute("SELECT run_id, result_stamp FROM runs WHERE campaign = ?", (campaign,)).fetchall()
    except sqlite3.Error:  # an older catalog (no column) or one that cannot be read: every folder read
        return {}
    return {r["run_id"]: r["result_stamp"] for r in rows}


def _folder_status(logs_root: PathLike, campaign: str, run_id: object, status: object, stamp: str | None = None) -> object:
    """``status`` of the results table, but ``damaged`` for a complete run whose folder's
    ``result.json`` no longer reads as its complete record (as ``ucr3 status`` says; ``stamp``:
    the catalog's record of that file, :func:`~pipeline.tracking.store.records_complete`)."""
    from ..tracking.catalog import run_folder
    from ..tracking.store import records_complete

    if status != "complete":
        return status
    path = run_folder(logs_root, campaign, run_id)
    return status if path is not None and records_complete(path, run_id, stamp) else "damaged"


def with_units(table: pd.DataFrame, intervals: pd.DataFrame | None = None, rules: tuple = ()) -> pd.DataFrame:
    """The table as shown: each metric column scaled to its unit (:func:`~pipeline.kinds.registry.unit_of`)
    and named ``name [unit]``; parameters, seed, ids and status as they are. With ``intervals``
    (the full table), a metric whose 95 % interval is there (``<name>_ci_low``, ``_ci_high``)
    and not shown itself is shown as ``value [low, high]``. ``rules`` (:func:`~pipeline.io.units.run_unit_rules`)
    come first: what the runs' configs decide."""
    import re

    out = {}
    for col in table.columns:
        if col in ("run_id", "status", "kind", "seed", "campaign") or col.startswith("param_") or not pd.api.types.is_numeric_dtype(table[col]):
            out[col] = table[col]
            continue
        unit = next((u for pattern, u in rules if re.fullmatch(pattern, col)), None) or registry.unit_of(col)
        name = f"{col} [{unit.label}]" if unit.label else col
        values = table[col] * unit.scale if unit.scale != 1.0 else table[col]
        low, high = interval_of(col)
        if intervals is not None and low in intervals.columns and high in intervals.columns and low not in table.columns:
            lo, hi = (intervals.loc[table.index, c] * unit.scale for c in (low, high))
            out[f"{name} (95 % interval)"] = [with_interval(v, a, b) for v, a, b in zip(values, lo, hi)]
            continue
        out[name] = values
    return pd.DataFrame(out, index=table.index)


def with_interval(value: float, low: float, high: float) -> str:
    """``value [low, high]`` to the digits the interval supports: the decimal place of the second
    significant digit of its larger half-width (``19.5 [17.9, 21.2]``, not ``19.537 [17.94,
    21.17]``); the value alone where there is no interval, ``NaN`` where there is no value."""
    if pd.isna(value):
        return "NaN"
    if pd.isna(low) or pd.isna(high):
        return f"{value:.5g}"
    half = max(value - low, high - value)
    if not (np.isfinite(half) and half > 0):
        return f"{value:.5g} [{low:.5g}, {high:.5g}]"
    decimals = max(0, 1 - int(np.floor(np.log10(half))))
    return f"{value:.{decimals}f} [{low:.{decimals}f}, {high:.{decimals}f}]"


def shown(name: str, value) -> str:
    """One metric value with its unit, as ``show`` prints it."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return str(value)
    unit = registry.unit_of(name)
    v = value * unit.scale
    text = f"{v:.6g}" if isinstance(v, float) else str(v)
    return f"{text} {unit.label}" if unit.label else text
