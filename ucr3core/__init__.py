"""ucr3core: pure numerics of the 3-UCR parallel manipulator (quaternion error model).

Modules follow the paper: :mod:`~ucr3core.quaternions` (eq. 1-3),
:mod:`~ucr3core.geometry` (Table 1, eq. 13), :mod:`~ucr3core.kinematics`
(eq. 4, 8-10), :mod:`~ucr3core.error_model` (eq. 5-14),
:mod:`~ucr3core.workspace` (the V of eq. 20) and :mod:`~ucr3core.sensitivity`
(eq. 15-21), :mod:`~ucr3core.calibration` (eq. 22-29),
:mod:`~ucr3core.identifiability` and :mod:`~ucr3core.compensation`; the Monte
Carlo of :mod:`~ucr3core.montecarlo` is built on
:mod:`~ucr3core.distributions`, :mod:`~ucr3core.stats` and
:mod:`~ucr3core.sobol`; :mod:`~ucr3core.paper_tables` holds the paper's
printed numbers and :mod:`~ucr3core.options` every option list and range.
Lengths are in mm, poses ``(..., 7)`` ``[x_E, y_E, z_E, q0, q1, q2, q3]``.

The public names (``__init__.pyi``) are imported on first use, so that
reading :mod:`ucr3core.options` (a command line's choices) loads no numerics.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
