"""The tolerance kind: a Monte-Carlo tolerance study of the pose error over a
workspace sample (:func:`ucr3core.tolerance_study`), one iteration record per
batch of error samples; its section is ``[tolerance]``."""

from dataclasses import dataclass
from typing import Any

import numpy as np

from ucr3core import PARAM_NAMES, SAMPLINGS, STOP_HALF_WIDTH_RANGE, STOP_METRICS, Interval, Sampling, position_covariance, tolerance_study, volume_rows

from ..io.units import CI, COUNT, DEG, MM, PARAMETER, PERCENT, RATIO, MetricRow
from ..tracking.blueprints import series_view
from ..tracking.rerun_merge import Compared
from ..tracking.view import COLORMAP, Bars, RunView, colormap
from .base import Kind, NullObserver, Observer, Plot, RunOutput, SectionChecker, default_of, section_of, show_scene
from .build import build_geometry, pose_set
from .constraints import Choice, Flag, Number, check_section, checked
from .metrics import N_POSES, NOTES, PERCENTAGES, REACH, VOLUME

#: Poses at which a tolerance run's recording draws the linear error ellipsoids.
N_ELLIPSOIDS = 6
N_SAMPLES = Interval(2, 10**8, integer=True)
BATCH_SIZE = Interval(1, 10**7, integer=True)
SOBOL_SAMPLES = Interval(0, 2**16, integer=True)
SOBOL_POSES = Interval(1, 10000, integer=True)
#: A run keeps every (sample, pose) error (float32, 8 bytes a solve, in ``arrays.npz``) up to
#: this many solves, so that ``ucr3 compare`` can pair designs over the poses they all reach.
KEEP_ERRORS_UP_TO = 2**21


@dataclass(frozen=True)
class ToleranceConfig:
    """The ``[tolerance]`` table: sample count and batches, the precision to stop at, Sobol indices."""

    n_samples: int = checked(2000, Number(N_SAMPLES))
    batch_size: int = checked(250, Number(BATCH_SIZE))
    stop_metric: str = checked(default_of(tolerance_study, "stop_metric"), Choice(STOP_METRICS))
    stop_half_width: float | None = checked(default_of(tolerance_study, "stop_half_width"), Number(STOP_HALF_WIDTH_RANGE, allow_none=True))
    sampling: Sampling = checked(default_of(tolerance_study, "sampling"), Choice(SAMPLINGS))
    control_variates: bool = checked(default_of(tolerance_study, "control_variates"), Flag())
    sobol_samples: int = checked(default_of(tolerance_study, "sobol_samples"), Number(SOBOL_SAMPLES))  # 0 or a power of 2: check()
    sobol_poses: int = checked(default_of(tolerance_study, "sobol_poses"), Number(SOBOL_POSES))
    stop_rse: None = None  # replaced by stop_metric and stop_half_width: refused with a message saying so


#: The views of a tolerance run's recording: ``(view name, contents)``; time series
#: take their legend names from the ``SeriesLines`` the logger writes.
SERIES = (
    ("running RMS position error / mm", ["history/position_rms", "derived/position_rms/**"]),
    (
        "position error percentiles / mm",
        ["history/position_p50", "history/position_p95", "history/position_p99", "derived/position_p95/**"],
    ),
    ("orientation error percentiles / deg", ["history/orientation_p50", "history/orientation_p95", "history/orientation_p99"]),
    ("does not assemble / % of (robot, pose) pairs", ["derived/no_assembly_percent"]),
)


#: The statistics whose 95 % interval the recording draws as a band: ``{metric: legend name}``
#: (the view's title names the quantity and its unit).
BANDS = {"position_rms": "RMS: 95 % interval", "position_p95": "p95: 95 % interval"}


def study_distribution(tc: Any) -> Any:
    if not tc.distributions:
        return tc.distribution
    return {n: tc.distributions.get(n, tc.distribution) for n in PARAM_NAMES}


class ToleranceKind(Kind):
    name = "tolerance"
    section = "tolerance"
    config = ToleranceConfig
    legacy_identity = True
    topic = "/tolerance/batch"
    scene_title = "workspace (scene in m): end effector coloured by the p95 position error / mm; 95 % linear error ellipsoids, to scale"
    bars = (("importance", "importance: share of the position error variance / %"),)
    default_metric = "position_p95"
    #: The metrics its runs report, one row each (:mod:`.metrics`: the rows other kinds report too).
    metrics = (
        MetricRow(
            "position_mean, position_std, position_rms, position_p50, position_p95, position_p99",
            rf"position_(?:mean|std|rms|p50|p95|p99){CI}",
            MM,
            "end-effector position error over the workspace (all (sample, pose) pairs that assemble), each with its 95 % "
            "interval `<statistic>_ci_low`, `<statistic>_ci_high` (`docs/statistics.md`)",
        ),
        MetricRow(
            "orientation_mean, orientation_std, orientation_rms, orientation_p50, orientation_p95, orientation_p99",
            rf"orientation_(?:mean|std|rms|p50|p95|p99){CI}",
            DEG,
            "orientation error angle over the workspace, with intervals likewise",
        ),
        *(
            MetricRow(
                f"{magnitude}_max",
                f"{magnitude}_max",
                unit,
                f"the largest sampled {what} (not in the default columns nor the comparisons)",
                no_interval="the largest value of the sample, not a statistic of the population: it grows with n_poses and n_samples "
                "(22.5 mm at 256 poses, 25.6 mm at 4096)",
            )
            for magnitude, unit, what in (("position", MM, "position error"), ("orientation", DEG, "orientation error angle"))
        ),
        MetricRow("p_no_assembly", rf"p_no_assembly{CI}", PERCENT, "pairs (sample, pose) whose robot does not assemble, with its interval"),
        MetricRow(
            "continuation_fraction",
            r"continuation_fraction",
            PERCENT,
            "pairs solved by the continuation (not Newton's fast path)",
            no_interval="what the solver did, not a property of the design",
        ),
        MetricRow(
            "share_<parameter>",
            rf"share_{PARAMETER}{CI}",
            PERCENT,
            "the parameter's share of the position error variance (linear model, Monte Carlo poses), with its interval over the sampling of the poses",
        ),
        MetricRow(
            "sobol_total_<parameter>, sobol_first_<parameter>",
            rf"sobol_(?:total|first)_{PARAMETER}{CI}",
            PERCENT,
            "total and first-order Sobol index of the position error (with `sobol_samples`), with their bootstrap intervals",
        ),
        MetricRow(
            "stop_half_width_reached",
            r"stop_half_width_reached",
            PERCENT,
            "the relative half-width of `stop_metric`'s interval at the end",
        ),
        MetricRow("stopped_early, stop_met", r"stopped_early|stop_met", COUNT, "whether the study stopped at its target half-width; whether it met it"),
        MetricRow(
            "stop_level",
            r"stop_level",
            PERCENT,
            "the confidence level of every interval of a study run to a precision: 1 - 0.05 / K over its K checks (`docs/statistics.md`, section 5)",
        ),
        MetricRow(
            "n_samples, n_failed, n_no_assembly, n_solver_failures",
            r"n_samples|n_failed|n_no_assembly|n_solver_failures",
            COUNT,
            "Monte Carlo samples; pairs that failed, that do not assemble, whose solver failed",
            no_interval="counts of this run's pairs, which grow with its size; p_no_assembly is the rate, with its interval",
        ),
        MetricRow(
            "ratio_x, ratio_y, ratio_z, ratio_q1, ratio_q2, ratio_q3",
            rf"ratio_(?:x|y|z|q1|q2|q3){CI}",
            RATIO,
            "Monte Carlo over linear-model standard deviation, per component, averaged over the poses, with its interval (the error "
            "samples' part, an upper bound, and the pose sampling's)",
        ),
        PERCENTAGES,
        N_POSES,
        REACH,
        VOLUME,
        NOTES,
    )
    columns = ("position_p95", "orientation_p95", "p_no_assembly", "ratio_z", "n_failed")
    plots = (
        Plot("percentiles", "Monte Carlo position error percentiles", "position error", ("position_p50", "position_p95", "position_p99")),
        Plot("orientation", "Monte Carlo orientation error percentiles", "orientation error", ("orientation_p50", "orientation_p95", "orientation_p99")),
        Plot("p_no_assembly", "(robot, pose) pairs that do not assemble", "does not assemble", ("p_no_assembly",)),
    )
    compared = (
        *(
            Compared(f"/history/{m}", band=f"/derived/{m}/" if m in BANDS else "")
            for m in ("position_rms", "position_p50", "position_p95", "position_p99", "orientation_p95")
        ),
        Compared("/derived/no_assembly_percent", "does not assemble", "%"),
    )

    def check(self, c: SectionChecker, t: dict) -> ToleranceConfig:
        t = check_section(c, "tolerance", ToleranceConfig, t)
        if t["stop_rse"] is not None:
            c.fail(
                "tolerance.stop_rse",
                "no value: it is replaced by 'stop_metric' and 'stop_half_width' (the relative half-width of the metric's "
                '95 % interval; stop_rse = r on the RMS is about stop_metric = "position_rms", stop_half_width = 1.96 r)',
                t["stop_rse"],
            )
        if t["sobol_samples"] and t["sobol_samples"] & (t["sobol_samples"] - 1):
            c.fail("tolerance.sobol_samples", "0 or a power of 2", t["sobol_samples"])
        return ToleranceConfig(**t)

    def expected_iterations(self, cfg: Any) -> int:
        return max(1, -(-section_of(cfg, ToleranceConfig).n_samples // section_of(cfg, ToleranceConfig).batch_size))

    def run(self, spec: Any, rng: np.random.Generator, observer: Observer | None = None) -> RunOutput:
        """A Monte-Carlo tolerance study over a workspace sample (one history record per batch)."""
        observer = observer or NullObserver()
        cfg = spec.config
        geometry = build_geometry(cfg.geometry)
        sample_rng, study_rng = rng.spawn(2)
        poses = pose_set(spec, geometry, sample_rng)
        sample = poses.sample
        scene = show_scene(geometry, sample.poses, observer)
        t = section_of(cfg, ToleranceConfig)
        study = tolerance_study(
            geometry,
            sample.lengths,
            t.n_samples,
            distribution=study_distribution(cfg.tolerances),
            rng=study_rng,
            batch_size=t.batch_size,
            scale=cfg.tolerances.scale,
            overrides=cfg.tolerances.overrides or None,
            nominal_poses=sample.poses if geometry.is_nominal else None,
            stop_metric=t.stop_metric,
            stop_half_width=t.stop_half_width,
            pose_ids=sample.index,
            pose_variance=poses.pose_variance,
            keep_errors=t.n_samples * len(sample) <= KEEP_ERRORS_UP_TO,
            sampling=t.sampling,
            control_variates=t.control_variates,
            sobol_samples=t.sobol_samples,
            sobol_poses=t.sobol_poses,
            callback=observer.record,
        )
        metrics = {**poses.metrics(), **study.summary(), "stopped_early": bool(study.stopped_early)}
        if t.stop_half_width is not None:
            metrics["stop_met"] = bool(study.stop["met"])
            metrics["stop_level"] = float(study.stop["level"])
        metrics["stop_half_width_reached"] = float(study.stop["reached"])
        notes = [*poses.notes(), *study.notes]
        if notes:
            metrics["notes"] = "\n".join(notes)
        imp = study.importance
        shares = imp.share_metrics()
        for i, n in enumerate(PARAM_NAMES):
            metrics.update({k: shares[k] for k in (f"share_{n}", f"share_{n}_ci_low", f"share_{n}_ci_high")})
            metrics[f"percentage_{n}"] = float(imp.paper[i])
            metrics[f"percentage_{n}_ci_low"], metrics[f"percentage_{n}_ci_high"] = (float(v) for v in imp.paper_ci[i])
            if t.sobol_samples:
                for index, value, ci in (("total", imp.sobol_total, imp.sobol_total_ci), ("first", imp.sobol_first, imp.sobol_first_ci)):
                    metrics[f"sobol_{index}_{n}"] = float(value[i])
                    metrics[f"sobol_{index}_{n}_ci_low"], metrics[f"sobol_{index}_{n}_ci_high"] = (float(v) for v in ci[i])
        replicates = {**study.replicates, "volume": volume_rows(sample)}  # the volume: paired across designs on common candidates
        arrays = {
            "std": study.std,
            "linear_std": study.linear_std,
            "ratio": study.ratio,
            "position_p95": study.position_error.per_pose["p95"],
            "orientation_p95": study.orientation_error.per_pose["p95"],
            "n_failed_per_pose": study.n_failed_per_pose,
            "p_no_assembly": study.p_no_assembly,
            "tolerances": study.tolerances,
            "poses": sample.poses,
            "pose_index": sample.index,
            "replicate_names": np.array(list(replicates)),
            "replicates": np.stack(list(replicates.values()), axis=1),
            **{f"{k}_errors": v for k, v in study.errors.items()},
        }
        return RunOutput(metrics, study.history, arrays, scene, _view(geometry, sample.poses, study))

    def log_record(self, rr: Any, record: dict, points: np.ndarray | None) -> None:
        """The 95 % interval bands of the running RMS and p95, the share that does not assemble,
        the workspace points coloured by the running per-pose p95."""
        for metric, name in BANDS.items():
            lo, hi = record.get(f"{metric}_ci_low", np.nan), record.get(f"{metric}_ci_high", np.nan)
            if np.isfinite(lo) and np.isfinite(hi):
                rr.scalar(f"derived/{metric}/upper", hi, name=name, color=[160, 160, 160], width=1.0)
                rr.scalar(f"derived/{metric}/lower", lo, name=name, color=[160, 160, 160], width=1.0)
        if "p_no_assembly" in record:
            rr.scalar("derived/no_assembly_percent", 100 * record["p_no_assembly"], name="does not assemble / %")
        if "position_p95_per_pose" in record and points is not None:
            colors, lo, hi = colormap(record["position_p95_per_pose"])
            rr.points("world/points", points, colors)
            rr.colorbar("legend", lo, hi, "mm")
            rr.document(
                "notes",
                f"**Points**: end-effector positions of the workspace sample, coloured ({COLORMAP}) by the p95 position error "
                f"of the robots at that pose after {record.get('n_samples', '?')} samples: dark purple = {lo:.3g} mm, yellow = {hi:.3g} mm.",
            )

    def views(self) -> list:
        return [series_view(name=n, contents=c, from_zero=n.startswith("does not assemble")) for n, c in SERIES]


def _view(geometry: Any, poses: np.ndarray, study: Any) -> RunView:
    """The robot at the worst pose (largest p95 position error), the workspace coloured by
    p95, 95 % linear error ellipsoids at poses spread over the p95 range, the importance bars."""
    p95 = np.asarray(study.position_error.per_pose["p95"], dtype=float)
    order = np.argsort(np.where(np.isfinite(p95), p95, -np.inf))
    worst = int(order[-1])
    picks = np.unique(order[np.linspace(0, len(order) - 1, min(N_ELLIPSOIDS, len(order))).round().astype(int)])
    cov = position_covariance(geometry.nominal(), poses[picks], study.sigma)
    view = RunView(
        geometry=geometry,
        pose=poses[worst],
        pose_title=f"the nominal robot at the worst pose of the study (pose {worst}, p95 position error {p95[worst]:.3g} mm)",
        points=poses[:, :3],
        values=p95,
        value_label="end-effector positions of the workspace sample; colour: p95 position error at that pose / mm",
        value_unit="mm",
        ellipsoids=(poses[picks, :3], cov),
        bars={"importance": Bars("share of the position error variance (linear model)", "%", PARAM_NAMES, 100 * study.importance.variance_share)},
    )
    half = view.ellipsoid_axes()[1]
    view.notes = (
        f"**Ellipsoids** (magenta): the linear model's 95 % position error ellipsoids (eq. 15, 19) at {len(picks)} poses from the best "
        f"to the worst, to scale: half-axes from {half.min():.2g} to {half.max():.2g} mm (zoom in to see them)."
    )
    return view
