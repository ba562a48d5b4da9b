"""The layouts recordings open on (rerun blueprints): a run's 3D scene with its kind's series and
bar charts beside their tables (:func:`run_blueprint`), and the views those are made of.
"""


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


def series_view(*, from_zero: bool = False, **options):
    """A rerun ``TimeSeriesView`` (``options`` as its own) with the legend at the top right: at the
    left, where rerun puts it, a legend of several series covers the axis's numbers. With
    ``from_zero`` (a share, a percentage) its y axis starts at 0 and scales its top to the data
    (``ScalarAxis(range=(0, inf))``): autoscaled, 0.515 to 0.59 % looked like a cliff."""
    import math

    import rerun.blueprint as rrb

    if from_zero:
        options.setdefault("axis_y", rrb.ScalarAxis(range=(0.0, math.inf)))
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
