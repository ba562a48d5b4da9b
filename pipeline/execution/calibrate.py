"""``ucr3 calibrate FILE``: a calibration from a measurement file, run as a campaign of one
run (a catalog row, per-iteration MCAP and rerun logs, replay and comparison), then
written as a geometry file with its provenance."""

import dataclasses
import pathlib
import re

import numpy as np

from ucr3core import PARAM_NAMES

from ..config import ConfigError, load_campaign
from ..io.calibrate import geometry_provenance
from ..io.files import PathLike, check_output
from ..io.measurements import is_written_geometry, write_geometry
from ..kinds.build import build_geometry
from ..kinds.calibration import file_campaign
from ..kinds.calibration_export import our_registration, write_registration
from ..kinds.calibration_files import file_report, tracker_file_report, usable
from ..tracking.store import ARRAYS_NAME, RESULT_NAME, read_result, result_damage
from .runner import CampaignReport, run_campaign
from .states import RunFailed

#: Poses (an even subset of the fitted ones) from which the unidentifiable combinations are named.
NULL_POSES = 2000


@dataclasses.dataclass
class CalibrationRun:
    """What ``ucr3 calibrate`` made: the run's folder, metrics and arrays, the geometry file,
    and the parameters it could not identify (with the combinations that hide them)."""

    report: CampaignReport
    run_dir: pathlib.Path
    metrics: dict
    dE: np.ndarray
    standard_errors: np.ndarray
    geometry_file: pathlib.Path
    unidentifiable: tuple
    null_combinations: list

    registration_file: pathlib.Path | None = None

    @property
    def lines(self) -> list[str]:
        """What ``ucr3 calibrate`` prints of it (the calibration kind's :func:`~pipeline.kinds.calibration.file_report`,
        or :func:`~pipeline.kinds.calibration_files.tracker_file_report` for a tracker file)."""
        if self.registration_file is not None:
            return tracker_file_report(self.metrics, self.run_dir)
        return file_report(self.metrics, self.dE, self.standard_errors, self.unidentifiable, self.null_combinations)

    @property
    def usable(self) -> bool:
        """Converged with the rank its poses can identify (:func:`~pipeline.kinds.calibration.usable`)."""
        return usable(self.metrics)


def calibrate_measurements(
    path: PathLike,
    out: PathLike | None = None,
    logs_root: PathLike = "logs",
    *,
    method: str = "lm",
    holdout: float = 0.2,
    seed: int = 0,
    geometry: PathLike | None = None,
    eta: float | None = None,
    force: bool = False,
    max_iter: int | None = None,
    frame: str | None = None,
    targets: dict | None = None,
    position_sigma: float | None = None,
) -> CalibrationRun:
    """Calibrate from a measurement file as a tracked run (campaign ``calibrate_<file stem>``
    under ``logs_root``) and write the calibrated geometry to ``out`` (default
    ``<logs_root>/calibrate_<file stem>/<file stem>.geometry.json``, beside the campaign's runs:
    never into the folder of the measurements, a source tree perhaps). Raises ValueError (ConfigError)
    for a bad file or argument before anything is computed, among them an ``out`` that is one
    of the inputs, or an existing file that is not a geometry file ucr3 wrote (unless ``force``:
    :func:`~pipeline.io.files.check_output`). ``max_iter`` is the campaign's
    ``calibration.max_iter`` (None: its default, and the run id of a campaign without it).

    A tracker file (``frame``, default from its columns: :func:`~pipeline.io.measurements.measurement_frame`)
    needs each target's approximate offset from E, ``targets`` ``{name: [x, y, z]}`` (mm,
    platform frame), and takes ``position_sigma`` (mm; default ``calibration.position_sigma``'s);
    its registration and target offsets are written beside ``out`` as ``<out stem>.registration.json``."""
    from ucr3core import identifiability

    from ..io.measurements import measurement_frame

    path = pathlib.Path(path).resolve()
    name = "calibrate_" + re.sub(r"[^A-Za-z0-9_-]", "_", path.stem)[:80]
    default = pathlib.Path(logs_root) / name / (path.stem + ".geometry.json")
    frame = frame or measurement_frame(path)
    tracker = _tracker_section(path, frame, targets, position_sigma)
    out = check_output(out if out else default, [path, geometry], replaceable=is_written_geometry, force=force)
    registration_file = None
    if tracker:
        registration_file = out.with_name(out.name.removesuffix(".json").removesuffix(".geometry") + ".registration.json")
        check_output(registration_file, [path, geometry], "--out", replaceable=our_registration, force=force)
    geo: dict = {"file": str(pathlib.Path(geometry).resolve())} if geometry else ({"eta": eta} if eta is not None else {})
    config = file_campaign(name, path, geo, method=method, holdout=holdout, seed=seed, max_iter=max_iter, tracker=tracker)
    try:
        campaign = load_campaign(config)  # every check, before anything is written
    except ConfigError as exc:  # the campaign is built here, not a file of the user's: the measurement file's own message
        if exc.key == "calibration.measurements" and isinstance(exc.got, str):
            raise ConfigError(exc.got) from None
        raise ConfigError(str(exc).removeprefix("<dict>: ")) from None
    report = run_campaign(campaign, logs_root=logs_root, progress=False)
    spec = campaign.runs()[0]
    run_dir = pathlib.Path(logs_root) / campaign.name / spec.run_id
    if not report.ok:
        raise RunFailed(f"the calibration run failed: {report.failures[0][1].strip().splitlines()[-1]} (traceback in {run_dir / 'error.txt'})")
    result = read_result(run_dir)
    if result is None:
        raise RunFailed(f"the calibration run's record {run_dir / RESULT_NAME} cannot be read back: {result_damage(run_dir)}")
    with np.load(run_dir / ARRAYS_NAME) as f:
        arrays = {k: f[k] for k in f.files}
    dE, se, lengths = arrays["dE"], arrays["standard_errors"][: len(PARAM_NAMES)], arrays["lengths"]
    start = build_geometry(spec.config.geometry)
    calibrated = start.replace(errors=dE)
    unidentifiable = tuple(n for n, v in zip(PARAM_NAMES, se) if not np.isfinite(v))
    # the combinations that hide them, named from (at most) NULL_POSES of the fitted poses: the structural ones need few
    # (a tracker run's notes name its own, with the registration and the offsets)
    combos = identifiability(calibrated, lengths[:: max(1, len(lengths) // NULL_POSES)]).null_combinations if unidentifiable and not tracker else []
    metrics = result["metrics"]
    write_geometry(
        out,
        calibrated,
        geometry_provenance(
            path,
            method,
            metrics,
            se,
            metrics.get("message"),
            metrics.get("n_validation", 0),
            run=spec.run_id,
            logs=str(run_dir.resolve()),
            not_identifiable={"parameters": list(unidentifiable), "null_combinations": combos},
        ),
    )
    if registration_file is not None:
        write_registration(registration_file, arrays, tracker, f"ucr3 calibrate {path.name} (run {spec.run_id})")
    return CalibrationRun(report, run_dir, metrics, dE, se, out, unidentifiable, combos, registration_file)


def _tracker_section(path: pathlib.Path, frame: str, targets: dict | None, position_sigma: float | None) -> dict:
    """The ``[calibration]`` keys of a tracker file's run (none for a base-frame file); ConfigError
    naming ``--targets`` (with the file's targets) when they are not given, ``--frame`` when
    unknown, and the tracker options given for a base-frame file."""
    from ..io.measurements import read_tracker_measurements

    if frame not in ("base", "tracker"):
        raise ConfigError(f"--frame must be 'base' or 'tracker'; got {frame!r}")
    if frame == "base":
        if targets or position_sigma is not None:
            given = f"--targets {targets}" if targets else f"--position-sigma {position_sigma}"
            raise ConfigError(f"--targets and --position-sigma apply to a tracker file; {path} is a base-frame file (x_E .. q3 per pose); got {given}")
        return {}
    if not targets:
        names = read_tracker_measurements(path).targets  # its own message when it is no tracker file
        shown = " ".join(f"--targets {n}=X,Y,Z" for n in names[:6])
        raise ConfigError(f"{path} is a tracker file (targets {', '.join(names)}): give each target's approximate offset from E, mm, platform frame: {shown}")
    section: dict = {"frame": "tracker", "targets": {n: list(v) for n, v in targets.items()}}
    if position_sigma is not None:
        section["position_sigma"] = position_sigma
    return section
