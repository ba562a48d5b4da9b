"""The compiled forward-kinematics kernels (numba), one module per algorithm,
gathered here: the per-pose damped Newton iteration with its 6 x 6 LU
(:mod:`._fk_newton`), the study kernel in SIMD lanes (:mod:`._fk_lanes`) and
the predictor-corrector continuation (:mod:`._fk_continuation`), stacked in
that order (lanes and continuation build on Newton; none imports another
upwards). :func:`ucr3core.mechanism.forward.compiled_kernels` returns this module;
importing it needs numba.
"""

from ._fk_continuation import continue_grid, home_branch
from ._fk_lanes import LANES, study_grid, study_grid_alone
from ._fk_newton import factor_jacobians, newton
from .fk_constants import DIVERGED, UNCERTIFIED

__all__ = ["DIVERGED", "LANES", "UNCERTIFIED", "continue_grid", "factor_jacobians", "home_branch", "newton", "study_grid", "study_grid_alone"]
