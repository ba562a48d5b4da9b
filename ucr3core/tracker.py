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
is the same change of every target's offset along ``Z'``: :func:`null_combinations` names what
a measurement set cannot identify.
"""

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike

from .constants import N_PARAMS, PARAM_NAMES
from .error_model import error_jacobian, skew
from .forward import forward_kinematics
from .geometry import Geometry
from .quaternions import angle_jacobian_from_quaternion_error, check_quaternion, matrix_from_quaternion

#: The methods of :func:`calibrate_tracker`.
TRACKER_METHODS: tuple[str, ...] = ("paper", "lm", "map")
#: The registration parameters: translation (mm) and small rotation (rad), tracker frame.
REGISTRATION_NAMES: tuple[str, ...] = ("reg_tx", "reg_ty", "reg_tz", "reg_rx", "reg_ry", "reg_rz")
#: A tracker's position uncertainty, mm (the default weight of a target point).
DEFAULT_POSITION_SIGMA: float = 0.015
#: A 6-DOF probe's orientation uncertainty, rad (0.01 deg: a tracker probe's typical specification).
DEFAULT_ORIENTATION_SIGMA: float = float(np.radians(0.01))


def _rotation():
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
    return _rotation().from_rotvec(w.reshape(-1, 3)).as_matrix().reshape(w.shape[:-1] + (3, 3))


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
    return float(np.degrees(_rotation().from_matrix(np.asarray(R, dtype=float)).magnitude()))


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

    def __post_init__(self):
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
    return _rotation().from_matrix(d.reshape(-1, 3, 3)).as_rotvec().reshape(d.shape[:-1])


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
    R = _rotation().align_vectors(b - cb, a - ca)[0].as_matrix()  # Kabsch on the centred points
    return R, cb - R @ ca


def _observations(
    pose_index, target_index, points, setup: TrackerSetup, n_poses: int, sigma, orientations=None, orientation_sigma=DEFAULT_ORIENTATION_SIGMA
) -> tuple:
    """The observations checked: pose and target indices (R,), points (R, 3) mm, sigma (R,) mm,
    the probes' measured orientations (R, 3, 3; identity on rows of targets that are no probe)
    and their sigma (R,) rad."""
    pose_index = np.asarray(pose_index)
    target_index = np.asarray(target_index)
    points = np.asarray(points, dtype=float)
    R, n_targets = len(points), setup.n_targets
    if points.shape != (R, 3) or pose_index.shape != (R,) or target_index.shape != (R,):
        raise ValueError(
            f"The 'points' (R, 3), 'pose_index' (R,) and 'target_index' (R,) arguments must agree; got {points.shape}, {pose_index.shape}, {target_index.shape}"
        )
    if not np.issubdtype(pose_index.dtype, np.integer) or not np.issubdtype(target_index.dtype, np.integer):
        raise ValueError("The 'pose_index' and 'target_index' arguments must be integer arrays")
    if R and (pose_index.min() < 0 or pose_index.max() >= n_poses or target_index.min() < 0 or target_index.max() >= n_targets):
        raise ValueError(f"The 'pose_index' and 'target_index' arguments must index {n_poses} poses and {n_targets} targets")
    if not np.all(np.isfinite(points)):
        raise ValueError("The 'points' argument must be finite")
    s = np.broadcast_to(np.asarray(sigma, dtype=float), (R,)).copy()
    if not np.all(np.isfinite(s) & (s > 0)):
        raise ValueError(f"The 'sigma' argument must be positive and finite; got {sigma!r}")
    rotations = np.broadcast_to(np.eye(3), (R, 3, 3)).copy()
    s_o = np.broadcast_to(np.asarray(orientation_sigma, dtype=float), (R,)).copy()
    probe = setup.probe_index[target_index] >= 0 if R else np.zeros(0, bool)
    if probe.any():
        if orientations is None:
            raise ValueError(f"The 'orientations' argument is needed: the setup's probes {setup.probes} read orientations")
        q = np.asarray(orientations, dtype=float)
        if q.shape != (R, 4):
            raise ValueError(f"The 'orientations' argument must have shape ({R}, 4) (a unit quaternion q0..q3 per observation); got {q.shape}")
        q = check_quaternion(np.where(probe[:, None], q, [1.0, 0.0, 0.0, 0.0]), "orientations")  # the rows of the probes only
        rotations[probe] = matrix_from_quaternion(q[probe] / np.linalg.norm(q[probe], axis=1, keepdims=True))
        if not np.all(np.isfinite(s_o[probe]) & (s_o[probe] > 0)):
            raise ValueError(f"The 'orientation_sigma' argument must be positive and finite; got {orientation_sigma!r}")
    return pose_index, target_index, points, s, rotations, s_o


def tracker_system(
    geometry: Geometry,
    lengths: np.ndarray,
    setup: TrackerSetup,
    pose_index,
    target_index,
    points,
    sigma,
    guess=None,
    chunk: int = 4096,
    free=None,
    orientations=None,
    orientation_sigma=None,
):
    """The weighted first-order system of the observations at ``(geometry, setup)``:
    ``(ReducedSystem of (J / sigma, residual / sigma), model poses (N, 7), converged (N,), rms mm,
    orientation rms deg)``, built over chunks of ``chunk`` poses (memory linear in one chunk);
    3 rows per observation and 3 more per observation of a probe (``orientations`` (R, 3, 3),
    ``orientation_sigma`` (R,) rad); the columns of parameters not ``free`` (P,) bool are zero."""
    from .reduced import reduce_rows

    poses, ok = forward_kinematics(geometry, lengths, guess)
    order = np.argsort(pose_index, kind="stable")
    starts = np.searchsorted(pose_index[order], np.arange(0, len(lengths) + chunk, chunk))
    slot = setup.probe_index
    probes = len(setup.probes) > 0
    sq, sq_o, n_o = 0.0, 0.0, 0

    def blocks():
        nonlocal sq, sq_o, n_o
        for lo in range(0, len(lengths), chunk):
            rows = order[starts[lo // chunk] : starts[lo // chunk + 1]]
            if not len(rows):
                continue
            p, t = pose_index[rows] - lo, target_index[rows]
            sub = poses[lo : lo + chunk]
            Jp, Jo = tracker_jacobians(geometry, sub, setup, orientation=probes)
            J = Jp[p, t]  # (r, 3, P)
            r = points[rows] - target_points(sub, setup)[p, t]  # (r, 3)
            sq += float(np.sum(r * r))
            J, r = J / sigma[rows][:, None, None], r / sigma[rows][:, None]
            k = slot[t]
            if probes and (k >= 0).any():
                o = rows[k >= 0]
                po, ko = p[k >= 0], k[k >= 0]
                ro = orientation_residual(orientations[o], probe_orientations(sub, setup)[po, ko])  # (ro, 3) rad
                sq_o += float(np.sum(ro * ro))
                n_o += len(o)
                J = np.concatenate([J, Jo[po, ko] / orientation_sigma[o][:, None, None]])
                r = np.concatenate([r, ro / orientation_sigma[o][:, None]])
            if free is not None:
                J = J * free
            yield J.reshape(-1, J.shape[-1]), r.reshape(-1)

    system = reduce_rows(blocks())
    rms_o = float(np.degrees(np.sqrt(sq_o / n_o))) if n_o else float("nan")
    return system, poses, ok, float(np.sqrt(sq / max(len(points), 1))), rms_o


def null_combinations(null: np.ndarray, names: tuple, tol: float = 1e-6) -> tuple[str, ...]:
    """The combinations of parameters a measurement set cannot see, readable: the null space
    (P, d) (parameter units) brought to reduced row echelon form (each combination led by a
    parameter of its own, largest first), small coefficients dropped, e.g.
    ``"reg_tz + 1 A1_z + 1 A2_z + 1 A3_z"`` (moving these together changes no measurement)."""
    M = np.asarray(null, dtype=float).T.copy()  # (d, P)
    used: list[int] = []
    for i in range(len(M)):
        free = [j for j in range(M.shape[1]) if j not in used]
        j = free[int(np.argmax(np.abs(M[i, free])))]
        M[i] /= M[i, j]
        for k in range(len(M)):
            if k != i:
                M[k] -= M[k, j] * M[i]
        used.append(j)
    out = []
    for i, j in enumerate(used):
        terms = [(c, n) for c, n in zip(M[i], names) if abs(c) > tol and n != names[j]]
        out.append(" ".join([names[j], *(f"{'+' if c > 0 else '-'} {abs(c):.3g} {n}" for c, n in terms)]))
    return tuple(out)


def known_null_directions(geometry: Geometry, setup: TrackerSetup) -> list[tuple[str, np.ndarray]]:
    """The exact symmetries of the extended parameters (module docstring), each ``(name, (P,)
    vector in parameter units)``: moving the parameters along one changes no target point.

    * ``base frame x, y, z``: every base joint ``A_i`` by ``e`` and the registration's
      translation by ``-R e`` (a rigid shift of the base frame);
    * ``platform frame x, y, z``: every platform joint ``a_i`` and every target offset by ``-e``
      (the platform frame's origin moved by ``e`` on the body);
    * ``platform rotation x, y, z``: ``a_i`` by ``-e x a_i``, each offset by
      ``-e x (L_OE e_z + o_k)`` and each probe's mount by ``-e`` (the platform frame turned on
      the body);
    * ``end-effector length``: ``L_OE`` by 1 and every offset's ``z`` by -1 (E is only a name
      for a point of the body; the targets are what is measured);
    * ``platform side``: ``L_m`` by 1 and each ``a_i`` by ``-radial_i / sqrt(3)`` (of
      :func:`~ucr3core.measurement.structural_null_space`).

    Parameters
    ----------
    geometry : Geometry
        Where the platform joints and ``L_OE`` are taken.
    setup : TrackerSetup

    Returns
    -------
    list of (str, ndarray of shape (23 + 6 + 3K + 3Kp,))
    """
    from .geometry import RADIAL, SQRT3

    K, P = setup.n_targets, setup.n_parameters
    off = slice(N_PARAMS + 6, N_PARAMS + 6 + 3 * K)  # the offsets' columns; the probes' mounts follow
    index = {n: i for i, n in enumerate(PARAM_NAMES)}
    a = geometry.platform_joints  # (3, 3), platform frame
    ends = setup.offsets + np.array([0.0, 0.0, geometry.L_OE])  # targets about O', platform frame
    out = []
    for axis, e in zip("xyz", np.eye(3)):
        v = np.zeros(P)
        for i in range(3):
            v[[index[f"A{i + 1}_{c}"] for c in "xyz"]] = e
        v[N_PARAMS : N_PARAMS + 3] = -setup.rotation @ e
        out.append((f"base frame {axis}", v))
    for axis, e in zip("xyz", np.eye(3)):
        v = np.zeros(P)
        for i in range(3):
            v[[index[f"a{i + 1}_{c}"] for c in "xyz"]] = -e
        v[off] = np.tile(-e, K)
        out.append((f"platform frame {axis}", v))
    for axis, e in zip("xyz", np.eye(3)):
        v = np.zeros(P)
        for i in range(3):
            v[[index[f"a{i + 1}_{c}"] for c in "xyz"]] = -np.cross(e, a[i])
        v[off] = (-np.cross(e, ends)).reshape(-1)
        v[off.stop :] = np.tile(-e, len(setup.probes))
        out.append((f"platform rotation {axis}", v))
    v = np.zeros(P)
    v[index["L_OE"]] = 1.0
    v[off][2::3] = -1.0
    out.append(("end-effector length", v))
    v = np.zeros(P)
    v[index["L_m"]] = 1.0
    for i in range(3):
        v[[index[f"a{i + 1}_x"], index[f"a{i + 1}_y"]]] = -RADIAL[i, :2] / SQRT3
    out.append(("platform side", v))
    return out


def describe(vector: np.ndarray, names: tuple, tol: float = 1e-3) -> str:
    """A combination of parameters as text, its largest coefficient 1: ``"A1_x + A2_x - 0.87 reg_tx"``."""
    v = np.asarray(vector, dtype=float)
    v = v / v[np.argmax(np.abs(v))]
    terms = [(c, n) for c, n in zip(v, names) if abs(c) > tol]
    coef = lambda c: "" if f"{abs(c):.3g}" == "1" else f"{abs(c):.3g} "  # noqa: E731
    text = " ".join(f"{'-' if c < 0 else '+'} {coef(c)}{n}" for c, n in terms)
    return text[2:] if text.startswith("+ ") else text


def name_null_space(null: np.ndarray, column_scale: np.ndarray, known: list, names: tuple) -> tuple[str, ...]:
    """Name what cannot be identified: each of the ``known`` directions (``(name, vector)``,
    :func:`known_null_directions`) that lies in the ``null`` space (P, d; orthonormal in units
    of the columns divided by ``column_scale``), as ``"<name>: <combination>"``; whatever of it
    they do not span as ``"other: <combination>"`` (:func:`null_combinations`)."""
    null = np.asarray(null, dtype=float)
    out, inside = [], []
    for name, v in known:
        u = v * column_scale
        u = u / np.linalg.norm(u)
        if np.linalg.norm(u - null @ (null.T @ u)) < 1e-6:
            out.append(f"{name}: {describe(v, names)}")
            inside.append(u)
    if inside:
        Q, _ = np.linalg.qr(np.array(inside).T)
        rest = null - Q @ (Q.T @ null)
    else:
        rest = null
    U, sv, _ = np.linalg.svd(rest, full_matrices=False)
    rest = U[:, sv > 1e-6]
    out += [f"other: {c}" for c in null_combinations(rest / column_scale[:, None], names)] if rest.shape[1] else []
    return tuple(out)


@dataclass(frozen=True)
class TrackerCalibration:
    """What :func:`calibrate_tracker` found.

    Attributes
    ----------
    geometry : Geometry
        The identified structure (start + the 23 errors found).
    setup : TrackerSetup
        The identified registration and target offsets.
    names : tuple of str
        The extended parameters (:func:`tracker_parameter_names`), (P,).
    standard_errors : ndarray, shape (P,)
        Of the identified parameters (mm; rad for the registration's rotation), from the final
        system; inf along what cannot be identified.
    rank : int
        Of the column-normalised first-order system, at most P.
    null_space : ndarray, shape (P, P - rank)
        What the measurements cannot identify, orthonormal in column-normalised units, given in
        parameter units; :attr:`null_combinations` names it.
    null_combinations : tuple of str
    covariance : ndarray, shape (P, P)
        Of the estimate: the pseudo-inverse of the weighted normal matrix (of the identifiable
        part, in column-normalised units) times the residual variance per degree of freedom;
        with ``"map"``, the posterior's. Its diagonal's root is ``standard_errors`` where finite.
    iterations : int
    converged : bool
    rms_before, rms_after : float
        RMS distance between the measured and the predicted target points, mm, at the start and at the end.
    history : list of dict
        Per iteration: ``iteration, rms_mm, step_norm, rank`` and the change from the start:
        ``structure_change_mm`` (RMS of the 23 errors), ``registration_shift_mm``,
        ``registration_turn_deg`` (from the starting registration), ``offsets_change_mm`` (RMS);
        with probes also ``orientation_rms_deg`` and ``mounts_turn_deg`` (the largest).
    orientation_rms_before, orientation_rms_after : float
        RMS angle between the probes' measured and predicted orientations, deg (nan without probes).
    """

    geometry: Geometry
    setup: TrackerSetup
    names: tuple
    standard_errors: np.ndarray
    rank: int
    null_space: np.ndarray
    null_combinations: tuple
    covariance: np.ndarray
    iterations: int
    converged: bool
    rms_before: float
    rms_after: float
    history: list
    orientation_rms_before: float = float("nan")
    orientation_rms_after: float = float("nan")


def calibrate_tracker(
    start: Geometry,
    setup: TrackerSetup,
    lengths: ArrayLike,
    pose_index: ArrayLike,
    target_index: ArrayLike,
    points: ArrayLike,
    *,
    sigma: float | ArrayLike = DEFAULT_POSITION_SIGMA,
    max_iter: int = 30,
    step_tol: float = 1e-11,
    rcond: float | None = None,
    free: ArrayLike | None = None,
    method: str = "paper",
    target_tolerance: float = 1.0,
    orientations: ArrayLike | None = None,
    orientation_sigma: float | ArrayLike = DEFAULT_ORIENTATION_SIGMA,
) -> TrackerCalibration:
    """Identify the structure, the registration and the target offsets together from target
    points measured in the tracker frame (Gauss-Newton with the minimum-norm truncated-SVD step
    of the column-normalised system, as the paper's method, on the extended parameters).

    Parameters
    ----------
    start : Geometry
        The structure to start from (the nominal one, or a previous calibration).
    setup : TrackerSetup
        The starting registration and offsets (:func:`register_tracker` gives the registration).
    lengths : array-like, shape (N, 3)
        Commanded limb lengths of each pose, mm.
    pose_index, target_index : array-like of int, shape (R,)
        Which pose and which target each observation is of.
    points : array-like, shape (R, 3)
        Measured target positions, mm, tracker frame.
    sigma : float or array-like, shape (R,)
        Each observation's position uncertainty, mm (the weights are 1 / sigma).
    max_iter, step_tol : int, float
        At most ``max_iter`` steps; converged when the largest step component is below
        ``step_tol`` (mm, rad).
    rcond : float, optional
        Relative singular-value cut-off (default :data:`~ucr3core.reduced.RCOND`).
    free : array-like of bool, shape (P,), optional
        Which parameters are identified (default all); the others keep their start values
        (e.g. the registration and offsets alone, for the nominal structure's accuracy).
    method : {"paper", "lm", "map"}
        ``"paper"``: Gauss-Newton with the minimum-norm truncated-SVD step (eq. 23);
        ``"lm"``: Levenberg-Marquardt (MINPACK's trust region, in the variables scaled by the
        first system's column norms); ``"map"``: Gauss-Newton on the data and a prior, the
        structure errors about the start's with its tolerances and the offsets about the
        start's with ``target_tolerance`` (the registration has none), full rank.
    target_tolerance : float
        The offsets' prior standard deviation, mm (``"map"``; the mounts have none).
    orientations : array-like, shape (R, 4), optional
        Measured orientations (unit quaternions q0..q3, probe frame to tracker frame) of the
        observations of the setup's probes (other rows are not read); needed when it has probes.
    orientation_sigma : float or array-like, shape (R,)
        Their uncertainty, rad (default :data:`DEFAULT_ORIENTATION_SIGMA`).

    Returns
    -------
    TrackerCalibration
    """
    from .kinematics import check_lengths
    from .reduced import RCOND, column_norms, reduce_rows, reduced_standard_errors, truncated_lstsq, trust_region_step

    if method not in TRACKER_METHODS:
        raise ValueError(f"The 'method' argument must be one of {TRACKER_METHODS}; got {method!r}")
    rcond = RCOND if rcond is None else float(rcond)
    lengths = check_lengths(lengths)
    pose_index, target_index, points, sig, rotations, sig_o = _observations(
        pose_index, target_index, points, setup, len(lengths), sigma, orientations, orientation_sigma
    )
    names = tracker_parameter_names(setup.targets, setup.probes)
    mask = None if free is None else np.asarray(free, dtype=bool)
    if mask is not None and mask.shape != (len(names),):
        raise ValueError(f"The 'free' argument must be {len(names)} booleans (one per parameter of tracker_parameter_names); got shape {mask.shape}")
    first = setup
    # the MAP prior: the structure errors about the start's with the tolerances, the offsets about the start's with
    # target_tolerance, the registration free (a parameter with no tolerance held at the start by a tiny sigma)
    n_mounts = 3 * len(setup.probes)
    structure_prior = np.where(start.tolerances > 0, start.tolerances, 1e-9)
    prior = np.r_[structure_prior, np.full(6, np.inf), np.full(3 * setup.n_targets, float(target_tolerance)), np.full(n_mounts, np.inf)]

    def system_at(g, st, guess):
        return tracker_system(g, lengths, st, pose_index, target_index, points, sig, guess, free=mask, orientations=rotations, orientation_sigma=sig_o)

    def evaluate(g, st, guess):
        system, guess, ok, *rms = system_at(g, st, guess)
        if not ok.all():
            raise ValueError(f"The model does not assemble at {int(np.count_nonzero(~ok))} of the {len(ok)} poses (first: pose {int(np.flatnonzero(~ok)[0])})")
        if method == "map":  # the prior's rows below the data's: (x - x_start) / sigma
            x = np.r_[g.errors - start.errors, np.zeros(6), (st.offsets - first.offsets).ravel(), np.zeros(n_mounts)]
            rows = np.isfinite(prior)
            A = np.eye(len(names))[rows] / prior[rows, None]
            system = reduce_rows([(system.R, system.qtr), (A, -x[rows] / prior[rows])])
        return system, guess, rms

    def moved(g, st, step):
        return g.perturbed(step[:N_PARAMS]), st.stepped(step[N_PARAMS:])

    def record(it, g, st, rms, step, rank):
        """An iteration's record: the fit and the change from the start, split by parameter kind."""
        turn = rotation_angle_deg(st.rotation @ first.rotation.T)
        probes = {}
        if n_mounts:
            turned = np.degrees(_rotation().from_matrix(st.mounts @ np.swapaxes(first.mounts, -1, -2)).magnitude())
            probes = {"orientation_rms_deg": rms[1], "mounts_turn_deg": float(turned.max())}
        return {
            "iteration": it,
            "rms_mm": rms[0],
            "step_norm": float(np.linalg.norm(step)),
            "rank": rank,
            "structure_change_mm": float(np.sqrt(np.mean((g.errors - start.errors) ** 2))),
            "registration_shift_mm": float(np.linalg.norm(st.translation - first.translation)),
            "registration_turn_deg": float(turn),
            "offsets_change_mm": float(np.sqrt(np.mean((st.offsets - first.offsets) ** 2))),
            **probes,
        }

    geometry, guess = start, None
    system, guess, rms = evaluate(geometry, setup, guess)
    rms_before = rms
    history: list[dict] = []
    converged = False
    scale = column_norms(system.R)  # the variables of the trust region (lm): z = scale x
    delta = 100.0
    it = 0
    while it < max_iter and not converged:
        if method == "lm":
            z = trust_region_step(system.R / scale, system.qtr, delta, rcond)
            step = z / scale
            predicted = system.rss - float(np.sum((system.qtr - system.R @ step) ** 2))
            trial = moved(geometry, setup, step)
            try:
                t_system, t_guess, t_rms = evaluate(trial[0], trial[1], guess)
                actual = system.rss - t_system.rss
            except ValueError:  # the trial does not assemble: shrink
                actual = -np.inf
            rho = actual / predicted if predicted > 0 else -1.0
            size = float(np.linalg.norm(z))
            delta = 0.25 * size if rho < 0.25 else (2 * size if rho > 0.75 and size >= 0.95 * delta else delta)
            converged = bool(np.max(np.abs(step)) < step_tol or predicted <= 1e-15 * max(system.rss, 1e-300))
            if rho < 1e-4:
                if size < 1e-14:
                    converged = True
                continue  # a rejected step: not an iteration
            history.append(record(it, geometry, setup, rms, step, 0))
            (geometry, setup), system, guess, rms = trial, t_system, t_guess, t_rms
        else:
            step, rank = truncated_lstsq(system.R, system.qtr, rcond)
            history.append(record(it, geometry, setup, rms, step, rank))
            geometry, setup = moved(geometry, setup, step)
            system, guess, rms = evaluate(geometry, setup, guess)
            converged = bool(np.max(np.abs(step)) < step_tol)
        it += 1
    history.append(record(it, geometry, setup, rms, np.zeros(len(names)), history[-1]["rank"] if history else 0))
    data_system = system_at(geometry, setup, guess)[0] if method == "map" else system
    c = column_norms(data_system.R)
    _, s, Vt = np.linalg.svd(data_system.R / c, full_matrices=False)
    rank = int(np.count_nonzero(s > rcond * s[0]))
    null_normalised = Vt[rank:].T if rank < len(names) else np.zeros((len(names), 0))
    # the rows of R can be fewer than P: the null space is then all of it beyond the rows
    if Vt.shape[0] < len(names):
        import scipy.linalg

        null_normalised = scipy.linalg.null_space(Vt[:rank])
    null = null_normalised / c[:, None]
    if method == "map":
        rows = np.isfinite(prior)
        covariance = np.linalg.inv(data_system.R.T @ data_system.R + np.diag(np.where(rows, 1.0 / np.where(rows, prior, 1.0) ** 2, 0.0)))
    else:
        dof = data_system.rows - rank
        V = Vt[:rank].T
        covariance = ((V / s[:rank] ** 2) @ V.T) / np.outer(c, c) * (data_system.rss / dof if dof > 0 else np.nan)
    return TrackerCalibration(
        geometry=geometry,
        setup=setup,
        names=names,
        standard_errors=reduced_standard_errors(data_system, rcond, prior_sigma=prior if method == "map" else None),
        rank=rank,
        null_space=null,
        null_combinations=name_null_space(null_normalised, c, known_null_directions(geometry, setup), names),
        covariance=covariance,
        iterations=len(history) - 1,
        converged=converged,
        rms_before=rms_before[0],
        rms_after=rms[0],
        history=history,
        orientation_rms_before=rms_before[1],
        orientation_rms_after=rms[1],
    )


def register_tracker(
    start: Geometry,
    setup: TrackerSetup,
    lengths: ArrayLike,
    pose_index: ArrayLike,
    target_index: ArrayLike,
    points: ArrayLike,
    orientations: ArrayLike | None = None,
) -> TrackerSetup:
    """The starting registration of :func:`calibrate_tracker`: the rigid fit (:func:`rigid_fit`)
    of the start model's target points onto the measured ones; with probes, each probe's mount
    is the mean (scipy's ``Rotation.mean``) of ``(R D_j)^T Q_j`` over its observations.

    Parameters
    ----------
    start : Geometry
    setup : TrackerSetup
        Its offsets, targets and probes are kept; its registration (and mounts) replaced.
    lengths : array-like, shape (N, 3)
        Commanded limb lengths, mm.
    pose_index, target_index : array-like of int, shape (R,)
    points : array-like, shape (R, 3)
        Measured target points, mm, tracker frame.
    orientations : array-like, shape (R, 4), optional
        Measured orientations of the probes' observations (unit quaternions q0..q3, probe frame
        to tracker frame); needed when the setup has probes.

    Returns
    -------
    TrackerSetup
    """
    pi, ti, measured, _, rotations, _ = _observations(pose_index, target_index, points, setup, len(np.asarray(lengths)), 1.0, orientations)
    base = replace(setup, rotation=np.eye(3), translation=np.zeros(3))
    model, poses, ok = predict_target_points(start, lengths, base)
    keep = ok[pi]
    R, t = rigid_fit(model[pi[keep], ti[keep]], measured[keep])
    if not setup.probes:
        return replace(setup, rotation=R, translation=t)
    D = matrix_from_quaternion(poses[:, 3:])
    mounts = []
    for name in setup.probes:
        rows = np.flatnonzero(keep & (ti == setup.targets.index(name)))
        if not len(rows):
            raise ValueError(f"The probe {name!r} has no observation at a pose that assembles: its mount cannot be estimated")
        mounts.append(_rotation().from_matrix(np.swapaxes(R @ D[pi[rows]], -1, -2) @ rotations[rows]).mean().as_matrix())
    return replace(setup, rotation=R, translation=t, mounts=np.array(mounts))
