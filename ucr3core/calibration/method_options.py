"""The options of each calibration method (``calibrate(method=...)``):
:class:`PaperOptions` (successive approximation, eq. 23, 28), :class:`LMOptions`
(damped least squares) and :class:`MAPOptions` (maximum a posteriori with the
Table 1 tolerances as prior); :func:`method_options` checks and builds them.
"""

import dataclasses
from dataclasses import dataclass
from typing import Any

from numpy.typing import ArrayLike

from ..options import JACOBIANS, LOSSES, METHODS, SOLVERS, JacobianMode, Loss, Method, Solver
from ..validation import check_choice


@dataclass(frozen=True)
class PaperOptions:
    """Options of the paper's successive approximation (``method="paper"``).

    Attributes
    ----------
    tol : float
        Stop when the weighted ``|dE_S|`` is below ``tol`` (the paper's 0.01).
    sensitivity : array-like, shape (23,), False or None
        ``tau_bar`` for the scaling of eq. (28); None: the eq. (21)
        percentages of the start geometry over 1024 Sobol poses of the
        default workspace; False: no scaling.
    """

    tol: float = 0.01
    sensitivity: ArrayLike | bool | None = None


@dataclass(frozen=True)
class LMOptions:
    """Options of damped least squares (``method="lm"``).

    Attributes
    ----------
    loss : {"linear", "soft_l1", "huber", "cauchy", "arctan"}
        ``"linear"`` (Levenberg-Marquardt on the reduced system) or a robust
        loss (``scipy.optimize.least_squares``' trust-region reflective, on the
        whole Jacobian).
    jacobian : {"analytic", "2-point", "3-point"}
        Analytic ``J_R`` or finite differences (then the history holds the solution only).
    solver : {"reduced", "minpack"}
        With the linear loss and the analytic ``J_R``: Levenberg-Marquardt on the reduced
        system (memory linear in the poses), or ``scipy.optimize.least_squares(method="lm")``
        (MINPACK) on the whole Jacobian, the reference it is tested against. The robust losses
        and finite differences always go through scipy.
    """

    loss: Loss = "linear"
    jacobian: JacobianMode = "analytic"
    solver: Solver = "reduced"


@dataclass(frozen=True)
class MAPOptions:
    """Options of the maximum a posteriori solver (``method="map"``).

    Attributes
    ----------
    prior_sigma : array-like, shape (23,), optional
        Prior standard deviations of the errors, mm (default: the start
        geometry's tolerances, Table 1).
    jacobian : {"analytic", "2-point", "3-point"}
    solver : {"reduced", "minpack"}
        As :class:`LMOptions`.
    """

    prior_sigma: ArrayLike | None = None
    jacobian: JacobianMode = "analytic"
    solver: Solver = "reduced"


#: The options class of each method.
METHOD_OPTIONS: dict[str, type] = {"paper": PaperOptions, "lm": LMOptions, "map": MAPOptions}
MethodOptions = PaperOptions | LMOptions | MAPOptions


def method_options(method: Method, **given: Any) -> MethodOptions:
    """The options object of ``method`` from the keyword arguments that were given
    (not None); an argument of another method is a ``ValueError``.

    Parameters
    ----------
    method : {"paper", "lm", "map"}
        The calibration method.
    **given
        Option values (None: not given), each a field of the method's options class.

    Returns
    -------
    PaperOptions or LMOptions or MAPOptions
        The options, defaults filled, choices checked.
    """
    check_choice(method, METHODS, "method")
    cls = METHOD_OPTIONS[method]
    own = {f.name for f in dataclasses.fields(cls)}
    for name, value in given.items():
        if value is not None and name not in own:
            users = [m for m, c in METHOD_OPTIONS.items() if name in {f.name for f in dataclasses.fields(c)}]
            raise ValueError(f"The '{name}' parameter applies to method {' or '.join(map(repr, users))} only; got method {method!r}")
    opts = cls(**{k: v for k, v in given.items() if k in own and v is not None})
    if hasattr(opts, "jacobian"):
        check_choice(opts.jacobian, JACOBIANS, "jacobian")
    if hasattr(opts, "loss"):
        check_choice(opts.loss, LOSSES, "loss")
    if hasattr(opts, "solver"):
        check_choice(opts.solver, SOLVERS, "solver")
    return opts
