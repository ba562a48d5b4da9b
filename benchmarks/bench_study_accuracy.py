"""Accuracy of the study kernel's poses: how far the fast path's certified
poses are from the constraints' roots, on the tolerance benchmark's problem.

Four batches of 250 samples (Table 1 tolerances, normal, seed 1) at 1,000 Sobol poses are solved
by ``study_grid``; every certified pose is then polished by Newton to a residual of 1e-14 mm
(the compiled ``newton`` kernel) and the largest distance, mm, between the two is printed. With
``--against DIR`` the same runs in that checkout (a subprocess), side by side.

Run from the repository root: ``python -m benchmarks.bench_study_accuracy [--against DIR]``
"""

import argparse
import json
import subprocess
import sys

from benchmarks.machine import machine_line

SCRIPT = r"""
import inspect, json
import numpy as np
from ucr3core import Geometry, Workspace
from ucr3core.mechanism import _fk_numba
from ucr3core.uncertainty.distributions import errors_from_uniform, resolve_distributions, resolve_tolerances
from ucr3core.mechanism.error_model import error_jacobian
from ucr3core.mechanism.kinematics import loop_state, origin_from_pose, pose_from_origin
try:
    from ucr3core.mechanism.fk_constants import CONTRACTION, FK_TOL, RATIO_CHANGE
    from ucr3core.mechanism.forward import signed_ratio
except ImportError:  # a checkout from before the forward-kinematics split (--against)
    from ucr3core.mechanism.kinematics import CONTRACTION, FK_TOL, RATIO_CHANGE, signed_ratio

g = Geometry.paper()
ws = Workspace().sample(g, 1000, rng=0)
J = np.ascontiguousarray(loop_state(g, ws.poses).jacobian)
LU, piv, _ = _fk_numba.factor_jacobians(J)
T_R = np.ascontiguousarray(error_jacobian(g, ws.poses))
rng = np.random.default_rng(1)
kinds, tol = resolve_distributions("normal"), resolve_tolerances(g, None, 1.0, None)
worst, n = 0.0, 0
lanes = "n_chord" not in inspect.signature(_fk_numba.study_grid.py_func).parameters
for _ in range(4):
    dE = errors_from_uniform(rng.random((250, 23)), kinds, tol)
    A, a, dr, L = (np.ascontiguousarray(v) for v in g.joints_of(g.errors + dE))
    head = (A, a, g.axes, L, dr, ws.lengths, ws.poses, signed_ratio(J), T_R, np.ascontiguousarray(dE))
    poses, status = (_fk_numba.study_grid(*head, piv, FK_TOL, CONTRACTION, RATIO_CHANGE) if lanes
                     else _fk_numba.study_grid(*head, LU, piv, FK_TOL, 8, CONTRACTION, RATIO_CHANGE))
    b, m = np.nonzero(status == 0)
    p, q = origin_from_pose(poses[b, m], L[b][:, None])
    P, Q, _st, res, _it = _fk_numba.newton(A[b], a[b], np.broadcast_to(g.axes, (len(b), 3, 3)).copy(), ws.lengths[m] + dr[b], p, q,
                                           1e-14, 8, 0.0, False)
    ok = res < 1e-12
    worst = max(worst, float(np.abs(poses[b, m, :3][ok] - pose_from_origin(P[ok], Q[ok], L[b][ok])[:, :3]).max()))
    n += int(ok.sum())
print(json.dumps({"pairs": n, "worst_mm": worst}))
"""


def measure(where):
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], cwd=where, capture_output=True, text=True, check=True, env={**__import__("os").environ, "PYTHONPATH": where}
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", default=None, help="another checkout, measured the same way")
    args = ap.parse_args(argv)
    print(machine_line())
    for label, where in (("this checkout", "."), *((("the other", args.against),) if args.against else ())):
        r = measure(where)
        print(f"  {label:14s}: {r['pairs']} certified poses, largest distance to the polished root {r['worst_mm']:.2g} mm")


if __name__ == "__main__":
    main()
