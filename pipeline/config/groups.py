"""Config groups (Hydra's defaults list): named fragments an experiment file takes instead of
copying ``[geometry]`` or ``[workspace]`` blocks between files.

An experiment file names a choice per group in its ``[defaults]`` table::

    [defaults]
    robot = "leg_b"          # robots/leg_b.toml (or robot/leg_b.toml) beside the file
    workspace = "reach"      # workspaces/reach.toml

Each choice is a TOML file in the folder named after the group (its plural, ``robots/``, or the
group itself, ``robot/``) beside the experiment file. A fragment holds the tables of a run's
config (``[geometry]``, ``[workspace]``, ``[tolerances]``, a kind's section), never the
experiment's own (``[experiment]``, ``[sweep]``, ``[execution]``, ``[defaults]``). The fragments
are merged in the order the ``[defaults]`` table lists them, each key set by one of them only (two
fragments setting one key is refused, naming both), and then the file's own values on top (the
file wins, as Hydra's ``_self_`` last). A relative path in a fragment (``geometry.file``,
``workspace.poses``, ``calibration.measurements``) is relative to the fragment's folder.

On the command line a group is chosen as a key of its own, ``robot=leg_b`` (or
``defaults.robot=leg_b``), and swept as any key, ``robot=leg_a,leg_b``; in a file's sweep,
``"defaults.robot" = ["leg_a", "leg_b"]``. A run's ``config.json`` records the choices it took
(``defaults``); its identity is the resolved config: the same values spelled through a group or
written in the file are one run.
"""

import pathlib
import tomllib
from typing import Any

from ..io.files import quoted, read_bounded
from .schema import ConfigError

#: The tables a fragment may not hold: the experiment's own.
NOT_IN_A_FRAGMENT = ("experiment", "sweep", "execution", "defaults")
#: The keys of a fragment that name files (relative to the fragment's folder).
FILE_KEYS = ("geometry.file", "workspace.poses", "calibration.measurements")
MAX_FRAGMENT_BYTES = 1024**2


def group_folders(base: pathlib.Path, group: str) -> list[pathlib.Path]:
    """The folders beside an experiment file (in ``base``) that hold the group's choices."""
    return [f for f in (base / f"{group}s", base / group) if f.is_dir()]


def choices(base: pathlib.Path, group: str) -> list[str]:
    """The names of the group's fragments (``<folder>/<name>.toml``), sorted."""
    return sorted({p.stem for f in group_folders(base, group) for p in f.glob("*.toml")})


def groups_beside(path: "str | pathlib.Path") -> set:
    """The groups a command line may choose for the experiment file at ``path``: every folder
    beside it that holds TOML fragments (``robots/`` gives ``robot``), and ``robots`` itself."""
    base = pathlib.Path(path).parent
    out = set()
    for folder in base.iterdir() if base.is_dir() else ():
        if folder.is_dir() and any(folder.glob("*.toml")):
            out.add(folder.name)
            if folder.name.endswith("s"):
                out.add(folder.name[:-1])
    return out


def fragment_path(path: "str | pathlib.Path", group: str, choice: Any) -> pathlib.Path:
    """The fragment of ``group`` named ``choice`` for the experiment file at ``path``;
    ConfigError naming ``defaults.<group>`` with the choices there are otherwise."""
    base = pathlib.Path(path).parent
    key = f"defaults.{group}"
    if not isinstance(choice, str) or not choice or "/" in choice or "\\" in choice or choice.startswith("."):
        raise ConfigError(f"{path}: '{key}' must be the name of a fragment (a file name without '.toml'); got {quoted(choice)}", key, choice)
    folders = group_folders(base, group)
    if not folders:
        raise ConfigError(f"{path}: '{key}' names a group with no folder beside the file (expected {base / (group + 's')}/ holding {choice}.toml)", key, choice)
    found = [f / f"{choice}.toml" for f in folders if (f / f"{choice}.toml").is_file()]
    if len(found) > 1:
        raise ConfigError(f"{path}: '{key}' = {choice!r} is in two folders ({found[0]} and {found[1]}): keep one", key, choice)
    if not found:
        raise ConfigError(f"{path}: '{key}' must be one of {choices(base, group)} (the fragments in {folders[0]}/); got {quoted(choice)}", key, choice)
    return found[0]


def read_fragment(fragment: pathlib.Path, key: str) -> dict:
    """A fragment's tables, checked (TOML; only a run config's tables), with its relative file paths made absolute."""
    data = read_bounded(fragment, MAX_FRAGMENT_BYTES)
    if data is None:
        raise ConfigError(f"{fragment}: more than {MAX_FRAGMENT_BYTES} bytes: not a config fragment (the '{key}' choice)", key)
    try:
        raw = tomllib.loads(data.decode("utf-8-sig"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{fragment}: not a TOML fragment (the '{key}' choice): {exc}", key) from None
    for table, value in raw.items():
        if table in NOT_IN_A_FRAGMENT or not isinstance(value, dict):
            raise ConfigError(
                f"{fragment}: '{table}' must be a table of a run's config ([geometry], [workspace], ...), not in a fragment (the '{key}' choice)", key
            )
    for dotted in FILE_KEYS:
        table, name = dotted.split(".")
        value = raw.get(table, {}).get(name)
        if isinstance(value, str) and value and not pathlib.Path(value).is_absolute():
            raw[table][name] = str((fragment.parent / value).resolve())
    return raw


def resolve(raw: dict, path: "str | pathlib.Path") -> tuple[dict, dict]:
    """The file's contents ``raw`` with the fragments its ``[defaults]`` chooses merged under
    its own values, without the ``[defaults]`` table, and the choices ``{group: name}``
    (module docstring). ConfigError naming the key for a bad choice, fragment or conflict."""
    chosen = raw.get("defaults", {})
    if not chosen:
        return {k: v for k, v in raw.items() if k != "defaults"}, {}
    if not isinstance(chosen, dict):
        raise ConfigError(f"{path}: 'defaults' must be a table {{group = \"choice\"}}; got {quoted(chosen)}", "defaults", chosen)
    merged: dict = {}
    set_by: dict = {}
    for group, choice in chosen.items():
        fragment = fragment_path(path, group, choice)
        for table, values in read_fragment(fragment, f"defaults.{group}").items():
            for name, value in values.items():
                other = set_by.get((table, name))
                if other is not None:
                    raise ConfigError(
                        f"{path}: '{table}.{name}' is set by two fragments ({other} and {fragment}): set it in one, or in the file", f"defaults.{group}"
                    )
                set_by[(table, name)] = fragment
                merged.setdefault(table, {})[name] = value
    return _merged(merged, {k: v for k, v in raw.items() if k != "defaults"}), {str(g): str(c) for g, c in chosen.items()}


def _merged(under: dict, over: dict) -> dict:
    """``under`` with ``over`` on top, table by table (a key of ``over`` wins; tables merge)."""
    out = dict(under)
    for key, value in over.items():
        out[key] = _merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out
