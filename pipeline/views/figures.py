"""Figures (matplotlib, Agg backend), written reproducibly: no timestamps or
version strings in the PNG metadata, so the same data give the same bytes."""

import textwrap
from dataclasses import dataclass
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Patch

from ..io.files import atomic_path

PNG_METADATA = {"Software": None}


#: Resolution of every figure, dots per inch.
DPI = 120


def save(fig, path, *, crop=True):
    """Write ``fig`` to ``path`` atomically and close it, cropped to what it draws (``crop``;
    False for a figure laid out to hold everything it draws, which then is drawn once).

    The crop is computed here, at the resolution of the file, and handed to ``savefig`` as a
    box: ``bbox_inches="tight"`` draws the whole figure once more to find it."""
    box = None
    if crop:
        with plt.rc_context({"figure.dpi": DPI}):
            fig.set_dpi(DPI)
            box = fig.get_tightbbox(fig.canvas.get_renderer()).padded(plt.rcParams["savefig.pad_inches"])
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI, metadata=PNG_METADATA, bbox_inches=box)
    plt.close(fig)


def fill(fig, text, fontsize):
    """``text`` with its lines broken to the width of ``fig`` at ``fontsize`` (points).

    Broken by characters (a character of DejaVu Sans is at most about 0.6 em wide), not by
    matplotlib's ``wrap=True``, which measures the text word by word at every draw: a third of
    the text layout of a comparison's figures."""
    width = int(fig.get_figwidth() * 72 / (0.6 * fontsize)) - 4
    return "\n".join(textwrap.fill(line, width) for line in text.splitlines())


def add_note(fig, x, y, text, **kw):
    """A note of 8 pt text at figure coordinates ``(x, y)``, its lines broken to the figure's width (:func:`fill`)."""
    return fig.text(x, y, fill(fig, text, 8), fontsize=8, **kw)


def bar_chart(path, names, series, ylabel, title, *, marked=(), mark=""):
    """Grouped bars: ``series`` is ``{label: (len(names),) values}``. The bars of the
    ``marked`` names are hatched and their names carry a dagger that ``mark`` explains
    (a note under the axes)."""
    fig, ax = plt.subplots(figsize=(11, 4.6 if marked else 4))
    x = np.arange(len(names))
    width = 0.8 / len(series)
    hatched = np.isin(np.asarray(names), list(marked))
    handles = []
    for k, (label, values) in enumerate(series.items()):
        bars = ax.bar(x + (k - (len(series) - 1) / 2) * width, values, width, color=f"C{k}")
        handles.append(Patch(color=f"C{k}", label=label))  # unhatched, whichever bar comes first
        for bar, h in zip(bars, hatched):
            if h:
                bar.set_hatch("///")
                bar.set_edgecolor("white")
    ax.set_xticks(x, [f"{n} †" if h else n for n, h in zip(names, hatched)], rotation=60, ha="right")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    if len(series) > 1:
        ax.legend(handles=handles)
    if marked and mark:
        fig.subplots_adjust(bottom=0.25)
        add_note(fig, 0.01, 0.01, f"† hatched: {mark}")
    save(fig, path)


def line_chart(path, x, series, *, xlabel, ylabel, title, group_of=None, style_of=None, log_x=False):
    """Lines of ``series`` (``{label: (len(x),) values}``) against ``x``.

    ``group_of(label)`` gives lines of one group one colour; ``style_of(label)``
    an index into solid, dashed, dotted, dash-dot.
    """
    fig, ax = plt.subplots(figsize=(9, 5))
    cmap = plt.get_cmap("tab10")
    styles = ["-", "--", ":", "-."]
    colours: dict = {}
    for label, values in series.items():
        group = group_of(label) if group_of else label
        colour = cmap(colours.setdefault(group, len(colours)) % 10)
        style = styles[(style_of(label) if style_of else 0) % 4]
        ax.plot(x, values, style, marker="o", ms=3, color=colour, label=label)
    if log_x:
        ax.set_xscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(ncol=4, fontsize=7)
    save(fig, path)


@dataclass(frozen=True)
class Line:
    """One line of :func:`panel_chart`: the mean ``y`` at ``x`` with a band ``lo``..``hi``.

    Lines of one ``group`` share a colour; ``style`` indexes solid, dashed,
    dotted, dash-dot.
    """

    label: str
    x: np.ndarray
    y: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    group: str = ""
    style: int = 0
    marked: np.ndarray | None = None  # differences: the points whose interval excludes zero (filled markers)
    group_label: str = ""  # what the colour says (the legend's colour key), when the lines vary in colour and style
    style_label: str = ""  # what the line style says (its style key)


def panel_chart(path, panels, xlabel, ylabel, title, differences=None):
    """Side-by-side panels sharing the y axis (from 0 when every value is >= 0); ``panels`` is
    ``[(panel title, [Line, ...])]``.

    A band is drawn where ``lo < hi`` (an interval, or several seeds); the legend of each
    panel names its lines. ``differences``, ``([(panel title, [Line, ...])], y label,
    caption)``, adds a row of panels below, one per panel above: each line's difference from
    a baseline with its interval as error bars, a zero line, filled markers where the line's
    ``marked`` is true (the interval excludes zero) and open ones elsewhere.
    """
    n = len(panels)
    cols = min(n, 3)
    rows = -(-n // cols)
    extra = rows if differences else 0
    # a row's panels share their y axis, labelled at the left only (small multiples; and the
    # tick labels not drawn are not laid out, a fifth of the drawing); one panel is given the width of two
    width = 5.2 * cols + 1.5 if n > 1 else 8.0
    fig, axes = plt.subplots(rows + extra, cols, figsize=(width, 4.2 * rows + 3.4 * extra + 0.6), squeeze=False, sharey="row")
    cmap = plt.get_cmap("tab10")
    colours: dict[str, int] = {}
    many = max(len(lines) for _, lines in panels) > 8
    # every panel draws the same lines: one legend for the figure, beside the panels (once, not
    # once a panel: repeated legends crowd each other and cost most of the drawing)
    shared = len({tuple(line.label for line in lines) for _, lines in panels}) == 1  # one panel too: its legend beside it, in the layout
    shared = shared and max(len(lines) for _, lines in panels) > 1  # one line: the axis names it, no legend
    top = axes[:rows]
    for ax, (name, lines) in zip(top.flat, panels):
        for line in lines:
            colour = cmap(colours.setdefault(line.group, len(colours)) % 10)
            ax.plot(line.x, line.y, STYLES[line.style % 4], marker=MARKERS[line.style % 4], ms=3, color=colour, label=line.label)
            if np.any(line.hi > line.lo):
                ax.fill_between(line.x, line.lo, line.hi, color=colour, alpha=0.15, linewidth=0)
        ax.set_title(name, fontsize=10)
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
        if not shared:
            ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=3 if many else 2, fontsize=6)
    _share_y(top, n)
    if all(np.all(line.lo >= 0) and np.all(line.y >= 0) for _, lines in panels for line in lines):  # a quantity >= 0: from 0, as a reader expects
        for ax in list(top.flat)[:n]:
            ax.set_ylim(bottom=0)
    for ax in top[:, 0]:
        ax.set_ylabel(ylabel)
    for ax in list(top.flat)[n:]:
        ax.set_visible(False)
    if differences:
        diff_panels, diff_label, caption = differences
        bottom = axes[rows:]
        for ax, (name, lines) in zip(bottom.flat, diff_panels):
            ax.axhline(0.0, color="black", linewidth=0.8)
            span = max((float(np.ptp(line.x)) for line in lines if len(line.x)), default=0.0) or 1.0
            for k, line in enumerate(lines):
                colour = cmap(colours.setdefault(line.group, len(colours)) % 10)
                err = np.vstack([line.y - line.lo, line.hi - line.y])
                x = line.x + (k - (len(lines) - 1) / 2) * min(0.012, 0.25 / len(lines)) * span  # dodged: the bars of one x side by side
                ax.errorbar(x, line.y, yerr=err, fmt="none", ecolor=colour, elinewidth=1.2, capsize=3)
                marked = np.zeros(len(line.x), bool) if line.marked is None else line.marked
                mark = MARKERS[line.style % 4]
                ax.plot(x[marked], line.y[marked], mark, ms=5, color=colour, linestyle="none")
                ax.plot(x[~marked], line.y[~marked], mark, ms=5, markerfacecolor="white", markeredgecolor=colour, linestyle="none")
            ax.set_title(name, fontsize=10)
            ax.set_xlabel(xlabel)
            ax.grid(alpha=0.3)
        _share_y(bottom, n)
        for ax in bottom[:, 0]:
            ax.set_ylabel(diff_label)
        for ax in list(bottom.flat)[n:]:
            ax.set_visible(False)
    suptitle = fill(fig, title, 11)
    fig.suptitle(suptitle, fontsize=11)  # broken to the figure's width: the figure is not cropped to what overflows it
    if shared or max(len(lines) for _, lines in panels) <= 1:  # no legend under a panel: the margins are known, in inches
        _fixed_margins(fig, rows + extra, cols, title_lines=suptitle.count("\n") + 1)
    else:
        fig.tight_layout()  # one pass over the panels' texts and their legends (with a rect it would take two)
    fig.set_layout_engine(None)  # laid out: else savefig lays the figure out again, for nothing
    # the legend at the right and the note at the foot get room of their own, the panels
    # staying as laid out, so that the figure holds everything and is drawn once (cropping
    # would lay every text out again)
    pad = 0.1  # inches
    note = legend = None
    side = foot = 0.0  # inches added at the right and at the foot
    if differences:
        note = add_note(fig, 0.5, 0.0, caption, ha="center", va="bottom")
        foot = float(note.get_window_extent().height) / fig.dpi + 2 * pad
    if shared:
        handles, labels = _legend_entries(top.flat[0], panels[0][1], colours)
        legend = fig.legend(handles, labels, loc="upper right", fontsize=7, ncol=2 if len(labels) > 20 else 1)
        side = float(legend.get_window_extent().width) / fig.dpi + pad
    _add_margins(fig, side, foot)
    if note is not None:
        note.set_position((0.5, pad / fig.get_figheight()))
    if legend is not None:
        legend.set_bbox_to_anchor((1.0, 1.0 - 0.6 / fig.get_figheight()))
    save(fig, path, crop=False)


#: Line styles and markers of :class:`Line` ``style`` 0 to 3 (the markers tell the series apart in the differences too).
STYLES: tuple[Any, ...] = ("-", "--", ":", "-.")  # matplotlib types them as literals
MARKERS = ("o", "s", "^", "D")


def _legend_entries(ax, lines, colours):
    """The legend of a panel's ``lines``: one entry per line, or, when the lines vary in colour
    and in style and say what each means (``group_label``, ``style_label``), a key of the
    colours and a key of the styles (a legend of every combination took half a figure)."""
    from matplotlib.lines import Line2D

    groups = dict.fromkeys((line.group, line.group_label) for line in lines)
    styles = dict.fromkeys((line.style, line.style_label) for line in lines)
    if len(groups) < 2 or len(styles) < 2 or not all(g for _, g in groups) or not all(t for _, t in styles):
        return ax.get_legend_handles_labels()
    cmap = plt.get_cmap("tab10")
    handles = [Line2D([], [], color=cmap(colours[g] % 10), marker="o", ms=3, label=label) for g, label in groups]
    handles += [Line2D([], [], color="0.3", linestyle=STYLES[st % 4], marker=MARKERS[st % 4], ms=3, label=label) for st, label in styles]
    return handles, [h.get_label() for h in handles]


def _fixed_margins(fig, rows: int, cols: int, *, title_lines: int) -> None:
    """Lay out a grid of panels with margins in inches: room for the y tick labels and label at
    the left, the x ones at the foot and under each row, each panel's title and the figure's
    ``title_lines`` lines above (10 pt titles, 10 pt labels). What ``tight_layout`` would find
    for these figures, without laying every tick label out to measure it (a third of a
    six-panel figure's drawing)."""
    width, height = fig.get_size_inches()
    left, right, bottom = 0.9, 0.15, 0.65
    top = 0.12 + title_lines * 0.22 + 0.3
    between_cols, between_rows = 0.25, 0.95
    ax_w = (width - left - right - (cols - 1) * between_cols) / cols
    ax_h = (height - top - bottom - (rows - 1) * between_rows) / rows
    fig.subplots_adjust(
        left=left / width, right=1 - right / width, bottom=bottom / height, top=1 - top / height, wspace=between_cols / ax_w, hspace=between_rows / ax_h
    )


def _add_margins(fig, right, bottom):
    """Widens ``fig`` by ``right`` and heightens it by ``bottom`` inches (room at the right and
    at the foot), every subplot keeping its size and its place from the top left."""
    width, height = fig.get_size_inches()
    p = fig.subplotpars
    fig.set_size_inches(width + right, height + bottom)
    w, h = width + right, height + bottom
    fig.subplots_adjust(left=p.left * width / w, right=p.right * width / w, bottom=(p.bottom * height + bottom) / h, top=(p.top * height + bottom) / h)


def _share_y(axes, n):
    """One y range over the first ``n`` panels of a block of axes."""
    shown = list(axes.flat)[:n]
    lo = min(ax.get_ylim()[0] for ax in shown)
    hi = max(ax.get_ylim()[1] for ax in shown)
    for ax in shown:
        ax.set_ylim(lo, hi)


@dataclass(frozen=True)
class TradeoffSeries:
    """One series of :func:`tradeoff_chart`: points ``(x, y)`` with ``y``'s interval ``lo``..``hi``
    (and ``x``'s, ``x_lo``..``x_hi``, when it has one), each labelled by ``names`` (the design
    value), drawn in order."""

    label: str
    x: np.ndarray
    y: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    names: list
    x_lo: np.ndarray | None = None  # x's interval, drawn as horizontal bars when given
    x_hi: np.ndarray | None = None


def tradeoff_chart(path, series, xlabel, ylabel, title, caption=None):
    """A trade-off: each series a line through its points, each point with a vertical bar (its
    interval) and its name beside it, one colour per series; the y axis starts at 0; ``caption``
    below."""
    fig, ax = plt.subplots(figsize=(9, 6))
    cmap = plt.get_cmap("tab10")
    for k, s in enumerate(series):
        colour = cmap(k % 10)
        xerr = None if s.x_lo is None or s.x_hi is None else [s.x - s.x_lo, s.x_hi - s.x]
        ax.errorbar(s.x, s.y, yerr=[s.y - s.lo, s.hi - s.y], xerr=xerr, fmt="-o", ms=5, capsize=3, color=colour, label=s.label)
        for x, y, name in zip(s.x, s.y, s.names):
            ax.annotate(name, (x, y), textcoords="offset points", xytext=(6, 6), fontsize=8, color=colour)
    top = max(float(np.max(np.r_[s.hi, s.y])) for s in series)
    ax.set_ylim(0, 1.1 * top)  # room for the names above the highest point
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    if len(series) > 1:
        ax.legend(fontsize=8)
    if caption:
        add_note(fig, 0.5, -0.02, caption, ha="center", va="top")
    save(fig, path)
