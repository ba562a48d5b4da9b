"""The mechanism: what the 3-UCR manipulator is and how it moves, with no statistics.

:mod:`.constants` (the 23 parameter names of eq. 13, Table 1's tolerances), :mod:`.geometry`
(Table 1, eq. 13), :mod:`.quaternions` (eq. 1-3),
:mod:`.kinematics` (eq. 4, 8-10: poses, loop constraints, inverse kinematics), the forward
family (:mod:`.forward`, its constants :mod:`.fk_constants`, the compiled kernels ``_fk_newton``,
``_fk_lanes``, ``_fk_continuation`` behind ``_fk_numba``, and :mod:`.perturbed`, the batched solver
of perturbed structures), :mod:`.error_model` (eq. 5-14: ``T_R``) and :mod:`.workspace` (the V of
eq. 20: reachable poses and their candidates). Lengths in mm, poses ``(..., 7)``.

Import rule (``tests/test_layout.py``): the mechanism imports only the core's base modules
(:mod:`ucr3core.options`, :mod:`ucr3core.validation`, :mod:`ucr3core.history`), never another wing.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
