"""The outlier rule (issue 40): over simulated robots (Table 1 tolerances) measured at 120 Sobol
poses with 0.01 mm and 1e-5 noise, with 1 % of the poses (at least one) moved by 2 to 5 mm in a
random direction, the pipeline's rule (``calibration.outlier_threshold``: ``drop_outliers``, the worst pose
dropped and the fit repeated) is run; it reports the share of outliers
named, the false drops, and the RMS position error on 512 fresh workspace poses against the
truth: with the rule, without it, and on the clean data.

``--frame tracker``: the same over simulated tracker files (``simulate_tracker_file``: 128 poses x 3
targets, 0.015 mm, 2 m and 30 degrees), 1 % of the 384 observations moved by 2 to 5 mm, the
tracker run's rule (``drop_outliers`` of the observations' distances in units of their sigma), and
also ``loss = "huber"`` without the rule; the fresh-pose error is the RMS distance of the target
points predicted at the 512 fresh poses from the true ones (true structure, registration, offsets).

Run from the repository root: ``python -m benchmarks.bench_outliers [--datasets 20] [--threshold 5] [--method lm] [--frame base|tracker]``
"""

import argparse
import pathlib
import time

import numpy as np

from benchmarks.bench_prediction import fresh_rms
from benchmarks.machine import machine_line
from pipeline.kinds.calibration_verdict import drop_outliers, position_residuals
from ucr3core import Geometry, Workspace, calibrate, simulate_measurements


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--datasets", type=int, default=20)
    ap.add_argument("--poses", type=int, default=120)
    ap.add_argument("--threshold", type=float, default=5.0)
    ap.add_argument("--method", default="lm")
    ap.add_argument("--frame", choices=("base", "tracker"), default="base")
    a = ap.parse_args(argv)
    print(machine_line())
    if a.frame == "tracker":
        return tracker(a)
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

        def residuals(r, kept, lengths=lengths, moved=moved):
            return position_residuals(r.geometry, lengths[kept], moved[kept])

        result, dropped = drop_outliers(fit, plain, len(lengths), residuals, a.threshold, minimum=4)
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


def _tracker_case(k: int, folder):
    """Simulated tracker dataset ``k``: ``(nominal, true geometry, true setup, lengths, pose and
    target indices, points, the start's setup)``."""
    import json

    from pipeline.io.measurements import read_tracker_measurements
    from pipeline.io.simulate import simulate_tracker_file
    from ucr3core import TrackerSetup, register_tracker, rotation_from_vector

    for seed in range(100 + k, 100000, 1000):  # a robot that assembles at every simulated pose
        try:
            path = simulate_tracker_file(folder / f"t{k}.csv", 128, seed=seed)
            break
        except RuntimeError:
            continue
    data = read_tracker_measurements(path)
    truth = json.loads(path.with_name(path.stem + ".truth.json").read_text())
    nominal = Geometry.paper(truth["nominal"]["eta"])
    true = nominal.replace(errors=np.array(list(truth["true_errors_mm"].values())))
    reg = truth["registration"]
    true_setup = TrackerSetup(
        rotation_from_vector(np.array(reg["rotation_vector_rad"])),
        np.array(reg["translation_mm"]),
        np.array([truth["true_offsets_mm"][t] for t in data.targets]),
        data.targets,
    )
    offsets = np.array([truth["nominal_offsets_mm"][t] for t in data.targets])
    start = register_tracker(nominal, TrackerSetup.identity(offsets, data.targets), data.lengths, data.pose_index, data.target_index, data.points)
    return nominal, true, true_setup, data, start


def _tracker_dataset(k: int, folder, a) -> tuple:
    """Dataset ``k`` of the ``--frame tracker`` benchmark: ``(outliers named, false drops, outliers,
    clean rows, {fit: fresh-pose error / the clean data's})``; ValueError where a fit leaves the mechanism."""
    from ucr3core import calibrate_tracker, predict_target_points

    nominal, true, true_setup, data, start = _tracker_case(k, folder)
    fresh = Workspace().sample(nominal, 512, rng=12345)
    truth = predict_target_points(true, fresh.lengths, true_setup, guess=fresh.poses)[0]
    rng = np.random.default_rng(300 + k)
    pi, ti, clean = data.pose_index, data.target_index, data.points
    bad = rng.choice(len(clean), max(1, round(0.01 * len(clean))), replace=False)
    moved = clean.copy()
    direction = rng.normal(size=(len(bad), 3))
    moved[bad] += direction / np.linalg.norm(direction, axis=1, keepdims=True) * rng.uniform(2.0, 5.0, (len(bad), 1))
    sigma = np.full(len(clean), 0.015)

    def fit(keep, points, loss="linear"):
        return calibrate_tracker(nominal, start, data.lengths, pi[keep], ti[keep], points[keep], sigma=sigma[keep], method=a.method, loss=loss)

    def residuals(cal, keep):
        predicted = predict_target_points(cal.geometry, data.lengths, cal.setup)[0][pi[keep], ti[keep]]
        return np.linalg.norm(moved[keep] - predicted, axis=1) / sigma[keep]

    def fresh_error(cal):
        got, _, ok = predict_target_points(cal.geometry, fresh.lengths, cal.setup, guess=fresh.poses)
        return float(np.sqrt(np.mean(np.sum((got[ok] - truth[ok]) ** 2, axis=-1))))

    everything = np.arange(len(clean))
    reference = fresh_error(fit(everything, clean))
    plain = fit(everything, moved)
    result, dropped = drop_outliers(lambda keep: fit(keep, moved), plain, len(clean), residuals, a.threshold, minimum=len(clean) // 2)
    robust = fit(everything, moved, "huber")
    ratios = {"rule": fresh_error(result) / reference, "huber": fresh_error(robust) / reference, "plain": fresh_error(plain) / reference}
    named = len(set(dropped) & set(bad.tolist()))
    return named, len(dropped) - named, len(bad), len(clean) - len(bad), ratios


def tracker(a) -> None:
    """The ``--frame tracker`` benchmark (module docstring)."""
    import tempfile

    named = total = false = clean_total = 0
    ratios: dict[str, list] = {"rule": [], "huber": [], "plain": []}
    failed: list[str] = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(a.datasets):
            try:
                n, f, t, c, r = _tracker_dataset(k, pathlib.Path(tmp), a)
            except ValueError as exc:  # a fit left the mechanism
                failed.append(f"dataset {k}: {exc}")
                continue
            named, false, total, clean_total = named + n, false + f, total + t, clean_total + c
            for name, v in r.items():
                ratios[name].append(v)
    shown = "; ".join(f"{name} median {np.median(r):.2f} (max {max(r):.2f})" for name, r in ratios.items())
    print(
        f"{a.datasets - len(failed)} of {a.datasets} tracker datasets of 128 poses x 3 targets, 1 % of the observations outliers (2-5 mm), "
        f"{a.method}, threshold {a.threshold:g}: outliers named {named}/{total} ({named / total:.0%}); false drops {false}/{clean_total} "
        f"({false / clean_total:.2%}); fresh-pose target-point RMS error / the clean data's: {shown} ({time.perf_counter() - t0:.0f} s)"
    )
    for line in failed:
        print(f"  not tabled: {line}")


if __name__ == "__main__":
    main()
