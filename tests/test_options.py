"""One owner for every option list and default: the core declares them
(ucr3core.options, the Workspace and Geometry fields, the defaults of the
core's functions); the experiment-file schema and the CLI use those objects
themselves, so a change in the core reaches them without an edit."""

import inspect

import pytest

from pipeline.cli import build_parser
from pipeline.config import schema
from pipeline.config.load import load_campaign
from pipeline.execution import launchers
from pipeline.io.calibrate import DEFAULT_METHOD
from pipeline.kinds.calibration import CalibrationConfig
from ucr3core import Geometry, Workspace, calibrate, options, tolerance_study
from ucr3core.calibration.method_options import LMOptions, PaperOptions


def choices(parser, command, flag):
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    return next(a for a in sub._actions if flag in a.option_strings)


def test_cli_choices_are_the_declared_lists():
    parser = build_parser()
    assert choices(parser, "calibrate", "--method").choices is options.METHODS
    assert choices(parser, "calibrate", "--method").default == DEFAULT_METHOD == CalibrationConfig.method
    assert choices(parser, "run", "--backend").choices is launchers.BACKENDS


def test_config_defaults_are_the_cores():
    for f in ("z_range", "max_tilt", "stroke", "min_conditioning"):
        assert getattr(schema.WorkspaceConfig(), f) == getattr(Workspace(), f), f
    assert schema.WorkspaceConfig.sampling == inspect.signature(Workspace.sample).parameters["method"].default
    for f in ("eta", "platform_radius", "end_effector_length"):
        assert getattr(schema.GeometryConfig(), f) == getattr(Geometry(), f), f
    assert schema.TolerancesConfig.scale == inspect.signature(tolerance_study).parameters["scale"].default
    assert CalibrationConfig.max_iter == inspect.signature(calibrate).parameters["max_iter"].default
    assert CalibrationConfig.tol == PaperOptions.tol and CalibrationConfig.loss == LMOptions.loss
    assert schema.ExecutionConfig.backend == launchers.DEFAULT_BACKEND
    assert set(launchers.LAUNCHERS) == set(launchers.BACKENDS)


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
