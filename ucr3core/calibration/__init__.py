"""Calibration: identifying the structure's errors from measured poses or tracker points.

:mod:`.measurement` (the pose-error model of eq. 22-25 and its identification Jacobian, simulated
measurements), :mod:`.reduced` (the reduced least-squares system: column scaling, truncated
solves, standard errors), :mod:`.least_squares` (:func:`calibrate`, eq. 26-29: the paper's
iteration, Levenberg-Marquardt and MAP) with :mod:`.method_options` (each method's options),
:mod:`.conditioning` (identifiability, observability, pose selection), the laser tracker
(:mod:`.tracker_model`: targets, probes and their Jacobians; :mod:`.null_space`: the naming of
unidentifiable combinations; :mod:`.tracker`: :func:`calibrate_tracker`) and
:mod:`.compensation` (joint corrections from an identified structure).

Import rule (``tests/test_layout.py``): calibration imports the core's base modules,
:mod:`ucr3core.mechanism` and :mod:`ucr3core.uncertainty`, never design.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
