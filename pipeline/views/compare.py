"""Comparison of runs: ``ucr3 compare``.

Runs are grouped by every swept key but the seed: the ``--by`` key is the x
axis, each combination of the other swept keys is its own line (or panel),
and the seeds of one combination give the mean and its spread. Nothing is
pooled over a swept key. Each comparison writes into a folder of its own,
named from its arguments:

- ``runs.csv``: the runs side by side (run id, swept keys, seed, metrics);
- ``<kind>_<plot>.png`` with ``<kind>_<plot>.csv`` beside it: exactly the
  plotted values (x, the other swept keys, the series, the mean over seeds,
  their standard deviation, minimum and maximum, the number of seeds, the unit;
  for a statistic with an interval its 95 % interval ``ci_low``, ``ci_high``, and
  with more than one x value the paired difference from the baseline design with
  its interval, :mod:`.paired`);
- ``runs.rrd``: one recording with every run under ``/runs/<label>/...``
  (its swept values) and a blueprint that overlays each metric of all runs
  (:func:`pipeline.tracking.rerun_merge.merge_recordings`).
"""

import functools
import pathlib
import re
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from ucr3core import parameter_limb

from ..io.files import PathLike, check_folder, inside, quoted, write_frame_csv
from ..io.units import Unit, interval_of, parameter_of, rules_of, run_unit_rules, unit_of
from ..kinds import registry
from ..tracking.rerun_merge import RUN_COLORS, merge_recordings
from ..tracking.store import intact, load_table, read_result
from . import figures, paired
from .drawer import Drawer, helper
from .outfolder import check_destination, publish, staged
from .queries import find_run

META = ("run_id", "status", "campaign", "kind", "latest")
#: The normal quantile of a 95 % interval (the runs' intervals are turned into standard errors with it).
Z95 = 1.959963984540054


def _slug(text):
    return re.sub(r"[^A-Za-z0-9_.=+-]+", "_", text).strip("_")


def short_names(keys):
    """``{param_ column: short name}``: the last dotted part, or more when two would clash."""
    names = {k: k[len("param_") :] for k in keys}
    for depth in (1, 2):
        tails = {k: ".".join(v.split(".")[-depth:]) for k, v in names.items()}
        if len(set(tails.values())) == len(tails):
            return tails
    return names


def run_labels(table):
    """``{run_id: "eta=1.1, scale=0.5, seed=0"}``: each run by the swept values that vary."""
    keys = [c for c in table.columns if c.startswith("param_") and table[c].nunique(dropna=False) > 1]
    short = short_names(keys)
    labels = {}
    for _, row in table.iterrows():
        parts = [f"{short[k]}={_fmt(row[k])}" for k in keys]
        if "seed" in table.columns and table["seed"].nunique() > 1:
            parts.append(f"seed={row['seed']}")
        labels[row["run_id"]] = ", ".join(parts) or str(row["run_id"])
    return labels


def recording_order(table, values):
    """The order and the colours of the runs in the comparison recording: ``(run ids, {run id:
    RGB})``. The runs go by kind, then by their swept values as numbers (1.0, 1.2, 1.36, 1.6,
    not as text), then by seed; ``values`` (``{run id: "eta=1.36"}``, the label without the
    kind) picks the colour, so one swept value has one colour in every view, whatever the kind."""
    params = sorted(c for c in table.columns if c.startswith("param_"))
    key = lambda v: (2, 0.0, "") if pd.isna(v) else paired.order_key(v)  # a key another kind's runs do not have: last
    swept = {row["run_id"]: (*(key(row[p]) for p in params), key(row.get("seed", 0))) for _, row in table.iterrows()}
    kind = {row["run_id"]: str(row.get("kind", "")) for _, row in table.iterrows()}
    order = sorted(swept, key=lambda r: (kind[r], swept[r]))
    palette: dict = {}
    for r in sorted(swept, key=lambda r: swept[r]):
        palette.setdefault(values[r], RUN_COLORS[len(palette) % len(RUN_COLORS)])
    return order, {r: palette[values[r]] for r in order}


def _fmt(v):
    """A swept value as a label shows it: ``1.0``, ``1.36``, ``paper``."""
    if isinstance(v, float) and v.is_integer():
        return str(v)
    return f"{v:.6g}" if isinstance(v, float) else str(v)


@dataclass(frozen=True)
class Comparison:
    """What :func:`compare` made.

    Attributes
    ----------
    table : pandas.DataFrame
        The runs side by side: run id, swept parameters, seed, metrics.
    files : list of pathlib.Path
        The table (CSV), the merged recording, and each PNG plot with the CSV
        of its plotted values, as written.
    key : str or None
        The ``param_`` column compared against.
    folder : pathlib.Path
        Where the files are.
    plotted : dict of str to pandas.DataFrame
        Per PNG file name, the values it shows (as in its CSV).
    baseline : object
        The x value the differences are taken from (None without ``by``).
    replaced : bool
        Whether the folder held an earlier comparison, now replaced.
    """

    table: pd.DataFrame
    files: list[pathlib.Path]
    key: str | None
    folder: pathlib.Path
    plotted: dict
    baseline: object = None
    replaced: bool = False  # the folder held an earlier comparison, now replaced

    def _diff_text(self, d) -> str:
        return "; ".join(
            f"{_fmt(r[self.key])}: {r['diff']:+.3g} [{r['diff_ci_low']:+.3g}, {r['diff_ci_high']:+.3g}]{'*' if r['distinguishable'] else ''}"
            for _, r in d.iterrows()
        )

    def differences(self) -> list[str]:
        """One line per plotted statistic with paired differences: each design minus the
        baseline with its 95 % interval, in the statistic's unit, and which differ from it."""
        out = []
        for name, values in self.plotted.items():
            if "diff" not in values.columns or values["series"].nunique() != 1 or values["diff"].isna().all():
                continue
            d = values.dropna(subset=["diff"])
            d = d[[not paired.same_value(x, self.baseline) for x in d[self.key]]]
            if d.empty:
                continue
            x_name = self.key[len("param_") :] if self.key else ""
            unit = d["unit"].iloc[0]
            over = f"over the poses all reach: {paired.common_poses_text(d)}" if (d["over"] == "common poses").all() else "over their own poses"
            others = [c for c in d.columns if c.startswith("param_") and c != self.key]
            short = short_names(others)
            pairing = "paired" if d["paired"].all() else "independent"
            head = f"{name[:-4]}: minus {x_name}={_fmt(self.baseline)} ({unit}, 95 % interval, {over}, {pairing}; * differs from 0)"
            out.append(head + (":" if others else ": ") + ("" if others else self._diff_text(d)))
            common = (d["over"] == "common poses").all()
            for combo, line in d.groupby(others, sort=True) if others else []:
                combo = combo if isinstance(combo, tuple) else (combo,)
                poses = f" ({paired.common_poses_text(line)})" if common and paired.common_poses_text(line) != paired.common_poses_text(d) else ""
                out.append("  " + ", ".join(f"{short[o]}={_fmt(v)}" for o, v in zip(others, combo)) + poses + ": " + self._diff_text(line))
        return out


def compare(
    logs_root: PathLike,
    runs: Sequence[str] | None = None,
    campaign: str | None = None,
    by: str | None = None,
    metric: str | None = None,
    out: PathLike | None = None,
    *,
    baseline: object = None,
    last: bool = False,
    force: bool = False,
) -> Comparison:
    """``ucr3 compare``: a table of runs side by side, a merged recording and PNG plots.

    Either ``runs`` (run ids or unique prefixes) or ``campaign`` (all its
    complete runs); ``by`` is the dotted key (or ``param_`` column) on the x
    axis; ``metric`` the metric of the main plot (default: each kind's
    ``default_metric``); ``baseline`` the value of ``by`` whose design the
    others are compared with (default the first); ``last``: of a campaign, only the runs of
    its latest invocation (default: every complete run, as ``ucr3 table``). The files go to ``out``, or to
    a folder named from the arguments under ``<logs>/<campaign>/compare/``
    (``<logs>/compare/`` for run ids): made beside it and moved in (:mod:`.outfolder`; an ``out``
    holding files that no comparison wrote is refused unless ``force``). Raises ``ValueError``
    naming the argument for an unknown key, metric, baseline, run or campaign, before anything
    is written.
    """
    logs_root = pathlib.Path(logs_root)
    if out is not None:
        check_folder(out, "--out")
    table, rows, base, what = _runs_to_compare(logs_root, runs, campaign, last)
    if out is not None:
        within = [r for r, d in rows if inside(out, d)]
        if within:
            raise ValueError(f"The '--out' option names a place inside the folder of a run it compares ({within[0]}): refused, nothing written")
    damaged = [r for r, d in rows if not intact(d)]
    if damaged:
        raise ValueError(
            f"{len(damaged)} of the runs to compare have files that are not as their result.json records ({', '.join(damaged[:3])}"
            f"{', ...' if len(damaged) > 3 else ''}): run ucr3 verify, then ucr3 run the campaign to redo them"
        )
    params = [c for c in table.columns if c.startswith("param_")]
    key = None
    if by:
        key = by if by.startswith("param_") else f"param_{by}"
        if key not in table.columns:
            if by != "seed":
                raise ValueError(f"The '--by' option must be one of the swept keys {[c[len('param_') :] for c in params]} (or 'seed'); got {quoted(by)}")
            key = "seed"
    metric_cols = [c for c in table.columns if c not in (*params, "seed", *META)]
    numeric = [c for c in metric_cols if pd.to_numeric(table[c], errors="coerce").notna().any()]
    if metric is not None and metric not in numeric:
        raise ValueError(f"The '--metric' option must be one of the metrics of these runs {sorted(numeric)}; got {quoted(metric)}")
    folder = (
        pathlib.Path(out)
        if out
        else base / _slug(what + (f"by_{by}" if by else "all") + (f"_{metric}" if metric else "") + (f"_baseline_{baseline}" if baseline is not None else ""))
    )
    check_destination(folder, out is not None, force)
    replaced = folder.is_dir() and any(folder.iterdir())
    baseline = _baseline_of(table, key, baseline)  # checked before anything is written
    with staged(folder) as stage:
        made, side, plotted = _made(table, rows, key, by=by, metric=metric, baseline=baseline, name=folder.name, folder=stage)
        files = publish(stage, folder, made, out is not None, force)
    return Comparison(side, files, key, folder, plotted, baseline, replaced)


def _made(table, rows, key, *, by, metric, baseline, name, folder):
    """The comparison's files made in ``folder`` (its recording named after the comparison's own
    folder ``name``): ``(their paths, the runs side by side, {PNG name: plotted values})``."""
    params = [c for c in table.columns if c.startswith("param_")]
    metric_cols = [c for c in table.columns if c not in (*params, "seed", *META)]
    side = table[["run_id", *params, "seed", *metric_cols]]
    if key:
        side = side.sort_values([key, *[p for p in params if p != key], "seed"], kind="stable")
    files = [folder / "runs.csv"]
    write_frame_csv(files[0], side, index=False)
    labels, values = {}, {}
    kinds = table.groupby("kind", sort=False) if "kind" in table.columns else [(None, table)]
    for kind, sub in kinds:  # the values that vary among the runs of one kind; the kind when there are several
        prefix = f"{kind}: " if "kind" in table.columns and table["kind"].nunique() > 1 else ""
        for r, label in run_labels(sub.dropna(axis=1, how="all")).items():
            labels[r], values[r] = prefix + label, label
    present = set(table["kind"]) if "kind" in table.columns else set()
    compared = [replace(s, rules=rules_of(k)) for k in registry.kinds_of(present) for s in k.compared]  # each titled in its kind's units
    order, colors = recording_order(table, values)
    position = {r: k for k, r in enumerate(order)}
    rows = sorted(rows, key=lambda row: position[row[0]])
    pool = helper()
    merging = pool.submit(
        merge_recordings,
        [(labels[r], d) for r, d in rows],
        folder / "runs.rrd",
        recording_id=f"compare-{name}",
        name=f"comparison of {len(rows)} runs" + (f" by {by}" if by else ""),
        colors=[colors[r] for r, _ in rows],
        compared=compared,
    )
    try:
        drawer = Drawer(pool, after=merging) if isinstance(pool, ProcessPoolExecutor) else Drawer()
        plotted = _compare_plots(table, key, metric, folder, baseline, dict(rows), files=files, drawer=drawer)
        files.insert(1, merging.result())
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return files, side, plotted


def _folder_of(logs_root: pathlib.Path, campaign: str, run_id: object) -> pathlib.Path:
    """The folder of a run the results table lists (:func:`~pipeline.tracking.catalog.run_folder`:
    a name, a real folder inside the logs root); ValueError naming it otherwise."""
    from ..tracking.catalog import run_folder

    path = run_folder(logs_root, campaign, run_id)
    if path is None or not path.is_dir():
        raise ValueError(
            f"the results table of campaign {campaign!r} lists a run {quoted(run_id)} that is no run folder of {logs_root} "
            "(not a run id, a symbolic link, or gone): refused, nothing read; ucr3 verify --rebuild-catalog, then ucr3 run the campaign"
        )
    return path


def _runs_to_compare(logs_root: pathlib.Path, runs: Sequence[str] | None, campaign: str | None, last: bool) -> tuple:
    """``(table, [(run id, folder)], default output root, name prefix)`` of the runs
    :func:`compare` is given: a campaign's complete runs (its latest invocation's with
    ``last``) or the runs named by id; ValueError when there are none."""
    if campaign:
        table = load_table(logs_root, campaign)
        missing = [c for c in ("run_id", "status") if c not in table.columns]
        if missing:
            raise ValueError(
                f"the results table of campaign {campaign!r} has no column {missing[0]!r}: run ucr3 run experiments/{campaign}.toml to write it again"
            )
        table = table[table["status"] == "complete"]
        if last and "latest" in table.columns:
            table = table[table["latest"].fillna(True).astype(bool)]
        table = table.copy()
        if table.empty:
            raise ValueError(f"campaign {campaign!r} has no complete run to compare")
        rows = [(r, _folder_of(logs_root, campaign, r)) for r in table["run_id"]]
        if len({r for r, _ in rows}) < len(rows):
            raise ValueError(f"the results table of campaign {campaign!r} lists a run twice: run ucr3 run experiments/{campaign}.toml to write it again")
        base = logs_root / campaign / "compare"
        what = ""
    elif runs:
        found = [find_run(logs_root, r) for r in runs]
        twice = sorted({r.run_id for r in found if sum(f.run_id == r.run_id for f in found) > 1})
        if twice:
            raise ValueError(f"The run ids name the run {twice[0]} twice: a comparison compares different runs")
        data = []
        for row in found:
            result = read_result(row.path) or {}
            data.append(
                {
                    "run_id": row.run_id,
                    "campaign": row.campaign,
                    "kind": row.kind,
                    **{f"param_{k}": v for k, v in row.params.items()},
                    "seed": row.seed,
                    **result.get("metrics", {}),
                }
            )
        table = pd.DataFrame(data)
        rows = [(row.run_id, row.path) for row in found]
        base = logs_root / "compare"
        what = "+".join(r.run_id[:8] for r in found) + "_"
    else:
        raise ValueError("give run ids or --campaign NAME")
    return table, rows, base, what


def _baseline_of(table, key, baseline):
    """The value of ``key`` the others are compared with: ``baseline`` as it is among the swept
    values, or the first of them; ValueError naming ``--baseline`` when it is none of them."""
    if not key:
        return baseline
    xs = sorted(table[key].dropna().unique().tolist(), key=paired.order_key)
    if baseline is None:
        return xs[0] if xs else None
    if not any(paired.same_value(x, baseline) for x in xs):
        raise ValueError(f"The '--baseline' option must be one of the values of {key[len('param_') :]} {[_fmt(x) for x in xs]}; got {quoted(baseline)}")
    return next(x for x in xs if paired.same_value(x, baseline))


def _compare_plots(table, key, metric, folder, baseline, folders, *, files, drawer=None):
    """The comparison's figures with their CSVs (their paths appended to ``files``):
    ``{PNG name: plotted values}``. ``drawer`` makes them (default: here, one after another)."""
    plotted = {}
    drawer = drawer or Drawer()
    if key:
        for path, values in _plots(table, key, metric, folder, baseline, folders, drawer=drawer):
            plotted[path.name] = values
            files.extend([path, path.with_suffix(".csv")])
    drawer.finish()
    return plotted


def plotted_values(table, key, columns, units=()):
    """The values a comparison plot shows: per (x, other swept keys, series) the
    mean over seeds, its spread and the number of seeds, in the series' unit.

    ``table`` holds one kind of run; ``key`` is the x column; ``columns`` the
    metric columns drawn (one series each); ``units`` the kind's unit rules
    (:func:`~pipeline.io.units.rules_of`). Rows with no value are left out.
    """
    others = [c for c in table.columns if c.startswith("param_") and c != key and table[c].nunique(dropna=False) > 1]
    parts = []
    for col in columns:
        unit = unit_of(col, units)
        values = pd.to_numeric(table[col], errors="coerce") * unit.scale
        frame = table[[key, *others]].assign(_v=values).dropna(subset=["_v"])
        if frame.empty:
            continue
        low, high = interval_of(col)
        if low in table.columns and high in table.columns:  # each run's 95 % interval: its standard error
            half = (pd.to_numeric(table[high], errors="coerce") - pd.to_numeric(table[low], errors="coerce")) * unit.scale / 2
            frame = frame.assign(_lo=pd.to_numeric(table[low], errors="coerce") * unit.scale, _hi=pd.to_numeric(table[high], errors="coerce") * unit.scale)
            frame = frame.assign(_se2=(half / Z95) ** 2)
        g = frame.groupby([key, *others], dropna=False, sort=True)
        stats = g["_v"].agg(mean="mean", sd="std", min="min", max="max", n_seeds="count").reset_index()
        if "_se2" in frame.columns:
            # one seed: the run's interval; several: the mean's, the seeds independent
            one = stats["n_seeds"] == 1
            se = np.sqrt(g["_se2"].sum().to_numpy()) / stats["n_seeds"].to_numpy()
            stats["ci_low"] = np.where(one, g["_lo"].first().to_numpy(), stats["mean"] - Z95 * se)
            stats["ci_high"] = np.where(one, g["_hi"].first().to_numpy(), stats["mean"] + Z95 * se)
        stats.insert(len(others) + 1, "series", col)
        stats["unit"] = unit.label
        parts.append(stats)
    if not parts:
        return None, others
    return pd.concat(parts, ignore_index=True), others


def _plots(table, key, metric, folder, baseline, folders, *, drawer):
    """``(PNG path, plotted values)`` per plot against ``key``: the chosen metric, and the
    kind's series plots (``kind.plots``); with more than one x value, each with the paired
    differences from the ``baseline`` design (:mod:`.paired`). Each figure is handed to
    ``drawer`` (a :class:`Drawer`) to be made; its CSV is written here."""
    kinds = table["kind"] if "kind" in table.columns else pd.Series(["runs"] * len(table), index=table.index)
    x_name = key[len("param_") :]
    out = []
    data = paired.load_runs(table, folders) if table[key].nunique() > 1 else {}  # once for every plot
    for kind in kinds.unique():
        sub = table[kinds == kind].dropna(axis=1, how="all")
        if key not in sub.columns or pd.to_numeric(sub[key], errors="coerce").isna().all():
            continue
        known = registry.lookup(kind)
        rules = (
            (*run_unit_rules(known, [folders[r] for r in sub["run_id"] if r in folders]), *rules_of(known)) if known else ()
        )  # the kind's unit rules, once for all its plots
        chosen = metric or (known.default_metric if known else None)
        with_differences: set = set()  # the plots drawn with their row of paired differences (what the trade-off's caption may point to)
        plots = [(_slug(chosen), chosen, chosen, [chosen])] if chosen in sub.columns else []
        plots += [(p.tag, p.title, p.y, [c for c in p.columns if c in sub.columns]) for p in (known.plots if known else ()) if p.tag != chosen]
        for tag, title, y, cols in plots:
            values, others = plotted_values(sub, key, cols, rules) if cols else (None, [])
            if values is None:
                continue
            if sub[key].nunique() > 1:
                diffs = paired.paired_differences(sub, key, cols, baseline, folders, data)
                if not diffs.empty:
                    scale = diffs["series"].map(lambda s: unit_of(s, rules).scale)  # noqa: B023 - called here
                    for c in ("diff", "diff_ci_low", "diff_ci_high"):
                        diffs[c] = diffs[c] * scale
                    values = values.merge(diffs, on=[key, *others, "series"], how="left")
            path = folder / f"{kind}_{tag}.png"
            write_frame_csv(path.with_suffix(".csv"), values, index=False)
            drawing = _figure(path, values, key, others, x_name=x_name, y_name=y, title=f"{title} against {x_name}", kind=kind, baseline=baseline)
            drawer(drawing, weight=len(drawing.args[1]) * (2 if drawing.keywords.get("differences") else 1))  # its panels
            if drawing.keywords.get("differences"):
                with_differences.add(tag)
            out.append((path, values))
        if chosen in sub.columns and chosen != "volume" and "volume" in sub.columns and pd.to_numeric(sub["volume"], errors="coerce").nunique() > 1:
            path = folder / f"{kind}_tradeoff.png"
            paired_figure = f"{kind}_{_slug(chosen)}.png" if _slug(chosen) in with_differences else None
            made = _tradeoff(path, sub, key, chosen, rules, kind, paired_figure=paired_figure)
            if made is not None:
                values, drawing = made
                drawer(drawing)
                out.append((path, values))
    return out


def _tradeoff(path, table, key, metric, units, kind, *, paired_figure=None):
    """The trade-off a design choice decides (eta: accuracy against reach): ``metric`` (mean over
    seeds, with its 95 % interval) against the workspace volume, one point per value of ``key``
    labelled by it, one colour per combination of the other keys that vary; the CSV beside it.
    ``(plotted values, the figure as a call to make)``, or None when there is nothing to plot."""
    error, others = plotted_values(table, key, [metric], units)
    volume, _ = plotted_values(table, key, ["volume"], units)
    if error is None or volume is None:
        return None
    names = {"mean": "volume", "min": "volume_min", "max": "volume_max", "ci_low": "volume_ci_low", "ci_high": "volume_ci_high"}
    volume = volume[[key, *others, *(c for c in names if c in volume.columns)]].rename(columns=names)
    merged = error.merge(volume, on=[key, *others])
    band = ("ci_low", "ci_high") if "ci_low" in merged.columns and merged["ci_low"].notna().all() else ("min", "max")
    short = short_names(others)
    groups = []
    for gkey, g in merged.groupby(others, dropna=False, sort=True) if others else [((), merged)]:
        gkey = gkey if isinstance(gkey, tuple) else (gkey,)
        g = g.sort_values(key, key=lambda c: c.map(paired.order_key))
        groups.append(
            figures.TradeoffSeries(
                label=", ".join(f"{short[o]}={_fmt(v)}" for o, v in zip(others, gkey)) or metric,
                x=g["volume"].to_numpy(float),
                x_lo=g["volume_ci_low"].to_numpy(float) if "volume_ci_low" in g.columns else None,
                x_hi=g["volume_ci_high"].to_numpy(float) if "volume_ci_high" in g.columns else None,
                y=g["mean"].to_numpy(float),
                lo=g[band[0]].to_numpy(float),
                hi=g[band[1]].to_numpy(float),
                names=[f"{key[len('param_') :].split('.')[-1]}={_fmt(v)}" for v in g[key]],
            )
        )
    unit = Unit(merged["unit"].iloc[0])
    x_unit = unit_of("volume", units)
    over, bars = _spread_words(band[0] == "ci_low", int(merged["n_seeds"].max()) > 1, "bars")
    paired_note = f"; {paired_figure} compares them paired" if paired_figure else ""  # only when that figure has its row of differences
    write_frame_csv(path.with_suffix(".csv"), merged, index=False)
    return merged, functools.partial(
        figures.tradeoff_chart,
        path,
        groups,
        x_unit.axis("workspace volume in (z_E, q1, q2)"),
        unit.axis(metric),
        f"{metric} against the workspace volume, one point per {key[len('param_') :]} ({kind}; {over}{bars}"
        + ("; the volume's 95 % interval horizontal" if "volume_ci_low" in merged.columns else "")
        + ")",
        caption=f"each design over its own workspace poses{paired_note}",
    )


def _spread_words(intervals, several, shape):
    """How a comparison figure's title says what its ``shape`` ("band", "bars") shows:
    ``("mean over seeds, " or "", "band: 95 % interval" | "band: min to max over seeds" |
    "one seed, no band")``."""
    over = "mean over seeds, " if several else ""
    if intervals:
        return over, f"{shape}: 95 % interval"
    return over, f"{shape}: min to max over seeds" if several else f"one seed, no {shape}"


#: The panels of a comparison of the 23 parameters' series (small multiples), in order.
PARAMETER_GROUPS = ("base joints A", "platform joints a", "limb lengths r", "L_m, L_OE")


def parameter_group(name: str) -> str:
    """Which panel of :data:`PARAMETER_GROUPS` a parameter is drawn in."""
    return {"A": PARAMETER_GROUPS[0], "a": PARAMETER_GROUPS[1], "r": PARAMETER_GROUPS[2]}.get(name[0], PARAMETER_GROUPS[3])


def _figure(path, values, key, others, *, x_name, y_name, title, kind, baseline=None):
    """Panels and lines of :func:`plotted_values`, as a call to make (``functools.partial`` of
    :func:`~.figures.panel_chart`, which a helper process can be sent). The 23 parameters' series (shares,
    percentages) are small multiples: a panel per parameter group (:data:`PARAMETER_GROUPS`)
    and combination of the other keys, a colour per limb (the same in every panel) and a line
    style per coordinate. Otherwise the first of two or more other keys makes the panels and
    the rest the lines (colour), the series the line style. The band is each point's 95 %
    interval where the series has one, else the min to max over seeds where there are several
    (else none, and the title says none); the y axis starts at 0. With paired differences a
    second row of panels shows each design minus the baseline with its interval, filled
    markers where the interval excludes zero."""
    series = list(dict.fromkeys(values["series"]))
    per_parameter = len(series) > 3 and all(parameter_of(s) for s in series)
    short = short_names(others)
    if per_parameter:
        values = values.assign(_group=values["series"].map(lambda s: parameter_group(parameter_of(s) or "")))
        values["_group"] = pd.Categorical(values["_group"], PARAMETER_GROUPS, ordered=True)
    facet = [*others, "_group"] if per_parameter else others if len(series) > 3 else others[:1] if len(others) > 1 else []
    hue = [o for o in others if o not in facet]
    intervals = "ci_low" in values.columns and values["ci_low"].notna().any()
    several = int(values["n_seeds"].max()) > 1
    has_diff = "diff" in values.columns and values["diff"].notna().any()
    panels, diff_panels = [], []
    for pkey, pframe in values.groupby(facet, dropna=False, sort=True, observed=True) if facet else [((), values)]:
        pkey = pkey if isinstance(pkey, tuple) else (pkey,)
        lines, diffs = [], []
        for (s, *hkey), lframe in pframe.groupby(["series", *hue], dropna=False, sort=False):
            lframe = lframe.sort_values(key)
            n_lo, n_hi = int(lframe["n_seeds"].min()), int(lframe["n_seeds"].max())
            seeds = "" if not several else f" ({n_lo} seed{'s' if n_hi > 1 else ''})" if n_lo == n_hi else f" ({n_lo}-{n_hi} seeds)"
            param = parameter_of(s) or ""
            parts = ([param if per_parameter else s] if len(series) > 1 else []) + [f"{short[h]}={_fmt(v)}" for h, v in zip(hue, hkey)]
            band = ("ci_low", "ci_high") if intervals and lframe["ci_low"].notna().all() else ("min", "max")
            if per_parameter:
                group = param if param in ("L_m", "L_OE") else f"limb {parameter_limb(param) + 1}"
                style = "xyz".index(param[-1]) if param[-2:] in ("_x", "_y", "_z") else 0
            else:
                group, style = (str(tuple(hkey)), series.index(s)) if hue else (s, 0)
            keys = ", ".join(f"{short[h]}={_fmt(v)}" for h, v in zip(hue, hkey))
            line = figures.Line(
                label=f"{', '.join(parts) or s}{seeds}",
                x=lframe[key].to_numpy(float),
                y=lframe["mean"].to_numpy(float),
                lo=lframe[band[0]].to_numpy(float),
                hi=lframe[band[1]].to_numpy(float),
                group=group,
                style=style,
                group_label=f"{keys}{seeds}" if hue and not per_parameter else "",
                style_label=s if hue and not per_parameter else "",
            )
            lines.append(line)
            if has_diff:
                d = lframe.dropna(subset=["diff"])
                diffs.append(
                    figures.Line(
                        label=line.label,
                        x=d[key].to_numpy(float),
                        y=d["diff"].to_numpy(float),
                        lo=d["diff_ci_low"].to_numpy(float),
                        hi=d["diff_ci_high"].to_numpy(float),
                        group=line.group,
                        style=line.style,
                        marked=d["distinguishable"].to_numpy(bool),
                        group_label=line.group_label,
                        style_label=line.style_label,
                    )
                )
        name = ", ".join(str(v) if f == "_group" else f"{short[f]}={_fmt(v)}" for f, v in zip(facet, pkey))
        panels.append((name, lines))
        diff_panels.append((name, diffs))
    over, band_text = _spread_words(intervals, several, "band")
    unit = Unit(values["unit"].iloc[0])
    below = None
    if has_diff:
        d = values.dropna(subset=["diff"])
        if (d["over"] == "common poses").all():
            lost = d.groupby(key)["n_poses_lost"].max()
            lost_text = ", ".join(f"{_fmt(x)}: {int(n)}" for x, n in lost.items() if n) or "none"
            poses = f"the poses every design reaches ({paired.common_poses_text(d)}; poses lost: {lost_text})"
        else:
            poses = "each design's own poses"
        pairing = "paired: shared random streams" if d["paired"].all() else "independent streams"
        below = (
            diff_panels,
            unit.axis(f"difference from {x_name}={_fmt(baseline)}"),
            f"each design minus {x_name}={_fmt(baseline)} over {poses}; {pairing}; bars: 95 % interval, filled: excludes 0",
        )
    return functools.partial(figures.panel_chart, path, panels, x_name, unit.axis(y_name), f"{title} ({kind}; {over}{band_text})", differences=below)
