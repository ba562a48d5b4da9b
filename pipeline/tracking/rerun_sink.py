"""The rerun sink: one ``RecordingStream`` per run (never the global one) saved to an ``.rrd``
with a default blueprint (:mod:`.blueprints`), and the handling of a writer that fails (a full
disk). The comparison recording is :mod:`.rerun_merge`'s; reading recordings back, and the
rerun CLI that checks them, :mod:`.rrd`'s.

The batcher never flushes on its own clock (``ChunkBatcherConfig.NEVER``):
chunks are cut only at the sink's own flushes, every ``FLUSH_EVERY``
iterations, so they do not depend on how fast the run went and two runs of one
config give recordings that ``rerun rrd compare`` finds equal. (The ``.rrd``
bytes still differ: rerun gives every chunk and row a fresh id.)
"""

import atexit
import errno
import os
import pathlib
import re
import shutil
import sys
import time

import numpy as np

from . import foxglove
from .foxglove import M_PER_MM
from .sink import T0_NS, FileSink

RRD_NAME = "run.rrd"
#: Seconds a flush of a recording may take (a local file: milliseconds) before its writer is
#: taken for dead.
FLUSH_TIMEOUT_S = 10.0
#: Seconds between two looks at the file's disk while a flush waits.
FLUSH_STEP_S = 0.5
#: Free bytes below which a failed write is put down to a full disk.
FULL_DISK_BYTES = 1024**2
#: Recording streams whose file writer died (see :func:`leave_rerun_behind`).
ABANDONED: list = []


def leave_rerun_behind(rec):
    """Keep ``rec``, whose file writer died, referenced until the process ends, and have the
    process end without rerun's exit hook: deleting the stream, disconnecting it or rerun's
    hook would each wait for the dead writer forever (rerun 0.41). An exit hook registered
    after rerun's runs before it and ends the process (exit status 1) once the streams are
    flushed; worker processes end with ``os._exit`` anyway."""
    if not ABANDONED:
        atexit.register(_exit_now)
    ABANDONED.append(rec)


def abandoned(rec):
    """Whether ``rec``'s file writer died (:func:`leave_rerun_behind`)."""
    return any(r is rec for r in ABANDONED)


def flush_or_raise(rec, path):
    """Flush ``rec`` to its file ``path`` within FLUSH_TIMEOUT_S, or raise an ``OSError`` naming
    the file. rerun's file writer stops at the first failed write (a full disk) and logs why,
    but its flush and its disconnect then wait for it forever (rerun 0.41), and so does the
    interpreter at exit: the stream is left behind (:func:`leave_rerun_behind`), and a later
    flush of it raises at once instead of waiting out the timeout again. The flush waits in
    steps of FLUSH_STEP_S and gives up early when the file's disk is full (a dead writer)."""
    if abandoned(rec):
        raise OSError(errno.EIO, "rerun could not write the recording (its writer stopped at an earlier failed write)", str(path))
    deadline = time.monotonic() + FLUSH_TIMEOUT_S
    while True:
        try:
            rec.flush(timeout_sec=max(0.0, min(FLUSH_STEP_S, deadline - time.monotonic())))
            return
        except RuntimeError as exc:
            if time.monotonic() >= deadline or _disk_full(path):
                leave_rerun_behind(rec)
                raise write_error(path, exc) from exc


def disconnect(rec):
    """``rec.disconnect()``, unless its writer died (that would wait forever)."""
    if not abandoned(rec):
        rec.disconnect()


def _disk_full(path):
    return shutil.disk_usage(pathlib.Path(path).parent).free < FULL_DISK_BYTES


def refuse_full_disk(path):
    """ENOSPC naming ``path`` when its disk is full: rerun's ``save`` of a new recording there can
    wait without end (rerun 0.47), so a recording is not opened on it."""
    if _disk_full(path):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))


def write_error(path, exc):
    """The ``OSError`` naming ``path`` for rerun's ``RuntimeError`` ``exc`` of a failed write:
    ENOSPC when the disk is full (rerun's message does not say so), else EIO with rerun's words."""
    full = _disk_full(path)
    return OSError(errno.ENOSPC if full else errno.EIO, "No space left on device" if full else f"rerun could not write the recording ({exc})", str(path))


def _exit_now():
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(1)


class RerunSink(FileSink):
    """One ``RecordingStream`` per run (never the global one), saved to an ``.rrd``
    with ``blueprint`` as its default layout (:func:`run_blueprint`); with ``live`` (a
    ``rerun+http://`` URL) the same stream also goes to a viewer."""

    def __init__(self, path, run_id, name, params, blueprint, live=None):
        import rerun as rr

        self.rr = rr
        os.close(self._open_tmp(path))
        refuse_full_disk(self._tmp)
        self.rec = rr.RecordingStream("ucr3", recording_id=run_id, send_properties=False, batcher_config=rr.ChunkBatcherConfig.NEVER())
        self.rec.set_log_time_enabled(False)
        self.rec.set_log_tick_enabled(False)
        try:
            if live:
                self.rec.set_sinks(rr.FileSink(self._tmp), rr.GrpcSink(live), default_blueprint=blueprint)
            else:
                self.rec.save(self._tmp, default_blueprint=blueprint)
        except RuntimeError as exc:  # rerun's words for a failed write
            raise write_error(self._tmp, exc) from exc
        # name and start time in one chunk (send_recording_name and
        # send_recording_start_time_nanos make two, flushed in either order)
        self.rec.log("/__properties", rr.archetypes.RecordingInfo(start_time=T0_NS, name=name), static=True)
        if params:
            self.rec.send_property("parameters", rr.AnyValues(**{re.sub(r"\W", "_", k): v for k, v in params.items()}))
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._iteration = 0
        self._series: dict = {}  # path: ([iteration, ...], [value, ...]) since the last flush

    def time(self, i):
        self._iteration = int(i)
        self.rec.set_time("iteration", sequence=self._iteration)

    def scalar(self, path, value, name=None, color=None, width=None):
        """One value of the series at ``path``, at the current iteration. Its legend ``name``
        (with unit) is logged once, static; the values wait for the sink's next flush and go
        out as one column per series (``send_columns``: a ``log`` call per value cost some
        0.1 ms, most of a long calibration's logging), after the legends, so that a static
        and a temporal chunk of one entity never share a flush (they would come out in either
        order, and the recordings of two runs would differ)."""
        if path not in self._series:
            self._series[path] = ([], [])
            self.rec.log(path, self.rr.SeriesLines(names=name or path.rsplit("/", 1)[-1], colors=color, widths=width), static=True)
        iterations, values = self._series[path]
        iterations.append(self._iteration)
        values.append(float(value))

    def bars(self, name, bars, colors=None):
        """The bar chart ``bars`` (a :class:`~.view.Bars`): one entity ``bars/<name>/<bar name>``
        per bar (a tooltip names it), at abscissa 0, 1, ..., and its table of numbered names and
        values at ``tables/<name>`` (the two views of :func:`bar_views`)."""
        for k, (bar, value) in enumerate(zip(bars.names, bars.values)):
            color = None if colors is None else colors[k]
            self.rec.log(f"bars/{name}/{bar}", self.rr.BarChart([float(value)], abscissa=[k], color=color))
        self.document(f"tables/{name}", bars.table())

    def text(self, message):
        self.rec.log("log", self.rr.TextLog(message))

    def document(self, path, markdown, static=False):
        self.rec.log(path, self.rr.TextDocument(markdown, media_type=self.rr.MediaType.MARKDOWN), static=static)

    def points(self, path, positions_mm, colors, radius_mm=2.5, labels=None):
        self.rec.log(path, self.rr.Points3D(np.asarray(positions_mm) * M_PER_MM, colors=colors, radii=radius_mm * M_PER_MM, labels=labels))

    def colorbar(self, path, lo, hi, unit):
        """The colour scale of the points: a gradient image with its ends and middle labelled."""
        from .view import colormap

        rgba, _, _ = colormap(np.linspace(lo, hi, 256), lo, hi)
        pad = 40  # dark margins and a dark band below, room for the labels
        image = np.full((56, 256 + 2 * pad, 3), 25, dtype=np.uint8)
        image[:24, pad : pad + 256] = (255 * rgba[None, :, :3]).round().astype(np.uint8)
        self.rec.log(f"{path}/gradient", self.rr.Image(image))
        ticks = [(pad + 0.5, lo), (pad + 128.0, 0.5 * (lo + hi)), (pad + 255.5, hi)]
        self.rec.log(
            f"{path}/ticks",
            self.rr.Points2D(
                [[x, 27.0] for x, _ in ticks], labels=[f"{v:.3g} {unit}" for _, v in ticks], radii=1.0, colors=[[235, 235, 235]], show_labels=True
            ),
        )

    def arrows(self, path, origins_mm, vectors_mm, colors, labels=None):
        """Arrows from ``origins_mm`` (K, 3) along ``vectors_mm`` (K, 3), mm, labelled."""
        rr = self.rr
        self.rec.log(path, rr.Arrows3D(origins=np.asarray(origins_mm) * M_PER_MM, vectors=np.asarray(vectors_mm) * M_PER_MM, colors=colors, labels=labels))

    def ellipsoids(self, path, centers_mm, half_mm, quats_xyzw):
        rr = self.rr
        self.rec.log(
            path,
            rr.Ellipsoids3D(
                centers=centers_mm * M_PER_MM,
                half_sizes=half_mm * M_PER_MM,
                quaternions=[rr.Quaternion(xyzw=q) for q in quats_xyzw],
                colors=[[230, 30, 160]],
                fill_mode=rr.components.FillMode.Solid,
            ),
            static=True,
        )

    def manipulator(self, path, geometry, pose, platform_color=(40, 115, 215), static=True):
        """The manipulator at ``pose`` (mm in, metres out) under ``path``."""
        rr = self.rr
        A, a, origin, E = (x * M_PER_MM for x in foxglove.manipulator_points(geometry, pose))
        log = lambda p, *arch: self.rec.log(f"{path}/{p}", *arch, static=static)
        log(
            "base",
            rr.LineStrips3D([np.vstack([A, A[:1]])], colors=[[90, 90, 100]], radii=1.5 * M_PER_MM),
            rr.Points3D(A, radii=4.0 * M_PER_MM, colors=[[90, 90, 100]]),
        )
        log("platform", rr.Transform3D(translation=origin, quaternion=rr.Quaternion(xyzw=foxglove.xyzw(np.asarray(pose)[3:]))))
        pj = geometry.platform_joints * M_PER_MM
        log("platform/joints", rr.Points3D(pj, radii=3.0 * M_PER_MM, colors=[platform_color]))
        log("platform/triangle", rr.LineStrips3D([np.vstack([pj, pj[:1]])], colors=[platform_color], radii=1.5 * M_PER_MM))
        log("limbs", rr.LineStrips3D([[A[i], a[i]] for i in range(3)], colors=[[240, 140, 25]], radii=2.0 * M_PER_MM))
        log(
            "end_effector",
            rr.Points3D([E], radii=4.0 * M_PER_MM, colors=[[215, 40, 40]]),
            rr.LineStrips3D([[origin, E]], colors=[[215, 40, 40]], radii=1.0 * M_PER_MM),
        )

    def _flush(self):
        """Everything logged so far, then the series' values since the last flush, one column
        each, in the order the series were first logged."""
        self._flush_or_raise()
        rr, sent = self.rr, False
        for path, (iterations, values) in self._series.items():
            if iterations:
                rr.send_columns(path, indexes=[rr.TimeColumn("iteration", sequence=iterations)], columns=rr.Scalars.columns(scalars=values), recording=self.rec)
                iterations.clear()
                values.clear()
                sent = True
        if sent:
            self._flush_or_raise()

    def _close(self):
        if abandoned(self.rec):  # its writer died at a flush that raised: nothing more reaches the file
            return
        self._flush()
        self.rec.disconnect()

    def _flush_or_raise(self):
        flush_or_raise(self.rec, self._tmp)
