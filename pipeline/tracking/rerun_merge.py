"""The comparison recording: the runs' recordings merged into one ``runs.rrd``, each run under
``/runs/<label>/`` in its colour, with one view per compared series (:class:`Compared`, each
kind's ``kind.compared``) overlaying the runs and their 95 % bands, and one 3D view per run.
"""

import pathlib
import re
from dataclasses import dataclass

from ..io.files import atomic_path
from ..io.units import unit_of
from .blueprints import series_view
from .rerun_sink import RRD_NAME, disconnect, flush_or_raise, refuse_full_disk, write_error
from .rrd import rrd_complete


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
        refuse_full_disk(tmp)
        try:
            rec.save(str(tmp))
        except RuntimeError as exc:  # rerun's words for a failed write
            raise write_error(tmp, exc) from exc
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

    views = [
        series_view(name=s.view_name(path), contents=[f"/runs/{slug}{p}" for slug in slugs for p in (path, *s.bounds())], from_zero=s.unit == "%")
        for s, path in shown
    ]
    scenes = [rrb.Spatial3DView(origin=f"/runs/{s}/world", name=label) for s, label in zip(slugs, labels)]
    return rrb.Blueprint(
        rrb.Tabs(rrb.Grid(*views, name="metrics (all runs overlaid)"), rrb.Grid(*scenes, name="3D (one view per run)"), active_tab=0), collapse_panels=True
    )


def _entity_part(label):
    """An entity path part from a run label (``eta=1.1, scale=0.5`` -> ``eta_1.1__scale_0.5``)."""
    return re.sub(r"[^A-Za-z0-9_.-]", "", label.replace(", ", "__").replace(": ", "__").replace("=", "_")) or "run"
