"""Resolution of the per-pose percentiles: the width of a histogram bin
relative to the p95 position error it resolves, at every pose of a study, with one range
for all poses (12 x the largest linear standard deviation over the workspace, as before)
and with each pose's own range (12 x its own linear standard deviation, now).

Run from the repository root: ``python -m benchmarks.bench_quantiles [--eta 1.0] [--poses 256] [--samples 500]``
"""

import argparse

import numpy as np

from benchmarks.machine import machine_line
from ucr3core import Geometry, Workspace, tolerance_study
from ucr3core.uncertainty.stats import N_BINS


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--eta", type=float, default=1.0)
    ap.add_argument("--poses", type=int, default=256)
    ap.add_argument("--samples", type=int, default=500)
    args = ap.parse_args(argv)
    print(machine_line())
    g = Geometry(eta=args.eta)
    sample = Workspace().sample(g, args.poses, rng=0)
    study = tolerance_study(g, sample.lengths, args.samples, rng=1, nominal_poses=sample.poses, sobol_samples=0)
    p95 = np.asarray(study.position_error.per_pose["p95"])
    upper = study.position_quantiles.edges_hi  # each pose's range, mm
    ok = np.isfinite(p95) & (p95 > 0)
    one_range = upper.max() / N_BINS / p95[ok]
    own_range = upper[ok] / N_BINS / p95[ok]
    print(f"eta {args.eta}, {ok.sum()} poses x {args.samples} samples; per-pose p95 from {p95[ok].min():.3f} to {p95[ok].max():.3f} mm; {N_BINS} bins")
    print(f"  bin / p95, one range for all poses : largest {100 * one_range.max():.3f} %, median {100 * np.median(one_range):.3f} %")
    print(f"  bin / p95, each pose's own range   : largest {100 * own_range.max():.3f} %, median {100 * np.median(own_range):.3f} %")
    print(f"  finer by {one_range.max() / own_range.max():.1f} x at the coarsest pose")
    ws_p95 = study.position_error.workspace["p95"]
    ws_bin = study.position_workspace.upper / N_BINS
    print(f"  workspace p95 {ws_p95:.4f} mm, its bin {ws_bin:.4f} mm ({100 * ws_bin / ws_p95:.3f} %)")


if __name__ == "__main__":
    main()
