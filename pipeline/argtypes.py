"""The types of the ``ucr3`` command's options (:mod:`pipeline.cli`): each parses one option's text
and raises ``argparse.ArgumentTypeError`` saying what it expected and what it got; the ranges of
options that stand for an experiment file's keys are asked of the kinds' constraints when parsed
(so that parsing loads nothing an option does not need)."""

import argparse
import math

from .io.files import quoted


def target(text: str) -> tuple[str, list[float]]:
    """A ``--targets`` value, ``NAME=X,Y,Z`` (mm): ``(name, [x, y, z])``."""
    name, _, rest = text.partition("=")
    try:
        xyz = [float(v) for v in rest.split(",")]
    except ValueError:
        xyz = []
    if not name.strip() or len(xyz) != 3 or not all(math.isfinite(v) for v in xyz):
        raise argparse.ArgumentTypeError(f"expected NAME=X,Y,Z (a target's offset from E, mm, e.g. T1=40,0,10); got {text!r}")
    return name.strip(), xyz


def positive(text: str) -> float:
    """A positive finite number (an option's type)."""
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number; got {text!r}")
    return v


def integer_in(interval_of):
    """An option's type: an integer in the interval ``interval_of()`` gives, the range of the
    file's key the option stands for, looked up when the option is parsed (so that parsing
    loads nothing the option does not need)."""

    def parse(text):
        interval = interval_of()
        try:
            n = int(text)
        except ValueError:
            n = None
        if n is None or n not in interval:
            raise argparse.ArgumentTypeError(f"must be {interval.describe()}; got {quoted(text)}")
        return n

    return parse


def field_range(section, name):
    """The interval of the field ``name`` of the run kind's section ``section`` (its constraint,
    :mod:`pipeline.kinds.constraints`): asked of the kind, not retyped."""
    import dataclasses

    from .kinds import registry
    from .kinds.constraints import constraint_of

    config = next(k.config for k in registry.all_kinds() if k.section == section and k.config is not None)
    return constraint_of(next(f for f in dataclasses.fields(config) if f.name == name)).interval


def n_jobs_range():
    from .config.load import N_JOBS

    return N_JOBS


jobs = integer_in(n_jobs_range)  # execution.n_jobs
max_iter = integer_in(lambda: field_range("calibration", "max_iter"))  # calibration.max_iter
