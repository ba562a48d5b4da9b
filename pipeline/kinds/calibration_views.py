"""The final views of a calibration run's recording that need more than its metrics: a tracker
calibration's measured and predicted target points (:func:`tracker_view`), and how far the
calibrated robot's joints moved (:func:`joint_shift`)."""

from typing import Any

import numpy as np

from ..tracking.foxglove import manipulator_points
from ..tracking.view import RunView
from .base import Observer, show_scene


def tracker_view(nominal: Any, after: Any, lengths: np.ndarray, observed: tuple, *, summary: str, observer: Observer) -> tuple:
    """``(scene, final view)`` of a tracker calibration ``after`` of the fitted poses' ``lengths``
    and ``observed``, ``(pi, ti, points)``: the measured points (of pose ``pi``, target ``ti``) in the registered base frame coloured
    by their distance to the model's, where the model puts them, and the nominal and calibrated
    robot at the pose of the worst; ``summary`` the view's notes."""
    from ucr3core import predict_target_points

    pi, ti, points = observed
    R = after.setup.rotation
    model, poses, _ = predict_target_points(after.geometry, lengths, after.setup)
    residual = np.linalg.norm(model[pi, ti] - points, axis=1)
    base_points = (points - after.setup.translation) @ R  # the measured points in the base frame
    scene = show_scene(nominal, poses, observer)
    shown = int(np.argmax(residual))
    view = RunView(
        geometry=nominal,
        overlay=after.geometry,
        pose=poses[pi[shown]],
        pose_title=f"the nominal (blue) and the calibrated (green) robot at the pose of the worst fitted target point ({residual[shown]:.3g} mm)",
        points=base_points,
        values=residual,
        value_label=f"the {len(points)} measured target points of {len(lengths)} poses, in the registered base frame; colour: distance to the model's / mm",
        value_unit="mm",
        predicted=(model[pi, ti] - after.setup.translation) @ R,
        predicted_label="where the calibrated model puts each measured target (registered base frame)",
        frame=(R.T, -R.T @ after.setup.translation, "tracker"),
        notes=summary,
    )
    return scene, view


def joint_shift(a: Any, b: Any, pose: np.ndarray) -> float:
    """The largest distance between corresponding joints of two geometries at one pose, mm."""
    A1, a1, _, _ = manipulator_points(a, pose)
    A2, a2, _, _ = manipulator_points(b, pose)
    return float(np.max(np.linalg.norm(np.vstack([A1 - A2, a1 - a2]), axis=1)))
