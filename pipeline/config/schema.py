"""The sections of an experiment file: frozen, typed dataclasses, and the checks
that turn a section's TOML table into one.

Defaults and option lists come from the numerical core, which declares them
once (:mod:`ucr3core.validation`): the workspace limits are ``Workspace``'s
fields, the geometry defaults ``Geometry``'s, the solver options the
``Literal`` lists of :mod:`ucr3core.calibration`, :mod:`ucr3core.sensitivity`,
:mod:`ucr3core.identifiability`, :mod:`ucr3core.distributions` and
:mod:`ucr3core.workspace`. Only the pipeline's own limits (sample counts,
chunks) are declared here. Every check names the file and the dotted key
(:class:`ConfigError`).
"""

import dataclasses
import inspect
import pathlib
from dataclasses import dataclass, field
from typing import Any, Literal, NoReturn

from ucr3core import PARAM_NAMES, Geometry, Workspace, calibrate, sensitivity_coefficients, tolerance_study
from ucr3core.calibration import LMOptions, PaperOptions
from ucr3core.options import (
    DEFINITIONS,
    DISTRIBUTIONS,
    ETA_RANGE,
    INDICES,
    LOSSES,
    MAX_TILT_RANGE,
    METHODS,
    MIN_CONDITIONING_RANGE,
    SAMPLINGS,
    SCALE_RANGE,
    STOP_RSE_RANGE,
)
from ucr3core.validation import Interval, options

from ..execution.launchers import DEFAULT_BACKEND, Backend
from ..io.calibrate import DEFAULT_METHOD

#: The kinds of run an experiment file can ask for (one runner each, :mod:`pipeline.execution.kinds`).
Kind = Literal["tolerance", "sensitivity", "calibration"]
KINDS = options(Kind)
#: Where a simulated calibration's poses come from, besides the core's observability indices.
POSE_SOURCES = ("random", "paper", *INDICES)
#: The true errors of a simulated calibration, when not a table of values.
TRUE_ERRORS = ("random", "paper")


class ConfigError(ValueError):
    """A config that cannot be run; the message names the file and the dotted key
    (also as ``key``, with the received value as ``got``, when one key is at fault)."""

    def __init__(self, message: str, key: str | None = None, got: Any = None):
        super().__init__(message)
        self.key, self.got = key, got


def _default(owner: Any, name: str) -> Any:
    """The default of ``name``: a dataclass field of ``owner``, or a parameter of the function ``owner``."""
    if dataclasses.is_dataclass(owner):
        return {f.name: f.default for f in dataclasses.fields(owner)}[name]
    return inspect.signature(owner).parameters[name].default


# --------------------------------------------------------------------------- typed sections
@dataclass(frozen=True)
class GeometryConfig:
    eta: float = _default(Geometry, "eta")
    platform_radius: float = _default(Geometry, "platform_radius")
    end_effector_length: float = _default(Geometry, "end_effector_length")
    file: str | None = None  # a geometry JSON (for instance a calibrated robot)
    errors: dict = field(default_factory=dict)  # fixed errors {name: mm} on top
    file_sha256: str | None = None  # set by the loader: the geometry file's contents are part of the run's identity


@dataclass(frozen=True)
class TolerancesConfig:
    scale: float = _default(tolerance_study, "scale")
    overrides: dict = field(default_factory=dict)
    distribution: str = _default(tolerance_study, "distribution")
    distributions: dict = field(default_factory=dict)


@dataclass(frozen=True)
class WorkspaceConfig:
    z_range: tuple = _default(Workspace, "z_range")
    max_tilt: float = _default(Workspace, "max_tilt")
    stroke: tuple = _default(Workspace, "stroke")
    min_conditioning: float = _default(Workspace, "min_conditioning")
    n_poses: int = 256
    sampling: str = _default(Workspace.sample, "method")


@dataclass(frozen=True)
class ToleranceConfig:
    n_samples: int = 2000
    batch_size: int = 250
    stop_rse: float | None = None
    sobol_samples: int = 128
    sobol_poses: int = 32


@dataclass(frozen=True)
class SensitivityConfig:
    definition: str = _default(sensitivity_coefficients, "definition")
    orientation_length: float | None = None
    chunks: int = 8


@dataclass(frozen=True)
class CalibrationConfig:
    method: str = DEFAULT_METHOD  # the pipeline's choice; calibrate() itself defaults to the paper's method
    n_poses: int = 30
    n_validation: int = 100
    position_noise: float = 0.01
    orientation_noise: float = 1e-5
    true_errors: Any = "random"  # "random" (uniform within the tolerances), "paper", or {name: mm}
    poses: str = "random"  # "random", "paper" (Table 3), or an index "O1".."O4" (selected from a pool)
    pool: int = 300
    max_iter: int = _default(calibrate, "max_iter")
    tol: float = _default(PaperOptions, "tol")
    loss: str = _default(LMOptions, "loss")
    # real data: a measurement file (relative to the config) instead of simulated poses
    measurements: str | None = None
    holdout: float = 0.2  # fraction of the file's poses held out for validation (none below 10 poses)
    holdout_seed: int = 0  # seed of that split (as ucr3 calibrate --seed)
    measurements_sha256: str | None = None  # set by the loader: the file's contents are part of the run's identity


@dataclass(frozen=True)
class RunConfig:
    """Everything one run needs, with the sweep values applied."""

    kind: str
    geometry: GeometryConfig
    tolerances: TolerancesConfig
    workspace: WorkspaceConfig
    tolerance: ToleranceConfig
    sensitivity: SensitivityConfig
    calibration: CalibrationConfig

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class ExecutionConfig:
    """The ``[execution]`` table: how a campaign runs (not part of any run's identity)."""

    n_jobs: int = 2
    backend: Backend = DEFAULT_BACKEND
    scheduler: str | None = None
    threads_per_run: int | None = None  # numba threads in each run (default: cores // n_jobs)



SECTIONS = {
    "geometry": GeometryConfig,
    "tolerances": TolerancesConfig,
    "workspace": WorkspaceConfig,
    "tolerance": ToleranceConfig,
    "sensitivity": SensitivityConfig,
    "calibration": CalibrationConfig,
}

#: The pipeline's own limits (the core's ranges are imported above).
ANY = Interval()
POSITIVE = Interval(0, None, "neither")
NON_NEGATIVE = Interval(0, None)
ERROR_MM = Interval(-10, 10)  # a fixed or true parameter error, mm
TOLERANCE_MM = Interval(0, 10)
HOLDOUT = Interval(0, 1, "left")  # [0, 1)
SEED_VALUE = Interval(0, 2**63 - 1, integer=True)
N_POSES = Interval(1, 100000, integer=True)
N_SAMPLES = Interval(2, 10**8, integer=True)
BATCH_SIZE = Interval(1, 10**7, integer=True)
SOBOL_SAMPLES = Interval(0, 2**16, integer=True)
SOBOL_POSES = Interval(1, 10000, integer=True)
CHUNKS = Interval(1, 1000, integer=True)
CALIBRATION_POSES = Interval(4, 100000, integer=True)
N_VALIDATION = Interval(0, 100000, integer=True)
MAX_ITER = Interval(1, 10000, integer=True)


class Checker:
    """Checks of one file's values; every failure is a :class:`ConfigError` naming the file and key."""

    def __init__(self, path):
        self.path = path

    def fail(self, key: str, expected: str, got: Any) -> NoReturn:
        raise ConfigError(f"{self.path}: '{key}' must be {expected}; got {got!r}", key, got)

    def number(self, key, v, interval=NON_NEGATIVE, allow_none=False):
        """``v`` as a float (an int for an integer interval) when it lies in ``interval``."""
        if v is None and allow_none:
            return None
        if v not in interval:
            self.fail(key, interval.describe(), v)
        return int(v) if interval.integer else float(v)

    def choice(self, key, v, choices):
        if v not in choices:
            self.fail(key, f"one of {list(choices)}", v)
        return v

    def pair(self, key, v, interval=ANY):
        if not (isinstance(v, (list, tuple)) and len(v) == 2):
            self.fail(key, "a pair [min, max] of numbers", v)
        a, b = (self.number(f"{key}[{i}]", x, interval) for i, x in enumerate(v))
        if not a < b:
            self.fail(key, "a pair [min, max] with min < max", v)
        return (a, b)

    def names(self, key, v, value_check):
        if not isinstance(v, dict):
            self.fail(key, "a table {parameter name = value}", v)
        for name, x in v.items():
            if name not in PARAM_NAMES:
                self.fail(f"{key}.{name}", f"a parameter name of {list(PARAM_NAMES)}", name)
            value_check(f"{key}.{name}", x)
        return dict(sorted(v.items()))


def _section(check, raw, name, cls):
    data = raw.get(name, {})
    if not isinstance(data, dict):
        check.fail(name, "a table", data)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in fields:
            check.fail(f"{name}.{key}", f"one of the keys {sorted(fields)}", key)
    values = {k: data.get(k, f.default if f.default is not dataclasses.MISSING else f.default_factory()) for k, f in fields.items()}
    return values


def _geometry_file(c, value, path):
    """The absolute path of a geometry file and the SHA-256 of its contents, read and
    checked here (a regular file of at most MAX_GEOMETRY_BYTES that
    :func:`~pipeline.io.measurements.load_geometry` accepts, with finite values)."""
    from ..io.measurements import MeasurementError, geometry_digest

    if not isinstance(value, str) or not value:
        c.fail("geometry.file", "a path to a geometry JSON file", value)
    f = pathlib.Path(value)
    if not f.is_absolute():
        f = (pathlib.Path(path).parent / f).resolve()
    try:
        return str(f), geometry_digest(f)
    except MeasurementError as exc:
        c.fail("geometry.file", "a readable geometry file", str(exc))


def _measurement_file(c, value, path):
    """The absolute path of a measurement file and the SHA-256 of its contents, read and
    checked here (:func:`~pipeline.io.measurements.read_measurements`) so a bad file is
    refused before anything runs."""
    from ..io.measurements import MeasurementError, measurement_digest

    if not isinstance(value, str) or not value:
        c.fail("calibration.measurements", "a path to a measurement file (.csv or .parquet)", value)
    f = pathlib.Path(value)
    if not f.is_absolute():
        f = (pathlib.Path(path).parent / f).resolve()
    try:
        return str(f), measurement_digest(f)
    except MeasurementError as exc:
        c.fail("calibration.measurements", "a readable measurement file", str(exc))


def run_config(raw: dict, path) -> RunConfig:
    """Validate every section of the (sweep-applied) file contents ``raw`` and build the typed :class:`RunConfig`."""
    c = Checker(path)
    exp = raw.get("experiment", {})
    kind = c.choice("experiment.kind", exp.get("kind"), KINDS)
    g = _section(c, raw, "geometry", GeometryConfig)
    g["eta"] = c.number("geometry.eta", g["eta"], ETA_RANGE)
    g["platform_radius"] = c.number("geometry.platform_radius", g["platform_radius"], POSITIVE)
    g["end_effector_length"] = c.number("geometry.end_effector_length", g["end_effector_length"], POSITIVE)
    if g["file_sha256"] is not None and (raw.get("geometry") or {}).get("file_sha256") is not None:
        c.fail("geometry.file_sha256", "no value: ucr3 sets it from the geometry file", g["file_sha256"])
    if g["file"] is not None:
        g["file"], g["file_sha256"] = _geometry_file(c, g["file"], path)
    g["errors"] = c.names("geometry.errors", g["errors"], lambda k, x: c.number(k, x, ERROR_MM))
    t = _section(c, raw, "tolerances", TolerancesConfig)
    t["scale"] = c.number("tolerances.scale", t["scale"], SCALE_RANGE)
    t["overrides"] = c.names("tolerances.overrides", t["overrides"], lambda k, x: c.number(k, x, TOLERANCE_MM))
    t["distribution"] = c.choice("tolerances.distribution", t["distribution"], DISTRIBUTIONS)
    t["distributions"] = c.names("tolerances.distributions", t["distributions"], lambda k, x: c.choice(k, x, DISTRIBUTIONS))
    w = _section(c, raw, "workspace", WorkspaceConfig)
    w["z_range"] = c.pair("workspace.z_range", w["z_range"])
    w["stroke"] = c.pair("workspace.stroke", w["stroke"], NON_NEGATIVE)
    w["max_tilt"] = c.number("workspace.max_tilt", w["max_tilt"], MAX_TILT_RANGE)
    w["min_conditioning"] = c.number("workspace.min_conditioning", w["min_conditioning"], MIN_CONDITIONING_RANGE)
    w["n_poses"] = c.number("workspace.n_poses", w["n_poses"], N_POSES)
    w["sampling"] = c.choice("workspace.sampling", w["sampling"], SAMPLINGS)
    tl = _section(c, raw, "tolerance", ToleranceConfig)
    tl["n_samples"] = c.number("tolerance.n_samples", tl["n_samples"], N_SAMPLES)
    tl["batch_size"] = c.number("tolerance.batch_size", tl["batch_size"], BATCH_SIZE)
    tl["stop_rse"] = c.number("tolerance.stop_rse", tl["stop_rse"], STOP_RSE_RANGE, allow_none=True)
    tl["sobol_samples"] = c.number("tolerance.sobol_samples", tl["sobol_samples"], SOBOL_SAMPLES)
    if tl["sobol_samples"] and tl["sobol_samples"] & (tl["sobol_samples"] - 1):
        c.fail("tolerance.sobol_samples", "0 or a power of 2", tl["sobol_samples"])
    tl["sobol_poses"] = c.number("tolerance.sobol_poses", tl["sobol_poses"], SOBOL_POSES)
    s = _section(c, raw, "sensitivity", SensitivityConfig)
    s["definition"] = c.choice("sensitivity.definition", s["definition"], DEFINITIONS)
    s["orientation_length"] = c.number("sensitivity.orientation_length", s["orientation_length"], POSITIVE, allow_none=True)
    s["chunks"] = c.number("sensitivity.chunks", s["chunks"], CHUNKS)
    k = _section(c, raw, "calibration", CalibrationConfig)
    k["method"] = c.choice("calibration.method", k["method"], METHODS)
    k["n_poses"] = c.number("calibration.n_poses", k["n_poses"], CALIBRATION_POSES)
    k["n_validation"] = c.number("calibration.n_validation", k["n_validation"], N_VALIDATION)
    k["position_noise"] = c.number("calibration.position_noise", k["position_noise"], NON_NEGATIVE)
    k["orientation_noise"] = c.number("calibration.orientation_noise", k["orientation_noise"], NON_NEGATIVE)
    te = k["true_errors"]
    if isinstance(te, dict):
        k["true_errors"] = c.names("calibration.true_errors", te, lambda kk, x: c.number(kk, x, ERROR_MM))
    else:
        c.choice("calibration.true_errors", te, TRUE_ERRORS)
    k["poses"] = c.choice("calibration.poses", k["poses"], POSE_SOURCES)
    k["pool"] = c.number("calibration.pool", k["pool"], CALIBRATION_POSES)
    k["max_iter"] = c.number("calibration.max_iter", k["max_iter"], MAX_ITER)
    k["tol"] = c.number("calibration.tol", k["tol"], POSITIVE)
    k["loss"] = c.choice("calibration.loss", k["loss"], LOSSES)
    k["holdout"] = c.number("calibration.holdout", k["holdout"], HOLDOUT)
    k["holdout_seed"] = c.number("calibration.holdout_seed", k["holdout_seed"], SEED_VALUE)
    if k["measurements_sha256"] is not None and (raw.get("calibration") or {}).get("measurements_sha256") is not None:
        c.fail("calibration.measurements_sha256", "no value: ucr3 sets it from the measurement file", k["measurements_sha256"])
    if k["measurements"] is not None:
        k["measurements"], k["measurements_sha256"] = _measurement_file(c, k["measurements"], path)
    return RunConfig(
        kind=kind,
        geometry=GeometryConfig(**g),
        tolerances=TolerancesConfig(**t),
        workspace=WorkspaceConfig(**w),
        tolerance=ToleranceConfig(**tl),
        sensitivity=SensitivityConfig(**s),
        calibration=CalibrationConfig(**k),
    )


def valid_keys() -> set:
    """Every dotted key of the sections (``geometry.eta``, ...)."""
    return {f"{name}.{f.name}" for name, cls in SECTIONS.items() for f in dataclasses.fields(cls)}


#: Sections whose keys are parameter names.
NAMED_TABLES = ("geometry.errors", "tolerances.overrides", "tolerances.distributions", "calibration.true_errors")


def sweepable(key: str) -> bool:
    """Whether a dotted key can be swept (a section key, ``experiment.kind``, or a parameter of a named table)."""
    if key in valid_keys() or key == "experiment.kind":
        return True
    head, _, name = key.rpartition(".")
    return head in NAMED_TABLES and name in PARAM_NAMES

