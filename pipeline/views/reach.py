"""``ucr3 workspace``: what a geometry can reach within its stroke and conditioning limits
(:func:`ucr3core.reach_map`), what a ``[workspace]`` section keeps of its candidates, and a
``[workspace]`` fragment that keeps a stated fraction, with a PNG of the reachable region."""

import pathlib
from typing import Any

import numpy as np

from ..io.files import PathLike, quoted
from ..kinds.reach import measure, suggest
from ..options import DEFAULT_FRACTION


def workspace_report(
    gc,
    wc,
    *,
    name: str,
    source: str,
    fraction: float = DEFAULT_FRACTION,
    out: PathLike | None = None,
    logs_root: PathLike = "logs",
    force: bool = False,
) -> tuple[list[str], pathlib.Path]:
    """``ucr3 workspace``: the report's lines and the PNG written, for the geometry ``gc`` and the
    workspace ``wc`` (a run config's sections) of ``source`` (what the report names). The PNG
    goes to ``out`` (an existing file only with ``force``), or to ``<logs>/workspace/<name>.png``.
    ValueError naming the option for a bad one, before anything is written."""
    from ucr3core import reach_map

    from ..kinds.build import build_geometry, build_workspace

    if not 0 < fraction < np.pi / 4:
        raise ValueError(f"The '--fraction' option must be in (0, {np.pi / 4:.3f}) (a workspace box's tilt disk holds pi/4 of it); got {fraction!r}")
    path = pathlib.Path(out) if out is not None else pathlib.Path(logs_root) / "workspace" / f"{name}.png"
    if out is not None and path.exists() and not force:
        raise ValueError(f"The '--out' option names an existing file ({path}): refused, nothing written (--force replaces it)")
    if path.suffix.lower() != ".png":
        raise ValueError(f"The '--out' option must name a .png file; got {quoted(str(path))}")
    geometry = build_geometry(gc)
    reach = reach_map(geometry, tuple(wc.stroke), wc.min_conditioning)
    own = build_workspace(wc)
    kept, candidates = measure(geometry, own)
    lines = [
        f"geometry of {source}: eta {geometry.eta:g}, platform radius {geometry.platform_radius:g} mm, L_O'E {geometry.end_effector_length:g} mm"
        + (" (a geometry file)" if gc.file else ""),
        f"limits: stroke {wc.stroke[0]:g} to {wc.stroke[1]:g} mm, min_conditioning {wc.min_conditioning:g} (the home assembly mode)",
    ]
    lines += _reach_lines(reach)
    here = f"z_range = [{wc.z_range[0]:g}, {wc.z_range[1]:g}], max_tilt = {wc.max_tilt:g}"
    lines.append(f"its [workspace] ({here}) keeps {_share(kept, candidates)} of its candidates; {_volume(own.box_volume, kept, candidates)}")
    try:
        s = suggest(geometry, tuple(wc.stroke), wc.min_conditioning, fraction, reach)
    except ValueError as exc:
        lines.append(f"no [workspace] keeps {fraction:.0%} of its candidates: {exc}")
        s = None
    if s is not None:
        lines.append(
            f"a [workspace] that keeps at least {fraction:.0%} of its candidates ({_share(s.kept, s.candidates)}; "
            f"{_volume(s.box_volume, s.kept, s.candidates)}):"
        )
        lines += ["  " + line for line in s.fragment().splitlines()]
    _figure(path, reach, wc, s, own=(kept, candidates), title=f"reachable region of {name}")
    lines.append(f"wrote {path} (z_E against tilt, coloured by conditioning)")
    return lines, path


def _bounds(kept: int, candidates: int) -> tuple[float, float, float]:
    """The share of the candidates kept and its 95 % interval (``ucr3core.binomial_interval``)."""
    from ucr3core import binomial_interval

    return (kept / candidates, *binomial_interval(kept, candidates))


def _share(kept: int, candidates: int) -> str:
    f, lo, hi = _bounds(kept, candidates)
    return f"{f:.1%} (95 % interval {lo:.1%} to {hi:.1%}; {kept} of {candidates} uniform random candidates)"


def _volume(box: float, kept: int, candidates: int) -> str:
    """The reachable volume of a box: the box's times the share kept, with its interval (mm)."""
    f, lo, hi = _bounds(kept, candidates)
    return f"reachable volume {box * f:.3g} mm (95 % interval {box * lo:.3g} to {box * hi:.3g})"


def _reach_lines(reach) -> list[str]:
    """The reachable heights, the volume, and the tilts reachable at each of about ten heights."""
    tilts = reach.tilt_range()
    rows = np.flatnonzero(~np.isnan(tilts[:, 0]))
    if not len(rows):
        return ["reachable: nothing within the stroke on the home assembly mode at the conditioning asked for"]
    every = reach.reachable.all(axis=-1)
    out = [
        f"reachable: z_E {reach.z_edges[rows[0]]:.0f} to {reach.z_edges[rows[-1] + 1]:.0f} mm, a volume of {reach.volume:.3g} mm "
        "((z_E, q1, q2) with q1, q2 the dimensionless tilt components; a sum over the grid's cells)",
        "  z_E [mm]   tilt reachable at some azimuth [deg]   largest tilt at every azimuth [deg]",
    ]
    for i in rows[:: max(1, len(rows) // 10)]:
        full = np.flatnonzero(every[i])
        largest = f"{reach.tilt[full].max():.1f}" if len(full) else "-"
        out.append(f"  {reach.z[i]:8.1f}   {tilts[i, 0]:6.1f} to {tilts[i, 1]:6.1f}{'':21}{largest:>8}")
    return out


def _kept(kept: int, candidates: int) -> str:
    """``keeps 51% (50% to 52%)``: a share of the candidates with its 95 % interval."""
    f, lo, hi = _bounds(kept, candidates)
    return f"keeps {f:.0%} ({lo:.0%} to {hi:.0%})"


def _figure(path: pathlib.Path, reach, wc, s, *, own: tuple[int, int], title: str) -> None:
    """z_E against tilt, each cell coloured by the smallest inverse condition number over the
    azimuths where all are drivable, grey where only some are; the file's box dashed and the
    suggested one solid, each with the share of its candidates it keeps (``own``: the file's
    ``(kept, candidates)``) and that share's 95 % interval."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch, Rectangle

    from .figures import save

    every = reach.reachable.all(axis=-1)
    some = reach.reachable.any(axis=-1)
    worst = np.where(every, reach.conditioning.min(axis=-1), np.nan)
    fig, ax = plt.subplots(figsize=(9, 5.5), layout="constrained")
    tilt_edges = np.rad2deg(2 * np.arcsin(reach.r_edges))
    ax.pcolormesh(reach.z_edges, tilt_edges, np.where(some & ~every, 1.0, np.nan).T, cmap="Greys", vmin=0, vmax=4, shading="flat")
    mesh = ax.pcolormesh(reach.z_edges, tilt_edges, worst.T, cmap="viridis", vmin=0, shading="flat")
    fig.colorbar(mesh, ax=ax, label="inverse condition number, smallest over the azimuths [1]")
    boxes: list[tuple[Any, float, Any, str]] = [(wc.z_range, wc.max_tilt, "--", f"its [workspace] {_kept(*own)}")]
    if s is not None:
        boxes.append((s.z_range, s.max_tilt, "-", f"suggested, {_kept(s.kept, s.candidates)}"))
    handles: list = [Patch(facecolor="lightgrey", label="reachable at some azimuths only")]
    for (z0, z1), tilt, style, label in boxes:
        ax.add_patch(Rectangle((z0, 0), z1 - z0, tilt, fill=False, edgecolor="tab:red", linestyle=style, linewidth=1.5))
        handles.append(plt.Line2D([], [], color="tab:red", linestyle=style, label=f"{label}: z_E {z0:g}-{z1:g} mm, tilt <= {tilt:g} deg"))
    ax.set_xlabel("z_E, height of E above the base [mm]")
    ax.set_ylabel("tilt of Z' from Z [deg]")
    ax.set_title(title, fontsize=10)
    ax.legend(handles=handles, loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    path.parent.mkdir(parents=True, exist_ok=True)
    save(fig, path, crop=False)
