"""Command-line overrides, Hydra style (``ucr3 run CONFIG key=value ...``).

* ``key=value`` sets the dotted config key (``tolerance.n_samples=100``); the
  value is a TOML value (``1.5``, ``true``, ``[300, 400]``, ``"text"``), or a
  bare word taken as a string (``tolerances.distribution=uniform``). A key the
  file sweeps is then swept no more: it has that one value.
* ``key=a,b,c`` sweeps the key over those values (Hydra's multirun syntax): an
  axis added to the sweep's grid (to each grid, with ``grids``), replacing the
  file's values of that key.
* ``sweep.seeds=0,1,2`` (or any ``sweep.*`` key) sets that key of the
  ``[sweep]`` table, a comma list becoming a list.

Overrides edit the file's contents before they are checked, so an override is
the same as editing the file: the same checks (an error names the override),
the same run identities.
"""

import copy
import tomllib
from dataclasses import dataclass
from typing import Any

from ..io.files import MAX_DEPTH, quoted, too_deep
from .schema import ConfigError, set_dotted, sweepable

_OPEN, _CLOSE = "[{", "]}"


@dataclass(frozen=True)
class Override:
    """One ``key=value`` of the command line: ``values`` has one value to set, or
    several to sweep."""

    text: str
    key: str
    values: tuple

    @property
    def sweeps(self) -> bool:
        return len(self.values) > 1


def parse_override(text: str) -> Override:
    """``"key=value"`` or ``"key=a,b,c"`` as an :class:`Override`; ConfigError when malformed.

    The value alone is parsed, as one TOML value (or a bare word): a control character (a
    newline: a second line of TOML), a table header or a second assignment in it is refused,
    so an override can only set its own key."""
    key, sep, value = str(text).partition("=")
    key = key.strip()
    if not sep or not key or any(not part.isidentifier() for part in key.split(".")):
        raise ConfigError(f"override {quoted(text)}: expected KEY=VALUE with a dotted key such as tolerance.n_samples=100 or geometry.eta=1.1,1.36")
    bad = next((ch for ch in str(text) if ord(ch) < 32 or ord(ch) == 127), None)
    if bad is not None:
        raise ConfigError(f"override {quoted(text)}: a control character ({bad!r}) in an override is refused: an override sets one key to one value")
    if len(value) > MAX_VALUE_CHARS:
        raise ConfigError(f"override {quoted(text)}: the value of '{key[:80]}' has {len(value)} characters, more than an override may give ({MAX_VALUE_CHARS})")
    pieces = _split(value, text)
    return Override(str(text), key, tuple(_value(piece, text, key) for piece in pieces))


#: The longest value an override may give, characters (a sweep of a few hundred values fits).
MAX_VALUE_CHARS = 10_000


def apply_overrides(raw: dict, overrides) -> dict:
    """A copy of the file's contents ``raw`` with the ``overrides`` applied: strings
    ``"key=value"`` (or :class:`Override`), or a dict ``{dotted key: value}`` (each
    value set as given, nothing swept)."""
    raw = copy.deepcopy(raw)
    if isinstance(overrides, dict):
        items = [Override(f"{k}={v!r}", k, (v,)) for k, v in overrides.items()]
    else:
        items = [o if isinstance(o, Override) else parse_override(o) for o in overrides]
    for o in items:
        _apply(raw, o)
    return raw


def _apply(raw, o):
    top = o.key.split(".")[0]
    if top == "sweep":
        set_dotted(raw, o.key, list(o.values) if o.sweeps else o.values[0])
        return
    if o.sweeps:
        if not sweepable(o.key):
            raise ConfigError(
                f"override {quoted(o.text)}: {o.key} cannot be swept (a sweep takes a run config key such as geometry.eta or tolerances.scale); "
                "give it one value"
            )
        sweep = raw.setdefault("sweep", {})
        if not isinstance(sweep, dict):
            raise ConfigError(f"override {quoted(o.text)}: the file's 'sweep' is not a table")
        grids = sweep["grids"] if isinstance(sweep.get("grids"), list) else [sweep.setdefault("grid", {})]
        for grid in grids:
            if isinstance(grid, dict):
                grid[o.key] = list(o.values)
        return
    sweep = raw.get("sweep")
    inside = sorted(k for k in _swept_keys(sweep) if k.startswith(f"{o.key}."))
    if inside:  # the sweep's values would replace the table's: the override would have no effect there
        raise ConfigError(
            f"override {quoted(o.text)}: the sweep varies {', '.join(inside)}, inside {o.key}: set it by its own key "
            f"({inside[0]}=VALUE, or {inside[0]}=a,b to sweep it)"
        )
    set_dotted(raw, o.key, o.values[0])
    if isinstance(sweep, dict):  # a key set on the command line is swept no more
        for grid in [sweep.get("grid")] + list(sweep.get("grids") or []):
            if isinstance(grid, dict):
                grid.pop(o.key, None)
        if sweep.get("grid") == {}:
            del sweep["grid"]
        if isinstance(sweep.get("grids"), list):
            sweep["grids"] = [g for g in sweep["grids"] if g != {}] or [{}]


def _swept_keys(sweep) -> set:
    """The dotted keys the file's ``[sweep]`` varies (in ``grid`` or any of ``grids``)."""
    if not isinstance(sweep, dict):
        return set()
    listed = sweep.get("grids")
    grids = [sweep.get("grid"), *(listed if isinstance(listed, list) else [])]
    return {k for g in grids if isinstance(g, dict) for k in g}


def _split(value, text):
    """The comma-separated pieces of ``value`` outside brackets, braces and quotes."""
    pieces, depth, quote, start = [], 0, None, 0
    for i, ch in enumerate(value):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in _OPEN:
            depth += 1
        elif ch in _CLOSE:
            depth -= 1
        elif ch == "," and depth == 0:
            pieces.append(value[start:i])
            start = i + 1
    pieces.append(value[start:])
    pieces = [p.strip() for p in pieces]
    if depth or quote or any(not p for p in pieces):
        raise ConfigError(f"override {quoted(text)}: expected a value, or values separated by commas (a,b,c); got {quoted(value)}")
    return pieces


def _value(piece: str, text: str, key: str = "") -> Any:
    try:
        parsed = tomllib.loads(f"v = {piece}")
    except tomllib.TOMLDecodeError:
        if piece[0] in _OPEN + "\"'" or not all(ch.isalnum() or ch in "-_./" for ch in piece):
            raise ConfigError(
                f'override {quoted(text)}: {quoted(piece)} is not a TOML value (numbers, true/false, [arrays], "strings") or a bare word'
            ) from None
        return piece
    except ValueError:  # not a TOMLDecodeError (caught above): an integer of more digits than Python converts
        raise ConfigError(f"override {quoted(text)}: the value of '{key[:80]}' is not a number Python can hold ({len(piece)} characters)") from None
    except RecursionError:
        parsed = None
    if parsed is None or too_deep(parsed.get("v")):
        raise ConfigError(f"override {quoted(text)}: {quoted(piece)} nests tables or arrays more than {MAX_DEPTH} deep")
    if set(parsed) != {"v"}:  # more than the value: another assignment or a table
        raise ConfigError(f"override {quoted(text)}: {quoted(piece)} is more than one TOML value (an override sets one key to one value)")
    return parsed["v"]
