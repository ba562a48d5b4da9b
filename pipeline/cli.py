"""The ``ucr3`` command: parses arguments, calls one pipeline function, prints the result.

Exit status: 0 on success, 1 when runs failed, 2 on bad input.
"""

import argparse
import sys

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def _paper(args):
    from .paper import run_paper

    result = run_paper(args.out, n_poses=args.n_poses, seed=args.seed)
    for claim in result.claims:
        print(f"[{claim.verdict}] {claim.text}")
    print("wrote:")
    for path in result.files:
        print(f"  {path}")
    return EXIT_OK


def _calibrate(args):
    from ucr3core import PARAM_NAMES

    from .calibrate import calibrate_file

    result, out = calibrate_file(
        args.measurements, out=args.out, method=args.method, holdout=args.holdout, seed=args.seed,
        geometry=args.geometry, eta=args.eta,
    )
    print(f"method {result.method}: {'converged' if result.converged else 'NOT converged'} ({result.message}), "
          f"{result.n_iterations} iterations, rank {result.rank} of 23, {result.n_poses} poses fitted")
    for note in result.notes:
        print(f"note: {note}")
    print(f"fit: RMS position {result.fit.rms_position:.4g} mm, RMS orientation {result.fit.rms_orientation:.4g} deg")
    if result.validation:
        b, a = result.validation["before"], result.validation["after"]
        print(f"held-out ({a.n_poses} poses): RMS position {b.rms_position:.4g} -> {a.rms_position:.4g} mm, "
              f"max {b.max_position:.4g} -> {a.max_position:.4g} mm; RMS orientation {b.rms_orientation:.4g} -> "
              f"{a.rms_orientation:.4g} deg")
    else:
        print("held-out: none (fewer than 10 poses, or --holdout 0)")
    print(f"{'parameter':>9} {'identified/mm':>14} {'std err/mm':>11}")
    for name, v, se in zip(PARAM_NAMES, result.dE, result.standard_errors):
        print(f"{name:>9} {v:+14.5f} {se:11.5f}")
    print(f"wrote {out}")
    return EXIT_OK if result.converged else EXIT_FAILED


def build_parser():
    parser = argparse.ArgumentParser(prog="ucr3", description="Tolerance analysis and calibration of a 3-UCR parallel manipulator.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = sub.add_parser(
        "paper",
        help="reproduce the paper's tables and figures into OUT/paper-reproduction.md",
        description="Recompute Table 2, Fig. 3 and Fig. 4 of the paper, check its claims, and write "
        "OUT/paper-reproduction.md with the figures (PNG + CSV) under OUT/figures.",
    )
    p.add_argument("--out", default="docs", help="output folder (default: docs)")
    p.add_argument("--n-poses", type=int, default=4096, help="workspace poses for Fig. 3 (default: 4096)")
    p.add_argument("--seed", type=int, default=0, help="seed of the Sobol workspace sample (default: 0)")
    p.set_defaults(func=_paper)
    c = sub.add_parser(
        "calibrate",
        help="calibrate from a measurement file and write the calibrated geometry",
        description="Identify the 23 parameter errors from a CSV or Parquet file with columns r1, r2, r3 "
        "(commanded lengths, mm), x_E, y_E, z_E (mm) and q0, q1, q2, q3 (unit quaternion); hold out a "
        "fraction of the poses for validation; write the calibrated geometry as JSON.",
    )
    c.add_argument("measurements", help="measurement file (.csv or .parquet)")
    c.add_argument("--out", help="geometry file to write (default: <measurements>.geometry.json)")
    c.add_argument("--method", choices=("paper", "lm", "map"), default="lm", help="solver (default: lm)")
    c.add_argument("--holdout", type=float, default=0.2, help="fraction of poses held out for validation (default: 0.2)")
    c.add_argument("--seed", type=int, default=0, help="seed of the hold-out split (default: 0)")
    c.add_argument("--geometry", help="start geometry file (default: the nominal design)")
    c.add_argument("--eta", type=float, default=None, help="structure scale of the nominal start (default: 1.36)")
    c.set_defaults(func=_calibrate)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as exc:
        print(f"ucr3 {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
