"""What a tracker measurement set cannot identify, named: the combinations of parameters in the
null space of the reduced system (:func:`null_combinations`), the directions known to be
unidentifiable by construction (:func:`known_null_directions`: rigid motions of the base frame,
the end-effector length against the targets' offsets) and the naming of a null space by them
(:func:`name_null_space`).
"""

import numpy as np

from ..mechanism.constants import N_PARAMS, PARAM_NAMES
from ..mechanism.geometry import Geometry
from .tracker_model import TrackerSetup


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
      :func:`~ucr3core.calibration.measurement.structural_null_space`).

    Parameters
    ----------
    geometry : Geometry
        Where the platform joints and ``L_OE`` are taken.
    setup : TrackerSetup

    Returns
    -------
    list of (str, ndarray of shape (23 + 6 + 3K + 3Kp,))
    """
    from ..mechanism.geometry import RADIAL, SQRT3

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
