"""Make a measurement file from a simulated robot (the shipped example, tests, trying
``ucr3 calibrate`` without a laser tracker).

``python -m pipeline.io.simulate OUT.csv [--poses 60] [--seed 2011] [--eta 1.36]
[--position-noise 0.01] [--orientation-noise 1e-5]`` writes the measurement file
(:mod:`.measurements`) and, beside it, ``OUT.truth.json``: the true parameter
errors (mm, by name) and how the file was made, to judge a calibration against.

``python -m pipeline.io.simulate OUT.csv --tracker [--targets 3] [--position-noise 0.015]
[--distance 2000] [--angle 30] [--offset-error 1]`` writes a tracker file instead (long format,
one row per target observation, tracker frame): a tracker ``--distance`` mm from the base,
turned ``--angle`` degrees about a random axis, ``--targets`` targets on the platform whose
true offsets differ from the nominal ones (``OUT.truth.json``: ``nominal_offsets_mm``, what a
config gives) by up to ``--offset-error`` mm per coordinate. ``--probes P`` makes the last P
targets 6-DOF probes (their rows give q0..q3 too, with ``--angle-noise`` degrees of noise,
each probe mounted at a random orientation: ``true_mounts`` in the truth file).
"""

import argparse
import json
import pathlib

import numpy as np

from ucr3core import ETA_RANGE

from .files import PathLike, check_output, write_text
from .measurements import write_measurements


def simulate_file(
    out: PathLike, n_poses: int = 60, seed: int = 2011, eta: float = 1.36, position_noise: float = 0.01, orientation_noise: float = 1e-5
) -> pathlib.Path:
    """A robot built to Table 1 tolerances (true errors uniform within them), measured at
    ``n_poses`` Sobol poses of the default workspace with normal noise (mm; per
    quaternion component); returns the path of the measurement file."""
    from ucr3core import Geometry, Workspace, simulate_measurements

    rng = np.random.default_rng(seed)
    err_rng, pose_rng, noise_rng = rng.spawn(3)
    nominal = Geometry.paper(eta)
    true = nominal.perturbed(nominal.tolerances * err_rng.uniform(-1.0, 1.0, 23))
    sample = Workspace().sample(nominal, n_poses, rng=pose_rng)
    measured, ok = simulate_measurements(true, sample.lengths, position_noise, orientation_noise, rng=noise_rng, guess=sample.poses)
    if not ok.all():
        raise RuntimeError(f"the simulated robot does not assemble at {int((~ok).sum())} of the {n_poses} poses: try another --seed")
    out = pathlib.Path(out)
    write_measurements(out, sample.lengths, measured)
    truth = {
        "true_errors_mm": {k: float(v) for k, v in true.errors_by_name().items()},
        "made_by": f"python -m pipeline.io.simulate {out.name} --poses {n_poses} --seed {seed} --eta {eta} "
        f"--position-noise {position_noise} --orientation-noise {orientation_noise}",
        "nominal": {"eta": eta},
        "position_noise_mm": position_noise,
        "orientation_noise": orientation_noise,
    }
    write_text(out.with_name(out.stem + ".truth.json"), json.dumps(truth, indent=2) + "\n")
    return out


def nominal_offsets(n_targets: int) -> np.ndarray:
    """Targets on a 40 mm circle about E, 10 mm above it, in the platform frame, (K, 3) mm."""
    angles = 2 * np.pi * np.arange(n_targets) / n_targets
    return np.c_[40 * np.cos(angles), 40 * np.sin(angles), np.full(n_targets, 10.0)]


def simulate_tracker_file(
    out: PathLike,
    n_poses: int = 100,
    *,
    n_targets: int = 3,
    seed: int = 2011,
    eta: float = 1.36,
    position_noise: float = 0.015,
    distance: float = 2000.0,
    angle_deg: float = 30.0,
    offset_error: float = 1.0,
    n_probes: int = 0,
    angle_noise_deg: float = 0.01,
) -> pathlib.Path:
    """A robot built to Table 1 tolerances measured by a laser tracker (module docstring): the
    tracker file (long format) and ``OUT.truth.json`` (true errors, registration, offsets,
    mounts)."""
    from scipy.spatial.transform import Rotation

    from ucr3core import Geometry, TrackerSetup, Workspace, predict_target_points, probe_orientations, quaternion_from_matrix, rotation_from_vector

    from .measurements import TrackerData, write_tracker_measurements

    rng = np.random.default_rng(seed)
    err_rng, pose_rng, setup_rng, noise_rng = rng.spawn(4)
    nominal = Geometry.paper(eta)
    true = nominal.perturbed(nominal.tolerances * err_rng.uniform(-1.0, 1.0, 23))
    sample = Workspace().sample(nominal, n_poses, rng=pose_rng)
    axis = setup_rng.normal(size=3)
    rotvec = np.radians(angle_deg) * axis / np.linalg.norm(axis)
    direction = setup_rng.normal(size=3)
    t = distance * direction / np.linalg.norm(direction)
    names = tuple(f"T{k + 1}" for k in range(n_targets))
    given = nominal_offsets(n_targets)
    offsets = given + setup_rng.uniform(-offset_error, offset_error, given.shape)
    if not 0 <= n_probes <= n_targets:
        raise ValueError(f"The 'n_probes' argument must be in [0, {n_targets}] (the targets); got {n_probes}")
    probes = names[n_targets - n_probes :]
    mounts = Rotation.random(n_probes, random_state=setup_rng).as_matrix().reshape(n_probes, 3, 3)
    setup = TrackerSetup(rotation_from_vector(rotvec), t, offsets, names, probes, mounts)
    points, model_poses, ok = predict_target_points(true, sample.lengths, setup, guess=sample.poses)
    if not ok.all():
        raise RuntimeError(f"the simulated robot does not assemble at {int((~ok).sum())} of the {n_poses} poses: try another --seed")
    pose_index, target_index = np.repeat(np.arange(n_poses), n_targets), np.tile(np.arange(n_targets), n_poses)
    measured = points[pose_index, target_index] + position_noise * noise_rng.standard_normal((len(pose_index), 3))
    orientations = None
    if n_probes:
        slot = setup.probe_index[target_index]
        rows = slot >= 0
        turn = rotation_from_vector(np.radians(angle_noise_deg) * noise_rng.standard_normal((int(rows.sum()), 3)))
        orientations = np.full((len(pose_index), 4), np.nan)
        orientations[rows] = quaternion_from_matrix(turn @ probe_orientations(model_poses, setup)[pose_index[rows], slot[rows]])
    data = TrackerData(sample.lengths, tuple(f"P{j + 1:04d}" for j in range(n_poses)), names, pose_index, target_index, measured, probes, orientations)
    out = pathlib.Path(out)
    write_tracker_measurements(out, data)
    truth = {
        "true_errors_mm": {k: float(v) for k, v in true.errors_by_name().items()},
        "registration": {"rotation_vector_rad": rotvec.tolist(), "rotation": setup.rotation.tolist(), "translation_mm": t.tolist()},
        "true_offsets_mm": {n: o.tolist() for n, o in zip(names, offsets)},
        "nominal_offsets_mm": {n: o.tolist() for n, o in zip(names, given)},
        "true_mounts": {n: m.tolist() for n, m in zip(probes, mounts)},
        "made_by": f"python -m pipeline.io.simulate {out.name} --tracker --poses {n_poses} --targets {n_targets} --seed {seed} --eta {eta} "
        f"--position-noise {position_noise} --distance {distance} --angle {angle_deg} --offset-error {offset_error}"
        + (f" --probes {n_probes} --angle-noise {angle_noise_deg}" if n_probes else ""),
        "nominal": {"eta": eta},
        "position_noise_mm": position_noise,
        **({"angle_noise_deg": angle_noise_deg} if n_probes else {}),
    }
    write_text(out.with_name(out.stem + ".truth.json"), json.dumps(truth, indent=2) + "\n")
    return out


#: The ranges of the command line's numbers (``python -m pipeline.io.simulate``): each is
#: refused outside its range, naming the option, before anything is written.
RANGES = {
    "poses": (1, 100_000),
    "eta": (ETA_RANGE.lo, ETA_RANGE.hi),
    "position_noise": (0.0, 10.0),
    "orientation_noise": (0.0, 0.1),
    "targets": (1, 26),
    "distance": (1.0, 100_000.0),
    "angle": (-360.0, 360.0),
    "offset_error": (0.0, 100.0),
    "probes": (0, 26),
    "angle_noise": (0.0, 10.0),
}
#: The file types of a simulated file.
SUFFIXES = (".csv", ".parquet", ".pq")


def simulated(truth: pathlib.Path) -> bool:
    """Whether ``truth`` is an ``OUT.truth.json`` this module wrote (its ``made_by`` names it): the
    pair it describes is this module's to replace."""
    try:
        if truth.stat().st_size > 1024**2:
            return False
        made_by = json.loads(truth.read_text(encoding="utf-8")).get("made_by", "")
    except (OSError, ValueError, AttributeError):
        return False
    return isinstance(made_by, str) and made_by.startswith("python -m pipeline.io.simulate ")


def _checked(ap: argparse.ArgumentParser, args: argparse.Namespace) -> tuple[pathlib.Path, pathlib.Path]:
    """The file and its truth file to write, after every check of the arguments (``ap.error``, exit 2, naming the option)."""
    for name, (low, high) in RANGES.items():
        value = getattr(args, name)
        if value is not None and not (np.isfinite(value) and low <= value <= high):
            ap.error(f"argument --{name.replace('_', '-')}: must be a number in [{low:g}, {high:g}]; got {value!r}")
    if args.probes > args.targets:
        ap.error(f"argument --probes: must be at most --targets ({args.targets}); got {args.probes}")
    out = pathlib.Path(args.out)
    if out.suffix.lower() not in SUFFIXES:
        ap.error(f"argument out: must name a .csv or .parquet file; got {str(out)!r}")
    truth = out.with_name(out.stem + ".truth.json")
    try:  # a pair this module wrote is replaced; any other file only with --force
        check_output(out, [], "out", replaceable=lambda _: simulated(truth), force=args.force)
        check_output(truth, [out], "out (its OUT.truth.json)", replaceable=simulated, force=args.force)
    except ValueError as exc:
        ap.error(str(exc))
    return out, truth


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m pipeline.io.simulate", description=__doc__.splitlines()[0])
    ap.add_argument("out", help="measurement file to write (.csv or .parquet)")
    ap.add_argument("--poses", type=int, default=None, help="measured poses (default 60; with --tracker 100)")
    ap.add_argument("--seed", type=int, default=2011)
    ap.add_argument("--eta", type=float, default=1.36)
    ap.add_argument("--position-noise", type=float, default=None, help="mm (default 0.01; with --tracker 0.015)")
    ap.add_argument("--orientation-noise", type=float, default=1e-5, help="per quaternion component (default 1e-5)")
    ap.add_argument("--tracker", action="store_true", help="a laser tracker's file: target points in the tracker frame, long format")
    ap.add_argument("--targets", type=int, default=3, help="with --tracker: targets on the platform (default 3)")
    ap.add_argument("--distance", type=float, default=2000.0, help="with --tracker: from the base to the tracker, mm (default 2000)")
    ap.add_argument("--angle", type=float, default=30.0, help="with --tracker: the tracker frame's rotation from the base frame, degrees (default 30)")
    ap.add_argument("--offset-error", type=float, default=1.0, help="with --tracker: the targets' offsets off the nominal ones, up to this, mm (default 1)")
    ap.add_argument("--probes", type=int, default=0, help="with --tracker: how many of the targets (the last ones) are 6-DOF probes (default 0)")
    ap.add_argument("--angle-noise", type=float, default=0.01, help="with --tracker --probes: a probe's orientation noise, degrees per axis (default 0.01)")
    ap.add_argument("--force", action="store_true", help="replace OUT or OUT.truth.json even when this module did not write them")
    args = ap.parse_args(argv)
    out, truth = _checked(ap, args)
    try:
        path = _simulate(args, out)
    except (RuntimeError, ValueError) as exc:
        ap.exit(2, f"{ap.prog}: error: {exc}\n")
    print(f"wrote {path} and {truth}")


def _simulate(args: argparse.Namespace, out: pathlib.Path) -> pathlib.Path:
    """The file the checked ``args`` ask for, written to ``out``."""
    if args.tracker:
        poses, noise = 100 if args.poses is None else args.poses, 0.015 if args.position_noise is None else args.position_noise
        return simulate_tracker_file(
            out,
            poses,
            n_targets=args.targets,
            seed=args.seed,
            eta=args.eta,
            position_noise=noise,
            distance=args.distance,
            angle_deg=args.angle,
            offset_error=args.offset_error,
            n_probes=args.probes,
            angle_noise_deg=args.angle_noise,
        )
    poses, noise = 60 if args.poses is None else args.poses, 0.01 if args.position_noise is None else args.position_noise
    return simulate_file(out, poses, args.seed, args.eta, noise, args.orientation_noise)


if __name__ == "__main__":
    main()
