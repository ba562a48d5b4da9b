"""Config groups (issue 42, part 2): ``[defaults] robot = "leg_b"`` takes ``robots/leg_b.toml``
beside the experiment file; the command line chooses (``robot=leg_b``) and sweeps
(``robot=leg_a,leg_b``) them; a run records what it took, and its identity is the resolved config."""

import json

import pytest

from pipeline.cli import main
from pipeline.config import ConfigError, load_campaign

EXPERIMENT = """
[experiment]
name = "lab"
kind = "tolerance"
seed = 3
{defaults}
[workspace]
n_poses = 8
{extra}
[tolerance]
n_samples = 16
batch_size = 8
sobol_samples = 0
"""


@pytest.fixture
def lab(tmp_path):
    """A lab with two robots (their geometry and stroke) and a workspace fragment."""
    (tmp_path / "robots").mkdir()
    (tmp_path / "robots" / "leg_a.toml").write_text("[geometry]\neta = 1.36\n")
    (tmp_path / "robots" / "leg_b.toml").write_text("[geometry]\neta = 1.8\nplatform_radius = 60.0\n\n[workspace]\nstroke = [280.0, 480.0]\n")
    (tmp_path / "workspaces").mkdir()
    (tmp_path / "workspaces" / "low.toml").write_text("[workspace]\nmin_conditioning = 0.1\n")

    def experiment(name="exp.toml", defaults='[defaults]\nrobot = "leg_a"\n', extra=""):
        path = tmp_path / name
        path.write_text(EXPERIMENT.format(defaults=defaults, extra=extra))
        return path

    return tmp_path, experiment


def test_a_group_chosen_in_the_file_on_the_command_line_or_written_out_is_one_run(lab):
    folder, experiment = lab
    in_file = load_campaign(experiment("b.toml", '[defaults]\nrobot = "leg_b"\n')).runs()[0]
    on_line = load_campaign(experiment(), ["robot=leg_b"]).runs()[0]
    dotted = load_campaign(experiment(), ["defaults.robot=leg_b"]).runs()[0]
    written = load_campaign(experiment("w.toml", "[geometry]\neta = 1.8\nplatform_radius = 60.0\n", extra="stroke = [280.0, 480.0]\n")).runs()[0]
    assert in_file.run_id == on_line.run_id == dotted.run_id == written.run_id
    assert in_file.config.geometry.eta == 1.8 and in_file.config.workspace.stroke == (280.0, 480.0) and in_file.config.workspace.n_poses == 8
    assert in_file.resolved()["defaults"] == {"robot": "leg_b"} and "defaults" not in written.resolved()
    assert load_campaign(experiment()).runs()[0].run_id != in_file.run_id  # leg_a is another robot


def test_a_group_is_swept_on_the_command_line_and_in_the_file(lab, capsys):
    folder, experiment = lab
    swept = load_campaign(experiment(), ["robot=leg_a,leg_b"]).runs()
    assert [(s.params_dict, s.config.geometry.eta) for s in swept] == [({"defaults.robot": "leg_a"}, 1.36), ({"defaults.robot": "leg_b"}, 1.8)]
    in_file = load_campaign(experiment("s.toml", extra='\n[sweep]\ngrid = { "defaults.robot" = ["leg_a", "leg_b"] }\n')).runs()
    assert [s.run_id for s in in_file] != [] and [s.config.geometry.eta for s in in_file] == [1.36, 1.8]
    logs = folder / "logs"
    assert main(["run", str(experiment()), "robot=leg_a,leg_b", "workspace=low", "--logs", str(logs), "--quiet"]) == 0
    capsys.readouterr()
    for spec in load_campaign(experiment(), ["robot=leg_a,leg_b", "workspace=low"]).runs():
        config = json.loads((logs / "lab" / spec.run_id / "config.json").read_text())
        assert config["defaults"] == {"robot": spec.params_dict["defaults.robot"], "workspace": "low"}
        assert config["config"]["workspace"]["min_conditioning"] == 0.1
    assert main(["table", "lab", "--logs", str(logs), "--format", "csv", "--columns", "robot", "--sort=-robot"]) == 0
    assert capsys.readouterr().out.split() == ["param_defaults.robot", "leg_b", "leg_a"]


def test_the_files_own_values_win_and_two_fragments_may_not_set_one_key(lab):
    folder, experiment = lab
    own = load_campaign(experiment(defaults='[defaults]\nrobot = "leg_b"\n\n[geometry]\neta = 1.5\n')).runs()[0]
    assert own.config.geometry.eta == 1.5 and own.config.geometry.platform_radius == 60.0
    (folder / "workspaces" / "wide.toml").write_text("[workspace]\nstroke = [250.0, 500.0]\n")
    with pytest.raises(ConfigError, match=r"'workspace.stroke' is set by two fragments .*leg_b.toml and .*wide.toml"):
        load_campaign(experiment(defaults='[defaults]\nrobot = "leg_b"\nworkspace = "wide"\n'))


@pytest.mark.parametrize(
    "defaults, override, says",
    [
        ('[defaults]\nrobot = "leg_c"\n', None, r"'defaults.robot' must be one of \['bad', 'leg_a', 'leg_b'\]"),
        ('[defaults]\narm = "x"\n', None, r"'defaults.arm' names a group with no folder beside the file"),
        ('[defaults]\nrobot = "../leg_a"\n', None, r"'defaults.robot' must be the name of a fragment"),
        ('[defaults]\nrobot = "bad"\n', None, r"bad.toml: 'experiment' must be a table of a run's config"),
        ('[defaults]\nrobot = "leg_a"\n', "robot=leg_z", r"must be one of \['bad', 'leg_a', 'leg_b'\]"),
    ],
)
def test_a_bad_choice_names_the_key_and_the_choices(lab, defaults, override, says):
    folder, experiment = lab
    (folder / "robots" / "bad.toml").write_text('[experiment]\nname = "x"\n')
    with pytest.raises(ConfigError, match=says):
        load_campaign(experiment(defaults=defaults), [override] if override else None)


def test_a_relative_file_in_a_fragment_is_beside_the_fragment(lab):
    folder, experiment = lab
    (folder / "robots" / "poses.csv").write_text("x,y\n")
    (folder / "robots" / "leg_p.toml").write_text('[workspace]\nposes = "poses.csv"\n')
    with pytest.raises(ConfigError) as err:
        load_campaign(experiment(defaults='[defaults]\nrobot = "leg_p"\n'))
    assert str(folder / "robots" / "poses.csv") in str(err.value)  # read from beside the fragment (and refused: not a pose file)


def test_the_shipped_lab_chooses_and_sweeps_its_robots():
    """``experiments/lab/`` (docs/configs.md): two robots and a workspace fragment."""
    import pathlib

    path = pathlib.Path(__file__).resolve().parents[1] / "experiments" / "lab" / "sweep.toml"
    runs = load_campaign(path, ["robot=leg_a,leg_b"]).runs()
    assert [(s.params_dict["defaults.robot"], s.config.geometry.eta, s.config.workspace.min_conditioning) for s in runs] == [
        ("leg_a", 1.36, 0.1),
        ("leg_a", 1.36, 0.1),
        ("leg_b", 1.25, 0.1),
        ("leg_b", 1.25, 0.1),
    ]
    assert runs[2].config.geometry.platform_radius == 80.0 and runs[2].config.workspace.stroke == (300.0, 500.0)
