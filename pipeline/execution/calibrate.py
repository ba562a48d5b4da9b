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
from ..kinds.calibration_files import file_report, usable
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

    @property
    def lines(self) -> list[str]:
        """What ``ucr3 calibrate`` prints of it (the calibration kind's :func:`~pipeline.kinds.calibration.file_report`)."""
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
) -> CalibrationRun:
    """Calibrate from a measurement file as a tracked run (campaign ``calibrate_<file stem>``
    under ``logs_root``) and write the calibrated geometry to ``out`` (default
    ``<logs_root>/calibrate_<file stem>/<file stem>.geometry.json``, beside the campaign's runs:
    never into the folder of the measurements, a source tree perhaps). Raises ValueError (ConfigError)
    for a bad file or argument before anything is computed, among them an ``out`` that is one
    of the inputs, or an existing file that is not a geometry file ucr3 wrote (unless ``force``:
    :func:`~pipeline.io.files.check_output`). ``max_iter`` is the campaign's
    ``calibration.max_iter`` (None: its default, and the run id of a campaign without it)."""
    from ucr3core import identifiability

    path = pathlib.Path(path).resolve()
    name = "calibrate_" + re.sub(r"[^A-Za-z0-9_-]", "_", path.stem)[:80]
    default = pathlib.Path(logs_root) / name / (path.stem + ".geometry.json")
    out = check_output(out if out else default, [path, geometry], replaceable=is_written_geometry, force=force)
    geo: dict = {"file": str(pathlib.Path(geometry).resolve())} if geometry else ({"eta": eta} if eta is not None else {})
    config = file_campaign(name, path, geo, method=method, holdout=holdout, seed=seed, max_iter=max_iter)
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
    with np.load(run_dir / ARRAYS_NAME) as arrays:
        dE, se, lengths = arrays["dE"], arrays["standard_errors"], arrays["lengths"]
    start = build_geometry(spec.config.geometry)
    calibrated = start.replace(errors=dE)
    unidentifiable = tuple(n for n, v in zip(PARAM_NAMES, se) if not np.isfinite(v))
    # the combinations that hide them, named from (at most) NULL_POSES of the fitted poses: the structural ones need few
    combos = identifiability(calibrated, lengths[:: max(1, len(lengths) // NULL_POSES)]).null_combinations if unidentifiable else []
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
    return CalibrationRun(report, run_dir, metrics, dE, se, out, unidentifiable, combos)
