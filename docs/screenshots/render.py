"""Screenshots of the shipped campaigns' recordings in the rerun web viewer.

Runs the campaigns if their runs are missing (``ucr3 run``), serves each
recording with the web viewer that ships with rerun-sdk, bound to 127.0.0.1
only, and saves what headless Chromium (Debian's ``chromium`` package,
software WebGL) shows into ``docs/screenshots/``::

    apt-get install -y chromium          # once
    .venv/bin/python docs/screenshots/render.py [--logs logs] [--chromium /usr/bin/chromium]

One screenshot per run kind (tolerance, calibration, sensitivity) and one of
the comparison recording of ``ucr3 compare --campaign eta_scales --by geometry.eta``.
"""

import argparse
import contextlib
import os
import pathlib
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request

import pandas as pd

from pipeline.execution.runner import run_campaign
from pipeline.tracking.rerun_sink import rerun_executable
from pipeline.views.compare import compare

ROOT = pathlib.Path(__file__).resolve().parents[2]
OUT = pathlib.Path(__file__).resolve().parent
#: (screenshot, campaign, which run: {swept key: value})
SHOTS = [
    ("tolerance", "tolerance_sweep", {"param_geometry.eta": 1.36, "param_tolerances.scale": 1.0, "seed": 0}),
    ("calibration", "calibration_poses", {"param_calibration.n_poses": 20, "param_calibration.position_noise": 0.005, "seed": 0}),
    ("sensitivity", "eta_scales", {"param_geometry.eta": 1.36, "kind": "sensitivity"}),
]
#: Chromium flags for this machine: headless, no network beyond loopback, software rendering.
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync", "--hide-scrollbars"]


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_dir(logs, campaign, where):
    table = pd.read_parquet(logs / campaign / "results.parquet")
    for key, value in where.items():
        table = table[table[key] == value]
    if table.empty:
        raise SystemExit(f"no run of {campaign} with {where}")
    return logs / campaign / table["run_id"].iloc[0]


@contextlib.contextmanager
def web_viewer(rrd):
    """``rerun --web-viewer`` on loopback serving ``rrd``; yields the viewer's URL."""
    grpc, http = free_port(), free_port()
    proc = subprocess.Popen([rerun_executable(), "--web-viewer", "--bind", "127.0.0.1", "--port", str(grpc), "--web-viewer-port", str(http), str(rrd)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env={**os.environ, "CI": "1"})
    try:
        for _ in range(100):
            with contextlib.suppress(OSError):
                urllib.request.urlopen(f"http://127.0.0.1:{http}/", timeout=1)
                break
            time.sleep(0.1)
        yield f"http://127.0.0.1:{http}/?url=" + urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc}/proxy", safe="")
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def screenshot(chromium, url, path, size=(1600, 1000), wait_ms=30000, attempts=4):
    """Chromium's ``--screenshot`` after ``wait_ms`` of virtual time; the viewer's
    WebAssembly sometimes loads slower than that, so a frame that is still the
    loading screen (a nearly uniform picture, under 40 kB) is taken again, longer."""
    for attempt in range(attempts):
        with tempfile.TemporaryDirectory() as profile:
            subprocess.run([chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", f"--window-size={size[0]},{size[1]}",
                            f"--virtual-time-budget={wait_ms * (attempt + 1)}", f"--screenshot={path}", url], check=True, capture_output=True, timeout=300)
        if path.stat().st_size > 40_000:
            break
    print(f"wrote {path} ({path.stat().st_size} bytes, attempt {attempt + 1})")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", default=str(ROOT / "logs"), help="logs root (default: the repository's logs/)")
    parser.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium", help="Chromium executable")
    args = parser.parse_args(argv)
    if not pathlib.Path(args.chromium).exists():
        raise SystemExit(f"no Chromium at {args.chromium}: apt-get install -y chromium, or give --chromium PATH")
    logs = pathlib.Path(args.logs)
    for campaign in sorted({c for _, c, _ in SHOTS}):
        run_campaign(ROOT / "experiments" / f"{campaign}.toml", logs_root=logs, progress=False)
    for name, campaign, where in SHOTS:
        with web_viewer(run_dir(logs, campaign, where) / "run.rrd") as url:
            screenshot(args.chromium, url, OUT / f"rerun_{name}.png")
    comparison = compare(logs, campaign="eta_scales", by="geometry.eta")
    with web_viewer(comparison.folder / "runs.rrd") as url:
        screenshot(args.chromium, url, OUT / "rerun_comparison.png")
    shutil.copyfile(comparison.folder / "sensitivity_shares.png", OUT / "compare_eta_scales_shares.png")
    shutil.copyfile(comparison.folder / "tolerance_position_p95.png", OUT / "compare_eta_scales_position_p95.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
