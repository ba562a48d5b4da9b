"""The compiled forward-kinematics kernels (numba), one module per algorithm,
gathered here: the per-pose damped Newton iteration with its 6 x 6 LU
(:mod:`._fk_newton`), the study kernel in SIMD lanes (:mod:`._fk_lanes`),
the predictor-corrector continuation (:mod:`._fk_continuation`) and the forward kinematics on
the home aspect built on it (:mod:`._fk_home`), stacked in that order (lanes and continuation build on Newton; none imports another
upwards). :func:`ucr3core.mechanism.forward.compiled_kernels` returns this module;
importing it needs numba.

**The kernel boundary.** The kernels take flat arguments, arrays (float64, C order; joints
``(3, 3)`` mm, poses ``(..., 7)``, lengths ``(..., 3)`` mm) and scalars (tolerances in mm,
counts), one parameter per quantity, named as in :func:`~ucr3core.mechanism.forward.forward_kinematics`
and documented in each kernel's docstring; only their scratch travels bundled, as tuples of
arrays (``newton_work()``, ``track_work()``). The long lists stay on purpose: a numba
structured array would pack arrays of different shapes into records (copies on every call, and
a layout to keep in step with the callers), a tuple argument adds a compiled signature per
combination of element types, and either hides from the caller which argument is which. Their
only callers, in :mod:`.forward` (``newton``, ``home_branch``) and :mod:`.perturbed`
(``study_grid``, ``continue_grid``), build the arguments from a :class:`~ucr3core.Geometry`.
"""

from ._fk_continuation import continue_grid
from ._fk_home import home_branch
from ._fk_lanes import LANES, study_grid, study_grid_alone
from ._fk_newton import factor_jacobians, newton
from .fk_constants import DIVERGED, UNCERTIFIED

__all__ = ["DIVERGED", "LANES", "UNCERTIFIED", "continue_grid", "factor_jacobians", "home_branch", "newton", "study_grid", "study_grid_alone"]
