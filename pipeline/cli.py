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
