"""Robust losses for the fits on reduced systems (:func:`~ucr3core.calibration.tracker.calibrate_tracker`):
the loss ``rho(z)`` of a squared whitened residual ``z = (r / sigma)^2`` and its derivative, as
``scipy.optimize.least_squares`` defines them with ``f_scale = 1`` (the scale is the noise model's
``sigma``), and the rows of a linearised system rescaled as scipy does (:func:`robust_rows`, after
Triggs et al., "Bundle adjustment: a modern synthesis", 2000, sec. 4.3): the least-squares step
of the rescaled rows is the Gauss-Newton step of the robust objective ``sum rho(z)``, whose
fixed point is a stationary point of it, and their sum of squares falls as that objective's
second-order model does, which Levenberg-Marquardt's acceptance test compares with the
objective's actual fall.
"""

import numpy as np

from ..options import LOSSES, Loss
from ..validation import check_choice


def robust_loss(z: np.ndarray, loss: Loss) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The loss ``rho(z)`` and its first two derivatives of squared whitened residuals.

    Parameters
    ----------
    z : ndarray, shape (...)
        Squared residuals in units of their standard deviation, ``(r / sigma)^2 >= 0``.
    loss : {"linear", "soft_l1", "huber", "cauchy", "arctan"}
        ``"linear"``: ``rho = z``; ``"soft_l1"``: ``2 (sqrt(1 + z) - 1)``; ``"huber"``: ``z``
        up to 1, then ``2 sqrt(z) - 1``; ``"cauchy"``: ``log(1 + z)``; ``"arctan"``: ``arctan(z)``
        (``scipy.optimize.least_squares``' definitions, ``f_scale = 1``).

    Returns
    -------
    rho : ndarray, shape (...)
        The loss of each residual (``sum rho`` is the robust objective).
    drho : ndarray, shape (...)
        Its derivative in ``z``, in (0, 1]: the weight of the row's squared residual.
    d2rho : ndarray, shape (...)
        Its second derivative in ``z`` (<= 0: the losses are concave).
    """
    check_choice(loss, LOSSES, "loss")
    z = np.asarray(z, dtype=float)
    if loss == "linear":
        return z, np.ones_like(z), np.zeros_like(z)
    if loss == "soft_l1":
        t = 1.0 + z
        return 2.0 * (np.sqrt(t) - 1.0), t**-0.5, -0.5 * t**-1.5
    if loss == "huber":
        big = z > 1.0
        root = np.sqrt(np.where(big, z, 1.0))
        return np.where(big, 2.0 * root - 1.0, z), np.where(big, 1.0 / root, 1.0), np.where(big, -0.5 / root**3, 0.0)
    if loss == "cauchy":
        t = 1.0 + z
        return np.log1p(z), 1.0 / t, -1.0 / t**2
    t = 1.0 + z * z  # arctan
    return np.arctan(z), 1.0 / t, -2.0 * z / t**2


def robust_rows(J: np.ndarray, r: np.ndarray, loss: Loss, newton: bool = True) -> tuple[np.ndarray, np.ndarray, float]:
    """Whitened rows ``(J (m, P), r (m,))`` rescaled for a step on ``sum rho(r^2)``.

    With ``newton`` (for a trust region), as ``scipy.optimize.least_squares`` scales them: ``J
    sqrt(a)`` and ``r rho' / sqrt(a)`` with ``a = rho' + 2 rho'' z`` (clipped at machine
    epsilon: a row past the loss's bend leaves the curvature), so that their least-squares step
    is the Gauss-Newton step of the objective and their sum of squares changes as its
    second-order model does. Without (for undamped steps), iteratively reweighted least squares:
    both times ``sqrt(rho')``, a majorizer of the objective (slower, but every step is safe).

    Parameters
    ----------
    J : ndarray, shape (m, P)
        The whitened rows' Jacobian.
    r : ndarray, shape (m,)
        Their whitened residuals.
    loss : {"linear", "soft_l1", "huber", "cauchy", "arctan"}
        As :func:`robust_loss`.
    newton : bool
        The trust region's scaling, or reweighting.

    Returns
    -------
    J, r : ndarray, shapes (m, P), (m,)
        The rescaled rows.
    cost : float
        ``sum rho(r^2)``, the objective at this point.
    """
    z = r * r
    rho, drho, d2rho = robust_loss(z, loss)
    if not newton:
        w = np.sqrt(drho)
        return J * w[:, None], r * w, float(np.sum(rho))
    root = np.sqrt(np.maximum(drho + 2.0 * d2rho * z, np.finfo(float).eps))
    return J * root[:, None], r * (drho / root), float(np.sum(rho))
