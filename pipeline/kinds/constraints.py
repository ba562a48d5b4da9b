"""Constraints as data: each field of a config section carries its check beside its default
(``checked(default, Number(Interval(...)))``, in the field's metadata), and one generic loop,
:func:`check_section`, validates a section's values with them and writes every message
(through the file's :class:`~pipeline.config.schema.Checker`: the file, the dotted key, the
expected and the received value). A kind's own ``check`` then does only what involves
several fields or a file. scikit-learn's ``_param_validation`` keeps its constraints the same
way and derives an invalid value of each for its common tests, as :meth:`invalid` does here
(``tests/test_options.py``).
"""

import dataclasses
from dataclasses import dataclass
from typing import Any, Protocol

from ucr3core import PARAM_NAMES, Interval

#: Any number (finite).
ANY = Interval()
POSITIVE = Interval(0, None, "neither")
NON_NEGATIVE = Interval(0, None)


class Constraint(Protocol):
    """What a field's check is: ``check`` returns the value as the section holds it or fails
    through the checker ``c``; ``invalid`` is a value it refuses, ``expected`` what its
    message says is expected of it."""

    def check(self, c: Any, key: str, value: Any) -> Any: ...

    def invalid(self) -> Any: ...

    def expected(self) -> str: ...

    def refusal(self, key: str) -> tuple[str, str, Any]:
        """``(key named, expected, received)`` of the message that refuses :meth:`invalid` at ``key``."""
        ...


class _Refused:
    """The refusal of a constraint whose message names the key itself."""

    def invalid(self) -> Any:
        raise NotImplementedError

    def expected(self) -> str:
        raise NotImplementedError

    def refusal(self, key: str) -> tuple[str, str, Any]:
        """``(key named, expected, received)`` of the message that refuses :meth:`invalid` at ``key``."""
        return key, self.expected(), self.invalid()


@dataclass(frozen=True)
class Number(_Refused):
    """A number in ``interval`` (an int for an integer interval), or None with ``allow_none``."""

    interval: Interval = NON_NEGATIVE
    allow_none: bool = False

    def check(self, c: Any, key: str, value: Any) -> Any:
        return c.number(key, value, self.interval, self.allow_none)

    def invalid(self) -> Any:
        i = self.interval
        if i.hi is not None:
            return i.hi + 1 if i.closed in ("both", "right") else i.hi
        if i.lo is not None:
            return i.lo - 1 if i.closed in ("both", "left") else i.lo
        return "not a number"

    def expected(self) -> str:
        return self.interval.describe()


@dataclass(frozen=True)
class Choice(_Refused):
    """One of ``options``."""

    options: tuple

    def check(self, c: Any, key: str, value: Any) -> Any:
        return c.choice(key, value, self.options)

    def invalid(self) -> str:
        return "no-such-option"

    def expected(self) -> str:
        return f"one of {list(self.options)}"


@dataclass(frozen=True)
class Flag(_Refused):
    """``true`` or ``false``."""

    def check(self, c: Any, key: str, value: Any) -> bool:
        if not isinstance(value, bool):
            c.fail(key, self.expected(), value)
        return value

    def invalid(self) -> str:
        return "yes"

    def expected(self) -> str:
        return "true or false"


@dataclass(frozen=True)
class Pair(_Refused):
    """``[min, max]`` of numbers in ``interval`` with ``min < max``."""

    interval: Interval = ANY

    def check(self, c: Any, key: str, value: Any) -> tuple[float, float]:
        return c.pair(key, value, self.interval)

    def invalid(self) -> list:
        return [1.0, 1.0]

    def expected(self) -> str:
        return "a pair [min, max] with min < max"


@dataclass(frozen=True)
class Names:
    """A table ``{parameter name = value}`` (eq. 13 names), each value checked by ``value``;
    kept sorted by name, its numbers as floats; ``absent``: the value of a name the table does
    not give (an entry equal to it is left out: the same config as without it)."""

    value: Any
    absent: Any = None  # None: every entry kept

    def check(self, c: Any, key: str, table: Any) -> dict:
        return c.names(key, table, lambda k, x: self.value.check(c, k, x), self.absent)

    def invalid(self) -> dict:
        return {"not_a_parameter": 1.0}

    def expected(self) -> str:
        return f"a parameter name of {list(PARAM_NAMES)}"

    def refusal(self, key: str) -> tuple[str, str, Any]:
        """The table's bad name is refused at its own key."""
        return f"{key}.not_a_parameter", self.expected(), "not_a_parameter"


def checked(default: Any = dataclasses.MISSING, check: Constraint | None = None, *, default_factory: Any = dataclasses.MISSING, **metadata: Any) -> Any:
    """A section's field with its default (or ``default_factory``) and its ``check`` (a
    :class:`Constraint`), as ``dataclasses.field`` takes them; ``metadata`` is added (for instance
    :data:`~pipeline.kinds.base.WHEN_SET`)."""
    meta = {**metadata, "check": check} if check is not None else metadata
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def constraint_of(f: dataclasses.Field) -> Any:  # a Constraint, or None
    """The check of a section's field, or None (a field its section checks by hand)."""
    return f.metadata.get("check")


def check_section(c: Any, name: str, cls: type, values: dict) -> dict:
    """``values`` of the section ``name`` (the file's over the defaults: ``Checker.section``)
    with every field that has a check checked, in the order of the fields; the others as given."""
    out = dict(values)
    for f in dataclasses.fields(cls):
        check = constraint_of(f)
        if check is not None:
            out[f.name] = check.check(c, f"{name}.{f.name}", out[f.name])
    return out
