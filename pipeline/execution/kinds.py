"""The work of one run, per experiment kind: typed config in, data out.

Each function takes a :class:`~pipeline.config.RunSpec`, the run's random
generator and an observer (the run's logger), and returns a :class:`RunOutput`
(flat metrics, the per-iteration history, arrays); it writes nothing.
:func:`pipeline.execution.runner.execute_run` does the files. One runner per
kind of :data:`pipeline.config.schema.KINDS`.
"""

from dataclasses import dataclass, field

import numpy as np

from ucr3core import (
    PAPER_ERRORS,
    PARAM_NAMES,
    accuracy,
    calibrate,
    forward_kinematics,
    local_sensitivity,
    pose_error_std,
    position_covariance,
    select_poses,
    sensitivity_coefficients,
    simulate_measurements,
    tolerance_study,
    vector_from_names,
)
from ucr3core.calibration import structural_null_space
from ucr3core.paper_tables import table3_lengths

from ..config.build import build_geometry, build_workspace
from ..config.schema import KINDS
from ..io.calibrate import check_measurements, split_holdout
from ..io.measurements import read_measurements
from ..tracking.foxglove import manipulator_points
from ..tracking.view import Bars, RunView


@dataclass
class RunOutput:
    """What a run computed.

    ``metrics``: flat ``{name: number or str}`` (one table row);
    ``history``: one dict per iteration (``iteration`` first, then scalars or
    arrays); ``arrays``: named arrays kept with the run; ``scene``: the
    geometry and the poses shown while the run computes; ``view``: what the
    recording shows at the end (:class:`~pipeline.tracking.view.RunView`).
    """

    metrics: dict
    history: list
    arrays: dict = field(default_factory=dict)
    scene: dict = field(default_factory=dict)
    view: RunView | None = None


class NullObserver:
    """What a run reports to while it computes (the pipeline passes a RunLogger)."""

    def scene(self, geometry, poses):
        """The geometry and the poses to show with the iterations."""

    def record(self, record):
        """One iteration record, as soon as it is made."""


#: A calibration whose identified error of a parameter exceeds this many tolerances gets a note.
FAR_BEYOND_TOLERANCE = 20
#: Poses at which a tolerance run's recording draws the linear error ellipsoids.
N_ELLIPSOIDS = 6


def _distribution(tc):
    if not tc.distributions:
        return tc.distribution
    return {n: tc.distributions.get(n, tc.distribution) for n in PARAM_NAMES}


SCENE_POSES = 64


def _scene(geometry, poses, observer=None):
    scene = {"geometry": geometry, "poses": np.asarray(poses)[:SCENE_POSES]}
    if observer is not None:
        observer.scene(scene["geometry"], scene["poses"])
    return scene


def run_sensitivity(spec, rng, observer=None):
    """Eq. (20)-(21) over a workspace sample, integrated in chunks (one history record each)."""
    observer = observer or NullObserver()
    cfg = spec.config
    geometry = build_geometry(cfg.geometry)
    ws = build_workspace(cfg.workspace)
    sample = ws.sample(geometry.nominal(), cfg.workspace.n_poses, rng=rng, method=cfg.workspace.sampling)
    scene = _scene(geometry, sample.poses, observer)
    s = cfg.sensitivity
    chunks = np.array_split(np.arange(len(sample)), min(s.chunks, len(sample)))
    tau = np.zeros(len(PARAM_NAMES))
    history = []
    done = 0
    for i, rows in enumerate(chunks):
        tau += sensitivity_coefficients(geometry, sample.poses[rows], sample.weights[rows], definition=s.definition, orientation_length=s.orientation_length)
        done += len(rows)
        history.append({"iteration": i, "n_poses": done, "percentages": tau / tau.sum(), "tau": tau.copy()})
        observer.record(history[-1])
    shares = tau / tau.sum()
    std = pose_error_std(geometry, sample.poses, total=True)
    metrics = {
        "volume": float(sample.volume),
        "mean_eq19_std": float(np.mean(std)),
        "max_eq19_std": float(np.max(std)),
        "top_parameter": PARAM_NAMES[int(np.argmax(shares))],
        **{f"share_{n}": float(v) for n, v in zip(PARAM_NAMES, shares)},
    }
    top = int(np.argmax(shares))
    local = local_sensitivity(geometry, sample.poses, definition=s.definition, orientation_length=s.orientation_length)
    local_share = 100 * local[:, top] / local.sum(axis=1)
    shown = int(np.argmax(local_share))
    view = RunView(
        geometry=geometry, pose=sample.poses[shown],
        pose_title=f"the nominal robot at the pose where {PARAM_NAMES[top]} weighs most (pose {shown}, local share {local_share[shown]:.3g} %)",
        points=sample.poses[:, :3], values=local_share,
        value_label=f"end-effector positions of the workspace sample; colour: local share of {PARAM_NAMES[top]} (the top parameter) in eq. (20) at that pose / %",
        value_unit="%",
        bars={"percentages": Bars("sensitivity percentages (eq. 21)", "%", PARAM_NAMES, 100 * shares)},
        notes=f"{len(sample)} workspace poses in {len(chunks)} chunks; the bars are the running eq. (21) percentages after each chunk.",
    )
    return RunOutput(metrics, history, {"percentages": shares, "poses": sample.poses, "eq19_std": std}, scene, view)


def run_tolerance(spec, rng, observer=None):
    """A Monte-Carlo tolerance study over a workspace sample (one history record per batch)."""
    observer = observer or NullObserver()
    cfg = spec.config
    geometry = build_geometry(cfg.geometry)
    ws = build_workspace(cfg.workspace)
    sample_rng, study_rng = rng.spawn(2)
    sample = ws.sample(geometry.nominal(), cfg.workspace.n_poses, rng=sample_rng, method=cfg.workspace.sampling)
    scene = _scene(geometry, sample.poses, observer)
    t = cfg.tolerance
    study = tolerance_study(
        geometry,
        sample.lengths,
        t.n_samples,
        distribution=_distribution(cfg.tolerances),
        rng=study_rng,
        batch_size=t.batch_size,
        scale=cfg.tolerances.scale,
        overrides=cfg.tolerances.overrides or None,
        nominal_poses=sample.poses if geometry.is_nominal else None,
        stop_rse=t.stop_rse,
        sobol_samples=t.sobol_samples,
        sobol_poses=t.sobol_poses,
        callback=observer.record,
    )
    metrics = {"volume": float(sample.volume), **study.summary(), "stopped_early": bool(study.stopped_early)}
    imp = study.importance
    for i, n in enumerate(PARAM_NAMES):
        metrics[f"share_{n}"] = float(imp.variance_share[i])
        metrics[f"paper_{n}"] = float(imp.paper[i])
        if t.sobol_samples:
            metrics[f"sobol_total_{n}"] = float(imp.sobol_total[i])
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
    }
    return RunOutput(metrics, study.history, arrays, scene, _tolerance_view(geometry, sample.poses, study))


def _tolerance_view(geometry, poses, study):
    """The robot at the worst pose (largest p95 position error), the workspace coloured by
    p95, 95 % linear error ellipsoids at poses spread over the p95 range, the importance bars."""
    p95 = np.asarray(study.position_error.per_pose["p95"], dtype=float)
    order = np.argsort(np.where(np.isfinite(p95), p95, -np.inf))
    worst = int(order[-1])
    picks = np.unique(order[np.linspace(0, len(order) - 1, min(N_ELLIPSOIDS, len(order))).round().astype(int)])
    cov = position_covariance(geometry.nominal(), poses[picks], study.sigma)
    view = RunView(
        geometry=geometry, pose=poses[worst], pose_title=f"the nominal robot at the worst pose of the study (pose {worst}, p95 position error {p95[worst]:.3g} mm)",
        points=poses[:, :3], values=p95, value_label="end-effector positions of the workspace sample; colour: p95 position error at that pose / mm", value_unit="mm",
        ellipsoids=(poses[picks, :3], cov),
        bars={"importance": Bars("share of the position error variance (linear model)", "%", PARAM_NAMES, 100 * study.importance.variance_share)},
    )
    half = view.ellipsoid_axes()[1]
    view.notes = (f"**Ellipsoids** (magenta): the linear model's 95 % position error ellipsoids (eq. 15, 19) at {len(picks)} poses from the best "
                  f"to the worst, to scale: half-axes from {half.min():.2g} to {half.max():.2g} mm (zoom in to see them).")
    return view


def _true_errors(cfg, geometry, rng):
    te = cfg.calibration.true_errors
    if te == "paper":
        return PAPER_ERRORS.copy()
    if te == "random":
        return geometry.tolerances * rng.uniform(-1.0, 1.0, len(PARAM_NAMES))
    return vector_from_names(te, "calibration.true_errors", default=np.zeros(len(PARAM_NAMES)))


def run_calibration(spec, rng, observer=None):
    """A calibration: from a measurement file (``calibration.measurements``: real data,
    a part held out for validation), or simulated (true robot, measured poses with
    noise, held-out validation on fresh poses)."""
    observer = observer or NullObserver()
    cfg = spec.config
    c = cfg.calibration
    nominal = build_geometry(cfg.geometry)
    if c.measurements is not None:
        lengths, measured, _ = read_measurements(c.measurements)
        fit, held = split_holdout(len(lengths), c.holdout, c.holdout_seed)
        notes = check_measurements(c.measurements, nominal, lengths, measured, fit, held)
        validation = (lengths[held], measured[held]) if len(held) else None
        return _calibrate_run(c, nominal, lengths[fit], measured[fit], validation, None, observer, source=f"the {len(fit)} fitted poses of {c.measurements}",
                              notes=notes)
    ws = build_workspace(cfg.workspace)
    err_rng, pose_rng, noise_rng, val_rng = rng.spawn(4)
    true = nominal.perturbed(_true_errors(cfg, nominal, err_rng))
    if c.poses == "paper":
        lengths, guess = table3_lengths(nominal)
        branch = "any"
    elif c.poses == "random":
        s = ws.sample(nominal, c.n_poses, rng=pose_rng, method=cfg.workspace.sampling)
        lengths, guess, branch = s.lengths, s.poses, "home"
    else:
        pool = ws.sample(nominal, max(c.pool, c.n_poses), rng=pose_rng)
        sel = select_poses(nominal, pool.lengths, c.n_poses, index=c.poses, rng=pose_rng, n_random=0)
        lengths, guess, branch = pool.lengths[sel.indices], pool.poses[sel.indices], "home"
    measured, ok = simulate_measurements(true, lengths, c.position_noise, c.orientation_noise, rng=noise_rng, guess=guess, branch=branch)
    if not ok.all():
        raise RuntimeError(f"the true robot does not assemble at {int((~ok).sum())} of the measured poses")
    validation = None
    if c.n_validation:
        v = ws.sample(nominal, c.n_validation, rng=val_rng)
        v_meas, v_ok = simulate_measurements(true, v.lengths, guess=v.poses)
        validation = (v.lengths[v_ok], v_meas[v_ok])
    return _calibrate_run(c, nominal, lengths, measured, validation, true, observer, source=f"the {len(measured)} measured end-effector positions")


def _calibrate_run(c, nominal, lengths, measured, validation, true, observer, source, notes=()):
    """The calibration of ``nominal`` from ``measured`` poses at ``lengths``; ``true`` is the
    simulated robot (None for real data: no true errors to compare with)."""
    scene = _scene(nominal, measured, observer)
    N = structural_null_space()
    history = []

    def record(h):  # the core's record, plus the identifiable estimate and the held-out error
        dE = np.asarray(h["dE"], dtype=float)
        extra = {"dE_identifiable": dE - N @ (N.T @ dE)}
        if validation is not None:
            extra["validation_rms_position"] = accuracy(nominal.replace(errors=dE), *validation).rms_position
        history.append({**h, **extra})
        observer.record(history[-1])

    options = {"max_iter": c.max_iter, "callback": record}
    if c.method == "paper":
        options["tol"] = c.tol
    if c.method == "lm":
        options["loss"] = c.loss
    result = calibrate(nominal, lengths, measured, method=c.method, validation=validation, **options)
    ident = lambda e: e - N @ (N.T @ e)  # the identifiable part
    far = [f"{n} {v:+.3g} mm ({abs(v) / t:.0f} x its tolerance)" for n, v, t in zip(PARAM_NAMES, ident(result.dE - nominal.errors), nominal.tolerances)
           if t > 0 and abs(v) > FAR_BEYOND_TOLERANCE * t]
    if far:
        notes = [*notes, (f"identified errors far beyond the tolerances ({', '.join(far[:4])}{', ...' if len(far) > 4 else ''}): check the "
                          "measurements for an offset, wrong units or the wrong frame before using this geometry")]
    metrics = {**result.summary(), "n_validation": 0 if validation is None else len(validation[0]), "message": result.message}
    if notes or result.notes:
        metrics["notes"] = "\n".join([*notes, *result.notes])
    arrays = {"dE": result.dE, "standard_errors": result.standard_errors, "lengths": lengths, "measured": measured}
    if true is not None:
        after = true.errors - result.dE
        metrics["error_rms_before"] = float(np.sqrt(np.mean(ident(true.errors - nominal.errors) ** 2)))
        metrics["error_rms_after"] = float(np.sqrt(np.mean(ident(after) ** 2)))
        arrays["true_errors"] = true.errors
        bars = {"final_errors": Bars("final parameter errors, identifiable part", "mm", PARAM_NAMES, ident(after))}
        bars_note = "The bars are true - estimate, projected the same way."
    else:
        bars = {"estimate": Bars("identified parameter errors, identifiable part", "mm", PARAM_NAMES, ident(result.dE))}
        bars_note = "Real data: no true errors to compare with; the bars are the identified errors, projected the same way."
    model, ok = forward_kinematics(result.geometry, lengths, measured)
    error = np.where(ok, np.linalg.norm(model[:, :3] - measured[:, :3], axis=1), np.nan)
    shown = int(np.nanargmax(error)) if np.isfinite(error).any() else 0
    view = RunView(
        geometry=nominal, overlay=result.geometry, pose=measured[shown],
        pose_title=f"the nominal (blue) and the calibrated (green) robot at measured pose {shown}, the worst fitted ({error[shown]:.3g} mm)",
        points=measured[:, :3], values=error, value_label=f"{source}; colour: position error of the calibrated model / mm",
        value_unit="mm",
        bars=bars,
        notes=(f"The two robots' joints differ by at most {_joint_shift(nominal, result.geometry, measured[shown]):.3g} mm at this pose "
               "(too little to see at this scale: the notes and the bars give the numbers).\n\n"
               "**Estimate**: logged at every iteration in identifiable coordinates, dE - N N^T dE, with N the two exact "
               "symmetries of the 23 parameters (structural_null_space(): platform joints along Z' with L_OE; L_m with the joints' radii). "
               + bars_note),
    )
    return RunOutput(metrics, history, arrays, scene, view)


def _joint_shift(a, b, pose):
    """The largest distance between corresponding joints of two geometries at one pose, mm."""
    A1, a1, _, _ = manipulator_points(a, pose)
    A2, a2, _, _ = manipulator_points(b, pose)
    return float(np.max(np.linalg.norm(np.vstack([A1 - A2, a1 - a2]), axis=1)))


RUNNERS = {"tolerance": run_tolerance, "sensitivity": run_sensitivity, "calibration": run_calibration}
assert tuple(RUNNERS) == KINDS, "one runner per kind of run"
