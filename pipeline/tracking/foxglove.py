"""Foxglove's well-known message schemas, as JSON Schema, written in the project
from Foxglove's documented message structure (``foxglove.SceneUpdate``,
``foxglove.FrameTransform`` and the types they contain), and the builders of
their JSON messages for the manipulator.

Times are ``{"sec", "nsec"}``; quaternions ``{"x", "y", "z", "w"}`` (Foxglove's
order: this module converts from the project's scalar-first ``(q0, q1, q2, q3)``).
"""

import numpy as np

from ucr3core.quaternions import matrix_from_quaternion


def _obj(title, properties, description=""):
    return {"title": title, "type": "object", "description": description, "properties": properties}


def _num(description=""):
    return {"type": "number", "description": description}


TIME = _obj("time", {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}})
DURATION = _obj("duration", {"sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}})
VECTOR3 = _obj("foxglove.Vector3", {"x": _num(), "y": _num(), "z": _num()}, "A vector in 3D space")
POINT3 = _obj("foxglove.Point3", {"x": _num(), "y": _num(), "z": _num()}, "A point in 3D space")
QUATERNION = _obj("foxglove.Quaternion", {"x": _num(), "y": _num(), "z": _num(), "w": _num()}, "A quaternion (x, y, z, w)")
POSE = _obj("foxglove.Pose", {"position": VECTOR3, "orientation": QUATERNION}, "A position and orientation")
COLOR = _obj("foxglove.Color", {"r": _num(), "g": _num(), "b": _num(), "a": _num()}, "An RGBA color in [0, 1]")
KEY_VALUE = _obj("foxglove.KeyValuePair", {"key": {"type": "string"}, "value": {"type": "string"}})


def _array(items):
    return {"type": "array", "items": items}


ARROW = _obj(
    "foxglove.ArrowPrimitive",
    {"pose": POSE, "shaft_length": _num(), "shaft_diameter": _num(), "head_length": _num(), "head_diameter": _num(), "color": COLOR},
)
CUBE = _obj("foxglove.CubePrimitive", {"pose": POSE, "size": VECTOR3, "color": COLOR})
SPHERE = _obj("foxglove.SpherePrimitive", {"pose": POSE, "size": VECTOR3, "color": COLOR})
CYLINDER = _obj(
    "foxglove.CylinderPrimitive", {"pose": POSE, "size": VECTOR3, "bottom_scale": _num(), "top_scale": _num(), "color": COLOR}
)
LINE = _obj(
    "foxglove.LinePrimitive",
    {
        "type": {"type": "integer", "enum": [0, 1, 2], "description": "0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST"},
        "pose": POSE,
        "thickness": _num(),
        "scale_invariant": {"type": "boolean"},
        "points": _array(POINT3),
        "color": COLOR,
        "colors": _array(COLOR),
        "indices": _array({"type": "integer", "minimum": 0}),
    },
)
TRIANGLES = _obj(
    "foxglove.TriangleListPrimitive",
    {"pose": POSE, "points": _array(POINT3), "color": COLOR, "colors": _array(COLOR), "indices": _array({"type": "integer", "minimum": 0})},
)
TEXT = _obj(
    "foxglove.TextPrimitive",
    {"pose": POSE, "billboard": {"type": "boolean"}, "font_size": _num(), "scale_invariant": {"type": "boolean"}, "color": COLOR, "text": {"type": "string"}},
)
MODEL = _obj(
    "foxglove.ModelPrimitive",
    {
        "pose": POSE,
        "scale": VECTOR3,
        "color": COLOR,
        "override_color": {"type": "boolean"},
        "url": {"type": "string"},
        "media_type": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
    },
)
SCENE_ENTITY = _obj(
    "foxglove.SceneEntity",
    {
        "timestamp": TIME,
        "frame_id": {"type": "string"},
        "id": {"type": "string"},
        "lifetime": DURATION,
        "frame_locked": {"type": "boolean"},
        "metadata": _array(KEY_VALUE),
        "arrows": _array(ARROW),
        "cubes": _array(CUBE),
        "spheres": _array(SPHERE),
        "cylinders": _array(CYLINDER),
        "lines": _array(LINE),
        "triangles": _array(TRIANGLES),
        "texts": _array(TEXT),
        "models": _array(MODEL),
    },
    "A visual element in a 3D scene",
)
SCENE_ENTITY_DELETION = _obj(
    "foxglove.SceneEntityDeletion",
    {"timestamp": TIME, "type": {"type": "integer", "enum": [0, 1], "description": "0 MATCHING_ID, 1 ALL"}, "id": {"type": "string"}},
)
SCENE_UPDATE = _obj(
    "foxglove.SceneUpdate",
    {"deletions": _array(SCENE_ENTITY_DELETION), "entities": _array(SCENE_ENTITY)},
    "An update to the entities displayed in a 3D scene",
)
FRAME_TRANSFORM = _obj(
    "foxglove.FrameTransform",
    {"timestamp": TIME, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"}, "translation": VECTOR3, "rotation": QUATERNION},
    "A transform between two reference frames in 3D space",
)
SCHEMAS = {"foxglove.SceneUpdate": SCENE_UPDATE, "foxglove.FrameTransform": FRAME_TRANSFORM}


# --------------------------------------------------------------------------- builders
def ftime(ns):
    return {"sec": int(ns // 1_000_000_000), "nsec": int(ns % 1_000_000_000)}


def _vec(v):
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def xyzw(q):
    """Foxglove / rerun quaternion order from the project's scalar-first ``q``."""
    return [float(q[1]), float(q[2]), float(q[3]), float(q[0])]


def _quat(q):
    x, y, z, w = xyzw(q)
    return {"x": x, "y": y, "z": z, "w": w}


IDENTITY = {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
COLORS = {
    "base": {"r": 0.35, "g": 0.35, "b": 0.4, "a": 1.0},
    "platform": {"r": 0.15, "g": 0.45, "b": 0.85, "a": 1.0},
    "limb": {"r": 0.95, "g": 0.55, "b": 0.1, "a": 1.0},
    "effector": {"r": 0.85, "g": 0.15, "b": 0.15, "a": 1.0},
}


def manipulator_points(geometry, pose):
    """Base joints (3, 3), platform joints (3, 3) and ``O'``, ``E`` in the base frame, mm."""
    pose = np.asarray(pose, dtype=float)
    D = matrix_from_quaternion(pose[3:])
    origin = pose[:3] - D[:, 2] * geometry.L_OE
    platform = origin + geometry.platform_joints @ D.T
    return geometry.base_joints, platform, origin, pose[:3]


def _sphere(p, d, color):
    return {"pose": {"position": _vec(p), "orientation": IDENTITY["orientation"]}, "size": _vec([d, d, d]), "color": color}


def _line(kind, points, color, thickness=2.0):
    return {
        "type": kind,
        "pose": IDENTITY,
        "thickness": thickness,
        "scale_invariant": True,
        "points": [_vec(p) for p in points],
        "color": color,
        "colors": [],
        "indices": [],
    }


def scene_update(geometry, pose, ns):
    """``foxglove.SceneUpdate`` of the manipulator at a pose (frame ``base``, mm)."""
    A, a, origin, E = manipulator_points(geometry, pose)
    t = ftime(ns)

    def entity(eid, spheres=(), lines=()):
        return {
            "timestamp": t, "frame_id": "base", "id": eid, "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False,
            "metadata": [], "arrows": [], "cubes": [], "spheres": list(spheres), "cylinders": [], "lines": list(lines),
            "triangles": [], "texts": [], "models": [],
        }

    limbs = [p for i in range(3) for p in (A[i], a[i])]
    return {
        "deletions": [],
        "entities": [
            entity("base", [_sphere(p, 8.0, COLORS["base"]) for p in A], [_line(1, A, COLORS["base"], 3.0)]),
            entity("platform", [_sphere(p, 6.0, COLORS["platform"]) for p in a], [_line(1, a, COLORS["platform"], 3.0)]),
            entity("limbs", [], [_line(2, limbs, COLORS["limb"], 4.0)]),
            entity("end_effector", [_sphere(E, 8.0, COLORS["effector"])], [_line(0, [origin, E], COLORS["effector"], 2.0)]),
        ],
    }


def frame_transform(geometry, pose, ns):
    """``foxglove.FrameTransform`` from ``base`` to ``platform`` (translation ``O'``, mm)."""
    _, _, origin, _ = manipulator_points(geometry, pose)
    return {"timestamp": ftime(ns), "parent_frame_id": "base", "child_frame_id": "platform", "translation": _vec(origin), "rotation": _quat(pose[3:])}
