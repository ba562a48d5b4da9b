"""The sections of an experiment file: frozen, typed dataclasses, and the checks
that turn a section's TOML table into one.

Here are the sections every kind shares (``[geometry]``, ``[tolerances]``,
``[workspace]``), the :class:`Checker` of one file and :func:`run_config`,
which assembles a :class:`RunConfig` from them and the sections of the kinds
(each kind owns its own: :mod:`pipeline.kinds`). Defaults and option lists
come from the numerical core, which declares them once
(:mod:`ucr3core.validation`): the workspace limits are ``Workspace``'s fields,
the geometry defaults ``Geometry``'s, the option lists those of
:mod:`ucr3core.options`. Every check names the file and the dotted key
(:class:`ConfigError`).
"""

import dataclasses
import functools
import pathlib
from dataclasses import dataclass, field
from typing import Any, NoReturn

from ucr3core import (
    DISTRIBUTIONS,
    ETA_RANGE,
    MAX_TILT_RANGE,
    MIN_CONDITIONING_RANGE,
    PARAM_NAMES,
    SAMPLINGS,
    SCALE_RANGE,
    Distribution,
    Geometry,
    Interval,
    Sampling,
    Workspace,
    tolerance_study,
)

from ..io.files import QUOTE_CHARS, quoted
from ..kinds import registry
from ..kinds.base import ERROR_MM, default_of
from ..kinds.constraints import ANY, NON_NEGATIVE, POSITIVE, Choice, Names, Number, Pair, check_section, checked
from ..options import DEFAULT_BACKEND, MAX_POSES, LauncherBackend


class ConfigError(ValueError):
    """A config that cannot be run; the message names the file and the dotted key
    (also as ``key``, with the received value as ``got``, when one key is at fault)."""

    def __init__(self, message: str, key: str | None = None, got: Any = None):
        super().__init__(message)
        self.key, self.got = key, got


# --------------------------------------------------------------------------- typed sections


#: The shared sections' own limits (the core's ranges are imported above; each kind declares its own).
TOLERANCE_MM = Interval(0, 10)
N_POSES = Interval(1, MAX_POSES, integer=True)


@dataclass(frozen=True)
class GeometryConfig:
    eta: float = checked(default_of(Geometry, "eta"), Number(ETA_RANGE))
    platform_radius: float = checked(default_of(Geometry, "platform_radius"), Number(POSITIVE))
    end_effector_length: float = checked(default_of(Geometry, "end_effector_length"), Number(POSITIVE))
    file: str | None = None  # a geometry JSON (for instance a calibrated robot)
    errors: dict[str, float] = checked(default_factory=dict, check=Names(Number(ERROR_MM), absent=0.0))  # fixed errors {name: mm} on top
    file_sha256: str | None = None  # set by the loader: the geometry file's contents are part of the run's identity


@dataclass(frozen=True)
class TolerancesConfig:
    scale: float = checked(default_of(tolerance_study, "scale"), Number(SCALE_RANGE))
    overrides: dict[str, float] = checked(default_factory=dict, check=Names(Number(TOLERANCE_MM)))
    distribution: Distribution = checked(default_of(tolerance_study, "distribution"), Choice(DISTRIBUTIONS))
    distributions: dict[str, Distribution] = checked(default_factory=dict, check=Names(Choice(DISTRIBUTIONS)))


@dataclass(frozen=True)
class WorkspaceConfig:
    z_range: tuple = checked(default_of(Workspace, "z_range"), Pair(ANY))
    max_tilt: float = checked(default_of(Workspace, "max_tilt"), Number(MAX_TILT_RANGE))
    stroke: tuple = checked(default_of(Workspace, "stroke"), Pair(NON_NEGATIVE))
    min_conditioning: float = checked(default_of(Workspace, "min_conditioning"), Number(MIN_CONDITIONING_RANGE))
    n_poses: int = checked(256, Number(N_POSES))
    sampling: Sampling = checked(default_of(Workspace.sample, "method"), Choice(SAMPLINGS))
    poses: str | None = None  # a task pose file (CSV or Parquet): every design is scored on exactly these poses
    poses_sha256: str | None = None  # set by the loader: the pose file's contents are part of the run's identity


@dataclass(frozen=True)
class RunConfig:
    """Everything one run needs, with the sweep values applied: the kind's name, the
    sections every kind shares, and the kinds' own sections (``sections``, by table name;
    each also an attribute: ``cfg.tolerance``). Which kinds' sections a run holds:
    :func:`run_config`."""

    kind: str
    geometry: GeometryConfig
    tolerances: TolerancesConfig
    workspace: WorkspaceConfig
    sections: dict = field(default_factory=dict)

    def __getattr__(self, name: str) -> Any:
        sections = self.__dict__.get("sections")
        if sections is not None and name in sections:
            return sections[name]
        raise AttributeError(f"{type(self).__name__!r} object has no attribute or section {name!r}")

    def to_dict(self) -> dict:
        """The run's config as plain data (``config.json``): the shared sections and the ones it holds."""
        shared = {"kind": self.kind, "geometry": self.geometry, "tolerances": self.tolerances, "workspace": self.workspace}
        return {k: v if isinstance(v, str) else identity_dict(v) for k, v in {**shared, **self.sections}.items()}

    def identity(self, data: dict | None = None) -> dict:
        """What the run's id covers: :meth:`to_dict` (or ``data``, its value) and the defaults of
        each :attr:`~pipeline.kinds.base.Kind.legacy_identity` kind's section the run does not hold.

        Those three sections were once part of every run; hashing their defaults where they
        are not held keeps the id of every run whose file gave no section of another kind."""
        out = dict(self.to_dict() if data is None else data)
        out.update({section: values for section, values in legacy_defaults().items() if section not in out})
        return out


@dataclass(frozen=True)
class ExecutionConfig:
    """The ``[execution]`` table: how a campaign runs (not part of any run's identity)."""

    n_jobs: int = 2
    backend: LauncherBackend = DEFAULT_BACKEND
    scheduler: str | None = None
    threads_per_run: int | None = None  # numba threads in each run (default: cores // n_jobs)


#: The sections every kind shares (each kind adds its own, :mod:`pipeline.kinds`).
SHARED_SECTIONS = {
    "geometry": GeometryConfig,
    "tolerances": TolerancesConfig,
    "workspace": WorkspaceConfig,
}


def sections() -> dict:
    """Every section an experiment file may hold: ``{table name: dataclass}``, the shared ones first."""
    return {**SHARED_SECTIONS, **{k.section: k.config for k in registry.all_kinds() if k.section}}


@functools.cache
def legacy_defaults() -> dict:
    """``{section: its defaults as plain data}`` of the kinds whose defaults every run's
    identity covers (:meth:`RunConfig.identity`)."""
    return {k.section: identity_dict(k.config()) for k in registry.all_kinds() if k.legacy_identity and k.section and k.config}


def identity_dict(section: Any) -> dict:
    """A section's values as plain data, as a run's identity covers them: every field, but a
    :data:`~pipeline.kinds.base.WHEN_SET` field at its default."""
    out = dataclasses.asdict(section)
    for f in dataclasses.fields(section):
        if f.metadata.get("identity") == "when set" and out[f.name] == _default_value(f):
            del out[f.name]
    return out


def _default_value(f: dataclasses.Field) -> Any:
    """The default of a dataclass field (its default, or its factory's value)."""
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    raise TypeError(f"the section field {f.name!r} has no default")


class Checker:
    """Checks of one file's values; every failure is a :class:`ConfigError` naming the file and key."""

    def __init__(self, path, raw=None):
        self.path = path
        self.raw = raw or {}

    def given(self, key: str) -> bool:
        """Whether the file itself sets the dotted ``key`` (not a default)."""
        node: Any = self.raw
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node:
                return False
            node = node[part]
        return node is not None

    def section(self, name, cls):
        """The values of the table ``name`` for the dataclass ``cls``: the file's over the defaults; unknown keys fail."""
        data = self.raw.get(name, {})
        if not isinstance(data, dict):
            self.fail(name, "a table", data)
        fields = {f.name: f for f in dataclasses.fields(cls)}
        for key in data:
            if key not in fields:
                self.fail(f"{name}.{key}", f"one of the keys {sorted(fields)}", key)
        return {k: data.get(k, _default_value(f)) for k, f in fields.items()}

    def file(self, key: str, value: Any, digest: Any, what: str, readable: str) -> tuple[str, str]:
        """The absolute path of the file that ``key`` names (relative to the experiment file)
        and ``digest(path)``, the SHA-256 of its contents, which reads and checks it here so that
        a bad file is refused before anything runs; ``what`` and ``readable`` say what was
        expected of the value and of the file."""
        from ..io.measurements import MeasurementError

        if not isinstance(value, str) or not value:
            self.fail(key, f"a path to {what}", value)
        f = pathlib.Path(value)
        if not f.is_absolute():
            f = (pathlib.Path(self.path).parent / f).resolve()
        try:
            return str(f), digest(f)
        except MeasurementError as exc:  # the file's own message, whole: it names the file, the row and the column
            self.fail(key, readable, str(exc), cut=False)

    def fail(self, key: str, expected: str, got: Any, cut: bool = True) -> NoReturn:
        """Refuse ``key``: the message quotes at most about 80 characters of the key and of the
        received value ``got`` (all of it with ``cut=False``: a file's own message)."""
        shown = key if len(key) <= QUOTE_CHARS and key.isprintable() else quoted(key)[1:-1]  # a line break in a key stays on the line
        raise ConfigError(f"{self.path}: '{shown}' must be {expected}; got {quoted(got) if cut else repr(got)}", key, got)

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

    def names(self, key, v, value_check, absent=None):
        """A table ``{parameter name = value}``, each value as ``value_check`` returns it (a number
        as a float: ``1`` and ``1.0`` are one value), sorted by name; an entry equal to
        ``absent`` (when not None), the value a name takes when the table does not give it, left
        out (so that giving it is the same config as not)."""
        if not isinstance(v, dict):
            self.fail(key, "a table {parameter name = value}", v)
        out = {}
        for name, x in v.items():
            if name not in PARAM_NAMES:
                self.fail(f"{key}.{name}", f"a parameter name of {list(PARAM_NAMES)}", name)
            out[name] = value_check(f"{key}.{name}", x)
        return {name: x for name, x in sorted(out.items()) if absent is None or x != absent}


def set_dotted(cfg: dict, key: str, value) -> None:
    """Set ``cfg["a"]["b"] = value`` for ``key = "a.b"`` (tables created as needed); a
    :class:`~pipeline.config.ConfigError` when a part of the key is a value, not a table."""
    parts = key.split(".")
    node = cfg
    for i, p in enumerate(parts[:-1]):
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise ConfigError(f"'{key}': '{'.'.join(parts[: i + 1])}' is a value ({quoted(node)}), not a table: nothing can be set below it", key, value)
    node[parts[-1]] = value


def run_config(raw: dict, path) -> RunConfig:
    """Validate every section of the (sweep-applied) file contents ``raw`` and build the typed :class:`RunConfig`."""
    c = Checker(path, raw)
    exp = raw.get("experiment", {})
    kind = c.choice("experiment.kind", exp.get("kind"), registry.names())
    g = check_section(c, "geometry", GeometryConfig, c.section("geometry", GeometryConfig))
    if g["file_sha256"] is not None and c.given("geometry.file_sha256"):
        c.fail("geometry.file_sha256", "no value: ucr3 sets it from the geometry file", g["file_sha256"])
    if g["file"] is not None:
        from ..io.measurements import geometry_digest  # a regular file of at most MAX_GEOMETRY_BYTES that load_geometry accepts

        g["file"], g["file_sha256"] = c.file("geometry.file", g["file"], geometry_digest, "a geometry JSON file", "a readable geometry file")
    t = check_section(c, "tolerances", TolerancesConfig, c.section("tolerances", TolerancesConfig))
    w = check_section(c, "workspace", WorkspaceConfig, c.section("workspace", WorkspaceConfig))
    if w["poses_sha256"] is not None and c.given("workspace.poses_sha256"):
        c.fail("workspace.poses_sha256", "no value: ucr3 sets it from the pose file", w["poses_sha256"])
    if w["poses"] is not None:
        from ..io.measurements import pose_file_digest  # a regular file that read_task_poses accepts

        w["poses"], w["poses_sha256"] = c.file(
            "workspace.poses", w["poses"], pose_file_digest, "a task pose file (CSV or Parquet)", "a readable task pose file"
        )
    mine = registry.lookup(kind)
    held = {mine.section, *mine.reads} if mine is not None else set()
    own = {}
    for k in registry.all_kinds():  # a kind's section is checked when the file has it, kept in the runs that read it
        if k.section and k.config is not None and (k.section in held or k.section in raw):
            typed = k.check(c, c.section(k.section, k.config))
            if k.section in held:
                own[k.section] = typed
    return RunConfig(
        kind=kind,
        geometry=GeometryConfig(**g),
        tolerances=TolerancesConfig(**t),
        workspace=WorkspaceConfig(**w),
        sections=own,
    )


#: Keys that are not a design's: sizes, sampling methods and the task; with common random
#: numbers, runs that differ in them get streams of their own.
NOT_DESIGN = ("workspace.n_poses", "workspace.sampling", "workspace.poses")


def is_design_key(key: str) -> bool:
    """Whether a dotted key is a design key: of the geometry, the tolerances or the
    workspace limits. Runs of a campaign that differ only in design keys share their random
    streams when common random numbers are on (:mod:`pipeline.config.sweep`)."""
    return key.split(".")[0] in ("geometry", "tolerances", "workspace") and key not in NOT_DESIGN


def valid_keys() -> set:
    """Every dotted key of the sections (``geometry.eta``, ...)."""
    return {f"{name}.{f.name}" for name, cls in sections().items() for f in dataclasses.fields(cls)}


#: Shared tables whose keys are parameter names (each kind names its own: ``named_tables``).
NAMED_TABLES = ("geometry.errors", "tolerances.overrides", "tolerances.distributions")


def named_tables() -> tuple:
    """Every table whose keys are parameter names."""
    return (*NAMED_TABLES, *(t for k in registry.all_kinds() for t in k.named_tables))


def sweepable(key: str) -> bool:
    """Whether a dotted key can be swept (a section key, ``experiment.kind``, or a parameter of a named table)."""
    if key in valid_keys() or key == "experiment.kind" or (key.startswith("defaults.") and key.count(".") == 1):  # a config group's choice
        return True
    head, _, name = key.rpartition(".")
    return head in named_tables() and name in PARAM_NAMES
