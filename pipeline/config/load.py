"""Experiment files: TOML parsed once, at the boundary, into a :class:`Campaign`.

The schema is documented in ``docs/configs.md``. Every error names the file,
the dotted key, the expected and the received value, and is raised before
anything runs (:class:`~pipeline.config.schema.ConfigError`, exit status 2 in
the CLI).
"""

import copy
import dataclasses
import functools
import pathlib
import re
import tomllib
from dataclasses import dataclass
from typing import Any

from ucr3core import Interval

from ..io.files import MAX_DEPTH, MAX_NAME, PathLike, quoted, read_bounded, too_deep, valid_name
from ..kinds import registry
from ..kinds.build import unreachable
from ..options import BACKENDS
from .groups import resolve as resolve_groups
from .overrides import apply_overrides
from .schema import Checker, ConfigError, ExecutionConfig, RunConfig, run_config, sections, set_dotted, sweepable
from .sweep import RunSpec, Sweep

OWN_TABLES = ("experiment", "sweep", "execution", "defaults")


def top_level() -> tuple:
    """The tables an experiment file may hold: its own, then every section."""
    return (*OWN_TABLES, *sections())


SEED = Interval(0, 2**63 - 1, integer=True)
REPEATS = Interval(1, 10**6, integer=True)
N_JOBS = Interval(1, 1024, integer=True)


EXECUTION_KEYS = tuple(f.name for f in dataclasses.fields(ExecutionConfig))


@dataclass(frozen=True)
class Campaign:
    """A parsed experiment file."""

    name: str
    kind: str
    description: str
    seed: int
    base: RunConfig
    sweep: Sweep
    execution: ExecutionConfig
    path: str
    raw: dict
    overrides: tuple = ()  # the command line's KEY=VALUE, applied to the file's contents (raw holds the result)

    def runs(self) -> list[RunSpec]:
        """All runs, in expansion order (built once per campaign)."""
        return list(self._runs)

    @functools.cached_property
    def _runs(self) -> tuple[RunSpec, ...]:
        return tuple(self.sweep.spec(self, i) for i in range(len(self.sweep)))


def parse_sweep(c: Checker, raw: dict) -> Sweep:
    """The ``[sweep]`` table as a :class:`Sweep` (keys, values and seeds checked)."""
    sw = raw.get("sweep", {})
    if not isinstance(sw, dict):
        c.fail("sweep", "a table", sw)
    allowed = {"grid", "grids", "exclude", "seeds", "repeats", "common_random_numbers"}
    for key in sw:
        if key not in allowed:
            c.fail(f"sweep.{key}", f"one of the keys {sorted(allowed)}", key)
    if "grid" in sw and "grids" in sw:
        c.fail("sweep", "either 'grid' or 'grids', not both", sorted(sw))
    if "grid" in sw and sw["grid"] == {}:
        c.fail("sweep.grid", "a non-empty table {dotted key = [values]} (or no 'grid' at all: one run per seed)", {})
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
            if not sweepable(key):
                c.fail(f'{where}."{key}"', "a dotted config key such as 'geometry.eta' or 'tolerances.scale'", key)
            if not isinstance(values, list) or not values:
                c.fail(f'{where}."{key}"', "a non-empty list of values", values)
            items.append((key, tuple(values)))
        grids.append(tuple(items))
    exclude = sw.get("exclude", [])
    if not isinstance(exclude, list) or not all(isinstance(e, dict) for e in exclude):
        c.fail("sweep.exclude", "a list of tables {dotted key = value}", exclude)
    for e in exclude:
        for key in e:
            if not sweepable(key):
                c.fail(f'sweep.exclude."{key}"', "a dotted config key", key)
    if "seeds" in sw and "repeats" in sw:
        c.fail("sweep", "either 'seeds' or 'repeats', not both", sorted(sw))
    if "seeds" in sw:
        seeds = sw["seeds"]
        if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds):
            c.fail("sweep.seeds", "a non-empty list of non-negative integers", seeds)
        if len(set(seeds)) != len(seeds):
            c.fail("sweep.seeds", "distinct seeds", seeds)
    else:
        repeats = c.number("sweep.repeats", sw.get("repeats", 1), REPEATS)
        seeds = list(range(repeats))
    crn = sw.get("common_random_numbers", True)
    if not isinstance(crn, bool):
        c.fail("sweep.common_random_numbers", "true or false", crn)
    sweep = Sweep(tuple(grids), tuple(dict(e) for e in exclude), tuple(seeds), crn)
    if len(sweep.points()) == 1 and sweep.points()[0] == () and any(grids_raw):
        c.fail("sweep", "at least one combination left after 'exclude'", "an empty sweep")
    if grids_raw != [{}] and not sweep.points():
        c.fail("sweep", "at least one combination left after 'exclude'", "an empty sweep")
    return sweep


def load_campaign(path: "PathLike | dict", overrides: "list[str] | dict[str, Any] | None" = None, *, check_workspace: bool = True) -> Campaign:
    """Parse and validate an experiment file into a :class:`Campaign`.

    Every run of the sweep is built (and so validated) here: a value out of
    range in any combination is reported before anything runs.

    Parameters
    ----------
    path : path-like or dict
        The experiment file, or a dict of the same structure.
    overrides : list of str or dict, optional
        Hydra-style ``"key=value"`` / ``"key=a,b,c"`` strings (a sweep axis;
        :mod:`pipeline.config.overrides`), or ``{dotted key: value}``, applied
        to the file's contents before they are checked.
    check_workspace : bool
        Refuse a run whose ``[workspace]`` reaches no pose of its geometry (default; ``ucr3
        workspace`` reads such a file to say what it could reach).
    """
    if isinstance(path, dict):  # the contents of an experiment file, built in Python (relative files: from the current folder)
        raw, path = copy.deepcopy(path), pathlib.Path("<dict>")
    else:
        path = pathlib.Path(path)
        try:
            if not path.is_file() and path.exists():
                raise ConfigError(f"{path}: not a regular file (an experiment file, TOML, is expected)")
            data = read_bounded(path, MAX_CONFIG_BYTES)  # the size first: a 2 GB file is refused unread
            if data is None:
                raise ConfigError(f"{path}: more than {MAX_CONFIG_BYTES} bytes: not an experiment file")
            text = data.decode("utf-8-sig")  # a BOM some editors write is not an error
        except FileNotFoundError:
            raise ConfigError(f"{path}: no such experiment file") from None
        except UnicodeDecodeError as exc:
            raise ConfigError(f"{path}: not UTF-8 text (TOML files are UTF-8): byte {exc.start} is {exc.object[exc.start : exc.start + 1]!r}") from None
        except OSError as exc:
            raise ConfigError(f"{path}: cannot be read: {exc}") from None
        try:
            raw = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: not valid TOML: {exc}") from None
        except RecursionError:
            raise ConfigError(f"{path}: tables or arrays nested more than {MAX_DEPTH} deep: not an experiment file") from None
    deep = too_deep(raw)
    if deep:
        raise ConfigError(f"{path}: {quoted(deep)} nests tables or arrays more than {MAX_DEPTH} deep: not an experiment file")
    if overrides:
        overrides = group_overrides(overrides, raw, path)
        raw = apply_overrides(raw, overrides)
        try:
            given = tuple(overrides) if not isinstance(overrides, dict) else tuple(f"{k}={v!r}" for k, v in overrides.items())
            return _campaign(path, raw, given, check_workspace)
        except ConfigError as exc:
            keys = [str(o).partition("=")[0] for o in overrides]
            parts = [k.split(".") for k in keys]  # the key or a table it names ('nosuch' of nosuch.key=1)
            prefixes = [{".".join(p[: i + 1]) for i in range(len(p))} for p in parts]
            named = [
                quoted(str(o))[1:-1]
                for o, k, pre in zip(overrides, keys, prefixes)
                if k in str(exc) or any(f"'{q}'" in str(exc) for q in pre) or k.split(".")[0] == "sweep" and "sweep" in str(exc)
            ]
            raise ConfigError(f"{exc} (set on the command line: {', '.join(named)})" if named else str(exc)) from None
    return _campaign(path, raw, (), check_workspace)


def _campaign(path: pathlib.Path, raw: dict, overrides: tuple, check_workspace: bool = True) -> Campaign:
    c = Checker(path)
    tables = top_level()
    for key in raw:
        if key not in tables:
            c.fail(key, f"one of the tables {list(tables)}", key)
    exp = raw.get("experiment")
    if not isinstance(exp, dict):
        c.fail("experiment", "a table with at least 'kind'", exp)
    for key in exp:
        if key not in ("name", "kind", "description", "seed"):
            c.fail(f"experiment.{key}", "one of the keys ['description', 'kind', 'name', 'seed']", key)
    name = exp.get("name", path.stem)
    if not valid_name(name):
        c.fail("experiment.name", f"a name of at most {MAX_NAME} ASCII letters, digits, '-' and '_'", name)
    if not isinstance(exp.get("description", ""), str):
        c.fail("experiment.description", "a string", exp.get("description"))
    seed = c.number("experiment.seed", exp.get("seed", 0), SEED)
    description = exp.get("description", "")
    ex = raw.get("execution", {})
    if not isinstance(ex, dict):
        c.fail("execution", "a table", ex)
    for key in ex:
        if key not in EXECUTION_KEYS:
            c.fail(f"execution.{key}", f"one of the keys {sorted(EXECUTION_KEYS)}", key)
    execution = ExecutionConfig(
        n_jobs=c.number("execution.n_jobs", ex.get("n_jobs", ExecutionConfig.n_jobs), N_JOBS),
        backend=c.choice("execution.backend", ex.get("backend", ExecutionConfig.backend), BACKENDS),
        scheduler=_scheduler(c, ex.get("scheduler")),
        threads_per_run=c.number("execution.threads_per_run", ex.get("threads_per_run"), N_JOBS, allow_none=True),
    )
    if execution.backend == "dask" and not execution.scheduler:
        c.fail("execution.scheduler", "the address of a Dask scheduler with backend 'dask'", None)
    base = run_config(resolve_groups(raw, path)[0], path)
    sweep = parse_sweep(c, raw)
    campaign = Campaign(name, base.kind, str(description), seed, base, sweep, execution, str(path), raw, overrides)
    if len(sweep) <= VALIDATE_EVERY_RUN_UP_TO:
        specs = campaign.runs()  # builds, and so validates, every combination
        ids = [s.run_id for s in specs]
        if len(set(ids)) != len(ids):
            c.fail("sweep", "combinations that give distinct runs", "duplicate runs")
        for spec in specs:  # a workspace with no reachable pose for its geometry; measurements that cannot calibrate
            cfg = spec.config
            kind = registry.get(cfg.kind)
            failed = kind.check_run(cfg)
            if failed:
                c.fail(*failed, cut=False)  # the kind's own message about the run, whole
            why = unreachable(cfg.geometry, cfg.workspace) if check_workspace and kind.uses_workspace(cfg) else None
            if why:
                from ..kinds.reach import suggestion_text

                where = ", ".join(f"{k}={v}" for k, v in spec.params_dict.items())
                hint = "" if cfg.workspace.poses else suggestion_text(cfg.geometry, cfg.workspace)
                c.fail("workspace", f"a workspace with reachable poses for its geometry{f' (at {where})' if where else ''}", why + hint, cut=False)
    else:
        validate_values(campaign)
    return campaign


def group_overrides(overrides, raw: dict, path: pathlib.Path):
    """The command line's overrides with each group choice (``robot=leg_b``: a key that is a group
    of the file's ``[defaults]`` or a folder of fragments beside it, ``workspace=low`` too when
    ``workspaces/`` is there) as ``defaults.robot=leg_b`` (:mod:`.groups`); the rest as given."""
    if isinstance(overrides, dict):
        return overrides
    from .groups import groups_beside

    chosen = raw.get("defaults")
    named: set = set(chosen) if isinstance(chosen, dict) else set()
    groups = named | groups_beside(path) if str(path) != "<dict>" else named
    out = []
    for text in overrides:
        key, eq, value = str(text).partition("=")
        key = key.strip()
        # a group may share a table's name (workspaces/ beside the file: workspace=low); a table is set by an inline table, {...}
        out.append(f"defaults.{key}={value}" if eq and "." not in key and key in groups and not value.lstrip().startswith("{") else text)
    return out


#: Experiment files above this size are refused unread.
MAX_CONFIG_BYTES = 16 * 1024**2


def _scheduler(c, value):
    if value is None:
        return None
    if not (isinstance(value, str) and re.fullmatch(r"(tcp|tls|ucx|inproc)://[^\s/]+(:\d+)?/?|[A-Za-z0-9.\-\[\]:]+:\d+", value)):
        c.fail("execution.scheduler", "a Dask scheduler address such as 'tcp://127.0.0.1:8786'", value)
    return value


#: Campaigns up to this many runs have every run built (and so validated) when
#: loaded; larger ones have each swept value checked once (:func:`validate_values`)
#: and their runs built when they are needed.
VALIDATE_EVERY_RUN_UP_TO = 2000


def validate_values(campaign: Campaign) -> None:
    """Check each swept value once: the base config with only that key set must be a
    valid run config. The schema's checks are per key, so this catches what
    building every combination would, at the cost of the sum of the value
    counts rather than their product."""
    import copy

    base = {k: v for k, v in campaign.raw.items() if k != "sweep"}
    seen = set()
    for grid in campaign.sweep.grids:
        for key, values in grid:
            for value in values:
                marker = (key, repr(value))
                if marker in seen:
                    continue
                seen.add(marker)
                cfg = copy.deepcopy(base)
                set_dotted(cfg, key, value)
                run_config(cfg, campaign.path)
