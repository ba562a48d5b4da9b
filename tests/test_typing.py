"""The public API carries type hints: every parameter and every return of the
core's exported functions and classes, and of the pipeline's entry points.
(``mypy`` in ``.ci/run`` then checks their bodies and their callers.)"""

import dataclasses
import inspect
import typing

import pytest

import pipeline.config
import pipeline.execution.calibrate
import pipeline.execution.runner
import pipeline.io.measurements
import pipeline.paper
import pipeline.views.compare
import pipeline.views.queries
import pipeline.views.replay
import ucr3core
from ucr3core import options

PIPELINE_API = [
    pipeline.config.load_campaign,
    pipeline.execution.runner.run_campaign,
    pipeline.execution.runner.execute_run,
    pipeline.execution.calibrate.calibrate_measurements,
    pipeline.io.measurements.read_measurements,
    pipeline.io.measurements.write_measurements,
    pipeline.io.measurements.load_geometry,
    pipeline.io.measurements.write_geometry,
    pipeline.paper.run_paper,
    pipeline.views.compare.compare,
    pipeline.views.queries.status,
    pipeline.views.queries.show,
    pipeline.views.queries.table_text,
    pipeline.views.replay.replay,
]


def public_callables():
    for name in ucr3core.__all__:
        obj = getattr(ucr3core, name)
        if inspect.isfunction(obj):
            yield name, obj
        elif inspect.isclass(obj):
            for attr, member in vars(obj).items():
                if attr.startswith("_") or dataclasses.is_dataclass(obj) and attr in {f.name for f in dataclasses.fields(obj)}:
                    continue
                func = member.fget if isinstance(member, property) else getattr(member, "__func__", member)
                if inspect.isfunction(func):
                    yield f"{name}.{attr}", func
    for func in PIPELINE_API:
        yield f"{func.__module__}.{func.__name__}", func


def missing_hints(func):
    sig = inspect.signature(func)
    missing = [p for p, v in sig.parameters.items() if p not in ("self", "cls") and v.annotation is inspect.Parameter.empty]
    if sig.return_annotation is inspect.Signature.empty:
        missing.append("return")
    return missing


@pytest.mark.parametrize("name, func", list(public_callables()), ids=lambda v: v if isinstance(v, str) else "")
def test_public_api_is_annotated(name, func):
    assert not missing_hints(func), f"{name}: no type hint for {missing_hints(func)}"


def test_option_hints_are_the_option_lists():
    """The Literal of each option argument is the single list the checks use."""

    def hint(func, name):
        return typing.get_args(inspect.signature(func).parameters[name].annotation)

    assert hint(ucr3core.calibrate, "method") == options.METHODS
    assert hint(ucr3core.forward_kinematics, "backend") == options.BACKENDS
    assert hint(ucr3core.Workspace.sample, "method") == options.SAMPLINGS
    assert hint(ucr3core.select_poses, "index") == options.INDICES
    assert hint(ucr3core.compensate, "match") == options.MATCHES


def test_the_check_sees_a_missing_hint():
    def bare(x, y: int):
        return x

    assert missing_hints(bare) == ["x", "return"]


def numpydoc_gaps(func):
    """The numpydoc sections a function's docstring lacks: Parameters when it takes any,
    Returns when it returns something."""
    doc = inspect.getdoc(func) or ""
    sig = inspect.signature(func)
    gaps = []
    if sig.parameters and "Parameters\n----------" not in doc:
        gaps.append("Parameters")
    if sig.return_annotation not in (None, "None", inspect.Signature.empty) and "Returns\n-------" not in doc:
        gaps.append("Returns")
    return gaps


@pytest.mark.parametrize("name", [n for n in ucr3core.__all__ if inspect.isfunction(getattr(ucr3core, n))])
def test_every_public_function_of_the_core_documents_its_parameters_and_returns(name):
    assert not numpydoc_gaps(getattr(ucr3core, name)), f"{name}: no numpydoc section {numpydoc_gaps(getattr(ucr3core, name))}"


def test_the_numpydoc_check_sees_a_missing_section():
    def f(x: int) -> int:
        """Twice ``x``."""
        return 2 * x

    assert numpydoc_gaps(f) == ["Parameters", "Returns"]
