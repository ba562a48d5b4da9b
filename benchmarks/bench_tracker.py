"""Calibration from a laser tracker (``docs/calibration.md``): accuracy against the noise floor,
against today's recipe, and the memory of a 1-million-row file.

Simulated (``pipeline.io.simulate.simulate_tracker_file``): a robot built to Table 1 tolerances,
100 poses, 3 targets, positions only, 0.015 mm noise, the tracker 2 m from the base and turned
30 degrees, the offsets known to 1 mm. 80 poses are fitted, 20 held out. Three calibrations:

* ``registration alone``: the nominal structure, with the registration and the offsets fitted;
* ``today's recipe``: that registration and those offsets held, then the structure calibrated;
* ``together``: the structure, the registration and the offsets identified at once.

Each one's held-out RMS distance of the target points (mm) is set against the noise floor of a 3D
distance (0.015 sqrt 3). For the joint calibration, each parameter with a finite standard error is
compared with its true value, in standard errors.

``--rows N`` calibrates a file of N target rows (N / 3 poses) in a fresh process, and reports its
peak memory (``ru_maxrss``) and time.

Run from the repository root: ``python -m benchmarks.bench_tracker [--seeds 5] [--rows 1000000]``.
"""

import argparse
import json
import pathlib
import subprocess
import sys
import tempfile
import time

import numpy as np

from benchmarks.machine import machine_line

NOISE = 0.015


def calibrations(path: pathlib.Path) -> dict:
    """The three calibrations of a simulated tracker file, their held-out RMS and the standard-error check."""
    from pipeline.io.measurements import read_tracker_measurements
    from ucr3core import N_PARAMS, Geometry, TrackerSetup, calibrate_tracker, predict_target_points, register_tracker

    data = read_tracker_measurements(path)
    truth = json.loads(path.with_name(path.stem + ".truth.json").read_text())
    nominal = Geometry.paper(truth["nominal"]["eta"])
    n_fit = int(0.8 * len(data.lengths))
    fit = data.pose_index < n_fit
    pi, ti, points = data.pose_index[fit], data.target_index[fit], data.points[fit]
    lengths = data.lengths[:n_fit]
    offsets = np.array([truth["nominal_offsets_mm"][t] for t in data.targets])
    start = register_tracker(nominal, TrackerSetup.identity(offsets, data.targets), lengths, pi, ti, points)
    P = N_PARAMS + 6 + 3 * len(data.targets)
    structure = np.arange(P) < N_PARAMS
    sigma = np.full(len(points), NOISE)
    alone = calibrate_tracker(nominal, start, lengths, pi, ti, points, sigma=sigma, free=~structure)
    recipe = calibrate_tracker(nominal, alone.setup, lengths, pi, ti, points, sigma=sigma, free=structure)
    joint = calibrate_tracker(nominal, start, lengths, pi, ti, points, sigma=sigma)

    def held(cal):
        model = predict_target_points(cal.geometry, data.lengths, cal.setup)[0][data.pose_index[~fit], data.target_index[~fit]]
        return float(np.sqrt(np.mean(np.sum((model - data.points[~fit]) ** 2, axis=1))))

    true = np.array(list(truth["true_errors_mm"].values()))
    se = joint.standard_errors[:N_PARAMS]
    finite = np.isfinite(se)
    z = np.abs(joint.geometry.errors - true)[finite] / se[finite]
    # the identifiable part as a whole: (estimate - truth)' J'WJ (estimate - truth) / s^2 ~ chi^2(rank); the
    # symmetries do not count (J maps them to nothing)
    from scipy import stats
    from scipy.spatial.transform import Rotation

    from ucr3core.calibration.tracker import tracker_system

    R_true = np.array(truth["registration"]["rotation"])
    true_offsets = np.array([truth["true_offsets_mm"][t] for t in data.targets])
    d = np.concatenate(
        [
            joint.geometry.errors - true,
            joint.setup.translation - np.array(truth["registration"]["translation_mm"]),
            Rotation.from_matrix(joint.setup.rotation @ R_true.T).as_rotvec(),
            (joint.setup.offsets - true_offsets).ravel(),
        ]
    )
    system = tracker_system(joint.geometry, lengths, joint.setup, pi, ti, points, sigma)[0]
    chi2 = float(np.sum((system.R @ d) ** 2) / (system.rss / (system.rows - joint.rank)))
    return {
        "alone": held(alone),
        "recipe": held(recipe),
        "joint": held(joint),
        "rank": joint.rank,
        "n_finite_se": int(finite.sum()),
        "max_z": float(z.max()) if z.size else np.nan,
        "names_finite": [n for n, f in zip(truth["true_errors_mm"], finite) if f],
        "chi2": chi2,
        "chi2_p": float(stats.chi2.sf(chi2, joint.rank)),
    }


def big(rows: int) -> None:
    """A calibration of a simulated file of ``rows`` target rows, in this process: prints time and peak memory."""
    import resource

    from pipeline.io.simulate import simulate_tracker_file

    with tempfile.TemporaryDirectory() as tmp:
        path = simulate_tracker_file(pathlib.Path(tmp) / "big.parquet", n_poses=rows // 3, n_targets=3, seed=7)
        t0 = time.perf_counter()
        result = calibrations(path)
        seconds = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    print(json.dumps({"rows": rows, "seconds": seconds, "peak_mib": peak, "joint_mm": result["joint"], "rank": result["rank"]}))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=5, help="simulated files (seeds 0 .. N-1)")
    parser.add_argument("--rows", type=int, default=0, help="also calibrate a file of this many target rows and report its peak memory")
    parser.add_argument("--big", type=int, default=0, help=argparse.SUPPRESS)  # the child process of --rows
    args = parser.parse_args(argv)
    if args.big:
        big(args.big)
        return
    from pipeline.io.simulate import simulate_tracker_file

    print(machine_line())
    floor = NOISE * np.sqrt(3)
    print(f"100 poses x 3 targets, positions only, {NOISE} mm noise, tracker 2 m away and turned 30 deg, offsets known to 1 mm; 80 fitted, 20 held out")
    print(f"held-out RMS distance of the target points, mm (noise floor {floor:.4f}):")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(args.seeds):
            path = simulate_tracker_file(pathlib.Path(tmp) / f"t{seed}.csv", seed=seed)
            t0 = time.perf_counter()
            r = calibrations(path)
            r["seconds"] = time.perf_counter() - t0
            rows.append(r)
            print(
                f"  seed {seed}: registration alone {r['alone']:.4f}, today's recipe {r['recipe']:.4f}, together {r['joint']:.4f} "
                f"({r['joint'] / floor:.2f} x the floor); rank {r['rank']}; the {r['n_finite_se']} parameters with a finite standard error "
                f"({', '.join(r['names_finite'])}) within {r['max_z']:.2f} of it; the identifiable part: chi^2 {r['chi2']:.1f} on {r['rank']} "
                f"(p = {r['chi2_p']:.2f}, {np.sqrt(r['chi2'] / r['rank']):.2f} standard errors RMS) ({r['seconds']:.1f} s)"
            )
    worst = max(r["joint"] for r in rows) / floor
    print(f"together: at most {worst:.2f} x the noise floor; today's recipe at least {min(r['recipe'] for r in rows) / floor:.1f} x")
    off = max(np.sqrt(r["chi2"] / r["rank"]) for r in rows)
    print(f"the identifiable structure, registration and offsets: at most {off:.2f} standard errors RMS from the truth")
    if args.rows:
        out = subprocess.run([sys.executable, "-m", "benchmarks.bench_tracker", "--big", str(args.rows)], capture_output=True, text=True, check=True)
        big_result = json.loads(out.stdout.strip().splitlines()[-1])
        print(
            f"{big_result['rows']} target rows ({big_result['rows'] // 3} poses): calibrated (the three calibrations) in {big_result['seconds']:.0f} s, "
            f"peak memory {big_result['peak_mib']:.0f} MiB (the whole process, the file's simulation included); held-out {big_result['joint_mm']:.4f} mm"
        )


if __name__ == "__main__":
    main()
