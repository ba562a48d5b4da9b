"""The rerun sink: one ``RecordingStream`` per run (never the global one)
saved to an ``.rrd`` with a default blueprint, and the rerun CLI
(``rerun rrd verify``, ``rerun rrd compare``) and reader used to check them.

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
import subprocess
import sys
import time
from dataclasses import dataclass

import numpy as np

from ..io.files import atomic_path
from ..io.units import unit_of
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
                raise _write_error(path, exc) from exc


def disconnect(rec):
    """``rec.disconnect()``, unless its writer died (that would wait forever)."""
    if not abandoned(rec):
        rec.disconnect()


def _disk_full(path):
    return shutil.disk_usage(pathlib.Path(path).parent).free < FULL_DISK_BYTES


def _refuse_full_disk(path):
    """ENOSPC naming ``path`` when its disk is full: rerun's ``save`` of a new recording there can
    wait without end (rerun 0.47), so a recording is not opened on it."""
    if _disk_full(path):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))


def _write_error(path, exc):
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
        _refuse_full_disk(self._tmp)
        self.rec = rr.RecordingStream("ucr3", recording_id=run_id, send_properties=False, batcher_config=rr.ChunkBatcherConfig.NEVER())
        self.rec.set_log_time_enabled(False)
        self.rec.set_log_tick_enabled(False)
        try:
            if live:
                self.rec.set_sinks(rr.FileSink(self._tmp), rr.GrpcSink(live), default_blueprint=blueprint)
            else:
                self.rec.save(self._tmp, default_blueprint=blueprint)
        except RuntimeError as exc:  # rerun's words for a failed write
            raise _write_error(self._tmp, exc) from exc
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


def run_blueprint(scene_title, views, bars=()):
    """The layout a run's recording opens on: the 3D scene (``scene_title``), the kind's
    ``bars`` (``(name, title)`` each, a chart beside its table: :func:`bar_views`), the
    colour scale and the notes on the left; the kind's named ``views`` (rerun blueprint
    views, :func:`series_panel`) and the log on the right."""
    import rerun.blueprint as rrb

    charts = [bar_views(name, title) for name, title in bars]
    left = rrb.Vertical(
        rrb.Spatial3DView(origin="world", name=scene_title),
        *charts,
        rrb.Spatial2DView(origin="legend", name="colour scale of the points"),
        rrb.TextDocumentView(origin="notes", name="notes and colour legend"),
        row_shares=[8 - 2 * len(charts), *[4] * len(charts), 1.6, 2],
    )
    log = rrb.TextLogView(origin="log", name="log")
    right = rrb.Vertical(series_panel(views), log, row_shares=[7, 1]) if views else log
    return rrb.Blueprint(rrb.Horizontal(left, right, column_shares=[1, 1]), collapse_panels=True)


def series_panel(views):
    """The kind's series ``views``, two to a row when there are more than two. The viewer numbers
    a y axis at powers of ten only (1, 2, 3 or 10, 20, 30, ...) and leaves out numbers less than
    about 20 px apart, so a series that spans most of a decade needs a plot some 200 px tall to
    be numbered: stacked four high beside a log in a 1000 px window, the views were 120 px tall
    and, from 2.6 to 10.2 mm, showed no number at all."""
    import rerun.blueprint as rrb

    return rrb.Grid(*views, grid_columns=2) if len(views) > 2 else rrb.Vertical(*views)


def series_view(**options):
    """A rerun ``TimeSeriesView`` (``options`` as its own) with the legend at the top right: at the
    left, where rerun puts it, a legend of several series covers the axis's numbers."""
    import rerun.blueprint as rrb

    return rrb.TimeSeriesView(plot_legend=rrb.PlotLegend(corner=rrb.components.Corner2D.RightTop), **options)


def bar_views(name, title):
    """A bar chart of :meth:`RerunSink.bars` ``name`` (titled ``title``, no legend: 23 entity
    paths do not fit) beside its table, which names the numbered bars."""
    import rerun.blueprint as rrb

    return rrb.Horizontal(
        rrb.BarChartView(origin=f"bars/{name}", name=title, plot_legend=rrb.PlotLegend(visible=False)),
        rrb.TextDocumentView(origin=f"tables/{name}", name=f"{name}: the bars by number"),
        column_shares=[3, 2],
    )


@dataclass(frozen=True)
class Compared:
    """A recorded series that a comparison recording overlays, one view for all runs.

    ``path`` is an entity path (``/history/position_p95``), or a folder ending in
    ``/`` (``/running/``) of which the ``top`` series with the largest last value,
    on average over the runs, are overlaid. ``title`` (may hold ``{field}``, the
    path's last part) and ``unit`` name the view; by default the field's name and
    its unit (:func:`pipeline.io.units.unit_of` by ``rules``, the kind's unit rules:
    :func:`pipeline.io.units.rules_of`). ``band`` is the folder of the series'
    95 % interval (``/derived/position_p95/``: its ``upper`` and ``lower`` series), drawn
    thin in each run's colour.
    """

    path: str
    title: str | None = None
    unit: str | None = None
    top: int = 0
    band: str = ""
    rules: tuple = ()

    def bounds(self):
        """The entity paths of the interval's series (none without a band)."""
        return (f"{self.band}upper", f"{self.band}lower") if self.band else ()

    def matches(self, entity_path):
        return entity_path.startswith(self.path) if self.top else entity_path == self.path or entity_path in self.bounds()

    def view_name(self, path):
        field = path.rsplit("/", 1)[-1]
        unit = unit_of(field, self.rules).label if self.unit is None else self.unit
        title = field.replace("_", " ") if self.title is None else self.title.format(field=field)
        title = f"{title} / {unit}" if unit else title
        return f"{title}, band: 95 % interval" if self.band else title


#: One colour per run in a comparison (matplotlib's tab10).
RUN_COLORS = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
)


def _chunks(path: pathlib.Path) -> list:
    """The chunks of a run's recording; ValueError naming the file when rerun cannot read it whole."""
    import warnings

    import rerun.chunk as rc
    from rerun.error_utils import RerunWarning

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", RerunWarning)  # rerun only warns of a truncated file (no footer)
            return list(rc.RrdReader(str(path)).store().stream())
    except (RuntimeError, ValueError, OSError, RerunWarning) as exc:
        first = str(exc).strip().splitlines()[0][:160] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"the recording {path} cannot be read ({first}): it is damaged or truncated; ucr3 verify marks its run for redoing") from None


def merge_recordings(runs, out_path, recording_id, name, compared=(), colors=None):
    """One ``.rrd`` with each run's chunks under ``/runs/<k>_<label>/...`` (``k`` its place in
    ``runs``, zero-padded), and a blueprint
    that compares: one time series view per :class:`Compared` series the runs have
    (each series named by its run's label, one colour per run), the runs' 3D
    views in one tab.

    ``runs`` is ``[(label, run folder)]`` in the order the legends list them; labels are
    the runs' swept values; ``compared`` the series to overlay (the runs' kinds say which:
    ``kind.compared``); ``colors`` an RGB per run (default :data:`RUN_COLORS` in turn: the
    caller gives runs of one swept value one colour in every view).
    """
    colors = [RUN_COLORS[k % len(RUN_COLORS)] for k in range(len(runs))] if colors is None else colors
    import rerun as rr

    out_path = pathlib.Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    # the viewer lists entities in natural order ("eta_1.6" before "eta_1.36"): a run's number first keeps the runs' order
    width = len(str(max(len(runs) - 1, 0)))
    slugs = [f"{k:0{width}d}_{_entity_part(label)}" for k, (label, _) in enumerate(runs)]
    exact = [c for c in compared if not c.top]
    ranked = [c for c in compared if c.top]
    present = {}  # per run, the compared series it has
    finals: dict = {}  # per series of a ranked folder, its last value in each run that has it
    with atomic_path(out_path) as tmp:
        rec = rr.RecordingStream("ucr3", recording_id=recording_id, send_properties=False)
        rec.set_log_time_enabled(False)
        rec.set_log_tick_enabled(False)
        _refuse_full_disk(tmp)
        try:
            rec.save(str(tmp))
        except RuntimeError as exc:  # rerun's words for a failed write
            raise _write_error(tmp, exc) from exc
        try:
            rec.send_recording_name(name)
            for slug, (_label, run_dir) in zip(slugs, runs):
                chunks, have, last = [], set(), {}
                for c in _chunks(pathlib.Path(run_dir) / RRD_NAME):
                    if not c.is_static and any(s.matches(c.entity_path) for s in compared):
                        have.add(c.entity_path)
                        if any(s.matches(c.entity_path) for s in ranked):
                            values = c.to_record_batch().to_pydict().get("Scalars:scalars")
                            if values:
                                last[c.entity_path] = values[-1][0]
                    chunks.append(c.with_entity_path(f"/runs/{slug}{c.entity_path}"))
                rec.send_chunks(chunks)
                present[slug] = have
                for path, value in last.items():
                    finals.setdefault(path, []).append(value)
            shown = [(s, s.path) for s in exact if any(s.path in h for h in present.values())]
            for s in ranked:
                mine = [p for p in finals if s.matches(p)]
                shown += [(s, p) for p in sorted(mine, key=lambda p: -sum(finals[p]) / len(finals[p]))[: s.top]]
            for k, (slug, (label, _)) in enumerate(zip(slugs, runs)):
                for s, path in shown:  # the legend names the run, not the series; one colour per run, its interval thin
                    # and of the same name: the viewer gives the series of one name one legend entry (the view's title
                    # names the band), so the legend lists the runs once each and hides or shows a run with its band
                    if path in present[slug]:
                        rec.log(f"/runs/{slug}{path}", rr.SeriesLines(names=label, colors=colors[k], widths=2.0), static=True)
                    for bound in (b for b in s.bounds() if b in present[slug]):
                        rec.log(f"/runs/{slug}{bound}", rr.SeriesLines(names=label, colors=colors[k], widths=0.75), static=True)
            rec.send_blueprint(comparison_blueprint(slugs, [label for label, _ in runs], shown), make_active=True, make_default=True)
            flush_or_raise(rec, tmp)
        finally:
            disconnect(rec)
    if not rrd_complete(out_path, recording_id):
        raise RuntimeError(f"the merged recording {out_path} was not written to its end (rerun cannot read its manifest)")
    return out_path


def comparison_blueprint(slugs, labels, shown):
    """Tab "metrics": one time series per ``(Compared, entity path)`` of ``shown``,
    overlaying the runs (with their intervals where the series has a band); tab "3D": each run's 3D view, titled by its label."""
    import rerun.blueprint as rrb

    views = [series_view(name=s.view_name(path), contents=[f"/runs/{slug}{p}" for slug in slugs for p in (path, *s.bounds())]) for s, path in shown]
    scenes = [rrb.Spatial3DView(origin=f"/runs/{s}/world", name=label) for s, label in zip(slugs, labels)]
    return rrb.Blueprint(
        rrb.Tabs(rrb.Grid(*views, name="metrics (all runs overlaid)"), rrb.Grid(*scenes, name="3D (one view per run)"), active_tab=0), collapse_panels=True
    )


def _entity_part(label):
    """An entity path part from a run label (``eta=1.1, scale=0.5`` -> ``eta_1.1__scale_0.5``)."""
    return re.sub(r"[^A-Za-z0-9_.-]", "", label.replace(", ", "__").replace(": ", "__").replace("=", "_")) or "run"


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


def rrd_complete(path, recording_id: str) -> bool:
    """Whether an ``.rrd`` was written to its end: rerun reads its footer and manifest (a file
    cut short has none, and rerun only warns of it), which list the recording ``recording_id``
    and a blueprint.

    For a recording whose every chunk was already verified where it was first written (a
    comparison's, merged from the runs' own): it reads the manifest only, about a quarter of a
    CPU-second for 54 runs where ``rerun rrd verify`` decodes every chunk in a process of its own (1.1).
    """
    import warnings

    import rerun.chunk as rc
    from rerun.error_utils import RerunWarning

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", RerunWarning)
            reader = rc.RrdReader(str(path))
            return [e.recording_id for e in reader.recordings()] == [recording_id] and len(reader.blueprints()) == 1
    except (RuntimeError, ValueError, OSError, RerunWarning):
        return False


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

    out: dict = {}
    for chunk in rc.RrdReader(str(path)).store().stream():
        batch = chunk.to_record_batch().to_pydict()
        col = next((k for k in batch if k.endswith("Scalars:scalars")), None)
        if col is None or "iteration" not in batch:
            continue
        it, vals = out.setdefault(chunk.entity_path, ([], []))
        it.extend(batch["iteration"])
        vals.extend(v[0] if isinstance(v, list) else v for v in batch[col])
    return {k: (np.array(i), np.array(v)) for k, (i, v) in out.items()}


def blueprint_views(path):
    """``{view name: view class}`` of the default blueprint stored in an ``.rrd``."""
    import rerun.chunk as rc

    reader = rc.RrdReader(str(path))
    views = {}
    for store in reader.blueprints():
        for chunk in reader.stream(store=store):
            batch = chunk.to_record_batch().to_pydict()
            names = batch.get("ViewBlueprint:display_name")
            classes = batch.get("ViewBlueprint:class_identifier")
            if names and classes:
                views[names[-1][0]] = classes[-1][0]
    return views


def views_without_data(path):
    """The names of the views of an ``.rrd``'s default blueprint that no entity of the recording
    falls in (the viewer shows them as "No data available"): a view holds the entities that its
    contents' expressions (``$origin`` substituted; ``path/**`` a subtree, ``path`` one entity)
    match. A recording that passes shows something in every view once it has streamed in."""
    import rerun.chunk as rc

    reader = rc.RrdReader(str(path))
    entities = {c.entity_path for c in reader.store().stream() if not c.entity_path.startswith("/__")}
    views: dict = {}  # view entity -> {"name", "origin", "query"}
    for store in reader.blueprints():
        for chunk in reader.stream(store=store):
            batch = chunk.to_record_batch().to_pydict()
            view = chunk.entity_path.removesuffix("/ViewContents")
            for key, field in (("ViewBlueprint:display_name", "name"), ("ViewBlueprint:space_origin", "origin"), ("ViewContents:query", "query")):
                if batch.get(key):
                    views.setdefault(view, {})[field] = batch[key][-1]

    def matches(expression, origin):
        expression = "/" + expression.replace("$origin", origin.strip("/")).strip("/")
        if expression.endswith("/**"):
            root = expression[: -len("/**")] or "/"
            return any(e == root or e.startswith(root.rstrip("/") + "/") for e in entities)
        return expression in entities

    return [v["name"][0] for v in views.values() if "name" in v and not any(matches(q, (v.get("origin") or ["/"])[0]) for q in v.get("query", ["$origin/**"]))]


def read_rrd_column(path, entity, component):
    """The rows of one component of one entity: ``[(iteration or None, value)]``, in file order."""
    import rerun.chunk as rc

    rows: list = []
    for chunk in rc.RrdReader(str(path)).store().stream():
        if chunk.entity_path != entity:
            continue
        batch = chunk.to_record_batch().to_pydict()
        if component in batch:
            its = batch.get("iteration", [None] * len(batch[component]))
            rows.extend(zip(its, batch[component]))
    return rows
