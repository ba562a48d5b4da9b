"""Uncertainty: tolerances as distributions and what they do to the pose over the workspace.

:mod:`.distributions` (a tolerance's error distribution, eq. 15-16), :mod:`.sobol` (scrambled Sobol
sequences), :mod:`.stats` (streaming per-pose statistics, compiled: ``_stats_numba``),
:mod:`.intervals` (grouped-jackknife intervals over samples and pose replicates, paired
differences, proportions) and :mod:`.error_rows` (the kept per-pair errors and their statistics
with each group left out), :mod:`.montecarlo` (the nonlinear Monte Carlo tolerance study) with
:mod:`.importance` (Sobol indices of the parameters), and :mod:`.sensitivity` (the paper's
statistical sensitivity model, eq. 15-21).

Import rule (``tests/test_layout.py``): uncertainty imports the core's base modules and
:mod:`ucr3core.mechanism`, never calibration or design.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
