"""Experiment configs: TOML files parsed once, at the boundary, into frozen typed objects.

The schema is documented in ``docs/configs.md``. Every error names the file,
the dotted key, the expected and the received value, and is raised before
anything runs (:class:`ConfigError`, exit status 2 in the CLI).
"""

import copy
import dataclasses
import hashlib
import itertools
import json
import pathlib
import tomllib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ucr3core import PARAM_NAMES
from ucr3core.constants import ETA_RANGE
from ucr3core.montecarlo import DISTRIBUTIONS

KINDS = ("tolerance", "sensitivity", "calibration")
BACKENDS = ("loky", "dask", "sequential")


class ConfigError(ValueError):
    """A config that cannot be run; the message names the file and the dotted key."""


# --------------------------------------------------------------------------- typed sections
@dataclass(frozen=True)
class GeometryConfig:
    eta: float = 68.0 / 50.0
    platform_radius: float = 50.0
    end_effector_length: float = 220.0
    file: str | None = None  # a geometry JSON (for instance a calibrated robot)
    errors: dict = field(default_factory=dict)  # fixed errors {name: mm} on top


@dataclass(frozen=True)
class TolerancesConfig:
    scale: float = 1.0
    overrides: dict = field(default_factory=dict)
    distribution: str = "normal"
    distributions: dict = field(default_factory=dict)


@dataclass(frozen=True)
class WorkspaceConfig:
    z_range: tuple = (300.0, 400.0)
    max_tilt: float = 85.0
    stroke: tuple = (250.0, 400.0)
    min_conditioning: float = 0.05
    n_poses: int = 256
    sampling: str = "sobol"  # sobol | random


@dataclass(frozen=True)
class ToleranceConfig:
    n_samples: int = 2000
    batch_size: int = 250
    stop_rse: float | None = None
    sobol_samples: int = 128
    sobol_poses: int = 32


@dataclass(frozen=True)
class SensitivityConfig:
    definition: str = "paper"
    orientation_length: float | None = None
    chunks: int = 8


@dataclass(frozen=True)
class CalibrationConfig:
    method: str = "lm"
    n_poses: int = 30
    n_validation: int = 100
    position_noise: float = 0.01
    orientation_noise: float = 1e-5
    true_errors: Any = "random"  # "random" (uniform within the tolerances), "paper", or {name: mm}
    poses: str = "random"  # "random", "paper" (Table 3), or an index "O1".."O4" (selected from a pool)
    pool: int = 300
    max_iter: int = 50
    tol: float = 0.01
    loss: str = "linear"


@dataclass(frozen=True)
class ExecutionConfig:
    n_jobs: int = 2
    backend: str = "loky"
    scheduler: str | None = None
    threads_per_run: int | None = None  # numba threads in each run (default: cores // n_jobs)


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

    def to_dict(self):
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign: its resolved config, parameters, seed and identity."""

    campaign: str
    index: int
    config: RunConfig
    params: tuple  # ((dotted key, value), ...) of the swept values, sorted
    seed: int  # the seed value (from the sweep's seeds / repeats)
    seed_entropy: tuple  # (campaign seed, seed value); spawn key (point index,)
    point_index: int
    config_hash: str

    @property
    def run_id(self):
        return f"{self.campaign}-{self.config_hash[:12]}"

    @property
    def params_dict(self):
        return dict(self.params)

    def seed_sequence(self):
        """The run's random stream: ``SeedSequence([campaign seed, seed]).spawn(n)[point_index]``."""
        return np.random.SeedSequence(list(self.seed_entropy), spawn_key=(self.point_index,))

    def resolved(self):
        """The resolved config as plain data (what the hash covers)."""
        return {
            "campaign": self.campaign,
            "params": dict(self.params),
            "seed": self.seed,
            "seed_entropy": list(self.seed_entropy),
            "spawn_key": [self.point_index],
            "config": self.config.to_dict(),
        }


@dataclass(frozen=True)
class Campaign:
    """A parsed experiment file."""

    name: str
    kind: str
    description: str
    seed: int
    base: RunConfig
    sweep: "Sweep"
    execution: ExecutionConfig
    path: str
    raw: dict

    def runs(self):
        """All runs, in expansion order."""
        return [self.sweep.spec(self, i) for i in range(len(self.sweep))]


# --------------------------------------------------------------------------- sweep expansion
@dataclass(frozen=True)
class Sweep:
    """Like scikit-learn's ``ParameterGrid``: a list of grids (sorted keys,
    Cartesian product each), minus the ``exclude`` combinations, times the seeds."""

    grids: tuple  # of tuples ((key, values), ...)
    exclude: tuple  # of dicts
    seeds: tuple

    def points(self):
        out = []
        for grid in self.grids:
            keys = [k for k, _ in grid]
            for values in itertools.product(*(v for _, v in grid)):
                point = tuple(zip(keys, values))
                if any(all(dict(point).get(k) == v for k, v in ex.items()) for ex in self.exclude):
                    continue
                if point not in out:
                    out.append(point)
        return out or [()]

    def __len__(self):
        return len(self.points()) * len(self.seeds)

    def __getitem__(self, i):
        points = self.points()
        if not -len(self) <= i < len(self):
            raise IndexError(f"sweep index {i} out of range for {len(self)} runs")
        i %= len(self)
        return points[i // len(self.seeds)], self.seeds[i % len(self.seeds)], i // len(self.seeds)

    def spec(self, campaign, i):
        point, seed, point_index = self[i]
        cfg = copy.deepcopy(campaign.raw)
        for key, value in point:
            _set_dotted(cfg, key, value)
        run_config = _run_config(cfg, campaign.path)
        spec = RunSpec(campaign.name, i, run_config, tuple(point), int(seed), (int(campaign.seed), int(seed)), point_index, "")
        digest = hashlib.sha256(canonical_json(spec.resolved()).encode()).hexdigest()
        return dataclasses.replace(spec, config_hash=digest)


def canonical_json(data):
    """Deterministic JSON (sorted keys, no spaces, floats as repr)."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"), default=_plain)


def _plain(v):
    if isinstance(v, tuple):
        return list(v)
    if isinstance(v, (np.integer, np.floating)):
        return v.item()
    raise TypeError(f"not JSON: {type(v).__name__}")


# --------------------------------------------------------------------------- parsing
SECTIONS = {
    "geometry": GeometryConfig,
    "tolerances": TolerancesConfig,
    "workspace": WorkspaceConfig,
    "tolerance": ToleranceConfig,
    "sensitivity": SensitivityConfig,
    "calibration": CalibrationConfig,
}
TOP_LEVEL = ("experiment", "sweep", "execution", *SECTIONS)


class _Checker:
    def __init__(self, path):
        self.path = path

    def fail(self, key, expected, got):
        raise ConfigError(f"{self.path}: '{key}' must be {expected}; got {got!r}")

    def number(self, key, v, lo=None, hi=None, integer=False, lo_open=False, allow_none=False):
        if v is None and allow_none:
            return None
        kind = "an integer" if integer else "a number"
        rng = ""
        if lo is not None or hi is not None:
            rng = f" in {'(' if lo_open else '['}{lo if lo is not None else '-inf'}, {hi if hi is not None else 'inf'}]"
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not float(v).is_integer()):
            self.fail(key, kind + rng, v)
        v = int(v) if integer else float(v)
        if not np.isfinite(v) or (lo is not None and (v <= lo if lo_open else v < lo)) or (hi is not None and v > hi):
            self.fail(key, kind + rng, v)
        return v

    def choice(self, key, v, choices):
        if v not in choices:
            self.fail(key, f"one of {list(choices)}", v)
        return v

    def pair(self, key, v, lo=None):
        if not (isinstance(v, (list, tuple)) and len(v) == 2):
            self.fail(key, "a pair [min, max] of numbers", v)
        a, b = (self.number(f"{key}[{i}]", x, lo=lo) for i, x in enumerate(v))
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


def _run_config(raw, path):
    """Validate every section and build the typed :class:`RunConfig`."""
    c = _Checker(path)
    exp = raw.get("experiment", {})
    kind = c.choice("experiment.kind", exp.get("kind"), KINDS)
    g = _section(c, raw, "geometry", GeometryConfig)
    g["eta"] = c.number("geometry.eta", g["eta"], *ETA_RANGE)
    g["platform_radius"] = c.number("geometry.platform_radius", g["platform_radius"], lo=0, lo_open=True)
    g["end_effector_length"] = c.number("geometry.end_effector_length", g["end_effector_length"], lo=0, lo_open=True)
    if g["file"] is not None:
        if not isinstance(g["file"], str):
            c.fail("geometry.file", "a path to a geometry JSON file", g["file"])
        f = pathlib.Path(g["file"])
        if not f.is_absolute():
            f = (pathlib.Path(path).parent / f).resolve()
        if not f.exists():
            c.fail("geometry.file", "an existing geometry file", str(f))
        g["file"] = str(f)
    g["errors"] = c.names("geometry.errors", g["errors"], lambda k, x: c.number(k, x, -10, 10))
    t = _section(c, raw, "tolerances", TolerancesConfig)
    t["scale"] = c.number("tolerances.scale", t["scale"], lo=0)
    t["overrides"] = c.names("tolerances.overrides", t["overrides"], lambda k, x: c.number(k, x, 0, 10))
    t["distribution"] = c.choice("tolerances.distribution", t["distribution"], DISTRIBUTIONS)
    t["distributions"] = c.names("tolerances.distributions", t["distributions"], lambda k, x: c.choice(k, x, DISTRIBUTIONS))
    w = _section(c, raw, "workspace", WorkspaceConfig)
    w["z_range"] = c.pair("workspace.z_range", w["z_range"])
    w["stroke"] = c.pair("workspace.stroke", w["stroke"], lo=0)
    w["max_tilt"] = c.number("workspace.max_tilt", w["max_tilt"], 0, 180, lo_open=True)
    w["min_conditioning"] = c.number("workspace.min_conditioning", w["min_conditioning"], 0, 0.999)
    w["n_poses"] = c.number("workspace.n_poses", w["n_poses"], 1, 100000, integer=True)
    w["sampling"] = c.choice("workspace.sampling", w["sampling"], ("sobol", "random"))
    tl = _section(c, raw, "tolerance", ToleranceConfig)
    tl["n_samples"] = c.number("tolerance.n_samples", tl["n_samples"], 2, 10**8, integer=True)
    tl["batch_size"] = c.number("tolerance.batch_size", tl["batch_size"], 1, 10**7, integer=True)
    tl["stop_rse"] = c.number("tolerance.stop_rse", tl["stop_rse"], 0, 1, lo_open=True, allow_none=True)
    tl["sobol_samples"] = c.number("tolerance.sobol_samples", tl["sobol_samples"], 0, 2**16, integer=True)
    if tl["sobol_samples"] and tl["sobol_samples"] & (tl["sobol_samples"] - 1):
        c.fail("tolerance.sobol_samples", "0 or a power of 2", tl["sobol_samples"])
    tl["sobol_poses"] = c.number("tolerance.sobol_poses", tl["sobol_poses"], 1, 10000, integer=True)
    s = _section(c, raw, "sensitivity", SensitivityConfig)
    s["definition"] = c.choice("sensitivity.definition", s["definition"], ("paper", "unit"))
    s["orientation_length"] = c.number("sensitivity.orientation_length", s["orientation_length"], 0, lo_open=True, allow_none=True)
    s["chunks"] = c.number("sensitivity.chunks", s["chunks"], 1, 1000, integer=True)
    k = _section(c, raw, "calibration", CalibrationConfig)
    k["method"] = c.choice("calibration.method", k["method"], ("paper", "lm", "map"))
    k["n_poses"] = c.number("calibration.n_poses", k["n_poses"], 4, 100000, integer=True)
    k["n_validation"] = c.number("calibration.n_validation", k["n_validation"], 0, 100000, integer=True)
    k["position_noise"] = c.number("calibration.position_noise", k["position_noise"], lo=0)
    k["orientation_noise"] = c.number("calibration.orientation_noise", k["orientation_noise"], lo=0)
    te = k["true_errors"]
    if isinstance(te, dict):
        k["true_errors"] = c.names("calibration.true_errors", te, lambda kk, x: c.number(kk, x, -10, 10))
    else:
        c.choice("calibration.true_errors", te, ("random", "paper"))
    k["poses"] = c.choice("calibration.poses", k["poses"], ("random", "paper", "O1", "O2", "O3", "O4"))
    k["pool"] = c.number("calibration.pool", k["pool"], 4, 100000, integer=True)
    k["max_iter"] = c.number("calibration.max_iter", k["max_iter"], 1, 10000, integer=True)
    k["tol"] = c.number("calibration.tol", k["tol"], 0, lo_open=True)
    k["loss"] = c.choice("calibration.loss", k["loss"], ("linear", "soft_l1", "huber", "cauchy", "arctan"))
    return RunConfig(
        kind=kind,
        geometry=GeometryConfig(**g),
        tolerances=TolerancesConfig(**t),
        workspace=WorkspaceConfig(**w),
        tolerance=ToleranceConfig(**tl),
        sensitivity=SensitivityConfig(**s),
        calibration=CalibrationConfig(**k),
    )


def _set_dotted(cfg, key, value):
    parts = key.split(".")
    node = cfg
    for p in parts[:-1]:
        node = node.setdefault(p, {})
    node[parts[-1]] = value


def _valid_keys():
    keys = set()
    for name, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            keys.add(f"{name}.{f.name}")
    return keys


def _sweep_key_ok(key):
    if key in _valid_keys() or key == "experiment.kind":
        return True
    head, _, name = key.rpartition(".")
    return head in ("geometry.errors", "tolerances.overrides", "tolerances.distributions", "calibration.true_errors") and name in PARAM_NAMES


def _parse_sweep(c, raw):
    sw = raw.get("sweep", {})
    if not isinstance(sw, dict):
        c.fail("sweep", "a table", sw)
    allowed = {"grid", "grids", "exclude", "seeds", "repeats"}
    for key in sw:
        if key not in allowed:
            c.fail(f"sweep.{key}", f"one of the keys {sorted(allowed)}", key)
    if "grid" in sw and "grids" in sw:
        c.fail("sweep", "either 'grid' or 'grids', not both", sorted(sw))
    grids_raw = [sw["grid"]] if "grid" in sw else sw.get("grids", [{}])
    if not isinstance(grids_raw, list) or not grids_raw:
        c.fail("sweep.grids", "a non-empty list of tables {dotted key = [values]}", grids_raw)
    grids = []
    for gi, grid in enumerate(grids_raw):
        where = "sweep.grid" if "grid" in sw else f"sweep.grids[{gi}]"
        if not isinstance(grid, dict):
            c.fail(where, "a table {dotted key = [values]}", grid)
        items = []
        for key in sorted(grid):
            values = grid[key]
            if not _sweep_key_ok(key):
                c.fail(f"{where}.\"{key}\"", "a dotted config key such as 'geometry.eta' or 'tolerances.scale'", key)
            if not isinstance(values, list) or not values:
                c.fail(f"{where}.\"{key}\"", "a non-empty list of values", values)
            items.append((key, tuple(values)))
        grids.append(tuple(items))
    exclude = sw.get("exclude", [])
    if not isinstance(exclude, list) or not all(isinstance(e, dict) for e in exclude):
        c.fail("sweep.exclude", "a list of tables {dotted key = value}", exclude)
    for e in exclude:
        for key in e:
            if not _sweep_key_ok(key):
                c.fail(f"sweep.exclude.\"{key}\"", "a dotted config key", key)
    if "seeds" in sw and "repeats" in sw:
        c.fail("sweep", "either 'seeds' or 'repeats', not both", sorted(sw))
    if "seeds" in sw:
        seeds = sw["seeds"]
        if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds):
            c.fail("sweep.seeds", "a non-empty list of non-negative integers", seeds)
        if len(set(seeds)) != len(seeds):
            c.fail("sweep.seeds", "distinct seeds", seeds)
    else:
        repeats = c.number("sweep.repeats", sw.get("repeats", 1), 1, 10**6, integer=True)
        seeds = list(range(repeats))
    sweep = Sweep(tuple(grids), tuple(dict(e) for e in exclude), tuple(seeds))
    if len(sweep.points()) == 1 and sweep.points()[0] == () and any(grids_raw):
        c.fail("sweep", "at least one combination left after 'exclude'", "an empty sweep")
    if grids_raw != [{}] and not sweep.points():
        c.fail("sweep", "at least one combination left after 'exclude'", "an empty sweep")
    return sweep


def load_campaign(path, overrides=None):
    """Parse and validate an experiment file into a :class:`Campaign`.

    Every run of the sweep is built (and so validated) here: a value out of
    range in any combination is reported before anything runs.

    Parameters
    ----------
    path : path-like
    overrides : dict, optional
        ``{dotted key: value}`` applied to the file's contents first (used by
        the CLI's ``--jobs``).
    """
    path = pathlib.Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such experiment file") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot be read: {exc}") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    for key, value in (overrides or {}).items():
        _set_dotted(raw, key, value)
    c = _Checker(path)
    for key in raw:
        if key not in TOP_LEVEL:
            c.fail(key, f"one of the tables {list(TOP_LEVEL)}", key)
    exp = raw.get("experiment")
    if not isinstance(exp, dict):
        c.fail("experiment", "a table with at least 'kind'", exp)
    for key in exp:
        if key not in ("name", "kind", "description", "seed"):
            c.fail(f"experiment.{key}", "one of the keys ['description', 'kind', 'name', 'seed']", key)
    name = exp.get("name", path.stem)
    if not (isinstance(name, str) and name and all(ch.isalnum() or ch in "-_" for ch in name)):
        c.fail("experiment.name", "a name of letters, digits, '-' and '_'", name)
    seed = c.number("experiment.seed", exp.get("seed", 0), 0, 2**63 - 1, integer=True)
    description = exp.get("description", "")
    ex = raw.get("execution", {})
    if not isinstance(ex, dict):
        c.fail("execution", "a table", ex)
    for key in ex:
        if key not in ("n_jobs", "backend", "scheduler", "threads_per_run"):
            c.fail(f"execution.{key}", "one of the keys ['backend', 'n_jobs', 'scheduler', 'threads_per_run']", key)
    execution = ExecutionConfig(
        n_jobs=c.number("execution.n_jobs", ex.get("n_jobs", 2), 1, 1024, integer=True),
        backend=c.choice("execution.backend", ex.get("backend", "loky"), BACKENDS),
        scheduler=ex.get("scheduler"),
        threads_per_run=c.number("execution.threads_per_run", ex.get("threads_per_run"), 1, 1024, integer=True, allow_none=True),
    )
    if execution.backend == "dask" and not execution.scheduler:
        c.fail("execution.scheduler", "the address of a Dask scheduler with backend 'dask'", None)
    base = _run_config(raw, path)
    sweep = _parse_sweep(c, raw)
    campaign = Campaign(name, base.kind, str(description), seed, base, sweep, execution, str(path), raw)
    specs = campaign.runs()  # validates every combination
    ids = [s.run_id for s in specs]
    if len(set(ids)) != len(ids):
        c.fail("sweep", "combinations that give distinct runs", "duplicate runs")
    return campaign
