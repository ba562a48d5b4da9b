"""Figures (matplotlib, Agg backend), written reproducibly: no timestamps or
version strings in the PNG metadata, so the same data give the same bytes."""

from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np

from ..io.files import atomic_path

PNG_METADATA = {"Software": None}


def save(fig, path):
    """Write ``fig`` to ``path`` atomically and close it."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120, metadata=PNG_METADATA, bbox_inches="tight")
    plt.close(fig)


def bar_chart(path, names, series, ylabel, title):
    """Grouped bars: ``series`` is ``{label: (len(names),) values}``."""
    fig, ax = plt.subplots(figsize=(11, 4))
    x = np.arange(len(names))
    width = 0.8 / len(series)
    for k, (label, values) in enumerate(series.items()):
        ax.bar(x + (k - (len(series) - 1) / 2) * width, values, width, label=label)
    ax.set_xticks(x, names, rotation=60, ha="right")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    if len(series) > 1:
        ax.legend()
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


def panel_chart(path, panels, xlabel, ylabel, title):
    """Side-by-side panels sharing the y axis; ``panels`` is ``[(panel title, [Line, ...])]``.

    A band is drawn where ``lo < hi`` (several seeds); the legend of each panel
    names its lines.
    """
    n = len(panels)
    cols = min(n, 3)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols + 1.5, 4.2 * rows + 0.6), sharey=True, squeeze=False)
    cmap = plt.get_cmap("tab10")
    styles = ["-", "--", ":", "-."]
    colours: dict[str, int] = {}
    many = max(len(lines) for _, lines in panels) > 8
    for ax, (name, lines) in zip(axes.flat, panels):
        for line in lines:
            colour = cmap(colours.setdefault(line.group, len(colours)) % 10)
            ax.plot(line.x, line.y, styles[line.style % 4], marker="o", ms=3, color=colour, label=line.label)
            if np.any(line.hi > line.lo):
                ax.fill_between(line.x, line.lo, line.hi, color=colour, alpha=0.15, linewidth=0)
        ax.set_title(name, fontsize=10)
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
        if n == 1:  # beside the plot, never over the lines
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), ncol=2 if many else 1, fontsize=6 if many else 8)
        else:
            ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=3 if many else 2, fontsize=6)
    for ax in axes[:, 0]:
        ax.set_ylabel(ylabel)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    save(fig, path)
