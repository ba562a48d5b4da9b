"""Figures (matplotlib, Agg backend), written reproducibly: no timestamps or
version strings in the PNG metadata, so the same data give the same bytes."""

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


def line_chart(path, x, series, xlabel, ylabel, title, group_of=None, style_of=None, log_x=False):
    """Lines of ``series`` (``{label: (len(x),) values}``) against ``x``.

    ``group_of(label)`` gives lines of one group one colour; ``style_of(label)``
    an index into solid, dashed, dotted, dash-dot.
    """
    fig, ax = plt.subplots(figsize=(9, 5))
    cmap = plt.get_cmap("tab10")
    styles = ["-", "--", ":", "-."]
    colours = {}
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
