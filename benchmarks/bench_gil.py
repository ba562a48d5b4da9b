"""How long a tolerance study keeps Python's lock: a thread that ticks every
20 ms runs beside one study of 20,000 samples x 400 poses in one batch; the longest gap between
its ticks is the longest a worker's watchdog thread could be kept waiting inside the kernels.

Run from the repository root: ``python -m benchmarks.bench_gil``.
"""

import threading
import time

import numpy as np

from benchmarks.machine import machine_line
from ucr3core import Geometry, Workspace, ensure_compiled, tolerance_study

TICK_S = 0.02


def main():
    ensure_compiled()
    geometry = Geometry.paper(1.36)
    sample = Workspace().sample(geometry, 400, rng=np.random.default_rng(0))
    ticks, stop = [], threading.Event()

    def tick():
        while not stop.is_set():
            ticks.append(time.perf_counter())
            time.sleep(TICK_S)

    thread = threading.Thread(target=tick, daemon=True)
    thread.start()
    t0 = time.perf_counter()
    tolerance_study(geometry, sample.lengths, 20000, batch_size=20000, rng=np.random.default_rng(1), nominal_poses=sample.poses, sobol_samples=0)
    seconds = time.perf_counter() - t0
    stop.set()
    thread.join()
    inside = np.array([t for t in ticks if t0 <= t <= t0 + seconds])
    gap = float(np.diff(np.r_[t0, inside, t0 + seconds]).max())
    print(machine_line())
    ticks_ms = f"{TICK_S * 1000:.0f} ms"
    print(f"study of 20000 samples x 400 poses in one batch: {seconds:.1f} s; longest gap between {ticks_ms} ticks of a thread beside it: {gap:.2f} s")


if __name__ == "__main__":
    main()
