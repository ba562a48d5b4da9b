"""The measurement model of a laser tracker: target points on the platform, measured in the
tracker's own frame, identified together with the structure.

A tracker measures the position of retro-reflector targets (SMRs) fixed on the platform, in its
own frame. Pose ``j`` (commanded lengths ``r_j``) puts the platform at ``(p_j, D_j)``: the
end-effector point E (mm, base frame) and the platform orientation (forward kinematics of the
true geometry). Target ``k`` sits at the offset ``o_k`` from E in the platform frame, so in the
base frame at ``p_j + D_j o_k``, and the tracker reads

.. math:: y_{jk} = R (p_j + D_j o_k) + t

with ``(R, t)`` the base-to-tracker registration. A 6-DOF probe (a target that also reads its
orientation) reads ``Q_jk = R D_j M_k`` too, with ``M_k`` the probe's mount: its frame's
orientation in the platform frame. The unknowns are the 23 structure errors ``dE_R`` (eq. 13),
the 6 registration parameters (a translation ``dt`` and a small rotation ``w`` of the base frame
about its origin, ``R <- exp([w]x) R``, ``t <- t + dt``, both in the tracker frame), 3 offset
corrections per target and 3 mount corrections per probe (``M <- exp([m]x) M``, platform frame)
(:func:`tracker_parameter_names`).

The first-order model (eq. 22 in the tracker frame): with ``T_R``'s position rows ``T_p``
(3, 23) and its small-rotation rows ``Theta = angle_jacobian(q) T_R[3:]`` (3, 23, base frame:
``D <- (I + [theta]x) D``),

.. math:: dy = R (T_p - [D o]_x \\Theta)\\, dE_R + dt - [y - t]_x w + R D\\, do

and a probe's orientation error (the rotation vector of ``Q_measured Q^T``, rad, tracker frame)

.. math:: d\\phi = R \\Theta\\, dE_R + w + R D\\, dm

Rigid motions of the base frame are exactly the registration's (three translations: a shift
``d`` of every ``A_i`` is the shift ``-R d`` of ``t``), and a change of the end-effector length
is the same change of every target's offset along ``Z'``: :func:`~.null_space.null_combinations` names what
a measurement set cannot identify.
"""

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..mechanism.constants import N_PARAMS, PARAM_NAMES
from ..mechanism.error_model import error_jacobian, skew
from ..mechanism.forward import forward_kinematics
from ..mechanism.geometry import Geometry
from ..mechanism.quaternions import angle_jacobian_from_quaternion_error, matrix_from_quaternion

#: The registration parameters: translation (mm) and small rotation (rad), tracker frame.
REGISTRATION_NAMES: tuple[str, ...] = ("reg_tx", "reg_ty", "reg_tz", "reg_rx", "reg_ry", "reg_rz")
#: A tracker's position uncertainty, mm (the default weight of a target point).
DEFAULT_POSITION_SIGMA: float = 0.015
#: A 6-DOF probe's orientation uncertainty, rad (0.01 deg: a tracker probe's typical specification).
DEFAULT_ORIENTATION_SIGMA: float = float(np.radians(0.01))


def scipy_rotation() -> Any:
    """scipy's ``Rotation``, imported when first used: scipy.spatial costs a fifth of a second to
    import, paid by every command that loads the run kinds."""
    from scipy.spatial.transform import Rotation

    return Rotation


def rotation_from_vector(w: ArrayLike) -> np.ndarray:
    """``exp([w]x)``: the rotation matrix of a rotation vector (scipy's ``Rotation.from_rotvec``).

    Parameters
    ----------
    w : array-like, shape (..., 3)
        Rotation vectors, rad.

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    w = np.asarray(w, dtype=float)
    return scipy_rotation().from_rotvec(w.reshape(-1, 3)).as_matrix().reshape(w.shape[:-1] + (3, 3))


def rotation_angle_deg(R: ArrayLike) -> float:
    """The angle of a rotation.

    Parameters
    ----------
    R : array-like, shape (3, 3)
        A rotation matrix.

    Returns
    -------
    float
        Its angle, deg.
    """
    return float(np.degrees(scipy_rotation().from_matrix(np.asarray(R, dtype=float)).magnitude()))


@dataclass(frozen=True)
class TrackerSetup:
    """Where the tracker and its targets are.

    Attributes
    ----------
    rotation : ndarray, shape (3, 3)
        ``R``: base-frame vectors to tracker-frame vectors.
    translation : ndarray, shape (3,)
        ``t``: the base origin in the tracker frame, mm.
    offsets : ndarray, shape (K, 3)
        Each target's offset from E in the platform frame, mm.
    targets : tuple of str
        The targets' names, (K,).
    probes : tuple of str
        The targets that are 6-DOF probes (read their orientation too), (Kp,), in ``targets`` order.
    mounts : ndarray, shape (Kp, 3, 3)
        Each probe's orientation: probe-frame vectors to platform-frame vectors.
    """

    rotation: np.ndarray
    translation: np.ndarray
    offsets: np.ndarray
    targets: tuple
    probes: tuple = ()
    mounts: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3)))

    def __post_init__(self) -> None:
        unknown = [p for p in self.probes if p not in self.targets]
        if unknown:
            raise ValueError(f"The 'probes' argument must name targets of {self.targets}; got {unknown}")
        if np.shape(self.mounts) != (len(self.probes), 3, 3):
            raise ValueError(f"The 'mounts' argument must have shape ({len(self.probes)}, 3, 3) (one per probe); got {np.shape(self.mounts)}")

    @classmethod
    def identity(cls, offsets: ArrayLike, targets: tuple | None = None) -> "TrackerSetup":
        """A tracker frame that is the base frame, with targets at ``offsets`` (K, 3) mm."""
        offsets = np.atleast_2d(np.asarray(offsets, dtype=float))
        names = tuple(targets) if targets is not None else tuple(f"T{k + 1}" for k in range(len(offsets)))
        return cls(np.eye(3), np.zeros(3), offsets, names)

    @property
    def n_targets(self) -> int:
        return len(self.offsets)

    @property
    def n_parameters(self) -> int:
        """The extended parameters' count, 23 + 6 + 3 K + 3 Kp (:func:`tracker_parameter_names`)."""
        return N_PARAMS + 6 + 3 * self.n_targets + 3 * len(self.probes)

    @property
    def probe_index(self) -> np.ndarray:
        """Each target's probe number, -1 for a target that reads no orientation, (K,)."""
        out = np.full(self.n_targets, -1)
        out[[self.targets.index(p) for p in self.probes]] = np.arange(len(self.probes))
        return out

    def moved(self, registration: ArrayLike, offsets: ArrayLike, mounts: ArrayLike | None = None) -> "TrackerSetup":
        """This setup moved by a registration step ``(dt, w)`` (6,), offset corrections (K, 3)
        and mount corrections (Kp, 3) rad (rotation vectors in the platform frame)."""
        d = np.asarray(registration, dtype=float)
        m = np.zeros((len(self.probes), 3)) if mounts is None else np.asarray(mounts, dtype=float).reshape(-1, 3)
        return replace(
            self,
            rotation=rotation_from_vector(d[3:]) @ self.rotation,
            translation=self.translation + d[:3],
            offsets=self.offsets + np.asarray(offsets, dtype=float).reshape(self.offsets.shape),
            mounts=rotation_from_vector(m) @ self.mounts,
        )

    def stepped(self, step: ArrayLike) -> "TrackerSetup":
        """This setup moved by the non-structure part of an extended step (6 + 3 K + 3 Kp,)."""
        d = np.asarray(step, dtype=float)
        K = self.n_targets
        return self.moved(d[:6], d[6 : 6 + 3 * K], d[6 + 3 * K :])


def tracker_parameter_names(targets: tuple, probes: tuple = ()) -> tuple[str, ...]:
    """The names of the extended parameters.

    Parameters
    ----------
    targets : tuple of str
        The targets' names, (K,).
    probes : tuple of str
        The 6-DOF probes among them, (Kp,).

    Returns
    -------
    tuple of str, (23 + 6 + 3K + 3Kp,)
        The 23 structure errors, the 6 registration parameters (:data:`REGISTRATION_NAMES`),
        ``<target>_x, _y, _z`` per target (mm) and ``<probe>_rx, _ry, _rz`` per probe (rad).
    """
    return (
        *PARAM_NAMES,
        *REGISTRATION_NAMES,
        *(f"{t}_{c}" for t in targets for c in "xyz"),
        *(f"{t}_r{c}" for t in probes for c in "xyz"),
    )


def target_points(poses: ArrayLike, setup: TrackerSetup) -> np.ndarray:
    """Where the tracker sees each target at each pose.

    Parameters
    ----------
    poses : array-like, shape (N, 7)
        Platform poses ``[x_E, y_E, z_E, q0..q3]``, mm, base frame.
    setup : TrackerSetup

    Returns
    -------
    ndarray, shape (N, K, 3)
        The target points, mm, tracker frame.
    """
    poses = np.asarray(poses, dtype=float)
    D = matrix_from_quaternion(poses[:, 3:])  # (N, 3, 3)
    base = poses[:, None, :3] + np.einsum("nij,kj->nki", D, setup.offsets)
    return base @ setup.rotation.T + setup.translation


def probe_orientations(poses: ArrayLike, setup: TrackerSetup) -> np.ndarray:
    """How each 6-DOF probe is turned at each pose: ``R D_j M_k``.

    Parameters
    ----------
    poses : array-like, shape (N, 7)
        Platform poses ``[x_E, y_E, z_E, q0..q3]``, mm, base frame.
    setup : TrackerSetup

    Returns
    -------
    ndarray, shape (N, Kp, 3, 3)
        Probe-frame vectors to tracker-frame vectors.
    """
    D = matrix_from_quaternion(np.asarray(poses, dtype=float)[:, 3:])
    return setup.rotation @ D[:, None] @ setup.mounts


def tracker_jacobians(geometry: Geometry, poses: np.ndarray, setup: TrackerSetup, orientation: bool) -> tuple:
    """:func:`tracker_jacobian` (N, K, 3, P) and, with ``orientation``, :func:`probe_jacobian`
    (N, Kp, 3, P; else None) from one evaluation of ``T_R``."""
    N, K, Kp = len(poses), setup.n_targets, len(setup.probes)
    T = error_jacobian(geometry, poses)  # (N, 6, 23)
    theta = angle_jacobian_from_quaternion_error(poses[:, 3:]) @ T[:, 3:]  # (N, 3, 23), rad per mm
    D = matrix_from_quaternion(poses[:, 3:])
    Do = np.einsum("nij,kj->nki", D, setup.offsets)  # (N, K, 3)
    R = setup.rotation
    RD = R @ D  # (N, 3, 3)
    reg, off, mnt = N_PARAMS, N_PARAMS + 6, N_PARAMS + 6 + 3 * K
    J = np.zeros((N, K, 3, setup.n_parameters))
    J[..., :N_PARAMS] = np.einsum("ij,nkjp->nkip", R, T[:, None, :3] - skew(Do) @ theta[:, None])
    J[..., reg : reg + 3] = np.eye(3)
    y = (poses[:, None, :3] + Do) @ R.T  # the point about the tracker origin, y - t
    J[..., reg + 3 : reg + 6] = -skew(y)
    for k in range(K):
        J[:, k, :, off + 3 * k : off + 3 * k + 3] = RD
    if not orientation:
        return J, None
    Jo = np.zeros((N, Kp, 3, setup.n_parameters))
    Jo[..., :N_PARAMS] = (R @ theta)[:, None]
    Jo[..., reg + 3 : reg + 6] = np.eye(3)
    for k in range(Kp):
        Jo[:, k, :, mnt + 3 * k : mnt + 3 * k + 3] = RD
    return J, Jo


def tracker_jacobian(geometry: Geometry, poses: ArrayLike, setup: TrackerSetup) -> np.ndarray:
    """The first-order change of every target point with the extended parameters (module
    docstring): columns in :func:`tracker_parameter_names` order.

    Parameters
    ----------
    geometry : Geometry
        The structure the poses are of.
    poses : array-like, shape (N, 7)
        Its poses at the measured lengths, mm, base frame.
    setup : TrackerSetup

    Returns
    -------
    ndarray, shape (N, K, 3, 23 + 6 + 3K + 3Kp)
        mm per parameter unit (mm; rad for the registration's rotation and the mounts).
    """
    return tracker_jacobians(geometry, np.asarray(poses, dtype=float), setup, orientation=False)[0]


def probe_jacobian(geometry: Geometry, poses: ArrayLike, setup: TrackerSetup) -> np.ndarray:
    """The first-order change of every probe's orientation with the extended parameters (module
    docstring, ``dphi``): columns in :func:`tracker_parameter_names` order.

    Parameters
    ----------
    geometry : Geometry
    poses : array-like, shape (N, 7)
        mm, base frame.
    setup : TrackerSetup

    Returns
    -------
    ndarray, shape (N, Kp, 3, 23 + 6 + 3K + 3Kp)
        Rad (a small rotation in the tracker frame) per parameter unit.
    """
    return tracker_jacobians(geometry, np.asarray(poses, dtype=float), setup, orientation=True)[1]


def orientation_residual(measured: ArrayLike, model: ArrayLike) -> np.ndarray:
    """The small rotation that carries the model's orientation onto the measured one,
    ``log(measured model^T)``.

    Parameters
    ----------
    measured, model : array-like, shape (..., 3, 3)
        Rotation matrices.

    Returns
    -------
    ndarray, shape (..., 3)
        Rotation vectors, rad (in the frame the matrices map into).
    """
    a, b = np.asarray(measured, dtype=float), np.asarray(model, dtype=float)
    d = a @ np.swapaxes(b, -1, -2)
    return scipy_rotation().from_matrix(d.reshape(-1, 3, 3)).as_rotvec().reshape(d.shape[:-1])


def predict_target_points(
    geometry: Geometry, lengths: ArrayLike, setup: TrackerSetup, guess: ArrayLike | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The target points a model predicts at commanded lengths (forward kinematics, home branch).

    Parameters
    ----------
    geometry : Geometry
    lengths : array-like, shape (N, 3)
        Commanded limb lengths, mm.
    setup : TrackerSetup
    guess : array-like, shape (N, 7), optional
        Starting poses of forward kinematics.

    Returns
    -------
    points : ndarray, shape (N, K, 3)
        mm, tracker frame.
    poses : ndarray, shape (N, 7)
        mm, base frame.
    converged : ndarray of bool, shape (N,)
    """
    poses, ok = forward_kinematics(geometry, lengths, guess)
    return target_points(poses, setup), poses, ok


def rigid_fit(model: ArrayLike, measured: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """The rigid motion that carries points onto others in the least-squares sense (Kabsch /
    Umeyama, no scale): ``measured ≈ model @ R.T + t``.

    Parameters
    ----------
    model, measured : array-like, shape (P, 3)
        Corresponding points, mm.

    Returns
    -------
    R : ndarray, shape (3, 3)
    t : ndarray, shape (3,)
        mm.
    """
    a, b = np.asarray(model, dtype=float), np.asarray(measured, dtype=float)
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    R = scipy_rotation().align_vectors(b - cb, a - ca)[0].as_matrix()  # Kabsch on the centred points
    return R, cb - R @ ca
