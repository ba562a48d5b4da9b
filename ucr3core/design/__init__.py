"""Tolerance design: the cheapest tolerances that meet a workspace accuracy target.

:mod:`.costs` (cost models and process tables), :mod:`.linear` (the linear step: the
Lagrange conditions on the linear variance model), :mod:`.search` (the verified search with the
nonlinear Monte Carlo and its one-sided upper confidence bound: :func:`design_tolerances`) and
:mod:`.allocation` (the paper's allocation of tolerances, eq. 15-21).

Import rule (``tests/test_layout.py``): design imports the core's base modules,
:mod:`ucr3core.mechanism` and :mod:`ucr3core.uncertainty`, never calibration.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
