"""One owner for every option list and default: the core declares them
(ucr3core.options, the Workspace and Geometry fields, the defaults of the
core's functions); the experiment-file schema and the CLI use those objects
themselves, so a change in the core reaches them without an edit."""

import dataclasses
import inspect
import json

import pytest

from pipeline import options as pipeline_options
from pipeline.cli import build_parser
from pipeline.config import schema
from pipeline.config.load import load_campaign
from pipeline.execution import launchers
from pipeline.io.calibrate import DEFAULT_METHOD
from pipeline.kinds import registry
from pipeline.kinds.calibration import CalibrationConfig
from pipeline.kinds.constraints import constraint_of
from pipeline.kinds.design import DesignConfig
from pipeline.kinds.tolerance import ToleranceConfig
from ucr3core import Geometry, Workspace, calibrate, design_tolerances, options, tolerance_study
from ucr3core.calibration.method_options import LMOptions, PaperOptions


def choices(parser, command, flag):
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    return next(a for a in sub._actions if flag in a.option_strings)


def test_cli_choices_are_the_declared_lists():
    parser = build_parser()
    assert choices(parser, "calibrate", "--method").choices is options.METHODS
    assert choices(parser, "calibrate", "--method").default == DEFAULT_METHOD == CalibrationConfig.method
    assert choices(parser, "run", "--backend").choices is pipeline_options.BACKENDS


def _toml(value):
    """A value as TOML writes it (the values the constraints' invalid() give)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + " }"
    return repr(value)


CHECKED = [(section, f.name, constraint_of(f)) for section, cls in schema.sections().items() for f in dataclasses.fields(cls) if constraint_of(f)]


def test_the_checked_fields_cover_the_sections():
    """Every section's fields carry their check as data, but the few its section checks by hand
    (a file and its digest, a table of targets, true errors that are a name or a table, a key
    that was replaced)."""
    by_hand = {(s, f.name) for s, cls in schema.sections().items() for f in dataclasses.fields(cls) if not constraint_of(f)}
    assert by_hand == {
        ("geometry", "file"),
        ("geometry", "file_sha256"),
        ("workspace", "poses"),
        ("workspace", "poses_sha256"),
        ("tolerance", "stop_rse"),
        ("calibration", "true_errors"),
        ("calibration", "measurements"),
        ("calibration", "measurements_sha256"),
        ("calibration", "targets"),
        ("design", "processes"),
    }
    assert len(CHECKED) > 50


@pytest.mark.parametrize("section, name, check", CHECKED, ids=[f"{s}.{n}" for s, n, _ in CHECKED])
def test_every_checked_field_refuses_an_invalid_value_naming_the_key_the_expected_and_the_received(tmp_path, section, name, check):
    """One invalid value per field, derived from its constraint: the message names the file,
    the key, what is expected and what was received, and nothing runs."""
    kind = section if section in registry.names() else "tolerance"
    path = tmp_path / "bad.toml"
    path.write_text(f'[experiment]\nkind = "{kind}"\n[{section}]\n{name} = {_toml(check.invalid())}\n')
    key, expected, got = check.refusal(f"{section}.{name}")
    with pytest.raises(schema.ConfigError) as exc:
        load_campaign(path)
    assert str(exc.value) == f"{path}: '{key}' must be {expected}; got {got!r}"
    assert exc.value.key == key


def test_config_defaults_are_the_cores():
    for f in ("z_range", "max_tilt", "stroke", "min_conditioning"):
        assert getattr(schema.WorkspaceConfig(), f) == getattr(Workspace(), f), f
    assert schema.WorkspaceConfig.sampling == inspect.signature(Workspace.sample).parameters["method"].default
    for f in ("eta", "platform_radius", "end_effector_length"):
        assert getattr(schema.GeometryConfig(), f) == getattr(Geometry(), f), f
    assert schema.TolerancesConfig.scale == inspect.signature(tolerance_study).parameters["scale"].default
    assert CalibrationConfig.max_iter == inspect.signature(calibrate).parameters["max_iter"].default
    study = inspect.signature(tolerance_study).parameters
    for f in ("stop_metric", "stop_half_width", "sampling", "control_variates", "sobol_samples", "sobol_poses"):
        assert getattr(ToleranceConfig, f) == study[f].default, f
    design = inspect.signature(design_tolerances).parameters
    for f in ("metric", "confidence", "cost", "max_iter"):
        assert getattr(DesignConfig, f) == design[f].default, f
    assert CalibrationConfig.tol == PaperOptions.tol and CalibrationConfig.loss == LMOptions.loss
    assert schema.ExecutionConfig.backend == pipeline_options.DEFAULT_BACKEND
    assert set(launchers.LAUNCHERS) == set(pipeline_options.BACKENDS)


@pytest.mark.parametrize(
    "key, value, listed",
    [
        ("calibration.method", "newton", options.METHODS),
        ("calibration.loss", "l2", options.LOSSES),
        ("sensitivity.definition", "mine", options.DEFINITIONS),
        ("workspace.sampling", "grid", options.SAMPLINGS),
        ("tolerances.distribution", "cauchy", options.DISTRIBUTIONS),
    ],
)
def test_config_checks_list_the_declared_options(tmp_path, key, value, listed):
    section, name = key.split(".")
    path = tmp_path / "bad.toml"
    path.write_text(f'[experiment]\nkind = "tolerance"\n[{section}]\n{name} = "{value}"\n')
    with pytest.raises(schema.ConfigError, match=f"'{key}' must be one of") as exc:
        load_campaign(path)
    assert str(list(listed)) in str(exc.value)


def test_config_ranges_are_the_cores(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('[experiment]\nkind = "tolerance"\n[workspace]\nmax_tilt = 180\n')
    with pytest.raises(schema.ConfigError, match=r"'workspace.max_tilt' must be a number in \(0, 180\)"):
        load_campaign(path)
    assert 180 not in options.MAX_TILT_RANGE and 179.9 in options.MAX_TILT_RANGE
    with pytest.raises(ValueError, match=r"'max_tilt' parameter must be in \(0, 180\) degrees"):
        Workspace(max_tilt=180)


def test_every_option_literal_has_its_tuple():
    names = {n: v for n, v in vars(options).items() if not n.startswith("_")}
    literals = {n for n, v in names.items() if getattr(v, "__origin__", None) is not None or type(v).__name__ == "_LiteralGenericAlias"}
    assert literals, "no Literal found"
    for n in literals:
        tuples = [v for v in names.values() if isinstance(v, tuple) and v == options.literal_options(names[n])]
        assert tuples, f"{n} has no derived tuple"


def _one_value_two_ways(check, default):
    """Two TOML spellings of one valid value of a field whose constraint is ``check`` (an int and
    a float; a table of one entry spelled both ways), or None for a field without numbers."""
    from pipeline.kinds.constraints import Names, Number

    number = check.value if isinstance(check, Names) else check
    if not isinstance(number, Number):
        return None
    inside = [
        v
        for v in ((default if isinstance(default, (int, float)) and not isinstance(default, bool) else 1), 1, 2, 10, 0)
        if float(v).is_integer() and v in number.interval
    ]
    if not inside:
        return None
    v = int(inside[0])
    if isinstance(check, Names):
        return f"{{ r1 = {v} }}", f"{{ r1 = {float(v)!r} }}"
    return str(v), repr(float(v))


def _first_id(tmp_path, text):
    path = tmp_path / "c.toml"
    path.write_text(text)
    return load_campaign(path).runs()[0].run_id


@pytest.mark.parametrize("section, name, check", CHECKED, ids=[f"{s}.{n}" for s, n, _ in CHECKED])
def test_one_config_has_one_identity_however_a_value_is_spelled(tmp_path, section, name, check):
    """For every checked key: a number written as an int or as a float, in a scalar or in a table
    of parameter names, and a value given at its default or not given, are one config, one run id
    (issue 39: tolerances.overrides.r1 = 1 and = 1.0 gave two ids, design.k = {r1 = 1.0}, the
    default, another than no k)."""
    kind = section if section in registry.names() else "tolerance"
    base = f'[experiment]\nname = "ids"\nkind = "{kind}"\n'
    own = "target = 30.0\n" if section == "design" and name != "target" else ""  # a target that loose bounds still meet
    base, section_head = (base + f"[{section}]\n{own}", "") if own else (base, f"[{section}]\n")
    field = next(f for f in dataclasses.fields(schema.sections()[section]) if f.name == name)
    default = field.default if field.default is not dataclasses.MISSING else field.default_factory()
    absent = _first_id(tmp_path, base)
    if default is not None and not (isinstance(default, dict) and not default):
        assert _first_id(tmp_path, f"{base}{section_head}{name} = {_toml(list(default) if isinstance(default, tuple) else default)}\n") == absent
    if getattr(check, "absent", None) is not None:
        assert _first_id(tmp_path, f"{base}{section_head}{name} = {{ r1 = {check.absent!r} }}\n") == absent
    spelled = _one_value_two_ways(check, default)
    if spelled is not None:
        a, b = (_first_id(tmp_path, f"{base}{section_head}{name} = {s}\n") for s in spelled)
        assert a == b, spelled
