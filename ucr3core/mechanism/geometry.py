"""Geometry of the 3-UCR manipulator: Table 1 and the 23 parameter errors of eq. (13).

Frames and conventions are those of ``MECHANISM.md``: base frame O-XYZ (Z up,
origin at the base centre), platform frame O'-X'Y'Z' (origin at the platform
centre, Z' normal to the platform), lengths in mm.
"""

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..options import ETA_RANGE
from ..validation import check_interval
from . import constants as C

SQRT3 = np.sqrt(3.0)


def _radial(angles: np.ndarray) -> np.ndarray:
    """Unit radial vectors ``(cos t, sin t, 0)``, shape (3, 3)."""
    return np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], axis=-1)


def _tangent(angles: np.ndarray) -> np.ndarray:
    """R-joint axes ``u_i = (-sin t, cos t, 0)``, shape (3, 3)."""
    return np.stack([-np.sin(angles), np.cos(angles), np.zeros_like(angles)], axis=-1)


RADIAL = _radial(C.JOINT_ANGLES)
AXES = _tangent(C.JOINT_ANGLES)


def check_eta(eta: float, name: str = "eta") -> float:
    """Validate a structure scale ``eta = R_B / R_m``; returns it as a float."""
    return check_interval(eta, ETA_RANGE, name)


def check_errors(dE: ArrayLike, name: str = "dE") -> np.ndarray:
    """Validate a vector of the 23 parameter errors (mm, eq. 13 order)."""
    dE = np.asarray(dE, dtype=float)
    if dE.shape != (C.N_PARAMS,):
        raise ValueError(f"The '{name}' argument must have shape ({C.N_PARAMS},) in eq. (13) order; got {dE.shape}")
    if not np.all(np.isfinite(dE)):
        raise ValueError(f"The '{name}' argument must be finite; got {dE}")
    return dE


def _frozen(a: ArrayLike) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Geometry:
    """A 3-UCR manipulator: nominal geometry plus the 23 parameter errors.

    Parameters
    ----------
    eta : float
        Structure scale ``R_B / R_m`` (the paper: 68/50 = 1.36), in [0.5, 4].
    errors : array-like, shape (23,), optional
        Parameter errors ``dE_R`` (mm) in eq. (13) order (:data:`PARAM_NAMES`);
        zero for the nominal geometry.
    platform_radius : float
        ``R_m = L_m / sqrt(3)``, mm (Table 1: 50).
    end_effector_length : float
        Nominal ``L_O'E``, mm (Table 1: 220).
    tolerances : array-like, shape (23,), optional
        Tolerance of each parameter (Table 1 by default), mm.

    Attributes
    ----------
    base_joints : ndarray, shape (3, 3)
        True centres ``A_i + dA_i`` of the R joints, base frame, one row a limb.
    platform_joints : ndarray, shape (3, 3)
        True centres ``a_i`` of the U joints, platform frame:
        ``(L_m + dL_m) / sqrt(3) * radial_i + da_i``.
    axes : ndarray, shape (3, 3)
        R-joint axes ``u_i`` (nominal, through the displaced ``A_i``).
    length_offsets : ndarray, shape (3,)
        ``dr_i``: true limb length = commanded + ``dr_i``.
    L_OE : float
        True end-effector length ``L_O'E + dL_OE``.
    """

    eta: float = C.PAPER_ETA
    errors: np.ndarray = field(default_factory=lambda: np.zeros(C.N_PARAMS))
    platform_radius: float = C.PLATFORM_RADIUS
    end_effector_length: float = C.END_EFFECTOR_LENGTH
    tolerances: np.ndarray = field(default_factory=lambda: C.TOLERANCES.copy())
    base_joints: np.ndarray = field(init=False, repr=False)
    platform_joints: np.ndarray = field(init=False, repr=False)
    axes: np.ndarray = field(init=False, repr=False)
    length_offsets: np.ndarray = field(init=False, repr=False)
    L_OE: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "eta", check_eta(self.eta))
        errors = np.zeros(C.N_PARAMS) if self.errors is None else check_errors(self.errors, "errors")
        tol = C.TOLERANCES if self.tolerances is None else check_errors(self.tolerances, "tolerances")
        if np.any(tol < 0):
            raise ValueError(f"The 'tolerances' argument must be non-negative; got {tol}")
        for name in ("platform_radius", "end_effector_length"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"The '{name}' parameter must be a positive length in mm; got {value!r}")
            set_(self, name, float(value))
        set_(self, "errors", _frozen(errors))
        set_(self, "tolerances", _frozen(tol))
        A, a, dr, L = self.joints_of(errors)
        set_(self, "platform_joints", _frozen(a))
        set_(self, "base_joints", _frozen(A))
        set_(self, "axes", _frozen(AXES))
        set_(self, "length_offsets", _frozen(dr))
        set_(self, "L_OE", float(L))

    def joints_of(self, errors: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Joints of this design with the errors ``errors`` (not added to its own).

        Parameters
        ----------
        errors : ndarray, shape (..., 23)
            Parameter errors, mm (a batch gives a batch of geometries).

        Returns
        -------
        base_joints : ndarray, shape (..., 3, 3)
        platform_joints : ndarray, shape (..., 3, 3)
        length_offsets : ndarray, shape (..., 3)
        L_OE : ndarray, shape (...)
        """
        errors = np.asarray(errors, dtype=float)
        limb = errors[..., C.LIMB_OFFSET :].reshape(errors.shape[:-1] + (3, C.LIMB_STRIDE))
        side = self.platform_radius * SQRT3 + errors[..., 1]
        a = side[..., None, None] / SQRT3 * RADIAL + limb[..., 1:4]
        A = self.base_radius * RADIAL + limb[..., 4:7]
        return A, a, limb[..., 0], self.end_effector_length + errors[..., 0]

    @classmethod
    def paper(cls, eta: float | None = None) -> "Geometry":
        """The nominal geometry of Table 1, at structure scale ``eta`` (default 68/50).

        Varying ``eta`` keeps the platform (``R_m = 50``) and scales the base.
        """
        return cls(eta=C.PAPER_ETA if eta is None else eta)

    @property
    def base_radius(self) -> float:
        """Nominal ``R_B = eta * R_m``, mm."""
        return self.eta * self.platform_radius

    @property
    def is_nominal(self) -> bool:
        """True when all 23 errors are zero."""
        return not np.any(self.errors)

    def perturbed(self, dE: ArrayLike) -> "Geometry":
        """This geometry with the errors ``dE`` (shape (23,), mm) added to its own."""
        return self.replace(errors=self.errors + check_errors(dE))

    def nominal(self) -> "Geometry":
        """The same design with all errors zero."""
        return self.replace(errors=np.zeros(C.N_PARAMS))

    def replace(self, **changes: Any) -> "Geometry":
        """A copy with some constructor arguments changed."""
        kwargs = {k: getattr(self, k) for k in ("eta", "errors", "platform_radius", "end_effector_length", "tolerances")}
        kwargs.update(changes)
        return type(self)(**kwargs)

    def errors_by_name(self) -> dict[str, float]:
        """The 23 errors as ``{name: value}`` in eq. (13) order."""
        return dict(zip(C.PARAM_NAMES, self.errors.tolist()))

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (for files); :meth:`from_dict` reads it back exactly."""
        return {
            "eta": self.eta,
            "platform_radius": self.platform_radius,
            "end_effector_length": self.end_effector_length,
            "errors": self.errors_by_name(),
            "tolerances": dict(zip(C.PARAM_NAMES, self.tolerances.tolist())),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Geometry":
        """Inverse of :meth:`to_dict`; unknown or missing parameter names raise ``ValueError``."""
        data = dict(data)
        for key in ("errors", "tolerances"):
            if key in data and isinstance(data[key], dict):
                data[key] = vector_from_names(data[key], key)
        return cls(**data)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Geometry):
            return NotImplemented
        return self.to_dict() == other.to_dict()  # (defining __eq__ makes instances unhashable)


def vector_from_names(values: dict[str, float], name: str = "values", default: ArrayLike | None = None) -> np.ndarray:
    """A (23,) vector from ``{parameter name: value}``.

    Parameters
    ----------
    values : dict
        Keys from :data:`PARAM_NAMES`.
    name : str
        Argument name used in errors.
    default : array-like, shape (23,), optional
        Values of the names not given; when None every name is required.

    Returns
    -------
    ndarray, shape (23,)
        In eq. (13) order (:data:`PARAM_NAMES`).

    Raises
    ------
    ValueError
        For an unknown name, or a missing name without ``default``.
    """
    unknown = sorted(set(values) - set(C.PARAM_NAMES))
    if unknown:
        raise ValueError(f"The '{name}' argument has unknown parameter names {unknown}; expected names from {C.PARAM_NAMES}")
    if default is None:
        missing = [n for n in C.PARAM_NAMES if n not in values]
        if missing:
            raise ValueError(f"The '{name}' argument is missing parameter names {missing}")
        out = np.zeros(C.N_PARAMS)
    else:
        out = np.array(default, dtype=float, copy=True)
    for i, n in enumerate(C.PARAM_NAMES):
        if n in values:
            out[i] = float(values[n])
    return out
