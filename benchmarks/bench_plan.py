"""How much better than random poses can a measurement plan be (issue 40, item 4)? On the default
workspace (Sobol candidates, the verdict's 512 prediction poses, 0.01 mm and 1e-5 noise), for
each N: the predicted workspace RMS position error of ``plan_poses``' N poses over that of N
random candidates (the median of 5 draws), and the same measured in simulation (robots built to
Table 1 tolerances, calibrated by lm from the planned and from random poses, the error at 512
fresh workspace poses against the truth, median over the robots); then the limit no plan can
pass: the continuous I-optimal design over the candidates (weights by the multiplicative
algorithm, a lower bound on its criterion from convexity: ``phi(M*) >= 2 phi(M) - max_i
tr(M^-1 A M^-1 F_i)``) against the candidates' uniform weights, which is what the ratio tends to
as N grows (both designs' errors fall as 1 / sqrt(N)).

``--frame tracker``: ``plan_tracker_poses`` for 3 targets (0.015 mm), the measured ratio from
tracker calibrations (lm) of simulated robots, registrations 2 m away turned 30 degrees and
offsets off by up to 1 mm, the error of the target points at the fresh poses against the truth.

Run from the repository root: ``python -m benchmarks.bench_plan [--poses 12 20 30 60 120] [--robots 10] [--pool 2000] [--frame base|tracker]``
"""

import argparse
import time

import numpy as np

from benchmarks.bench_prediction import fresh_rms
from benchmarks.machine import machine_line
from ucr3core import DEFAULT_NOISE, Geometry, Workspace, calibrate, plan_poses, simulate_measurements
from ucr3core.mechanism.error_model import error_jacobian


def continuous_limit(nominal, candidates, workspace, iterations: int = 2000) -> tuple[float, float]:
    """``(ratio, lower bound of the ratio)`` of the continuous I-optimal design's RMS to the
    uniform design's (per unit of information: the ratio of two designs of equally many poses)."""
    T = error_jacobian(nominal, candidates)
    Tw = error_jacobian(nominal, workspace)[:, :3]
    A = np.einsum("kip,kiq->pq", Tw, Tw) / len(workspace)
    w = np.array([1 / DEFAULT_NOISE[0]] * 3 + [1 / DEFAULT_NOISE[1]] * 3)
    F = np.einsum("kip,i,kiq->kpq", T, w * w, T)

    def phi_and_d(x):
        Mi = np.linalg.pinv(np.einsum("k,kpq->pq", x, F), rcond=1e-12)  # the 2 exact symmetries: A is null there too
        G = Mi @ A @ Mi
        return float(np.trace(A @ Mi)), np.einsum("pq,kqp->k", G, F)

    uniform = phi_and_d(np.full(len(F), 1.0 / len(F)))[0]
    x = np.full(len(F), 1.0 / len(F))
    for _ in range(iterations):
        _, d = phi_and_d(x)
        x = x * np.sqrt(d)
        x /= x.sum()
    phi, d = phi_and_d(x)
    return float(np.sqrt(phi / uniform)), float(np.sqrt(max(2 * phi - d.max(), 0.0) / uniform))


OFFSETS = np.array([[40.0, 0.0, 10.0], [-20.0, 34.641, 10.0], [-20.0, -34.641, 10.0]])


def _tracker_ratios(nominal, candidates, judged, fresh, n: int, a) -> tuple:
    """``(the tracker plan of n poses, [measured plan / random error per robot])``."""
    from scipy.spatial.transform import Rotation

    from ucr3core import TrackerSetup, calibrate_tracker, plan_tracker_poses, predict_target_points, register_tracker

    names = ("T1", "T2", "T3")
    plan = plan_tracker_poses(nominal, TrackerSetup.identity(OFFSETS, names), candidates.poses, judged.poses, n, sigma=0.015, rng=0)
    pi, ti = np.repeat(np.arange(n), 3), np.tile(np.arange(3), n)
    measured = []
    for k in range(a.robots):
        rng = np.random.default_rng(700 + k)
        true = nominal.perturbed(nominal.tolerances * rng.uniform(-1.0, 1.0, 23))
        axis = rng.normal(size=3)
        rotation = Rotation.from_rotvec(np.radians(30) * axis / np.linalg.norm(axis)).as_matrix()
        setup = TrackerSetup(rotation, rng.normal(size=3) * 1150, OFFSETS + rng.uniform(-1, 1, (3, 3)), names)
        truth = predict_target_points(true, fresh.lengths, setup, guess=fresh.poses)[0]
        errors = []
        for pick in (plan.indices, rng.choice(a.pool, n, replace=False)):
            lengths = candidates.lengths[pick]
            points, _, ok = predict_target_points(true, lengths, setup, guess=candidates.poses[pick])
            if not ok.all():
                break
            observed = points[pi, ti] + rng.normal(0, 0.015, (3 * n, 3))
            start = register_tracker(nominal, TrackerSetup.identity(OFFSETS, names), lengths, pi, ti, observed)
            try:
                cal = calibrate_tracker(nominal, start, lengths, pi, ti, observed, sigma=0.015, method="lm")
            except ValueError:
                break
            got, _, fine = predict_target_points(cal.geometry, fresh.lengths, cal.setup, guess=fresh.poses)
            errors.append(float(np.sqrt(np.mean(np.sum((got[fine] - truth[fine]) ** 2, axis=-1)))))
        if len(errors) == 2:
            measured.append(errors[0] / errors[1])
    return plan, measured


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, nargs="+", default=[12, 20, 30, 60, 120])
    ap.add_argument("--robots", type=int, default=10)
    ap.add_argument("--pool", type=int, default=2000)
    ap.add_argument("--frame", choices=("base", "tracker"), default="base")
    a = ap.parse_args(argv)
    print(machine_line())
    t0 = time.perf_counter()
    nominal = Geometry.paper(1.36)
    ws = Workspace()
    candidates = ws.sample(nominal, a.pool, rng=0)
    judged = ws.sample(nominal, 512, rng=20110)
    fresh = ws.sample(nominal, 512, rng=12345)
    print(f"{'N':>5} {'predicted plan/random':>22} {'measured plan/random (median of robots)':>40}")
    for n in a.poses:
        if a.frame == "tracker":
            plan, measured = _tracker_ratios(nominal, candidates, judged, fresh, n, a)
            print(f"{n:>5} {plan.predicted_rms_position / plan.random_rms_position:>22.2f} {np.median(measured):>40.2f}")
            continue
        plan = plan_poses(nominal, candidates.poses, judged.poses, n, rng=0)
        measured = []
        for k in range(a.robots):
            rng = np.random.default_rng(500 + k)
            true = nominal.perturbed(nominal.tolerances * rng.uniform(-1.0, 1.0, 23))
            errors = []
            for pick in (plan.indices, rng.choice(a.pool, n, replace=False)):
                m, ok = simulate_measurements(true, candidates.lengths[pick], 0.01, 1e-5, rng=rng, guess=candidates.poses[pick])
                errors.append(fresh_rms(calibrate(nominal, candidates.lengths[pick][ok], m[ok], method="lm"), true, fresh))
            measured.append(errors[0] / errors[1])
        print(f"{n:>5} {plan.predicted_rms_position / plan.random_rms_position:>22.2f} {np.median(measured):>40.2f}")
    if a.frame == "tracker":
        return
    ratio, bound = continuous_limit(nominal, candidates.poses, judged.poses)
    print(
        f"limit as N grows: the continuous I-optimal design over the {a.pool} candidates has {ratio:.3f} x the uniform design's RMS "
        f"(no design below {bound:.3f} x) ({time.perf_counter() - t0:.0f} s)"
    )


if __name__ == "__main__":
    main()
