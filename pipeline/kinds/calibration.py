"""The calibration kind: the structure calibration of eq. (22)-(29) from a
measurement file (``calibration.measurements``: real data, a part held out for
validation) or from simulated measurements; one iteration record per solver
iteration; its section is ``[calibration]``."""

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from ucr3core import (
    INDICES,
    LOSSES,
    METHODS,
    MIN_CALIBRATION_POSES,
    PAPER_ERRORS,
    PARAM_NAMES,
    Branch,
    Index,
    Interval,
    LMOptions,
    Loss,
    Method,
    PaperOptions,
    accuracy,
    calibrate,
    calibrate_tracker,
    forward_kinematics,
    select_poses,
    simulate_measurements,
    split_holdout,
    structural_null_space,
    table3_lengths,
    vector_from_names,
)

from ..io.calibrate import DEFAULT_METHOD
from ..io.files import quoted
from ..io.measurements import measurement_digest, read_measurements, tracker_digest
from ..tracking.blueprints import series_view
from ..tracking.rerun_merge import Compared
from ..tracking.view import Bars, RunView
from . import calibration_export
from .base import ERROR_MM, WHEN_SET, Kind, NullObserver, Observer, Plot, RunOutput, SectionChecker, default_of, section_of, show_scene
from .build import build_geometry, build_workspace
from .calibration_files import check_measurements, tracker_data, unusable_measurements
from .calibration_metrics import METRICS
from .calibration_tracker import outlier_table, tracker_run
from .calibration_verdict import CHI3_MEDIAN, diagnosis, drop_outliers, position_residuals, predicted_verdict, verdict_markdown
from .calibration_views import joint_shift
from .constraints import NON_NEGATIVE, POSITIVE, Choice, Number, check_section, checked

#: Where a simulated calibration's poses come from, besides the core's observability indices.
POSE_SOURCES = ("random", "paper", *INDICES)
#: The true errors of a simulated calibration, when not a table of values.
TRUE_ERRORS = ("random", "paper")
CALIBRATION_POSES = Interval(4, 100000, integer=True)
N_VALIDATION = Interval(0, 100000, integer=True)
MAX_ITER_RANGE = Interval(1, 10000, integer=True)
HOLDOUT = Interval(0, 1, "left")  # [0, 1)
ANY_MM = Interval(-1000, 1000)  # a target's offset from E, mm
SEED_VALUE = Interval(0, 2**63 - 1, integer=True)
#: An outlier threshold, in robust standard deviations of the position residual (2 would drop good poses).
OUTLIER_RANGE = Interval(2.0, 1e6)


#: The measurement frames of ``calibration.frame``.
FRAMES = ("base", "tracker")


@dataclass(frozen=True)
class CalibrationConfig:
    """The ``[calibration]`` table: the method and its options, and either simulated
    measurements (true errors, poses, noise) or a measurement file with a held-out part."""

    method: Method = checked(DEFAULT_METHOD, Choice(METHODS))  # the pipeline's choice; calibrate() itself defaults to the paper's method
    n_poses: int = checked(30, Number(CALIBRATION_POSES))
    n_validation: int = checked(100, Number(N_VALIDATION))
    position_noise: float = checked(0.01, Number(NON_NEGATIVE))
    orientation_noise: float = checked(1e-5, Number(NON_NEGATIVE))
    true_errors: str | dict[str, float] = "random"  # "random" (uniform within the tolerances), "paper", or {name: mm}: check()
    poses: str = checked("random", Choice(POSE_SOURCES))  # "random", "paper" (Table 3), or an index "O1".."O4" (selected from a pool)
    pool: int = checked(300, Number(CALIBRATION_POSES))
    max_iter: int = checked(default_of(calibrate, "max_iter"), Number(MAX_ITER_RANGE))
    tol: float = checked(default_of(PaperOptions, "tol"), Number(POSITIVE))
    loss: Loss = checked(default_of(LMOptions, "loss"), Choice(LOSSES))
    # base frame: poses whose position residual exceeds this many robust standard deviations are dropped and the fit repeated
    outlier_threshold: float | None = checked(None, Number(OUTLIER_RANGE, allow_none=True), **WHEN_SET)
    # real data: a measurement file (relative to the config) instead of simulated poses
    measurements: str | None = None
    holdout: float = checked(0.2, Number(HOLDOUT))  # fraction of the file's poses held out for validation (none below 10 poses)
    holdout_seed: int = checked(0, Number(SEED_VALUE))  # seed of that split (as ucr3 calibrate --seed)
    measurements_sha256: str | None = None  # set by the loader: the file's contents are part of the run's identity
    # a laser tracker's file (long format, tracker frame): the registration and the target offsets are identified too
    frame: str = checked("base", Choice(FRAMES), **WHEN_SET)  # "base" (poses at E, base frame) or "tracker"
    targets: dict = field(default_factory=dict, metadata=WHEN_SET)  # {target: [x, y, z]}: approximate offset from E, platform frame, mm
    position_sigma: float = checked(default_of(calibrate_tracker, "sigma"), Number(POSITIVE), **WHEN_SET)  # tracker: a of the uncertainty a + b x distance, mm
    position_sigma_per_m: float = checked(0.0, Number(NON_NEGATIVE), **WHEN_SET)  # tracker: b, mm per m of distance from the tracker
    target_tolerance: float = checked(1.0, Number(POSITIVE), **WHEN_SET)  # tracker: how well the offsets are known, mm (the map prior)
    orientation_sigma: float = checked(0.01, Number(POSITIVE), **WHEN_SET)  # tracker: a 6-DOF probe's orientation uncertainty, deg


#: The records' errors whose convergence the recording shows as log10 series (``convergence/<field>``).
CONVERGENCE = ("residual_norm", "position_rms", "validation_rms_position")
#: The views of a calibration run's recording: ``(view name, contents)``.
SERIES = (
    ("log10 of the residual norm / mm (eq. 28 scaling)", ["convergence/residual_norm"]),
    ("log10 of the fitted RMS position error / mm", ["convergence/position_rms"]),
    ("log10 of the held-out RMS position error / mm", ["convergence/validation_rms_position"]),
    ("estimate, identifiable part / mm", ["estimate/**"]),
)


class CalibrationKind(Kind):
    name = "calibration"
    section = "calibration"
    config = CalibrationConfig
    legacy_identity = True
    topic = "/calibration/iteration"
    scene_title = "robot nominal (blue), calibrated (green) (scene in m); poses: error after calibration / mm"
    default_metric = "after_rms_position"
    #: The metrics its runs report, one row each (:mod:`.calibration_metrics`).
    metrics = METRICS
    columns = ("after_rms_position", "before_rms_position", "iterations", "converged", "rank")
    plots = (
        Plot("accuracy", "held-out RMS position error before and after calibration", "RMS position error", ("before_rms_position", "after_rms_position")),
        Plot("parameters", "identifiable parameter error RMS", "parameter error RMS", ("error_rms_before", "error_rms_after")),
    )
    named_tables = ("calibration.true_errors",)
    compared = tuple(Compared(f"/convergence/{error}", f"log10 of the {error.replace('_', ' ')}", "mm") for error in CONVERGENCE)

    def check(self, c: SectionChecker, k: dict) -> CalibrationConfig:
        k = check_section(c, "calibration", CalibrationConfig, k)
        te = k["true_errors"]
        if isinstance(te, dict):
            k["true_errors"] = c.names("calibration.true_errors", te, lambda kk, x: c.number(kk, x, ERROR_MM))
        else:
            c.choice("calibration.true_errors", te, TRUE_ERRORS)
        if k["measurements_sha256"] is not None and c.given("calibration.measurements_sha256"):
            c.fail("calibration.measurements_sha256", "no value: ucr3 sets it from the measurement file", k["measurements_sha256"])
        if not isinstance(k["targets"], dict):
            c.fail("calibration.targets", "a table {target = [x, y, z]} (mm, platform frame, from E)", k["targets"])
        for name, offset in k["targets"].items():
            if not (isinstance(offset, list) and len(offset) == 3):
                c.fail(f"calibration.targets.{name}", "an offset [x, y, z] from E in the platform frame, mm", offset)
            k["targets"][name] = [c.number(f"calibration.targets.{name}[{i}]", v, ANY_MM) for i, v in enumerate(offset)]
        k["targets"] = dict(sorted(k["targets"].items()))
        tracker = k["frame"] == "tracker"
        if k["loss"] != "linear" and not tracker and k["method"] != "lm":  # an option no fit of this run would honour is refused
            expected = "'linear' unless calibration.method = 'lm' or frame = 'tracker' (the base frame's paper and map fits have no robust loss)"
            c.fail("calibration.loss", expected, k["loss"])
        if tracker:
            if k["measurements"] is None:
                c.fail("calibration.measurements", "a tracker file with frame = 'tracker' (python -m pipeline.io.simulate OUT.csv --tracker makes one)", None)
            if not k["targets"]:
                c.fail("calibration.targets", "each target's approximate offset from E with frame = 'tracker', e.g. { T1 = [40, 0, 10] }", k["targets"])
        elif k["targets"]:
            c.fail("calibration.targets", "no table unless calibration.frame = 'tracker'", sorted(k["targets"]))
        if k["measurements"] is not None:
            if tracker:
                digest, what, readable = tracker_digest, "a tracker file (long format, .csv or .parquet)", "a readable tracker file"
            else:
                digest, what, readable = measurement_digest, "a measurement file (.csv or .parquet)", "a readable measurement file"
            k["measurements"], k["measurements_sha256"] = c.file("calibration.measurements", k["measurements"], digest, what, readable)
        return CalibrationConfig(**k)

    def check_run(self, cfg: Any) -> tuple[str, str, Any] | None:
        kc = section_of(cfg, CalibrationConfig)
        if kc.frame == "tracker":
            missing = sorted(set(tracker_data(kc).targets) - set(kc.targets))
            if missing:
                shown = ", ".join(quoted(t) for t in missing[:5]) + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
                return "calibration.targets", f"an offset for every target of {kc.measurements} (none for {shown})", sorted(kc.targets)
            unmeasured = sorted(set(kc.targets) - set(tracker_data(kc).targets))
            if unmeasured:  # its offset would be a parameter no observation tells
                return (
                    f"calibration.targets.{unmeasured[0]}",
                    f"a target that {kc.measurements} measures (its targets: {', '.join(tracker_data(kc).targets)})",
                    unmeasured[0],
                )
            return None
        if section_of(cfg, CalibrationConfig).measurements is not None:
            why = unusable_measurements(cfg.geometry, section_of(cfg, CalibrationConfig))
            if why:
                return "calibration.measurements", "measurements that the start geometry can calibrate", why
        return None

    def report(self, run_dir: Any) -> list[str]:
        """The identified parameters with their standard errors (and a tracker's registration)."""
        return calibration_export.report(run_dir)

    def export(self, run_dir: Any, folder: Any, *, force: bool = False) -> list:
        """The calibrated geometry file, the parameters (CSV) and a tracker's registration (:mod:`.calibration_export`)."""
        return calibration_export.export(run_dir, folder, force=force)

    def uses_workspace(self, cfg: Any) -> bool:
        return section_of(cfg, CalibrationConfig).measurements is None and section_of(cfg, CalibrationConfig).poses != "paper"

    def expected_iterations(self, cfg: Any) -> int:
        return max(1, section_of(cfg, CalibrationConfig).max_iter + 1)

    def run(self, spec: Any, rng: np.random.Generator, observer: Observer | None = None) -> RunOutput:
        """A calibration: from a measurement file (``calibration.measurements``: real data,
        a part held out for validation), or simulated (true robot, measured poses with
        noise, held-out validation on fresh poses)."""
        observer = observer or NullObserver()
        cfg = spec.config
        c = section_of(cfg, CalibrationConfig)
        nominal = build_geometry(cfg.geometry)
        ws = build_workspace(cfg.workspace)
        if c.frame == "tracker":
            return tracker_run(c, nominal, observer, ws)
        if c.measurements is not None:
            lengths, measured, _ = read_measurements(c.measurements)
            fit, held = split_holdout(len(lengths), c.holdout, c.holdout_seed)
            notes = check_measurements(c.measurements, nominal, lengths, measured, fit, held)
            validation = (lengths[held], measured[held]) if len(held) else None
            return _calibrate_run(
                c,
                nominal,
                lengths[fit],
                measured[fit],
                validation=validation,
                true=None,
                observer=observer,
                source=f"the {len(fit)} fitted poses of {c.measurements}",
                notes=notes,
                workspace=ws,
                rows=fit + 1,
            )
        err_rng, pose_rng, noise_rng, val_rng = rng.spawn(4)
        true = nominal.perturbed(_true_errors(cfg, nominal, err_rng))
        if c.poses == "paper":
            lengths, guess = table3_lengths(nominal)
            branch: Branch = "any"
        elif c.poses == "random":
            s = ws.sample(nominal, c.n_poses, rng=pose_rng, method=cfg.workspace.sampling)
            lengths, guess, branch = s.lengths, s.poses, "home"
        else:
            pool = ws.sample(nominal, max(c.pool, c.n_poses), rng=pose_rng)
            index = cast(Index, c.poses)  # neither random nor paper: one of INDICES (the check's Choice)
            sel = select_poses(nominal, pool.lengths, c.n_poses, index=index, rng=pose_rng, n_random=0)
            lengths, guess, branch = pool.lengths[sel.indices], pool.poses[sel.indices], "home"
        measured, ok = simulate_measurements(true, lengths, c.position_noise, c.orientation_noise, rng=noise_rng, guess=guess, branch=branch)
        if not ok.all():
            raise RuntimeError(f"the true robot does not assemble at {int((~ok).sum())} of the measured poses")
        validation = None
        if c.n_validation:
            v = ws.sample(nominal, c.n_validation, rng=val_rng)
            v_meas, v_ok = simulate_measurements(true, v.lengths, guess=v.poses)
            validation = (v.lengths[v_ok], v_meas[v_ok])
        return _calibrate_run(
            c,
            nominal,
            lengths,
            measured,
            validation=validation,
            true=true,
            observer=observer,
            source=f"the {len(measured)} measured end-effector positions",
            workspace=ws,
        )

    def log_record(self, rr: Any, record: dict, points: np.ndarray | None) -> None:
        """The convergence as log10 of the errors (they fall by decades: on a linear axis every
        iteration after the first sits on zero), and the estimate in identifiable coordinates, one
        series per parameter. A zero error (a noise-free fit) has no logarithm and no point."""
        for error in CONVERGENCE:
            v = record.get(error)
            if v is not None and np.isfinite(v) and v > 0:
                rr.scalar(f"convergence/{error}", np.log10(v), name=f"log10 {error.replace('_', ' ')} / mm")
        if "dE_identifiable" in record:
            for name, v in zip(PARAM_NAMES, record["dE_identifiable"]):
                rr.scalar(f"estimate/{name}", v, name=f"{name} / mm")

    def views_for(self, cfg: Any) -> list:
        """A tracker calibration's own series: the fit, and each iterate's change from the start split
        into the structure, the registration and the target offsets."""
        if section_of(cfg, CalibrationConfig).frame != "tracker":
            return self.views()
        probes = bool(tracker_data(section_of(cfg, CalibrationConfig)).probes)
        views = [
            series_view(name="RMS distance of the fitted target points / mm", contents=["history/rms_mm"]),
            series_view(
                name="change from the start / mm: structure errors (RMS of 23), target offsets (RMS), registration shift",
                contents=["history/structure_change_mm", "history/offsets_change_mm", "history/registration_shift_mm"],
            ),
        ]
        if not probes:
            return [*views, series_view(name="registration turn from the rigid fit / deg", contents=["history/registration_turn_deg"])]
        return [
            *views,
            series_view(name="RMS angle of the probes' fitted orientations / deg", contents=["history/orientation_rms_deg"]),
            series_view(
                name="turn from the start / deg: registration, probe mounts (largest)", contents=["history/registration_turn_deg", "history/mounts_turn_deg"]
            ),
        ]

    def views(self) -> list:
        return [series_view(name=n, contents=c) for n, c in SERIES]

    def bars_for(self, cfg: Any) -> tuple:
        """The final errors (true - estimate) of a simulated calibration; of real data, the
        identified errors (no true ones); a tracker calibration's own views have no bars."""
        c = section_of(cfg, CalibrationConfig)
        if c.frame == "tracker":
            return ()
        if c.measurements is not None:
            return (("estimate", "identified errors, identifiable part / mm"),)
        return (("final_errors", "final errors (true - estimate), identifiable part / mm"),)


def _true_errors(cfg: Any, geometry: Any, rng: np.random.Generator) -> np.ndarray:
    te = section_of(cfg, CalibrationConfig).true_errors
    if te == "paper":
        return PAPER_ERRORS.copy()
    if te == "random":
        return geometry.tolerances * rng.uniform(-1.0, 1.0, len(PARAM_NAMES))
    assert isinstance(te, dict)  # the check made it "paper", "random" or a table of errors
    return vector_from_names(te, "calibration.true_errors", default=np.zeros(len(PARAM_NAMES)))


def _calibrate_run(
    c: CalibrationConfig,
    nominal: Any,
    lengths: np.ndarray,
    measured: np.ndarray,
    *,
    validation: tuple | None,
    true: Any,
    observer: Observer,
    source: str,
    notes: Sequence[str] = (),
    workspace: Any = None,
    rows: Any = None,
) -> RunOutput:
    """The calibration of ``nominal`` from ``measured`` poses at ``lengths``; ``true`` is the
    simulated robot (None for real data: no true errors to compare with)."""
    scene = show_scene(nominal, measured, observer)
    N = structural_null_space()
    history = []

    def record(h: dict) -> None:  # the core's record, plus the identifiable estimate and the held-out error
        dE = np.asarray(h["dE"], dtype=float)
        extra = {"dE_identifiable": dE - N @ (N.T @ dE)}
        if validation is not None:
            extra["validation_rms_position"] = accuracy(nominal.replace(errors=dE), *validation).rms_position
        history.append({**h, **extra})
        observer.record(history[-1])

    options: dict[str, Any] = {"max_iter": c.max_iter}
    if c.method == "paper":
        options["tol"] = c.tol
    if c.method == "lm":
        options["loss"] = c.loss
    rows = np.arange(1, len(lengths) + 1) if rows is None else np.asarray(rows)
    threshold = c.outlier_threshold
    result = calibrate(nominal, lengths, measured, method=c.method, validation=validation, callback=None if threshold is not None else record, **options)
    dropped: list[int] = []
    if threshold is not None:
        fit = lambda keep: calibrate(nominal, lengths[keep], measured[keep], method=c.method, validation=validation, **options)  # noqa: E731
        residuals = lambda r, kept: position_residuals(r.geometry, lengths[kept], measured[kept])  # noqa: E731
        result, dropped = drop_outliers(fit, result, len(lengths), residuals, threshold, minimum=MIN_CALIBRATION_POSES)
    out = np.array(sorted(dropped), dtype=int)
    kept = np.setdiff1d(np.arange(len(rows)), dropped)
    distance, spread = position_residuals(result.geometry, lengths[out], measured[out]), position_residuals(result.geometry, lengths[kept], measured[kept])
    files = outlier_table({"row": rows[out], "residual_mm": distance, "robust_sd": distance / (np.median(spread) / CHI3_MEDIAN)})
    if threshold is not None:
        lengths, measured = lengths[kept], measured[kept]
        for h in result.history:  # the fit that stands: its iterations, logged
            record(h)
    if len(out):
        notes = [
            f"dropped {len(out)} outlier pose(s) (listed in outliers.csv), rows {', '.join(str(int(r)) for r in rows[out][:20])}"
            f"{', ...' if len(out) > 20 else ''} "
            f"of {source}: their position residual exceeded {threshold:g} robust standard deviations; refitted on the other {len(lengths)}",
            *notes,
        ]
    ident = lambda e: e - N @ (N.T @ e)  # the identifiable part
    unidentifiable = (  # the parameters this calibration could not identify: no finite standard error
        tuple(n for n, se in zip(PARAM_NAMES, result.standard_errors) if not np.isfinite(se)),
        "no finite standard error: it lies in a combination these poses cannot identify (always the 2 of structural_null_space(): "
        "the platform joints along Z' with L_OE; L_m with the joints' radii); the value is its identifiable part",
    )
    notes = [*notes, *diagnosis(result, nominal, ident(result.dE - nominal.errors))]
    metrics = {**result.summary(), "n_validation": 0 if validation is None else len(validation[0]), "message": result.message, "n_outliers": len(out)}
    identifiable = len(PARAM_NAMES) - N.shape[1]  # what end-effector poses can identify at best (two exact symmetries)
    metrics["rank_deficit"] = identifiable - result.rank
    verdict = predicted_verdict(result, nominal, workspace, measured)
    metrics.update(verdict.metrics)
    metrics["trustworthy"] = bool(result.converged and metrics["rank_deficit"] == 0 and not verdict.reasons)
    if not result.converged:
        notes = [f"NOT TRUSTWORTHY: the fit did not converge in {result.n_iterations} iterations ({result.message})", *notes]
    notes = [*verdict.reasons, *notes]
    if metrics["rank_deficit"] > 0:  # the poses do not tell apart what other poses would: the estimate is one of many
        notes = [
            f"rank {result.rank} of the {identifiable} that end-effector poses can identify: {metrics['rank_deficit']} more parameter "
            "combinations are not told apart by these poses (too few distinct poses, or poses too alike), so this estimate is one "
            "of many that fit as well; measure more, and more varied, poses (select_poses)",
            *notes,
        ]
    if notes or result.notes:
        metrics["notes"] = "\n".join([*notes, *result.notes])
    arrays = {"dE": result.dE, "standard_errors": result.standard_errors, "lengths": lengths, "measured": measured, "outlier_rows": rows[out]}
    if result.covariance is not None:
        arrays["covariance"] = result.covariance
    if true is not None:
        after = true.errors - result.dE
        metrics["error_rms_before"] = float(np.sqrt(np.mean(ident(true.errors - nominal.errors) ** 2)))
        metrics["error_rms_after"] = float(np.sqrt(np.mean(ident(after) ** 2)))
        arrays["true_errors"] = true.errors
        bars = {"final_errors": Bars("final parameter errors, identifiable part", "mm", PARAM_NAMES, ident(after), *unidentifiable)}
        bars_note = "The bars are true - estimate, projected the same way."
    else:
        bars = {"estimate": Bars("identified parameter errors, identifiable part", "mm", PARAM_NAMES, ident(result.dE), *unidentifiable)}
        bars_note = "Real data: no true errors to compare with; the bars are the identified errors, projected the same way."
    model, ok = forward_kinematics(result.geometry, lengths, measured)
    error = np.where(ok, np.linalg.norm(model[:, :3] - measured[:, :3], axis=1), np.nan)
    shown = int(np.nanargmax(error)) if np.isfinite(error).any() else 0
    view = RunView(
        geometry=nominal,
        overlay=result.geometry,
        pose=measured[shown],
        pose_title=f"the nominal (blue) and the calibrated (green) robot at measured pose {shown}, the worst fitted ({error[shown]:.3g} mm)",
        points=measured[:, :3],
        values=error,
        value_label=f"{source}; colour: position error of the calibrated model / mm",
        value_unit="mm",
        bars=bars,
        headline=verdict_markdown(metrics, notes),
        notes=(
            f"The two robots' joints differ by at most {joint_shift(nominal, result.geometry, measured[shown]):.3g} mm at this pose "
            "(too little to see at this scale: the notes and the bars give the numbers).\n\n"
            "**Estimate**: logged at every iteration in identifiable coordinates, dE - N N^T dE, with N the two exact "
            "symmetries of the 23 parameters (structural_null_space(): platform joints along Z' with L_OE; L_m with the joints' radii). " + bars_note
        ),
    )
    return RunOutput(metrics, history, arrays, scene, view, files=files)


def file_campaign(
    name: str, path: Any, geometry: dict, *, method: str, holdout: float, seed: int, max_iter: int | None = None, tracker: dict | None = None
) -> dict:
    """The campaign of ``ucr3 calibrate FILE``, as an experiment file's contents: one calibration
    run named ``name`` from the measurement file ``path`` with the ``[geometry]`` table
    ``geometry``, the method, the held-out fraction and its seed (``max_iter`` left out when None,
    so that the run id is that of a campaign without it); ``tracker``: the keys of a tracker
    file's run (``frame = "tracker"``, ``targets`` and perhaps ``position_sigma``)."""
    section = {"measurements": str(path), "method": method, "holdout": holdout, "holdout_seed": seed}
    if max_iter is not None:
        section["max_iter"] = max_iter
    section |= tracker or {}
    kind = CalibrationKind
    return {"experiment": {"name": name, "kind": kind.name, "description": f"ucr3 calibrate {path}"}, "geometry": geometry, str(kind.section): section}
