"""Does a calibration's predicted workspace accuracy hold (issue 40)? Over simulated robots
(Table 1 tolerances, true errors uniform within them, a fresh robot per dataset), measured with
0.01 mm and 1e-5 noise at poses spread over the default workspace (Sobol) or from a small region
(the poses nearest one pose), each is calibrated and its predicted RMS position error over 512
workspace poses (``ucr3core.predict_accuracy``) compared with the error measured there against
the truth: the share of datasets whose measured RMS lies in ``predicted_rms_position``'s 95 %
interval, the median ratio measured / predicted, and how many read trustworthy by the verdict's
rule (predicted RMS at most the fit's RMS residual and below the correction).

Run from the repository root: ``python -m benchmarks.bench_prediction [--datasets 20] [--poses 60] [--method lm]``
"""

import argparse
import time

import numpy as np

from benchmarks.machine import machine_line
from ucr3core import PREDICTION_NOISE_MULTIPLE, Geometry, Workspace, calibrate, forward_kinematics, predict_accuracy, simulate_measurements


def dataset(seed: int, n_poses: int, region: bool):
    """``(true robot, lengths, measured poses)`` of one simulated dataset."""
    nominal = Geometry.paper(1.36)
    rng = np.random.default_rng(seed)
    true = nominal.perturbed(nominal.tolerances * rng.uniform(-1.0, 1.0, 23))
    if region:
        big = Workspace().sample(nominal, 20000, rng=seed + 1)
        x = big.poses[:, [2, 4, 5]]
        x = (x - x.mean(0)) / x.std(0)
        pick = np.argsort(np.linalg.norm(x - x[rng.integers(len(x))], axis=1))[:n_poses]
        lengths, guess = big.lengths[pick], big.poses[pick]
    else:
        s = Workspace().sample(nominal, n_poses, rng=seed + 1)
        lengths, guess = s.lengths, s.poses
    measured, ok = simulate_measurements(true, lengths, 0.01, 1e-5, rng=np.random.default_rng(seed + 2), guess=guess)
    return true, lengths[ok], measured[ok]


def fresh_rms(result, true, fresh) -> float:
    """The RMS position error of a calibration ``result`` at the ``fresh`` workspace poses (a
    sample) against the ``true`` robot, mm (poses where the calibrated model does not assemble left out)."""
    truth, _ = forward_kinematics(true, fresh.lengths, fresh.poses)
    poses, ok = forward_kinematics(result.geometry, fresh.lengths, fresh.poses)
    return float(np.sqrt(np.mean(np.sum((poses[ok, :3] - truth[ok, :3]) ** 2, axis=1))))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--datasets", type=int, default=20)
    ap.add_argument("--poses", type=int, default=60)
    ap.add_argument("--method", default="lm")
    a = ap.parse_args(argv)
    print(machine_line())
    nominal = Geometry.paper(1.36)
    fresh = Workspace().sample(nominal, 512, rng=12345)
    for region in (False, True):
        t0 = time.perf_counter()
        inside, ratios, trusted, failed = 0, [], 0, 0
        for k in range(a.datasets):
            true, lengths, measured = dataset(1000 * k + 7, a.poses if not region else 2 * a.poses, region)
            try:
                result = calibrate(nominal, lengths, measured, method=a.method)
            except ValueError:  # the fit left the mechanism: no prediction, not trustworthy
                failed += 1
                continue
            poses, ok = forward_kinematics(result.geometry, fresh.lengths, fresh.poses)
            p = predict_accuracy(result.geometry, result.covariance, poses[ok], result.dE - nominal.errors)
            measured_rms = fresh_rms(result, true, fresh)
            inside += p.rms_position_ci[0] <= measured_rms <= p.rms_position_ci[1]
            ratios.append(measured_rms / p.rms_position)
            trusted += bool(
                result.converged and p.rms_position <= PREDICTION_NOISE_MULTIPLE * result.fit.rms_position and p.rms_position <= p.correction_rms_position
            )
        what = f"{2 * a.poses} poses from a small region" if region else f"{a.poses} poses over the workspace"
        print(
            f"{what}, {a.method}, {a.datasets} datasets: measured RMS inside the predicted 95 % interval {inside}/{len(ratios)} "
            f"({inside / max(len(ratios), 1):.0%}); measured / predicted median {np.nanmedian(ratios):.2f} "
            f"(range {np.nanmin(ratios):.2f}-{np.nanmax(ratios):.2f}); "
            f"trustworthy {trusted}/{a.datasets}{f'; {failed} fits left the mechanism' if failed else ''} ({time.perf_counter() - t0:.1f} s)"
        )


if __name__ == "__main__":
    main()
