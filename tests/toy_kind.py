"""A toy run kind, the smallest a kind can be: one section, one iteration, one metric (its row:
name, unit, what it is, and why it has no interval).

``tests/test_kinds.py`` registers it (``UCR3_KINDS=tests.toy_kind:ToyKind``) and runs
it through the whole ``ucr3`` command; ``docs/kinds.md`` walks through the same lines.
"""

from dataclasses import dataclass

from pipeline.io.units import MetricRow, Unit
from pipeline.kinds import Kind, RunOutput, section_of
from pipeline.tracking.rerun_merge import Compared


@dataclass(frozen=True)
class ToyConfig:
    x: float = 2.0


class ToyKind(Kind):
    name = "toy"
    section = "toy"
    config = ToyConfig
    topic = "/toy/iteration"
    default_metric = "square"
    columns = ("square",)
    metrics = (MetricRow("square", "square", Unit("mm^2"), "x squared", no_interval="exact: no sampling"),)
    compared = (Compared("/history/square"),)

    def run(self, spec, rng, observer=None):
        x = section_of(spec.config, ToyConfig).x  # its section, typed (spec.config.toy is an untyped lookup)
        record = {"iteration": 0, "square": x * x, "noise": float(rng.standard_normal())}
        if observer is not None:
            observer.record(record)
        return RunOutput({"square": x * x}, [record])
