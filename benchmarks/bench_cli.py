"""How fast the command line answers (issue 41, item 3): the wall time of each read-only verb
in a fresh process (best of ``--repeat``), and its import profile (``python -X importtime``: the
slowest top-level imports and whether numba or scipy are among them).

The verbs run over a 1,000-run campaign (``--logs``, made the first time: 1,000 small tolerance
runs, a few minutes) and the main job's file: ``ucr3 --help``, ``status``, ``table``, ``show``,
``plan experiments/tolerance_sweep.toml``.

Run from the repository root: ``python -m benchmarks.bench_cli [--logs logs/bench_cli] [--repeat 5]``
"""

import argparse
import pathlib
import re
import subprocess
import sys
import time

from benchmarks.machine import machine_line

ROOT = pathlib.Path(__file__).resolve().parent.parent
CAMPAIGN = """
[experiment]
name = "k1000"
kind = "tolerance"
description = "1,000 small tolerance runs: the read-only verbs' benchmark"
[workspace]
n_poses = 16
[tolerance]
n_samples = 16
batch_size = 16
[sweep]
repeats = 1000
"""


def make_campaign(logs: pathlib.Path) -> None:
    if (logs / "k1000" / "results.parquet").exists():
        return
    logs.mkdir(parents=True, exist_ok=True)
    config = logs.parent / "k1000.toml"
    config.write_text(CAMPAIGN)
    subprocess.run([sys.executable, "-m", "pipeline", "run", str(config), "--logs", str(logs), "--quiet"], cwd=ROOT, check=True)


def timed(args: list, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "pipeline", *args], cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
        best = min(best, time.perf_counter() - t)
    return best


def import_profile(args: list) -> tuple[float, list, list]:
    """``(seconds of imports, the 4 slowest top-level imports, heavy packages imported)``."""
    err = subprocess.run([sys.executable, "-X", "importtime", "-m", "pipeline", *args], cwd=ROOT, capture_output=True, text=True).stderr
    rows = [m.groups() for m in re.finditer(r"import time:\s+(\d+) \|\s+(\d+) \|( *)(\S+)", err)]
    top = sorted(((int(cum), name) for _, cum, indent, name in rows if indent == " "), reverse=True)
    heavy = sorted({name.split(".")[0] for *_, name in rows} & {"numba", "scipy", "matplotlib", "rerun", "pandas", "numpy"})
    return sum(c for c, _ in top) / 1e6, [f"{name} {c / 1e6:.2f} s" for c, name in top[:4]], heavy


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", default=str(ROOT / "logs" / "bench_cli"), help="its logs root (default: logs/bench_cli; the campaign is made there once)")
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args(argv)
    print(machine_line())
    logs = pathlib.Path(a.logs)
    make_campaign(logs)
    run = sorted(p.name for p in (logs / "k1000").glob("k1000-*"))[0]
    verbs = {
        "--help": ["--help"],
        "status": ["status", "--logs", str(logs)],
        "table (1,000 runs)": ["table", "k1000", "--logs", str(logs)],
        "show RUN": ["show", run, "--logs", str(logs)],
        "plan tolerance_sweep": ["plan", str(ROOT / "experiments" / "tolerance_sweep.toml"), "--logs", str(logs)],
    }
    for name, args in verbs.items():
        wall = timed(args, a.repeat)
        imports, top, heavy = import_profile(args)
        loads = ", ".join(heavy) or "none of numpy, pandas, scipy, numba"
        print(f"{name:22s} {wall:5.2f} s (best of {a.repeat}); imports {imports:.2f} s: {', '.join(top)}; loads {loads}")


if __name__ == "__main__":
    main()
