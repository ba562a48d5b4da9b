"""The pipeline's own option lists, declared once for the command line, the experiment
files' ``[execution]`` table and the launchers (as :mod:`ucr3core.options` declares the
core's): the joblib backends a campaign runs on, and the most poses a workspace holds. Imports nothing of the pipeline, so that
every layer may read it and the command line parses without loading the launchers."""

from typing import Literal

from ucr3core import Method, literal_options

#: The launcher backends (``execution.backend``, ``ucr3 run --backend``; the core's ``Backend`` is forward kinematics' numba or NumPy).
LauncherBackend = Literal["loky", "dask", "sequential"]
BACKENDS = literal_options(LauncherBackend)
#: The backend of a campaign that names none.
DEFAULT_BACKEND: LauncherBackend = "loky"

#: The most poses of a run's workspace: ``workspace.n_poses`` at most, and the rows of a task
#: pose file (``workspace.poses``).
MAX_POSES = 100_000

#: The calibration method of ``ucr3 calibrate`` and of a ``[calibration]`` that names none (the
#: core's ``calibrate()`` itself defaults to the paper's method).
DEFAULT_METHOD: Method = "lm"

#: The share of its candidates the ``[workspace]`` that ``ucr3 workspace`` suggests keeps, by default.
DEFAULT_FRACTION = 0.5
