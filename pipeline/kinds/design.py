"""The design kind: the least-cost tolerances that meet a workspace accuracy target with a stated
confidence (:func:`ucr3core.design.search.design_tolerances`), one iteration record per Monte Carlo
check; its section is ``[design]``. The Monte Carlo takes its sizes from ``[tolerance]``
(``n_samples``, ``batch_size``, ``sampling``), its distributions and reference tolerances from
``[tolerances]`` (Table 1 times ``scale``, with ``overrides``) and its poses from ``[workspace]``,
as a tolerance run does."""

import pathlib
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ucr3core import (
    COSTS,
    DESIGN_METRICS,
    PARAM_GROUPS,
    PARAM_NAMES,
    CostName,
    DesignMetric,
    Interval,
    LinearModel,
    ProcessTable,
    design_tolerances,
    metric_unit,
    resolve_tolerances,
)

from ..io.units import CI, COUNT, DEG, MM, PARAMETER, STATISTIC, MetricRow, Unit
from ..tracking.blueprints import series_view
from ..tracking.rerun_merge import Compared
from ..tracking.view import Bars, RunView
from .base import Kind, NullObserver, Observer, Plot, RunOutput, SectionChecker, default_of, section_of, show_scene
from .build import build_geometry, pose_set
from .constraints import POSITIVE, Choice, Names, Number, check_section, checked
from .metrics import N_POSES, NOTES, REACH, VOLUME
from .tolerance import ToleranceConfig, study_distribution

if TYPE_CHECKING:
    import pandas as pd

CONFIDENCE = Interval(0.5, 0.999)
TOLERANCE_MM = Interval(0, 10, "neither")
MAX_ITER_RANGE = Interval(1, 50, integer=True)


@dataclass(frozen=True)
class DesignConfig:
    """The ``[design]`` table: what to meet, with what confidence, at what cost."""

    metric: DesignMetric = checked(default_of(design_tolerances, "metric"), Choice(DESIGN_METRICS))
    target: float = checked(0.5, Number(POSITIVE))
    confidence: float = checked(default_of(design_tolerances, "confidence"), Number(CONFIDENCE))
    cost: CostName = checked(default_of(design_tolerances, "cost"), Choice(COSTS))
    k: dict = checked(default_factory=dict, check=Names(Number(POSITIVE), absent=1.0))  # {parameter: cost coefficient}, default 1
    lower: dict = checked(default_factory=dict, check=Names(Number(TOLERANCE_MM)))  # {parameter: smallest tolerance, mm}, default reference / 100
    upper: dict = checked(default_factory=dict, check=Names(Number(TOLERANCE_MM)))  # {parameter: largest tolerance, mm}, default reference * 100
    pinned: dict = checked(default_factory=dict, check=Names(Number(TOLERANCE_MM)))  # {parameter: tolerance, mm} the designer cannot change
    max_iter: int = checked(default_of(design_tolerances, "max_iter"), Number(MAX_ITER_RANGE))
    processes: dict = field(default_factory=dict)  # {group: [{name, tolerance (mm), cost}, ...]} with cost = "process"


#: A design's cost: 1 is one parameter at its reference tolerance (``k = 1``; a process table: its own cost unit).
COST = Unit("reference costs", docs="reference costs: 1 is one parameter at its reference tolerance (a process table: its costs' unit)")
#: The fields in the unit of the design's statistic (:data:`~pipeline.io.units.STATISTIC`).
STATISTIC_FIELDS = r"achieved(_ci_low|_ci_high)?|upper_bound|linear_upper_bound|uniform_upper_bound|target|linear"

#: The keys of one process of ``[design.processes]``.
PROCESS_KEYS = ("name", "tolerance", "cost")
#: The unit of a design's statistic: the metric's (mm for a position metric, deg for an orientation one).


def bounds(cfg: Any, geometry: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(reference, lower, upper, k)`` (23,) of a design run: the reference tolerances of
    ``[tolerances]`` (mm), the bounds of ``[design]`` with its pins (``lower == upper``; with a
    process table, no default bound: every process of the group) and the cost coefficients."""
    d = section_of(cfg, DesignConfig)
    reference = resolve_tolerances(geometry, None, cfg.tolerances.scale, cfg.tolerances.overrides or None)
    vector = lambda table, default: np.array([table.get(n, v) for n, v in zip(PARAM_NAMES, default)], dtype=float)  # noqa: E731
    by_process = d.cost == "process"
    lower = vector(d.lower, np.zeros(len(PARAM_NAMES)) if by_process else reference / 100)
    upper = vector(d.upper, np.full(len(PARAM_NAMES), np.inf) if by_process else reference * 100)
    pinned = vector(d.pinned, np.full(len(PARAM_NAMES), np.nan))
    lower, upper = np.where(np.isnan(pinned), lower, pinned), np.where(np.isnan(pinned), upper, pinned)
    return reference, lower, upper, vector(d.k, np.ones(len(PARAM_NAMES)))


def crossed_bounds(cfg: Any) -> tuple[str, str, Any] | None:
    """``(key, expected, got)`` of the first parameter whose bounds cannot hold a tolerance: a
    given ``design.upper`` below its lower bound (given, or the default reference / 100), a given
    ``design.lower`` above its upper bound (given, or reference x 100), a ``design.pinned`` value
    outside a bound given for it; None when every parameter has room."""
    d = section_of(cfg, DesignConfig)
    if d.cost == "process":  # no default bounds: every process of the group (checked with the table)
        return None
    reference = resolve_tolerances(build_geometry(cfg.geometry), None, cfg.tolerances.scale, cfg.tolerances.overrides or None)
    for i, name in enumerate(PARAM_NAMES):
        lo, hi = d.lower.get(name), d.upper.get(name)
        low = lo if lo is not None else reference[i] / 100
        high = hi if hi is not None else reference[i] * 100
        if hi is not None and hi < low:
            said = f"design.lower.{name}" if lo is not None else f"its default lower bound, the reference / 100 = {low:.4g} mm"
            return f"design.upper.{name}", f"at least {said} ({low:.4g} mm)", hi
        if lo is not None and lo > high:
            return f"design.lower.{name}", f"at most its default upper bound, the reference x 100 = {high:.4g} mm (or give design.upper.{name})", lo
        pin = d.pinned.get(name)
        if pin is not None and ((lo is not None and pin < lo) or (hi is not None and pin > hi)):
            return f"design.pinned.{name}", f"within design.lower.{name} and design.upper.{name} given for it ({low:.4g} to {high:.4g} mm)", pin
    return None


def process_table(processes: dict) -> dict:
    """``[design.processes]`` as the core takes it: ``{group: [(name, tolerance, cost), ...]}``."""
    return {g: [(p["name"], p["tolerance"], p["cost"]) for p in rows] for g, rows in processes.items()}


_TIGHTEST: dict = {}


def tightest_statistic(cfg: Any) -> tuple[float, str, int]:
    """The linear model's ``design.metric`` with every tolerance at its tightest (lower bound or
    tightest process), over a fixed sample of the run's workspace: what no design can beat
    (first order); ``(value, where, n_poses)``, kept per config."""
    from ..io.measurements import read_task_poses
    from .build import build_workspace

    key = repr(cfg)
    if key not in _TIGHTEST:
        geometry = build_geometry(cfg.geometry)
        nominal = geometry.nominal()
        ws = build_workspace(cfg.workspace)
        wc = cfg.workspace
        sample = ws.task(nominal, read_task_poses(wc.poses))[0] if wc.poses else ws.sample(nominal, min(wc.n_poses, 256), rng=0)
        reference, lower, upper, k = bounds(cfg, geometry)
        free = reference > 0
        if section_of(cfg, DesignConfig).cost == "process":
            pins = np.where(~free | (lower == upper), np.where(free, lower, 0.0), np.nan)
            t, where = ProcessTable.of(process_table(section_of(cfg, DesignConfig).processes), k, lower, upper, pins).extreme(True), "its tightest process"
        else:
            t, where = np.where(free, lower, 0.0), "its lower bound"
        linear = LinearModel.of(nominal, sample.poses, study_distribution(cfg.tolerances), 1000, np.random.default_rng(0))
        _TIGHTEST[key] = (linear.value(t, section_of(cfg, DesignConfig).metric), where, len(sample.poses))
    return _TIGHTEST[key]


def allocation(run_dir: Any) -> "pd.DataFrame":
    """The allocation of a design run's folder: parameter, reference_mm, allocated_mm, ratio, and
    with a process table the process of each parameter ("" where pinned)."""
    import pandas as pd

    with np.load(pathlib.Path(run_dir) / "arrays.npz") as f:
        tol, ref = f["tolerances"], f["reference"]
        processes = f["processes"] if "processes" in f.files else None
    ratio = np.divide(tol, ref, out=np.full(len(ref), np.nan), where=ref > 0)
    frame = pd.DataFrame({"parameter": PARAM_NAMES, "reference_mm": ref, "allocated_mm": tol, "ratio": ratio})
    if processes is not None:
        frame["process"] = [str(p) for p in processes]
    return frame


def allocation_markdown(result: Any) -> str:
    """The allocation of a :class:`~ucr3core.ToleranceDesign` as a markdown table (the recording's notes)."""
    by_process = result.processes is not None
    head = "| parameter | reference / mm | allocated / mm | ratio |" + (" process |" if by_process else "")
    rule = "|---|---:|---:|---:|" + ("---|" if by_process else "")
    rows = []
    for i, name in enumerate(PARAM_NAMES):
        ref, tol = result.reference[i], result.tolerances[i]
        ratio = f"{tol / ref:.3g}" if ref > 0 else "-"
        rows.append(f"| {name} | {ref:.4g} | {tol:.4g} | {ratio} |" + (f" {result.processes[i] or '(pinned)'} |" if by_process else ""))
    return "\n".join(["**Allocation**", "", head, rule, *rows])


#: The first words of an exported ``tolerances.toml``: a file that starts so is ucr3's to replace.
EXPORT_HEADER = "# the tolerances of the design "


class DesignKind(Kind):
    name = "design"
    section = "design"
    config = DesignConfig
    reads = ("tolerance",)  # the Monte Carlo checks' sizes and sampling
    topic = "/design/iteration"
    scene_title = "workspace (scene in m): end effector coloured by the p95 position error at the design / mm"
    bars = (
        ("tolerances", "tolerances of the design's iterate / mm"),
        ("allocation", "allocated tolerance over the reference (final design), ratio"),
    )
    default_metric = "cost"
    #: The metrics its runs report, one row each (:mod:`.metrics`: the rows other kinds report too).
    metrics = (
        MetricRow(
            "cost, uniform_cost, linear_cost, reference_cost",
            rf"(?:uniform_|linear_|reference_)?cost{CI}",
            COST,
            "cost of the design, of Table 1 scaled uniformly to meet the same target, of the linear step alone, of the reference; 1 is one "
            "parameter at its reference tolerance (`docs/design.md`), with the intervals the Monte Carlo's carries",
        ),
        MetricRow("achieved", rf"achieved{CI}", STATISTIC, "the design's statistic (`design.metric`) with its 95 % interval"),
        MetricRow(
            "upper_bound, linear_upper_bound, uniform_upper_bound, target",
            r"upper_bound|linear_upper_bound|uniform_upper_bound|target",
            STATISTIC,
            "the design statistic's one-sided upper confidence bound at `design.confidence`, the same bound of the linear step and of the "
            "uniform design, the target",
            no_interval="a confidence bound is itself the end of an interval (of `achieved`); the target is set",
        ),
        MetricRow("tol_<parameter>", rf"tol_{PARAMETER}", MM, "the designed tolerance of each of the 23 parameters"),
        MetricRow(
            "meets_target, uniform_scale, confidence",
            r"meets_target|uniform_scale|confidence",
            COUNT,
            "whether the upper bound is at most the target; the factor on the reference of the uniform design; the one-sided confidence",
            no_interval="a verdict from the upper bound; a factor and a level the design sets",
        ),
        N_POSES,
        REACH,
        VOLUME,
        NOTES,
    )
    columns = ("cost", "uniform_cost", "achieved", "upper_bound", "meets_target")
    named_tables = ("design.k", "design.lower", "design.upper", "design.pinned", "design.processes")

    def units_of_config(self, config: dict) -> tuple:
        """The unit of the design's statistic in a run of ``config`` (a run's resolved config, as
        ``config.json`` holds it): mm for a position ``design.metric``, deg for an orientation one
        (``ucr3 compare`` labels its axes so when every run it plots agrees)."""
        metric = str((config.get("design") or {}).get("metric", ""))
        return ((STATISTIC_FIELDS, DEG if metric.startswith("orientation") else MM),)

    #: The units of its history fields (its metrics' are their rows', :attr:`metrics`).
    units = (
        (r"(uniform_|linear_|reference_)?cost(_ci_low|_ci_high)?", COST),
        (r"uniform_scale|step|meets_target|confidence", COUNT),
        (STATISTIC_FIELDS, STATISTIC),
        (r"tol_.*", MM),
    )
    plots = (Plot("costs", "cost of the design and of the uniformly scaled reference (both meet the target)", "cost", ("cost", "uniform_cost")),)
    compared = (Compared("/derived/cost/design"), Compared("/derived/statistic/design_upper_bound"))

    def check(self, c: SectionChecker, d: dict) -> DesignConfig:
        d = check_section(c, "design", DesignConfig, d)
        for name in d["lower"].keys() & d["upper"].keys():
            if d["lower"][name] > d["upper"][name]:
                c.fail(f"design.lower.{name}", f"at most design.upper.{name} ({d['upper'][name]} mm)", d["lower"][name])
        d["processes"] = self._processes(c, d)
        return DesignConfig(**d)

    def _processes(self, c: SectionChecker, d: dict) -> dict:
        """``[design.processes]`` checked: with ``cost = "process"`` a list of processes for every
        group of :data:`~ucr3core.design.costs.PARAM_GROUPS`, each ``{name, tolerance (mm), cost}``;
        bounds at or above the tightest process of their parameter's group."""
        table = d["processes"]
        if not isinstance(table, dict):
            c.fail("design.processes", "a table {group = [{name, tolerance, cost}, ...]}", table)
        if d["cost"] != "process":
            if table:
                c.fail("design.processes", "no table unless design.cost = 'process'", sorted(table))
            return {}
        for group in table:
            if group not in PARAM_GROUPS:
                c.fail(f"design.processes.{group}", f"one of the groups {list(PARAM_GROUPS)}", group)
        out = {}
        for group, params in PARAM_GROUPS.items():
            key = f"design.processes.{group}"
            rows = table.get(group)
            if not isinstance(rows, list) or not rows:
                what = f"every group of {list(PARAM_GROUPS)} with cost 'process'; this one holds {', '.join(params)}"
                c.fail(key, f"a non-empty list of processes {{name, tolerance (mm), cost}} ({what})", rows)
            checked = []
            for j, row in enumerate(rows):
                at = f"{key}[{j}]"
                if not isinstance(row, dict) or set(row) != set(PROCESS_KEYS):
                    c.fail(at, f"a table with the keys {list(PROCESS_KEYS)}", row)
                if not isinstance(row["name"], str) or not row["name"]:
                    c.fail(f"{at}.name", "a non-empty string", row["name"])
                tolerance = c.number(f"{at}.tolerance", row["tolerance"], TOLERANCE_MM)
                checked.append({"name": row["name"], "tolerance": tolerance, "cost": c.number(f"{at}.cost", row["cost"], POSITIVE)})
            names = [p["name"] for p in checked]
            if len(set(names)) != len(names):
                c.fail(key, "processes with distinct names", names)
            out[group] = sorted(checked, key=lambda p: p["tolerance"])
            tightest = out[group][0]["tolerance"]
            for bound in ("lower", "upper"):
                for name in params:
                    if name in d[bound] and d[bound][name] < tightest:
                        c.fail(
                            f"design.{bound}.{name}",
                            f"at least the tightest process of the group '{group}' ({tightest:g} mm: '{out[group][0]['name']}'), as no process holds less",
                            d[bound][name],
                        )
        return out

    def check_run(self, cfg: Any) -> tuple[str, str, Any] | None:
        """Bounds that cross (a given bound against the other, given or default, and a pin outside
        the bounds given), then a target below what the tightest tolerances give, to first
        order, over the workspace: what cannot be designed, named at its key."""
        crossed = crossed_bounds(cfg)
        if crossed is not None:
            return crossed
        value, where, n = tightest_statistic(cfg)
        d = section_of(cfg, DesignConfig)
        if value > d.target:
            unit = metric_unit(d.metric)
            return (
                "design.target",
                (
                    f"a target that the tightest tolerances can meet: with every tolerance at {where}, the linear model gives "
                    f"{d.metric} = {value:.4g} {unit} over {n} poses of the workspace, above the target {d.target:g} {unit}"
                ),
                d.target,
            )
        return None

    def log_record(self, rr: Any, record: dict, points: np.ndarray | None) -> None:
        """Per phase (the design's iterates, then the uniform design's) its own series: cost, and the
        statistic's upper confidence bound against the target; for the design's iterates the
        statistic with its 95 % interval and the 23 tolerances as labelled bars (mm)."""
        phase = str(record.get("phase", "design"))
        rr.scalar(f"derived/cost/{phase}", record["cost"], name=f"cost: {phase}")
        rr.scalar(f"derived/statistic/{phase}_upper_bound", record["upper_bound"], name=f"upper confidence bound: {phase} / mm")
        rr.scalar("derived/statistic/target", record["target"], name="target / mm", color=[220, 40, 40])
        if phase != "design":
            return
        rr.scalar("derived/statistic/achieved", record["achieved"], name="achieved: design / mm")
        lo, hi = record.get("achieved_ci_low", np.nan), record.get("achieved_ci_high", np.nan)
        if np.isfinite(lo) and np.isfinite(hi):
            rr.scalar("derived/statistic/band/upper", hi, name="achieved: 95 % interval", color=[160, 160, 160], width=1.0)
            rr.scalar("derived/statistic/band/lower", lo, name="achieved: 95 % interval", color=[160, 160, 160], width=1.0)
        names = tuple(n for n in PARAM_NAMES if f"tol_{n}" in record)
        if names:
            rr.bars("tolerances", Bars("tolerances of the iterate", "mm", names, np.array([record[f"tol_{n}"] for n in names])))

    def views(self) -> list:
        return [
            series_view(name="cost of each iterate: the design's, then the uniformly scaled reference's", contents=["derived/cost/**"]),
            series_view(
                name="statistic / mm: achieved (band: 95 % interval), upper confidence bounds, target",
                contents=["derived/statistic/**"],
            ),
        ]

    def uses_workspace(self, cfg: Any) -> bool:
        return True

    def report(self, run_dir: Any) -> list[str]:
        """The allocation: per parameter the reference and allocated tolerance (mm) and their ratio."""
        frame = allocation(run_dir)
        by_process = "process" in frame
        lines = ["  allocation", f"    {'parameter':<10} {'reference/mm':>13} {'allocated/mm':>13} {'ratio':>8}" + ("  process" if by_process else "")]
        lines += [
            f"    {r.parameter:<10} {r.reference_mm:13.5g} {r.allocated_mm:13.5g} {r.ratio:8.3g}" + (f"  {r.process or '(pinned)'}" if by_process else "")
            for r in frame.itertuples()
        ]
        return lines

    def export(self, run_dir: Any, folder: Any, *, force: bool = False) -> list:
        """``allocation.csv`` and ``tolerances.toml``: ``[tolerances] overrides = {...}`` with all 23
        parameters, which another experiment file takes as it is (the next tolerance study runs on
        the designed tolerances: overrides are not scaled by ``tolerances.scale``)."""
        import tomli_w

        from ..io.files import check_output, first_line, write_frame_csv, write_text

        frame = allocation(run_dir)
        folder = pathlib.Path(folder)
        csv, toml = folder / "allocation.csv", folder / "tolerances.toml"
        head = ",".join(frame.columns)
        for out, ours in ((csv, lambda p: first_line(p) == head), (toml, lambda p: first_line(p).startswith(EXPORT_HEADER))):
            check_output(out, [pathlib.Path(run_dir) / f for f in ("result.json", "arrays.npz")], "--export", replaceable=ours, force=force)
        write_frame_csv(csv, frame, index=False)
        overrides = {r.parameter: float(r.allocated_mm) for r in frame.itertuples()}
        header = f"{EXPORT_HEADER}{pathlib.Path(run_dir).name} (mm), for an experiment file's [tolerances]\n"
        write_text(toml, header + tomli_w.dumps({"tolerances": {"overrides": overrides}}))
        return [csv, toml]

    def expected_iterations(self, cfg: Any) -> int:
        return 2 * section_of(cfg, DesignConfig).max_iter

    def run(self, spec: Any, rng: np.random.Generator, observer: Observer | None = None) -> RunOutput:
        """A tolerance design over a workspace sample (one history record per Monte Carlo check)."""
        observer = observer or NullObserver()
        cfg = spec.config
        geometry = build_geometry(cfg.geometry)
        sample_rng, design_rng = rng.spawn(2)
        poses = pose_set(spec, geometry, sample_rng)
        sample = poses.sample
        scene = show_scene(geometry, sample.poses, observer)
        d, t = section_of(cfg, DesignConfig), section_of(cfg, ToleranceConfig)
        reference, lower, upper, k = bounds(cfg, geometry)
        result = design_tolerances(
            geometry,
            sample.lengths,
            d.target,
            d.metric,
            confidence=d.confidence,
            cost=d.cost,
            processes=process_table(d.processes) if d.cost == "process" else None,
            k=k,
            reference=reference,
            lower=lower,
            upper=upper,
            distribution=study_distribution(cfg.tolerances),
            n_samples=t.n_samples,
            batch_size=t.batch_size,
            nominal_poses=sample.poses if geometry.is_nominal else None,
            pose_ids=sample.index,
            pose_variance=poses.pose_variance,
            sampling=t.sampling,
            rng=design_rng,
            max_iter=d.max_iter,
            callback=observer.record,
        )
        metrics = {
            **poses.metrics(),
            "target": d.target,
            "confidence": d.confidence,
            "cost": result.cost,
            "cost_ci_low": result.cost_ci[0],
            "cost_ci_high": result.cost_ci[1],
            "uniform_cost": result.uniform_cost,
            "uniform_cost_ci_low": result.uniform_cost_ci[0],
            "uniform_cost_ci_high": result.uniform_cost_ci[1],
            "uniform_scale": result.uniform_scale,
            "linear_cost": result.linear_cost,
            "reference_cost": result.reference_cost,
            "achieved": result.achieved,
            "achieved_ci_low": result.achieved_ci[0],
            "achieved_ci_high": result.achieved_ci[1],
            "upper_bound": result.upper_bound,
            "linear_upper_bound": result.linear_upper_bound,
            "uniform_upper_bound": result.uniform_upper_bound,
            "meets_target": result.meets_target,
            **{f"tol_{n}": float(v) for n, v in zip(PARAM_NAMES, result.tolerances)},
        }
        notes = [*poses.notes(), *result.notes]
        if notes:
            metrics["notes"] = "\n".join(notes)
        magnitude = d.metric.split("_", 1)[0]
        arrays = {"tolerances": result.tolerances, "reference": result.reference, "poses": sample.poses, f"{magnitude}_p95": result.per_pose}
        if result.processes is not None:
            arrays["processes"] = np.array(result.processes)
        ratio = np.where(result.reference > 0, result.tolerances / np.where(result.reference > 0, result.reference, 1.0), np.nan)
        view = RunView(
            geometry=geometry,
            points=sample.poses[:, :3],
            values=result.per_pose,
            value_label=f"end-effector positions of the workspace sample; colour: p95 {magnitude} error at the design / {result.unit}",
            value_unit=result.unit,
            bars={"allocation": Bars("allocated tolerance over the reference", "1", PARAM_NAMES, ratio)},
        )
        u = result.unit
        view.notes = (
            f"**Design** for {d.metric} <= {d.target:g} {u} with {d.confidence:.0%} confidence ({d.cost} cost): cost {result.cost:.4g} "
            f"against {result.uniform_cost:.4g} for the reference scaled by {result.uniform_scale:.3g}; achieved {result.achieved:.4g} {u} "
            f"[{result.achieved_ci[0]:.4g}, {result.achieved_ci[1]:.4g}], upper bound {result.upper_bound:.4g} {u}.\n\n" + allocation_markdown(result)
        )
        return RunOutput(metrics, result.history, arrays, scene, view)
