"""Argument checks shared by the core's public functions, and the vocabulary in
which the core declares its options and ranges once.

A bad argument gets a ``ValueError`` that names it, the expected and the
received value. Option lists are ``typing.Literal`` types (the type hints) and
the tuples derived from them with :func:`options` (the runtime checks, the
config schema and the CLI ``choices``); numeric ranges are :class:`Interval`
objects. The pipeline derives its checks and defaults from these declarations
and never retypes them (scikit-learn's ``StrOptions`` and ``Interval``).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any, Literal, get_args


def literal_options(literal: Any) -> tuple[str, ...]:
    """The names of a ``Literal[...]`` type, in declaration order.

    Parameters
    ----------
    literal : typing.Literal of str
        For instance ``Literal["paper", "lm", "map"]``.

    Returns
    -------
    tuple of str
        Its values.

    Raises
    ------
    TypeError
        When ``literal`` is not a ``Literal`` of strings.
    """
    names = get_args(literal)
    if not names or not all(isinstance(n, str) for n in names):
        raise TypeError(f"literal_options() takes a Literal of strings; got {literal!r}")
    return tuple(names)


def check_choice(value: Any, choices: tuple[str, ...], name: str) -> Any:
    """``value`` if it is one of ``choices``, else a ``ValueError`` naming the parameter ``name``."""
    if value not in choices:
        raise ValueError(f"The '{name}' parameter must be one of {tuple(choices)}; got {value!r}")
    return value


@dataclass(frozen=True)
class Interval:
    """A range of real (or integer) values.

    Parameters
    ----------
    lo, hi : float or None
        Bounds (None: unbounded on that side).
    closed : {"both", "left", "right", "neither"}
        Which bounds belong to the interval.
    integer : bool
        Only whole numbers.
    """

    lo: float | None = None
    hi: float | None = None
    closed: Literal["both", "left", "right", "neither"] = "both"
    integer: bool = False

    def __contains__(self, value: object) -> bool:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            return False
        v: int | float
        if isinstance(value, numbers.Integral):  # compared exactly: float(2**63 - 1) is 2**63
            v = int(value)
        else:
            try:
                v = float(value)
            except OverflowError:
                return False
            if not math.isfinite(v) or (self.integer and not v.is_integer()):
                return False
        left = self.closed in ("both", "left")
        right = self.closed in ("both", "right")
        if self.lo is not None and (v < self.lo if left else v <= self.lo):
            return False
        if self.hi is not None and (v > self.hi if right else v >= self.hi):
            return False
        return True

    def __str__(self) -> str:
        """``"in [0.5, 4.0]"``, ``"in (0, 1)"``, ``">= 2"``; empty when unbounded."""
        if self.lo is None and self.hi is None:
            return ""
        if self.hi is None:
            return f"{'>=' if self.closed in ('both', 'left') else '>'} {self.lo}"
        if self.lo is None:
            return f"{'<=' if self.closed in ('both', 'right') else '<'} {self.hi}"
        left = "[" if self.closed in ("both", "left") and self.lo is not None else "("
        right = "]" if self.closed in ("both", "right") or self.hi is None else ")"
        lo = "-inf" if self.lo is None else self.lo
        hi = "inf" if self.hi is None else self.hi
        return f"in {left}{lo}, {hi}{right}"

    def describe(self) -> str:
        """``"a number in [0.5, 4.0]"`` or ``"an integer in [1, 1024]"``."""
        kind = "an integer" if self.integer else "a number"
        return f"{kind} {self}".rstrip()


def check_interval(value: Any, interval: Interval, name: str, unit: str = "") -> float:
    """``float(value)`` (``int`` for an integer interval) if it lies in ``interval``,
    else a ``ValueError`` naming the parameter ``name`` (and the ``unit`` of the range)."""
    if value not in interval:
        what = interval.describe() if interval.integer or interval.lo is None or interval.hi is None else str(interval)
        raise ValueError(f"The '{name}' parameter must be {what}{' ' + unit if unit else ''}; got {value!r}")
    return int(value) if interval.integer else float(value)
