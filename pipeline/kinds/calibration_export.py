"""What a calibration run gives away (``ucr3 show RUN`` and ``--export DIR``): the calibrated
geometry as a file ``--geometry`` and ``[geometry] file`` take, the identified parameters with
their standard errors (and those of their identifiable parts), the compensation table over the
run's workspace, and for a tracker calibration the registration and the target offsets.

Every output is checked before any is written (:func:`~pipeline.io.files.check_output`): an
earlier export is replaced, a file ucr3 did not write only with ``force``."""

import json
import pathlib
from typing import Any

import numpy as np

#: The first line of an exported ``parameters.csv`` (what makes it ucr3's to replace; the second, an earlier export's).
PARAMETERS_HEADER = "parameter,identified_mm,standard_error_mm,identifiable_part_standard_error_mm,tolerance_mm"
OLD_PARAMETERS_HEADER = "parameter,identified_mm,standard_error_mm,tolerance_mm"
#: The first line of an exported ``compensation.csv``.
COMPENSATION_HEADER = "x_E,y_E,z_E,q0,q1,q2,q3,r1_nominal,r2_nominal,r3_nominal,r1,r2,r3,uncorrected_error_mm,corrected_error_mm"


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


def identifiable_part_errors(arrays: dict) -> np.ndarray:
    """The standard errors (P,) of each parameter's identifiable part: the roots of the diagonal of the
    run's covariance (``arrays["covariance"]``: the pseudo-inverse on what the data determine,
    so finite also where the parameter itself, moving along a combination the data cannot see,
    is not); nan for a run made before the covariance was kept."""
    if "covariance" not in arrays:
        return np.full(len(np.asarray(arrays["standard_errors"])), np.nan)
    return np.sqrt(np.clip(np.diag(np.asarray(arrays["covariance"], dtype=float)), 0.0, None))


def parameter_rows(start: Any, arrays: dict) -> list[tuple]:
    """``(name, identified mm, standard error mm or inf, its identifiable part's standard error mm,
    tolerance mm)`` of the 23 structure parameters."""
    from ucr3core import PARAM_NAMES

    n = len(PARAM_NAMES)
    dE, se = np.asarray(arrays["dE"], dtype=float), np.asarray(arrays["standard_errors"], dtype=float)[:n]
    part = identifiable_part_errors(arrays)[:n]
    return [(name, float(v), float(s), float(p), float(t)) for name, v, s, p, t in zip(PARAM_NAMES, dE, se, part, start.tolerances)]


def report(run_dir: Any) -> list[str]:
    """The identified parameters (and a tracker's registration), for ``ucr3 show``."""
    run_dir = pathlib.Path(run_dir)
    try:
        start, arrays, _, _ = _run_parts(run_dir)
    except (OSError, KeyError, TypeError, ValueError):
        return []
    lines = ["  identified parameters (mm; standard error, or not identifiable and the standard error of its identifiable part)"]
    for name, v, se, part, t in parameter_rows(start, arrays):
        told = "+/- " + format(se, ".5f") if np.isfinite(se) else "not identifiable" + (f" (part +/- {part:.5f})" if np.isfinite(part) else "")
        lines.append(f"    {name:<6} {v:+11.5f}  {told:>16}  (tolerance {t:g})")
    if "registration_rotation" in arrays:
        from ucr3core import quaternion_from_matrix

        R, t = arrays["registration_rotation"], arrays["registration_translation"]
        q = quaternion_from_matrix(R)
        angle = float(np.degrees(2.0 * np.arctan2(np.linalg.norm(q[1:]), abs(q[0]))))  # numpy alone: show loads no scipy
        lines.append(f"  registration (base to tracker): translation {np.round(t, 4).tolist()} mm, quaternion {np.round(q, 8).tolist()}, {angle:.3f} deg")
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
        folder / "parameters.csv": lambda p: first_line(p) in (PARAMETERS_HEADER, OLD_PARAMETERS_HEADER),
        folder / "compensation.csv": lambda p: first_line(p) == COMPENSATION_HEADER,
    }
    if tracker:
        outputs[folder / "registration.json"] = our_registration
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
    calibrated = start.replace(errors=np.array([r[1] for r in rows]))
    table = compensation_table(start, calibrated, config)  # computed before anything is written
    written = [write_geometry(folder / "calibrated.geometry.json", calibrated, provenance)]
    number = lambda v: repr(v) if np.isfinite(v) else ""  # noqa: E731  (an empty cell: not identifiable, or not kept)
    lines = [PARAMETERS_HEADER, *(f"{n},{v!r},{number(s)},{number(p)},{t!r}" for n, v, s, p, t in rows)]
    write_text(folder / "parameters.csv", "\n".join(lines) + "\n")
    written.append(folder / "parameters.csv")
    write_text(folder / "compensation.csv", table)
    written.append(folder / "compensation.csv")
    if tracker:
        written.append(write_registration(folder / "registration.json", arrays, section, f"ucr3 show {run_dir.name} --export"))
    return written


def compensation_table(start: Any, calibrated: Any, config: dict) -> str:
    """``compensation.csv``: over the run's workspace (its :data:`~.calibration_verdict.N_PREDICTION_POSES`
    poses, as the verdict samples them), each target pose (the nominal robot's, base frame, mm
    and unit quaternion), the commands the nominal model gives for it, the commands
    :func:`ucr3core.compensate` gives with the calibrated geometry (matching the position of E,
    which three actuators reach exactly), and the position error of the calibrated robot at the
    nominal and at the corrected commands, mm."""
    import io
    from types import SimpleNamespace

    from ucr3core import compensate, forward_kinematics, inverse_kinematics

    from .build import build_workspace
    from .calibration_verdict import N_PREDICTION_POSES, PREDICTION_SEED

    workspace = build_workspace(SimpleNamespace(**((config.get("config") or {}).get("workspace") or {})))
    sample = workspace.sample(start.nominal(), N_PREDICTION_POSES, rng=PREDICTION_SEED)
    targets = sample.poses
    nominal_r = inverse_kinematics(start, targets)
    corrected = compensate(calibrated, targets, match="position")

    def error(r: np.ndarray) -> np.ndarray:
        reached, ok = forward_kinematics(calibrated, np.where(np.isfinite(r), r, nominal_r), targets)
        return np.where(ok & np.isfinite(r).all(axis=1), np.linalg.norm(reached[:, :3] - targets[:, :3], axis=1), np.nan)

    values = np.column_stack([targets, nominal_r, corrected, error(nominal_r), error(corrected)])
    buffer = io.StringIO()
    buffer.write(COMPENSATION_HEADER + "\n")
    np.savetxt(buffer, values, delimiter=",", fmt="%.17g")
    return buffer.getvalue()


def write_registration(path: pathlib.Path, arrays: dict, section: dict, made_by: str) -> pathlib.Path:
    """``registration.json`` of a tracker run's ``arrays`` (its ``[calibration]`` ``section`` names the targets)."""
    from ucr3core import quaternion_from_matrix

    from ..io.files import write_text

    R, t = np.asarray(arrays["registration_rotation"], dtype=float), np.asarray(arrays["registration_translation"], dtype=float)
    matrix = np.eye(4)
    matrix[:3, :3], matrix[:3, 3] = R, t
    names = sorted((section.get("targets") or {}).keys())
    offsets = np.asarray(arrays["offsets"], dtype=float)
    data = {
        "made_by": made_by,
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
    part = identifiable_part_errors(arrays)
    if np.isfinite(part).all() and len(part) >= 29 + len(offsets) * 3:  # the registration's and the offsets' after the 23 structure errors
        data["standard_errors_of_identifiable_parts"] = {
            "what": "standard errors of each parameter's identifiable part (the covariance on what the data determine): a registration "
            "translation or an offset also moves along combinations the data cannot see (the run's notes name them)",
            "registration_translation_mm": part[23:26].tolist(),
            "registration_rotation_rad": part[26:29].tolist(),
            "target_offsets_mm": {n: part[29 + 3 * k : 32 + 3 * k].tolist() for k, n in enumerate(names)},
        }
    write_text(path, json.dumps(data, indent=1) + "\n")
    return path


def our_registration(path: pathlib.Path) -> bool:
    """Whether ``path`` is a registration file ucr3 wrote (its ``made_by`` says so: an export or ``ucr3 calibrate``)."""
    from ..io.jsonio import read_json

    data = read_json(path, max_bytes=1024**2)
    return isinstance(data, dict) and str(data.get("made_by", "")).startswith(("ucr3 show ", "ucr3 calibrate "))
