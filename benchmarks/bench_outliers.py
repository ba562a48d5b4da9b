"""The outlier rule (issue 40): over simulated robots (Table 1 tolerances) measured at 120 Sobol
poses with 0.01 mm and 1e-5 noise, with 1 % of the poses (at least one) moved by 2 to 5 mm in a
random direction, the pipeline's rule (``calibration.outlier_threshold``: ``drop_outliers``, the worst pose
dropped and the fit repeated) is run; it reports the share of outliers
named, the false drops, and the RMS position error on 512 fresh workspace poses against the
truth: with the rule, without it, and on the clean data.

Run from the repository root: ``python -m benchmarks.bench_outliers [--datasets 20] [--threshold 5] [--method lm]``
"""

import argparse
import time

import numpy as np

from benchmarks.bench_prediction import fresh_rms
from benchmarks.machine import machine_line
from pipeline.kinds.calibration_verdict import drop_outliers
from ucr3core import Geometry, Workspace, calibrate, simulate_measurements


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--datasets", type=int, default=20)
    ap.add_argument("--poses", type=int, default=120)
    ap.add_argument("--threshold", type=float, default=5.0)
    ap.add_argument("--method", default="lm")
    a = ap.parse_args(argv)
    print(machine_line())
    nominal = Geometry.paper(1.36)
    fresh = Workspace().sample(nominal, 512, rng=12345)
    named = total = false = clean_total = 0
    ratios_rule, ratios_plain = [], []
    t0 = time.perf_counter()
    for k in range(a.datasets):
        rng = np.random.default_rng(100 + k)
        true = nominal.perturbed(nominal.tolerances * rng.uniform(-1, 1, 23))
        s = Workspace().sample(nominal, a.poses, rng=200 + k)
        measured, ok = simulate_measurements(true, s.lengths, 0.01, 1e-5, rng=rng, guess=s.poses)
        lengths, clean = s.lengths[ok], measured[ok]
        bad = rng.choice(len(clean), max(1, round(0.01 * len(clean))), replace=False)
        moved = clean.copy()
        direction = rng.normal(size=(len(bad), 3))
        moved[bad, :3] += direction / np.linalg.norm(direction, axis=1, keepdims=True) * rng.uniform(2.0, 5.0, (len(bad), 1))
        reference = fresh_rms(calibrate(nominal, lengths, clean, method=a.method), true, fresh)
        plain = calibrate(nominal, lengths, moved, method=a.method)

        def fit(keep, lengths=lengths, moved=moved):
            return calibrate(nominal, lengths[keep], moved[keep], method=a.method)

        result, dropped = drop_outliers(fit, plain, lengths, moved, a.threshold, minimum=4)
        named += len(set(dropped) & set(bad.tolist()))
        false += len(set(dropped) - set(bad.tolist()))
        total += len(bad)
        clean_total += len(lengths) - len(bad)
        ratios_rule.append(fresh_rms(result, true, fresh) / reference)
        ratios_plain.append(fresh_rms(plain, true, fresh) / reference)
    print(
        f"{a.datasets} datasets of {a.poses} poses, 1 % outliers (2-5 mm), {a.method}, threshold {a.threshold:g}: outliers named "
        f"{named}/{total} ({named / total:.0%}); false drops {false}/{clean_total} ({false / clean_total:.2%}); fresh-pose RMS error / the "
        f"clean data's: with the rule median {np.median(ratios_rule):.2f} (max {max(ratios_rule):.2f}), without {np.median(ratios_plain):.2f} "
        f"(max {max(ratios_plain):.2f}) ({time.perf_counter() - t0:.0f} s)"
    )


if __name__ == "__main__":
    main()
