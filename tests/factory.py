"""What the tests share: small campaign configs and the helpers that write and run them, a
well-conditioned workspace and random structure errors (imported by the test modules, in place of
importing one another)."""

import textwrap

from pipeline.config import load_campaign
from pipeline.execution.runner import run_campaign
from ucr3core import PARAM_NAMES, Geometry, Workspace

#: A small tolerance campaign of four runs; ``.format(name=..., extra=...)`` (``extra``: more TOML at the end).
TOLERANCE = """
[experiment]
name = "{name}"
kind = "tolerance"
seed = 5

[workspace]
n_poses = 16
min_conditioning = 0.15

[tolerance]
n_samples = 48
batch_size = 16
sobol_samples = 0

[sweep]
grid = {{ "geometry.eta" = [1.2, 1.36], "tolerances.scale" = [0.5, 1.0] }}
{extra}
"""

#: :data:`TOLERANCE` smaller still (6 poses, 16 samples).
TINY = TOLERANCE.replace("n_poses = 16", "n_poses = 6").replace("n_samples = 48", "n_samples = 16").replace("batch_size = 16", "batch_size = 8")

#: One small campaign per kind, for the logging round trips (:func:`campaign`).
CONFIGS = {
    "calibration": """
        [experiment]
        name = "logcal"
        kind = "calibration"
        [calibration]
        n_poses = 12
        n_validation = 20
        method = "paper"
        tol = 1e-9
        [sweep]
        grid = { "calibration.position_noise" = [0.0, 0.01] }
        """,
    "tolerance": """
        [experiment]
        name = "logtol"
        kind = "tolerance"
        [workspace]
        n_poses = 16
        [tolerance]
        n_samples = 60
        batch_size = 12
        sobol_samples = 0
        [sweep]
        grid = { "tolerances.scale" = [0.5, 1.0] }
        """,
    "sensitivity": """
        [experiment]
        name = "logsens"
        kind = "sensitivity"
        [workspace]
        n_poses = 64
        [sensitivity]
        chunks = 4
        [sweep]
        grid = { "geometry.eta" = [1.1, 1.36, 1.8] }
        """,
}


def write(tmp_path, text, name="camp.toml"):
    """``text`` (dedented) written to ``tmp_path / name``; its path."""
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def campaign(tmp_path, kind, root="logs"):
    """Runs the campaign of :data:`CONFIGS` ``[kind]`` into ``tmp_path / root``: its config path and ``[(run spec, run folder)]``."""
    cfg = tmp_path / f"{kind}.toml"
    cfg.write_text(textwrap.dedent(CONFIGS[kind]))
    report = run_campaign(cfg, logs_root=tmp_path / root, progress=False)
    assert report.ok
    camp = load_campaign(cfg)
    return cfg, [(s, tmp_path / root / camp.name / s.run_id) for s in camp.runs()]


def tree(root):
    """Every file under ``root`` with its size and modification time (to see that nothing was written)."""
    return {p: (p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*")} if root.exists() else {}


def random_errors(rng, scale=1.0, geometry=None):
    geometry = geometry or Geometry.paper()
    return scale * geometry.tolerances * rng.standard_normal(len(PARAM_NAMES))


#: A workspace whose poses are all well conditioned.
WELL_CONDITIONED = Workspace(stroke=(100.0, 500.0), min_conditioning=0.15)
