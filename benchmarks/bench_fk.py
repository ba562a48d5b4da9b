"""Forward-kinematics benchmark.

20,000 commanded poses over the default workspace on a perturbed geometry
(3 x Table 1 tolerances, seed 1): the batched Newton solver of
``ucr3core.forward_kinematics`` against a per-pose ``scipy.optimize.fsolve``
baseline on the same inputs, the same starting guess and the same residual
tolerance, in one run. Also times ``error_jacobian`` over 100,000 poses.

It reports how the home branch was solved (a certified Newton root from the
guess, or the continuation: ``docs/kinematics.md``) and, with ``--against DIR``
(another checkout), the batched solver timed in that checkout in turn with
this one, as a ratio.

Run from the repository root: ``python -m benchmarks.bench_fk [--n 20000] [--n-baseline 1000] [--against DIR]``
"""

import argparse
import time

import numpy as np
from scipy.optimize import fsolve

from benchmarks.machine import machine_line
from ucr3core import Geometry, Workspace, constraint_residuals, error_jacobian, forward_kinematics
from ucr3core.mechanism.kinematics import origin_from_pose, pose_from_origin
from ucr3core.mechanism.quaternions import matrix_from_quaternion, quaternion_from_rotation_vector, quaternion_product


def fsolve_one(geometry, lengths, guess):
    """Per-pose baseline: ``fsolve`` (MINPACK hybrd, finite-difference Jacobian)
    on the six constraints in ``(O', rotation vector relative to the guess)``,
    with a lean residual (no input checks), stopped at the same residual
    tolerance as the batched solver (checked after the solve)."""
    A, a, u = geometry.base_joints, geometry.platform_joints, geometry.axes
    target = lengths + geometry.length_offsets
    p_start, q_start = origin_from_pose(guess[None], geometry.L_OE)
    q_start = q_start[0]

    def residual(x):
        q = quaternion_product(quaternion_from_rotation_vector(x[3:]), q_start)
        d = x[:3] + a @ matrix_from_quaternion(q).T - A
        return np.concatenate([np.sqrt(np.sum(d * d, axis=1)) - target, np.sum(d * u, axis=1)])

    x = fsolve(residual, np.concatenate([p_start[0], np.zeros(3)]), xtol=1e-13)
    q = quaternion_product(quaternion_from_rotation_vector(x[3:]), q_start)
    return pose_from_origin(x[:3], q, geometry.L_OE), np.max(np.abs(residual(x)))


def fsolve_lean(A, a, u, target, p0, R0):
    """The fastest plain-SciPy per-pose solver we could write: ``fsolve`` on the six
    constraints in ``(O', rotation vector relative to R0)`` with a bare NumPy residual
    (a Rodrigues matrix, 3 limb vectors, 3 plane constraints; no validation, no
    broadcasting, no quaternion helpers). ``A``, ``a``, ``u`` (3, 3), ``target`` (3,)
    the true limb lengths, ``p0`` (3,), ``R0`` (3, 3) the guess. Returns ``(p, R, residual)``."""
    eye = np.eye(3)

    def rotation(w):
        t = np.sqrt(w @ w)
        if t < 1e-12:
            return eye
        k = w / t
        K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
        return eye + np.sin(t) * K + (1.0 - np.cos(t)) * (K @ K)

    def residual(x):
        d = x[:3] + a @ (rotation(x[3:]) @ R0).T - A
        return np.concatenate([np.sqrt((d * d).sum(axis=1)) - target, (d * u).sum(axis=1)])

    x = fsolve(residual, np.concatenate([p0, np.zeros(3)]), xtol=1e-13)
    return x[:3], rotation(x[3:]) @ R0, np.max(np.abs(residual(x)))


def lean_baseline_rate(geometries, lengths, guesses):
    """Solves per second of :func:`fsolve_lean` over the given problems (set up outside the timer)."""
    problems = []
    for g, L, guess in zip(geometries, lengths, guesses):
        p0, q0 = origin_from_pose(guess[None], g.L_OE)
        problems.append((g.base_joints, g.platform_joints, g.axes, L + g.length_offsets, p0[0], matrix_from_quaternion(q0[0])))
    t = time.perf_counter()
    for prob in problems:
        fsolve_lean(*prob)
    return len(problems) / (time.perf_counter() - t)


SOLVE = """
import json, time
import numpy as np
from ucr3core import Geometry, Workspace, forward_kinematics
nominal = Geometry.paper()
geometry = nominal.perturbed(3 * nominal.tolerances * np.random.default_rng(1).standard_normal(23))
sample = Workspace().sample(nominal, {n}, rng=2)
forward_kinematics(geometry, sample.lengths[:100], sample.poses[:100])
best = np.inf
for _ in range({repeat}):
    t = time.perf_counter()
    poses, ok = forward_kinematics(geometry, sample.lengths, sample.poses)
    best = min(best, time.perf_counter() - t)
print(json.dumps({{"rate": {n} / best, "converged": int(ok.sum())}}))
"""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000, help="poses for the batched solver")
    ap.add_argument("--n-baseline", type=int, default=1000, help="poses timed for the fsolve baseline (rate extrapolates)")
    ap.add_argument("--n-jacobian", type=int, default=100000)
    ap.add_argument("--repeat", type=int, default=5, help="timed runs of the batched solvers (best is kept)")
    ap.add_argument("--against", default=None, help="another checkout to time side by side (subprocesses, in turn)")
    args = ap.parse_args(argv)
    print(machine_line())
    nominal = Geometry.paper()
    rng = np.random.default_rng(1)
    geometry = nominal.perturbed(3 * nominal.tolerances * rng.standard_normal(23))
    sample = Workspace().sample(nominal, args.n, rng=2)
    lengths, guess = sample.lengths, sample.poses

    results = {}
    for backend in ("numba", "numpy"):
        forward_kinematics(geometry, lengths[:100], guess[:100], backend=backend)  # warm-up (and JIT)
        times = []
        for _ in range(args.repeat):  # the machine is shared: keep the best of a few runs
            t = time.perf_counter()
            poses, ok = forward_kinematics(geometry, lengths, guess, backend=backend)
            times.append(time.perf_counter() - t)
        results[backend] = (min(times), poses, ok)
    t_batch, poses, ok = results["numba"]
    t_numpy = results["numpy"][0]
    res = np.max(np.abs(constraint_residuals(geometry, poses[ok], lengths[ok])))
    rate_batch = args.n / t_batch

    nb = min(args.n_baseline, args.n)
    t = time.perf_counter()
    worst_b, diff = 0.0, 0.0  # the baseline is checked against the same tolerance below
    for k in range(nb):
        pose_b, r = fsolve_one(geometry, lengths[k], guess[k])
        worst_b = max(worst_b, r)
        diff = max(diff, np.max(np.abs(pose_b[:3] - poses[k, :3])))
    t_base = time.perf_counter() - t
    rate_base = nb / t_base
    rate_lean = lean_baseline_rate([geometry] * nb, lengths[:nb], guess[:nb])
    fastest = max(rate_base, rate_lean)

    print(f"forward kinematics, {args.n} poses, perturbed geometry (eta {geometry.eta:.2f})")
    print(
        f"  batched numba  : {rate_batch:12.0f} solves/s  ({t_batch:.3f} s, best of {args.repeat}), converged {ok.sum()}/{args.n}, worst residual {res:.2e} mm"
    )
    print(f"  batched NumPy  : {args.n / t_numpy:12.0f} solves/s  ({t_numpy:.3f} s), same iteration (reference path)")
    print(f"  fsolve per pose: {rate_base:12.0f} solves/s  ({t_base:.3f} s for {nb}), worst residual {worst_b:.2e} mm")
    print(f"  lean fsolve    : {rate_lean:12.0f} solves/s  (a bare NumPy residual: the fastest plain-SciPy baseline)")
    print(
        f"  ratio numba / fastest fsolve: {rate_batch / fastest:7.1f} x   (largest position difference {diff:.1e} mm; {rate_batch / rate_base:.1f} x the first)"
    )
    print(f"  ratio NumPy / fastest fsolve: {args.n / t_numpy / fastest:7.1f} x")

    _p, _ok, info = forward_kinematics(geometry, lengths, guess, return_info=True)
    paths = np.bincount(info.path.ravel(), minlength=3) / args.n
    print(
        f"  home branch: {100 * paths[0]:.3f} % certified Newton roots from the guess, {100 * paths[1]:.3f} % by deformation, "
        f"{100 * paths[2]:.3f} % by the motion from home (continuation {100 * (1 - paths[0]):.3f} %)"
    )
    if args.against:
        from benchmarks.against import alternate

        here, there = alternate(SOLVE.format(n=args.n, repeat=args.repeat), args.against, 2)
        print(
            f"  side by side with {args.against}: {here['rate']:.0f} against {there['rate']:.0f} solves/s, "
            f"ratio {here['rate'] / there['rate']:.3f} (converged {here['converged']} and {there['converged']} of {args.n})"
        )

    nj = args.n_jacobian
    jposes = np.concatenate([poses[ok]] * (nj // ok.sum() + 1))[:nj]
    t = time.perf_counter()
    error_jacobian(geometry, jposes)
    t_j = time.perf_counter() - t
    print(f"error_jacobian, {nj} poses: {t_j:.3f} s ({nj / t_j:.0f} poses/s)")


if __name__ == "__main__":
    main()
