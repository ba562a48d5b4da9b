"""Foxglove's published message schemas (``foxglove.SceneUpdate``,
``foxglove.FrameTransform``), protobuf-encoded with the classes of
``foxglove-schemas-protobuf``, built for the manipulator in **metres**
(REP 103: x forward, z up; the project computes in mm).

Quaternions are ``(x, y, z, w)`` here (Foxglove's and rerun's order); the
project's are scalar-first ``(q0, q1, q2, q3)``, converted by :func:`xyzw`.
"""

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp

from ucr3core import matrix_from_quaternion, quaternion_xyzw_from_wxyz

#: The most points drawn as spheres in the scene (a real-data calibration can have 100,000s of
#: poses: one protobuf sphere each would take gigabytes and no viewer draws them usefully);
#: rerun's recording keeps them all.
SCENE_POINTS = 5000
#: Metres per millimetre: every position written for a viewer is in metres.
M_PER_MM = 1e-3
BASE_FRAME = "base"
PLATFORM_FRAME = "platform"

COLORS = {
    "base": (0.35, 0.35, 0.4, 1.0),
    "platform": (0.15, 0.45, 0.85, 1.0),
    "overlay": (0.1, 0.7, 0.35, 1.0),
    "limb": (0.95, 0.55, 0.1, 1.0),
    "effector": (0.85, 0.15, 0.15, 1.0),
}


def xyzw(q):
    """Foxglove / rerun quaternion order from the project's scalar-first ``q`` (4,), as floats."""
    return [float(v) for v in quaternion_xyzw_from_wxyz(q)]


def manipulator_points(geometry, pose):
    """Base joints (3, 3), platform joints (3, 3), ``O'`` and ``E`` in the base frame, mm."""
    pose = np.asarray(pose, dtype=float)
    D = matrix_from_quaternion(pose[3:])
    origin = pose[:3] - D[:, 2] * geometry.L_OE
    platform = origin + geometry.platform_joints @ D.T
    return geometry.base_joints, platform, origin, pose[:3]


def _stamp(ns):
    return Timestamp(seconds=int(ns // 1_000_000_000), nanos=int(ns % 1_000_000_000))


def _point(p):
    return Point3(x=float(p[0]) * M_PER_MM, y=float(p[1]) * M_PER_MM, z=float(p[2]) * M_PER_MM)


def _color(rgba):
    return Color(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]) if len(rgba) > 3 else 1.0)


def _pose(p=(0.0, 0.0, 0.0), q_xyzw=(0.0, 0.0, 0.0, 1.0)):
    return Pose(
        position=Vector3(x=float(p[0]) * M_PER_MM, y=float(p[1]) * M_PER_MM, z=float(p[2]) * M_PER_MM),
        orientation=Quaternion(x=q_xyzw[0], y=q_xyzw[1], z=q_xyzw[2], w=q_xyzw[3]),
    )


def _sphere(p, d_mm, rgba, axes=None, q_xyzw=(0.0, 0.0, 0.0, 1.0)):
    size = np.full(3, d_mm) if axes is None else np.asarray(axes, dtype=float)
    return SpherePrimitive(pose=_pose(p, q_xyzw), size=Vector3(x=size[0] * M_PER_MM, y=size[1] * M_PER_MM, z=size[2] * M_PER_MM), color=_color(rgba))


def _line(kind, points, rgba, thickness=2.0):
    return LinePrimitive(type=kind, pose=_pose(), thickness=thickness, scale_invariant=True, points=[_point(p) for p in points], color=_color(rgba))


def manipulator_entities(geometry, pose, ns, prefix="", platform_color=COLORS["platform"]):
    """The scene entities of the manipulator at ``pose`` (frame ``base``, metres)."""
    A, a, origin, E = manipulator_points(geometry, pose)
    t = _stamp(ns)
    limbs = [p for i in range(3) for p in (A[i], a[i])]
    return [
        SceneEntity(
            timestamp=t,
            frame_id=BASE_FRAME,
            id=f"{prefix}base",
            spheres=[_sphere(p, 8.0, COLORS["base"]) for p in A],
            lines=[_line(LinePrimitive.LINE_LOOP, A, COLORS["base"], 3.0)],
        ),
        SceneEntity(
            timestamp=t,
            frame_id=BASE_FRAME,
            id=f"{prefix}platform",
            spheres=[_sphere(p, 6.0, platform_color) for p in a],
            lines=[_line(LinePrimitive.LINE_LOOP, a, platform_color, 3.0)],
        ),
        SceneEntity(timestamp=t, frame_id=BASE_FRAME, id=f"{prefix}limbs", lines=[_line(LinePrimitive.LINE_LIST, limbs, COLORS["limb"], 4.0)]),
        SceneEntity(
            timestamp=t,
            frame_id=BASE_FRAME,
            id=f"{prefix}end_effector",
            spheres=[_sphere(E, 8.0, COLORS["effector"])],
            lines=[_line(LinePrimitive.LINE_STRIP, [origin, E], COLORS["effector"], 2.0)],
        ),
    ]


def scene_update(view, ns):
    """A ``foxglove.SceneUpdate`` of a :class:`~pipeline.tracking.logger.RunView`: the
    manipulator (and the overlaid geometry), the coloured points and the
    error ellipsoids, in metres in frame ``base``."""
    entities = []
    if view.geometry is not None and view.pose is not None:
        entities += manipulator_entities(view.geometry, view.pose, ns)
        if view.overlay is not None:
            entities += manipulator_entities(view.overlay, view.pose, ns, prefix="calibrated/", platform_color=COLORS["overlay"])
    if view.points is not None:
        colors = view.colors() if view.values is not None else np.tile([0.6, 0.6, 0.6, 1.0], (len(view.points), 1))
        shown = shown_points(len(view.points), view.values)
        entities.append(
            SceneEntity(
                timestamp=_stamp(ns),
                frame_id=BASE_FRAME,
                id="points",
                spheres=[_sphere(view.points[i], 4.0, colors[i]) for i in shown],
                metadata=[KeyValuePair(key="shown", value=f"{len(shown)} of {len(view.points)} points")],
            )
        )
    if view.ellipsoids is not None:
        centers, half, quats = view.ellipsoid_axes()
        entities.append(
            SceneEntity(
                timestamp=_stamp(ns),
                frame_id=BASE_FRAME,
                id="ellipsoids",
                spheres=[_sphere(c, 0.0, (0.85, 0.2, 0.6, 0.5), axes=2 * h, q_xyzw=q) for c, h, q in zip(centers, half, quats)],
            )
        )
    return SceneUpdate(entities=entities)


def shown_points(n, values=None, most=None):
    """Indices of the points drawn in the scene: all of them up to ``most`` (SCENE_POINTS), else
    ``most`` evenly spaced ones, with the point of the largest finite value among them."""
    most = SCENE_POINTS if most is None else most
    if n <= most:
        return np.arange(n)
    shown = np.unique(np.linspace(0, n - 1, most).round().astype(int))
    if values is not None and np.isfinite(values).any():
        worst = int(np.nanargmax(np.where(np.isfinite(values), values, np.nan)))
        shown = np.union1d(shown[:-1] if worst not in shown else shown, [worst])
    return shown


def frame_transform(geometry, pose, ns):
    """``foxglove.FrameTransform`` from ``base`` to ``platform`` (translation ``O'``, metres)."""
    _, _, origin, _ = manipulator_points(geometry, pose)
    x, y, z, w = xyzw(np.asarray(pose, dtype=float)[3:])
    return FrameTransform(
        timestamp=_stamp(ns),
        parent_frame_id=BASE_FRAME,
        child_frame_id=PLATFORM_FRAME,
        translation=Vector3(x=float(origin[0]) * M_PER_MM, y=float(origin[1]) * M_PER_MM, z=float(origin[2]) * M_PER_MM),
        rotation=Quaternion(x=x, y=y, z=z, w=w),
    )
