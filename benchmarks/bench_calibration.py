"""Calibration benchmark: 100 poses, analytic Jacobian against finite differences.

A true robot with errors uniform within the Table 1 tolerances (seed 0), 100
Sobol poses of the default workspace, measurements with 0.01 mm / 1e-5 noise;
Levenberg-Marquardt (``calibrate(method="lm")``: on the reduced system, in
blocks of poses) with the analytic ``J_R``; the same with ``solver="minpack"``
(``scipy.optimize.least_squares(method="lm")`` on the whole Jacobian, the
solver before the reduced system), and how far apart the two estimates are; ``scipy``'s
2-point finite differences; and the paper's successive approximation, each a
whole ``calibrate`` call (standard errors and accuracy reports included), timed
side by side (best of ``--repeat``).

Run from the repository root: ``python -m benchmarks.bench_calibration``
"""

import argparse
import time

import numpy as np

from benchmarks.machine import machine_line
from ucr3core import Geometry, Workspace, calibrate, simulate_measurements


def best_time(fn, repeat):
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100, help="measured poses")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    print(machine_line())
    nominal = Geometry.paper()
    true = nominal.perturbed(nominal.tolerances * np.random.default_rng(0).uniform(-1, 1, 23))
    lengths = Workspace().sample(nominal, args.n, rng=1).lengths
    measured, _ok = simulate_measurements(true, lengths, 0.01, 1e-5, rng=2)
    held = Workspace().sample(nominal, 200, rng=3).lengths
    held_measured, _ = simulate_measurements(true, held)
    calibrate(nominal, lengths[:10], measured[:10], method="lm")  # warm-up (JIT)
    rows = []
    for label, kwargs in (
        ("lm, analytic J_R", {"method": "lm"}),
        ("lm, analytic J_R, MINPACK", {"method": "lm", "solver": "minpack"}),
        ("lm, 2-point finite differences", {"method": "lm", "jacobian": "2-point"}),
        ("paper (successive approximation)", {"method": "paper"}),
    ):
        t, r = best_time(lambda kw=kwargs: calibrate(nominal, lengths, measured, validation=(held, held_measured), **kw), args.repeat)
        rows.append((label, t, r))
    print(f"calibration of {args.n} poses (noise 0.01 mm, 1e-5), held-out accuracy on 200 poses")
    for label, t, r in rows:
        a = r.validation["after"]
        its = f"{r.n_iterations:3d} iterations" if "finite" not in label else "iterations not recorded"
        print(f"  {label:34s}: {t:7.3f} s, {its}, held-out RMS position {a.rms_position:.4f} mm")
    gap = np.max(np.abs(rows[0][2].dE - rows[1][2].dE))
    print(f"  the two analytic lm solvers' estimates are {gap:.1e} mm apart")
    print(f"  ratio finite differences / analytic: {rows[2][1] / rows[0][1]:.1f} x; MINPACK (whole Jacobian) / reduced system: {rows[1][1] / rows[0][1]:.2f} x")


if __name__ == "__main__":
    main()
