"""Make a measurement file from a simulated robot (the shipped example, tests, trying
``ucr3 calibrate`` without a laser tracker).

``python -m pipeline.io.simulate OUT.csv [--poses 60] [--seed 2011] [--eta 1.36]
[--position-noise 0.01] [--orientation-noise 1e-5]`` writes the measurement file
(:mod:`.measurements`) and, beside it, ``OUT.truth.json``: the true parameter
errors (mm, by name) and how the file was made, to judge a calibration against.
"""

import argparse
import json
import pathlib

import numpy as np

from .files import PathLike, write_text
from .measurements import write_measurements


def simulate_file(
    out: PathLike, n_poses: int = 60, seed: int = 2011, eta: float = 1.36, position_noise: float = 0.01, orientation_noise: float = 1e-5
) -> pathlib.Path:
    """A robot built to Table 1 tolerances (true errors uniform within them), measured at
    ``n_poses`` Sobol poses of the default workspace with normal noise (mm; per
    quaternion component); returns the path of the measurement file."""
    from ucr3core import Geometry, Workspace, simulate_measurements

    rng = np.random.default_rng(seed)
    err_rng, pose_rng, noise_rng = rng.spawn(3)
    nominal = Geometry.paper(eta)
    true = nominal.perturbed(nominal.tolerances * err_rng.uniform(-1.0, 1.0, 23))
    sample = Workspace().sample(nominal, n_poses, rng=pose_rng)
    measured, ok = simulate_measurements(true, sample.lengths, position_noise, orientation_noise, rng=noise_rng, guess=sample.poses)
    if not ok.all():
        raise RuntimeError(f"the simulated robot does not assemble at {int((~ok).sum())} of the {n_poses} poses: try another --seed")
    out = pathlib.Path(out)
    write_measurements(out, sample.lengths, measured)
    truth = {
        "true_errors_mm": {k: float(v) for k, v in true.errors_by_name().items()},
        "made_by": f"python -m pipeline.io.simulate {out.name} --poses {n_poses} --seed {seed} --eta {eta} "
        f"--position-noise {position_noise} --orientation-noise {orientation_noise}",
        "nominal": {"eta": eta},
        "position_noise_mm": position_noise,
        "orientation_noise": orientation_noise,
    }
    write_text(out.with_name(out.stem + ".truth.json"), json.dumps(truth, indent=2) + "\n")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m pipeline.io.simulate", description=__doc__.splitlines()[0])
    ap.add_argument("out", help="measurement file to write (.csv or .parquet)")
    ap.add_argument("--poses", type=int, default=60)
    ap.add_argument("--seed", type=int, default=2011)
    ap.add_argument("--eta", type=float, default=1.36)
    ap.add_argument("--position-noise", type=float, default=0.01, help="mm (default 0.01)")
    ap.add_argument("--orientation-noise", type=float, default=1e-5, help="per quaternion component (default 1e-5)")
    args = ap.parse_args(argv)
    path = simulate_file(args.out, args.poses, args.seed, args.eta, args.position_noise, args.orientation_noise)
    print(f"wrote {path} and {path.with_name(path.stem + '.truth.json')}")


if __name__ == "__main__":
    main()
