"""The rerun sink: one ``RecordingStream`` per run (never the global one)
saved to an ``.rrd`` with a default blueprint, and the rerun CLI
(``rerun rrd verify``, ``rerun rrd compare``) and reader used to check them.

The batcher never flushes on its own clock (``ChunkBatcherConfig.NEVER``):
chunks are cut only at the sink's own flushes, every ``FLUSH_EVERY``
iterations, so they do not depend on how fast the run went and two runs of one
config give recordings that ``rerun rrd compare`` finds equal. (The ``.rrd``
bytes still differ: rerun gives every chunk and row a fresh id.)
"""

import os
import pathlib
import re
import shutil
import subprocess
import sys

import numpy as np

from . import foxglove
from .sink import T0_NS, FileSink

RRD_NAME = "run.rrd"


class RerunSink(FileSink):
    """One ``RecordingStream`` per run (never the global one), saved to an ``.rrd``."""

    def __init__(self, path, run_id, name, params, kind):
        import rerun as rr

        self.rr = rr
        os.close(self._open_tmp(path))
        self.rec = rr.RecordingStream("ucr3", recording_id=run_id, send_properties=False, batcher_config=rr.ChunkBatcherConfig.NEVER())
        self.rec.set_log_time_enabled(False)
        self.rec.set_log_tick_enabled(False)
        self.rec.save(self._tmp, default_blueprint=blueprint(kind))
        # name and start time in one chunk (send_recording_name and
        # send_recording_start_time_nanos make two, flushed in either order)
        self.rec.log("/__properties", rr.archetypes.RecordingInfo(start_time=T0_NS, name=name), static=True)
        if params:
            self.rec.send_property("parameters", rr.AnyValues(**{re.sub(r"\W", "_", k): v for k, v in params.items()}))
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    def time(self, i):
        self.rec.set_time("iteration", sequence=int(i))

    def scalars(self, prefix, values):
        for k, v in values.items():
            if isinstance(v, (bool, np.bool_)) or v is None:
                continue
            if isinstance(v, (int, float, np.integer, np.floating)) and np.isfinite(v):
                self.rec.log(f"{prefix}/{k}", self.rr.Scalars([float(v)]))

    def bars(self, path, values):
        self.rec.log(path, self.rr.BarChart(np.asarray(values, dtype=float)))

    def text(self, message):
        self.rec.log("log", self.rr.TextLog(message))

    def manipulator(self, geometry, pose):
        rr = self.rr
        A, a, origin, E = foxglove.manipulator_points(geometry, pose)
        self.rec.log("world/base", rr.LineStrips3D([np.vstack([A, A[:1]])], colors=[[90, 90, 100]]), rr.Points3D(A, radii=4.0))
        self.rec.log("world/platform", rr.Transform3D(translation=origin, quaternion=rr.Quaternion(xyzw=foxglove.xyzw(pose[3:]))))
        pj = geometry.platform_joints
        self.rec.log("world/platform/joints", rr.Points3D(pj, radii=3.0, colors=[[40, 115, 215]]))
        self.rec.log("world/platform/triangle", rr.LineStrips3D([np.vstack([pj, pj[:1]])], colors=[[40, 115, 215]]))
        self.rec.log("world/limbs", rr.LineStrips3D([[A[i], a[i]] for i in range(3)], colors=[[240, 140, 25]]))
        self.rec.log("world/end_effector", rr.Points3D([E], radii=4.0, colors=[[215, 40, 40]]), rr.LineStrips3D([[origin, E]], colors=[[215, 40, 40]]))

    def _flush(self):
        self.rec.flush()

    def _close(self):
        try:
            self.rec.flush()
        finally:
            self.rec.disconnect()


def blueprint(kind):
    """The default viewer layout: the manipulator in 3D, the time series, the bar chart, the log."""
    import rerun.blueprint as rrb

    side = [rrb.TimeSeriesView(origin="metrics", name="metrics")]
    if kind == "calibration":
        side.append(rrb.TimeSeriesView(origin="parameters", name="parameter errors"))
    side.append(rrb.BarChartView(origin="sensitivity", name="sensitivity percentages"))
    side.append(rrb.TextLogView(origin="log", name="log"))
    return rrb.Blueprint(rrb.Horizontal(rrb.Spatial3DView(origin="world", name="manipulator"), rrb.Vertical(*side), column_shares=[3, 2]), collapse_panels=True)


def rerun_executable():
    """The ``rerun`` command that ships with the SDK (beside this Python), or on PATH."""
    here = pathlib.Path(sys.executable).parent / "rerun"
    return str(here) if here.exists() else shutil.which("rerun")


def rerun_cli(*args, timeout=120):
    """Run the rerun CLI (analytics off); returns the CompletedProcess."""
    exe = rerun_executable()
    if not exe:
        raise RuntimeError("the 'rerun' command of rerun-sdk was not found (pip install rerun-sdk)")
    env = {**os.environ, "CI": "1"}  # the rerun CLI sends no analytics on CI
    return subprocess.run([exe, *args], capture_output=True, text=True, timeout=timeout, env=env)


def rrd_verify(path):
    r = rerun_cli("rrd", "verify", str(path))
    return r.returncode == 0


def rrd_compare(a, b, unordered=False):
    """``rerun rrd compare [--unordered] A B``: ``(equal, what rerun printed)``.
    ``unordered`` ignores the order of the chunks, for recordings written by
    other tools whose batcher cut them on a timer."""
    r = rerun_cli("rrd", "compare", *(["--unordered"] if unordered else []), str(a), str(b))
    return r.returncode == 0, (r.stdout + r.stderr).strip()


def read_rrd_scalars(path):
    """``{entity path: (iterations, values)}`` of the scalar series of an ``.rrd`` (``RrdReader``)."""
    import rerun.chunk as rc

    out = {}
    for chunk in rc.RrdReader(str(path)).store().stream():
        batch = chunk.to_record_batch().to_pydict()
        col = next((k for k in batch if k.endswith("Scalars:scalars")), None)
        if col is None or "iteration" not in batch:
            continue
        it, vals = out.setdefault(chunk.entity_path, ([], []))
        it.extend(batch["iteration"])
        vals.extend(v[0] if isinstance(v, list) else v for v in batch[col])
    return {k: (np.array(i), np.array(v)) for k, (i, v) in out.items()}
