"""Screenshots of the shipped campaigns' recordings in the rerun web viewer.

Runs the campaigns if their runs are missing (``ucr3 run``), serves each
recording with the web viewer that ships with rerun-sdk, bound to 127.0.0.1
only, and saves what headless Chromium (Debian's ``chromium`` package,
software WebGL, driven by Playwright so that the script waits until the
viewer has drawn) shows into ``docs/screenshots/``::

    apt-get install -y chromium && .venv/bin/pip install playwright    # once
    .venv/bin/python docs/screenshots/render.py [--logs logs] [--out docs/screenshots] [--chromium /usr/bin/chromium]

One screenshot per run kind (tolerance, calibration, sensitivity) and one of
the comparison recording of ``ucr3 compare --campaign eta_scales --by geometry.eta``;
the comparison's figures that the README shows, and the design costs of
``ucr3 compare --campaign tolerance_design --by geometry.eta --metric cost``.

Before a recording is shown, every view of its blueprint must have data in it
(:func:`pipeline.tracking.rrd.views_without_data`: otherwise the viewer
would say "No data available" there, and the script stops naming the views);
then the screenshot waits until the viewer has drawn and two screenshots
``STABLE_S`` apart are the same (the recording has streamed in: a half-loaded
view changes as it fills).
"""

import argparse
import contextlib
import os
import pathlib
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.parse
import urllib.request

import pandas as pd

from pipeline.execution.runner import run_campaign
from pipeline.tracking.rrd import rerun_executable, views_without_data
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
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
]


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


#: Seconds between two screenshots that must be the same for the viewer to count as drawn.
STABLE_S = 8.0


def settle_time(rrd):
    """Seconds to let a recording stream into the software-rendered viewer: 10 s and 60 s per MB
    (the comparison recording of eta_scales, 5.3 MB, had shown only its first runs after 200 s)."""
    return 10.0 + 60.0 * pathlib.Path(rrd).stat().st_size / 1e6


@contextlib.contextmanager
def web_viewer(rrd):
    """``rerun --web-viewer`` on loopback serving ``rrd``; yields the viewer's URL."""
    grpc, http = free_port(), free_port()
    proc = subprocess.Popen(
        [rerun_executable(), "--web-viewer", "--bind", "127.0.0.1", "--port", str(grpc), "--web-viewer-port", str(http), str(rrd)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "CI": "1"},
        start_new_session=True,
    )
    try:
        for _ in range(100):
            with contextlib.suppress(OSError):
                urllib.request.urlopen(f"http://127.0.0.1:{http}/", timeout=1)
                break
            time.sleep(0.1)
        yield f"http://127.0.0.1:{http}/?url=" + urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc}/proxy", safe="")
    finally:  # the whole group: the ``rerun`` wrapper and the viewer binary it starts
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=10)


def screenshot(chromium, url, path, size=(1600, 1000), settle_s=12.0, timeout_s=1800.0):
    """Open ``url`` in headless Chromium (driven by Playwright, with the system's
    browser: nothing is downloaded), wait until the viewer has drawn its canvas,
    for ``settle_s`` more, then until two screenshots ``STABLE_S`` apart are the same
    (the recording has streamed in), and save the page. Raises when it never settles."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_FLAGS[1:])
        try:
            page = browser.new_page(viewport={"width": size[0], "height": size[1]})
            page.goto(url, timeout=timeout_s * 1000)
            page.wait_for_selector("canvas", state="visible", timeout=timeout_s * 1000)
            page.wait_for_function("() => !document.body.innerText.includes('Loading')", timeout=timeout_s * 1000)
            page.wait_for_timeout(settle_s * 1000)  # the recording streams in and the views lay out
            # then until the picture stops changing: a large recording streams in for minutes on a
            # software rasterizer (the viewer draws on a canvas, so the page has no text to wait for)
            deadline = time.monotonic() + timeout_s
            shot = page.screenshot()
            while time.monotonic() < deadline:
                page.wait_for_timeout(STABLE_S * 1000)
                again = page.screenshot()
                if again == shot:
                    break
                shot = again
            else:
                raise RuntimeError(f"the viewer was still drawing {path.name} after {timeout_s:.0f} s")
            path.write_bytes(shot)
        finally:
            browser.close()
    print(f"wrote {path} ({path.stat().st_size} bytes)")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", default=str(ROOT / "logs"), help="logs root (default: the repository's logs/)")
    parser.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium", help="Chromium executable")
    parser.add_argument("--out", default=str(OUT), help="folder of the screenshots (default: docs/screenshots/, replaced)")
    args = parser.parse_args(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if not pathlib.Path(args.chromium).exists():
        raise SystemExit(f"no Chromium at {args.chromium}: apt-get install -y chromium, or give --chromium PATH")
    logs = pathlib.Path(args.logs)
    for campaign in sorted({c for _, c, _ in SHOTS}):
        run_campaign(ROOT / "experiments" / f"{campaign}.toml", logs_root=logs, progress=False)
    recordings = [(name, run_dir(logs, campaign, where) / "run.rrd") for name, campaign, where in SHOTS]
    comparison = compare(logs, campaign="eta_scales", by="geometry.eta")
    recordings.append(("comparison", comparison.folder / "runs.rrd"))
    for name, rrd in recordings:
        empty = views_without_data(rrd)  # the viewer would show "No data available" in these, however long it is given
        if empty:
            raise SystemExit(f"{rrd}: {len(empty)} view(s) of its blueprint have no data: {', '.join(empty)}")
        with web_viewer(rrd) as url:
            screenshot(args.chromium, url, out / f"rerun_{name}.png", settle_s=settle_time(rrd))
    for figure in ("sensitivity_percentages", "tolerance_position_p95", "tolerance_tradeoff"):
        shutil.copyfile(comparison.folder / f"{figure}.png", out / f"compare_eta_scales_{figure.split('_', 1)[1]}.png")
    run_campaign(ROOT / "experiments" / "tolerance_design.toml", logs_root=logs, progress=False)  # the README's design figure
    designs = compare(logs, campaign="tolerance_design", by="geometry.eta", metric="cost")
    shutil.copyfile(designs.folder / "design_costs.png", out / "compare_tolerance_design_costs.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
