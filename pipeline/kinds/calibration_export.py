"""What a calibration run gives away (``ucr3 show RUN`` and ``--export DIR``): the calibrated
geometry as a file ``--geometry`` and ``[geometry] file`` take, the identified parameters with
their standard errors, and for a tracker calibration the registration and the target offsets.

Every output is checked before any is written (:func:`~pipeline.io.files.check_output`): an
earlier export is replaced, a file ucr3 did not write only with ``force``."""

import json
import pathlib
from typing import Any

import numpy as np

#: The first line of an exported ``parameters.csv`` (what makes it ucr3's to replace).
PARAMETERS_HEADER = "parameter,identified_mm,standard_error_mm,tolerance_mm"


def _run_parts(run_dir: pathlib.Path) -> tuple:
    """``(start geometry, arrays, metrics, config)`` of a complete calibration run's folder."""
    from types import SimpleNamespace

    from ..io.jsonio import read_json
    from .build import build_geometry

    config = read_json(run_dir / "config.json") or {}
    result = read_json(run_dir / "result.json") or {}
    start = build_geometry(SimpleNamespace(**((config.get("config") or {}).get("geometry") or {})))  # the [geometry] the run was made with
    with np.load(run_dir / "arrays.npz") as f:
        arrays = {k: f[k] for k in f.files}
    return start, arrays, result.get("metrics") or {}, config


def parameter_rows(start: Any, arrays: dict) -> list[tuple]:
    """``(name, identified mm, standard error mm or inf, tolerance mm)`` of the 23 structure parameters."""
    from ucr3core import PARAM_NAMES

    dE, se = np.asarray(arrays["dE"], dtype=float), np.asarray(arrays["standard_errors"], dtype=float)[: len(PARAM_NAMES)]
    return [(n, float(v), float(s), float(t)) for n, v, s, t in zip(PARAM_NAMES, dE, se, start.tolerances)]


def report(run_dir: Any) -> list[str]:
    """The identified parameters (and a tracker's registration), for ``ucr3 show``."""
    run_dir = pathlib.Path(run_dir)
    try:
        start, arrays, _, _ = _run_parts(run_dir)
    except (OSError, KeyError, TypeError, ValueError):
        return []
    lines = ["  identified parameters (mm; standard error, or not identifiable)"]
    for name, v, se, t in parameter_rows(start, arrays):
        lines.append(f"    {name:<6} {v:+11.5f}  {'+/- ' + format(se, '.5f') if np.isfinite(se) else 'not identifiable':>16}  (tolerance {t:g})")
    if "registration_rotation" in arrays:
        from ucr3core import quaternion_from_matrix, rotation_angle_deg

        R, t = arrays["registration_rotation"], arrays["registration_translation"]
        q = quaternion_from_matrix(R)
        lines.append(
            f"  registration (base to tracker): translation {np.round(t, 4).tolist()} mm, quaternion {np.round(q, 8).tolist()}, {rotation_angle_deg(R):.3f} deg"
        )
    return lines


def export(run_dir: Any, folder: Any, *, force: bool = False) -> list:
    """``calibrated.geometry.json``, ``parameters.csv`` and, for a tracker calibration,
    ``registration.json`` (translation mm, quaternion q0..q3 and the 4 x 4 matrix of the
    base-to-tracker transform, and each target's offset from E, platform frame, mm) into ``folder``."""
    from ..io.calibrate import geometry_provenance
    from ..io.files import check_output, first_line, write_text
    from ..io.measurements import is_written_geometry, write_geometry

    run_dir, folder = pathlib.Path(run_dir), pathlib.Path(folder)
    start, arrays, metrics, config = _run_parts(run_dir)
    tracker = "registration_rotation" in arrays
    inputs = [run_dir / n for n in ("result.json", "arrays.npz", "config.json")]
    outputs = {
        folder / "calibrated.geometry.json": is_written_geometry,
        folder / "parameters.csv": lambda p: first_line(p) == PARAMETERS_HEADER,
    }
    if tracker:
        outputs[folder / "registration.json"] = _our_registration
    for out, ours in outputs.items():  # every check before anything is written
        check_output(out, inputs, "--export", replaceable=ours, force=force)
    rows = parameter_rows(start, arrays)
    se = np.array([r[2] for r in rows])
    section = (config.get("config") or {}).get("calibration") or {}
    provenance = geometry_provenance(
        section.get("measurements") or "simulated measurements",
        str(metrics.get("method", "")),
        {"n_poses": metrics.get("n_poses", 0), "converged": metrics.get("converged", False), "rank": metrics.get("rank", 0), **metrics},
        se,
        str(metrics.get("message", "")),
        int(metrics.get("n_validation", 0)),
        run=run_dir.name,
        logs=str(run_dir.resolve()),
    )
    written = [write_geometry(folder / "calibrated.geometry.json", start.replace(errors=np.array([r[1] for r in rows])), provenance)]
    lines = [PARAMETERS_HEADER, *(f"{n},{v!r},{'' if not np.isfinite(s) else repr(s)},{t!r}" for n, v, s, t in rows)]
    write_text(folder / "parameters.csv", "\n".join(lines) + "\n")
    written.append(folder / "parameters.csv")
    if tracker:
        written.append(_write_registration(folder / "registration.json", arrays, section, run_dir.name))
    return written


def _write_registration(path: pathlib.Path, arrays: dict, section: dict, run_id: str) -> pathlib.Path:
    from ucr3core import quaternion_from_matrix

    from ..io.files import write_text

    R, t = np.asarray(arrays["registration_rotation"], dtype=float), np.asarray(arrays["registration_translation"], dtype=float)
    matrix = np.eye(4)
    matrix[:3, :3], matrix[:3, 3] = R, t
    names = sorted((section.get("targets") or {}).keys())
    offsets = np.asarray(arrays["offsets"], dtype=float)
    data = {
        "made_by": f"ucr3 show {run_id} --export",
        "registration": {
            "what": "the base frame's pose in the tracker frame: p_tracker = R p_base + t",
            "translation_mm": t.tolist(),
            "quaternion_q0_q3": quaternion_from_matrix(R).tolist(),
            "matrix": matrix.tolist(),
        },
        "target_offsets_mm": {n: o.tolist() for n, o in zip(names, offsets)} if len(names) == len(offsets) else offsets.tolist(),
    }
    if "mounts" in arrays:
        data["probe_mounts"] = np.asarray(arrays["mounts"], dtype=float).tolist()
    write_text(path, json.dumps(data, indent=1) + "\n")
    return path


def _our_registration(path: pathlib.Path) -> bool:
    """Whether ``path`` is a ``registration.json`` an export wrote (its ``made_by`` says so)."""
    from ..io.jsonio import read_json

    data = read_json(path, max_bytes=1024**2)
    return isinstance(data, dict) and str(data.get("made_by", "")).startswith("ucr3 show ")
