"""The registry of run kinds: ``experiment.kind`` name -> kind object.

The shipped kinds are listed in :data:`KINDS` as ``"module:Class"`` and
imported when first asked for: :func:`lookup` and :func:`kinds_of` import only
the kinds they are asked for; :func:`names`, :func:`all_kinds` and
:func:`unit_of` import every kind (and so the numerics each imports, about half
a second). More kinds come from :func:`register` (in
this process) or from the ``UCR3_KINDS`` environment variable, a comma-
separated list of ``module:Class`` read in every process (the workers of a
campaign too), the way Hydra finds its plugins by module path.
"""

import importlib
import os
from collections.abc import Iterable
from typing import Any

from ..io import units
from ..io.files import quoted
from ..io.units import Unit
from .base import RunKind

#: The shipped kinds, in the order their sections appear in a run's config.
KINDS = {
    "tolerance": "pipeline.kinds.tolerance:ToleranceKind",
    "sensitivity": "pipeline.kinds.sensitivity:SensitivityKind",
    "calibration": "pipeline.kinds.calibration:CalibrationKind",
    "design": "pipeline.kinds.design:DesignKind",
}
#: Extra kinds for every process: ``module:Class[,module:Class...]``.
ENV = "UCR3_KINDS"

_registered: dict[str, RunKind] = {}
_loaded: dict[str, RunKind] = {}


def _as_kind(obj: Any, what: str) -> RunKind:
    """``obj``, or an instance of it when it is a class, checked to be a :class:`RunKind`."""
    kind = obj() if isinstance(obj, type) else obj
    if not isinstance(kind, RunKind):
        raise TypeError(f"{what} is not a run kind (see pipeline.kinds.RunKind)")
    return kind


def _cached(target: str) -> RunKind:
    """The kind object of ``"module:Class"``, imported and made once per process."""
    if target not in _loaded:
        module, _, attr = target.partition(":")
        try:
            obj = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise ValueError(f"the run kind {target!r} cannot be imported: {exc}") from exc
        _loaded[target] = _as_kind(obj, target)
    return _loaded[target]


def _from_env() -> list[str]:
    return [t.strip() for t in os.environ.get(ENV, "").split(",") if t.strip()]


def register(kind: RunKind) -> RunKind:
    """Add ``kind`` (an object, or a class to instantiate) to this process's registry; returns it."""
    kind = _as_kind(kind, repr(kind))
    _registered[kind.name] = kind
    return kind


def unregister(name: str) -> None:
    """Remove a kind added with :func:`register` (tests)."""
    _registered.pop(name, None)


def all_kinds() -> list[RunKind]:
    """Every kind: the shipped ones in their order, then those of ``UCR3_KINDS``, then :func:`register`'s
    (which replace one of the same name)."""
    out = {name: _cached(target) for name, target in KINDS.items()}
    for target in _from_env():
        kind = _cached(target)
        out.setdefault(kind.name, kind)
    out.update(_registered)
    return list(out.values())


def kinds_of(names: Iterable[str]) -> list[RunKind]:
    """The kinds called ``names`` (those this installation has), in the registry's order; only
    these are imported (every kind imports the numerics of all: half a second)."""
    names = set(names)
    shipped = [n for n in KINDS if n in names]
    return [k for n in shipped + sorted(n for n in names if n not in KINDS) if (k := lookup(n)) is not None]


def names() -> tuple[str, ...]:
    """The names ``experiment.kind`` accepts."""
    return tuple(k.name for k in all_kinds())


def lookup(name: str | None) -> RunKind | None:
    """The kind called ``name``, or None (a run of a kind this installation does not have)."""
    if name in _registered:
        return _registered[name]
    if name in KINDS:
        return _cached(KINDS[name])
    return next((k for k in all_kinds() if k.name == name), None)


def unit_of(name: str) -> Unit:
    """The unit of a metric or history field, whatever kind of run made it: the kinds' metric
    rows first, then their own fields' units (each in the registry's order), then the shared
    rules (:func:`pipeline.io.units.unit_of`)."""
    kinds = all_kinds()
    rules = (*(m.rule for kind in kinds for m in getattr(kind, "metrics", ())), *(rule for kind in kinds for rule in kind.units))
    return units.unit_of(name, rules)


def get(name: str) -> RunKind:
    """The kind called ``name``; ``ValueError`` naming the known kinds when there is none."""
    kind = lookup(name)
    if kind is None:
        raise ValueError(f"The run kind must be one of {list(names())}; got {quoted(name)}")
    return kind
