"""``ucr3 measurements plan CONFIG --poses N --out FILE``: the poses to measure for a calibration,
chosen from the experiment file's ``[workspace]`` for the smallest predicted position error over
it (:func:`ucr3core.plan_poses`, the criterion of the calibration's verdict), written as the
commanded lengths and the expected (nominal) pose of each."""

import pathlib
from dataclasses import dataclass

import numpy as np

from ..io.files import PathLike, check_output, first_line, write_text
from ..kinds.build import build_geometry, build_workspace
from ..kinds.calibration_verdict import N_PREDICTION_POSES, PREDICTION_SEED  # the workspace poses a plan is judged over: the verdict's

#: The header of a plan file (what makes it ucr3's to replace).
PLAN_HEADER = "pose,r1,r2,r3,x_E,y_E,z_E,q0,q1,q2,q3"


@dataclass(frozen=True)
class MeasurementPlan:
    """What :func:`plan_measurements` wrote and predicts."""

    out: pathlib.Path
    n_poses: int
    predicted_rms_position: float
    random_rms_position: float
    noise: tuple
    targets: tuple = ()

    def lines(self) -> list[str]:
        if self.targets:
            what = f"RMS error of the target points ({', '.join(self.targets)}; tracker noise {self.noise[0]:g} mm)"
        else:
            what = f"RMS position error (noise {self.noise[0]:g} mm, {self.noise[1]:g})"
        return [
            f"wrote {self.out}: {self.n_poses} poses to measure (commanded r1, r2, r3 in mm and the expected pose)",
            f"predicted {what} over the workspace after measuring them: "
            f"{self.predicted_rms_position:.3g} mm; {self.n_poses} random poses of the same workspace: {self.random_rms_position:.3g} mm "
            f"(ratio {self.predicted_rms_position / self.random_rms_position:.2f})",
        ]


def plan_measurements(config: PathLike, n: int, out: PathLike, *, pool: int = 2000, seed: int = 0, force: bool = False) -> MeasurementPlan:
    """Plan ``n`` poses from the first run of the experiment file ``config`` (its geometry and
    workspace; a calibration's noise model) out of ``pool`` candidates of its workspace (drawn
    with ``seed``), and write them to ``out`` (CSV). ValueError naming the argument, before
    anything is written, for an output that is the config or a file it names, or an existing file
    that is no plan (unless ``force``). A tracker calibration's plan (``frame = "tracker"``) is
    for its targets' points (:func:`ucr3core.plan_tracker_poses`, with ``position_sigma`` and
    ``target_tolerance``)."""
    from ucr3core import DEFAULT_NOISE, TrackerSetup, forward_kinematics, plan_poses, plan_tracker_poses

    from ..config import load_campaign

    config = pathlib.Path(config)
    if pathlib.Path(out).suffix.lower() != ".csv":
        raise ValueError(f"The '--out' option must name a .csv file; got {str(out)!r}")
    if not 1 <= n <= pool:
        raise ValueError(f"The '--poses' option must be in [1, {pool}] (the --pool of candidates); got {n}")
    cfg = load_campaign(config).runs()[0].config
    section = cfg.sections.get("calibration")
    inputs = [config, cfg.geometry.file, cfg.workspace.poses, getattr(section, "measurements", None)]  # the files it names are inputs too
    out = check_output(out, inputs, "--out", replaceable=lambda p: first_line(p) == PLAN_HEADER, force=force)
    nominal = build_geometry(cfg.geometry).nominal()
    ws = build_workspace(cfg.workspace)
    candidates = ws.sample(nominal, pool, rng=seed)
    judged = ws.sample(nominal, N_PREDICTION_POSES, rng=PREDICTION_SEED)
    targets: tuple = ()
    if section is not None and section.frame == "tracker":  # the targets' points, at the tracker's noise
        targets = tuple(section.targets)
        setup = TrackerSetup.identity(np.array([section.targets[t] for t in targets], dtype=float), targets)
        noise = (section.position_sigma, float("nan"))
        plan = plan_tracker_poses(nominal, setup, candidates.poses, judged.poses, n, sigma=noise[0], target_tolerance=section.target_tolerance, rng=seed)
    else:
        noise = DEFAULT_NOISE if section is None else (section.position_noise or DEFAULT_NOISE[0], section.orientation_noise or DEFAULT_NOISE[1])
        plan = plan_poses(nominal, candidates.poses, judged.poses, n, noise=noise, rng=seed)
    lengths = candidates.lengths[plan.indices]
    poses, _ = forward_kinematics(nominal, lengths, candidates.poses[plan.indices])
    rows = [PLAN_HEADER, *(f"P{k + 1:04d}," + ",".join(repr(float(v)) for v in np.r_[lengths[k], poses[k]]) for k in range(n))]
    write_text(out, "\n".join(rows) + "\n")
    return MeasurementPlan(pathlib.Path(out), n, plan.predicted_rms_position, plan.random_rms_position, tuple(noise), targets)
