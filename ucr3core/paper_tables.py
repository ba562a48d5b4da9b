"""The paper's printed numbers: Tables 2 and 3, the error vector of its
calibration simulation (Section 3.2) and what it reports of that calibration.

The printed tables came through OCR and do not all agree with the model of
``MECHANISM.md``; ``docs/paper-reproduction.md`` compares them with the
recomputed values. :func:`table3_lengths` gives the commanded lengths of
Table 3 that the model can use.
"""

import numpy as np

from .mechanism.geometry import Geometry
from .mechanism.kinematics import inverse_kinematics, pose_from_tilt

#: The error vector of the paper's calibration simulation (Section 3.2), mm.
PAPER_ERRORS = np.array(
    [-0.1, 0.1, 0.05, 0.08, -0.08, -0.08, 0.08, 0.08, -0.08, -0.05, 0.08, 0.08,
     -0.08, -0.08, 0.08, -0.08, 0.05, -0.08, -0.08, 0.08, -0.08, 0.08, 0.08]
)  # fmt: skip

#: Table 2 as printed: r1, r2, r3, x_E, y_E, z_E (mm), q0, q1, q2, q3.
PAPER_TABLE2 = np.array(
    [
        [300.042, 265.307, 349.770, 219.956, 24.0, 304.4, 0.714, 0.0, 0.7, 0.0],
        [289.905, 269.18, 350.913, 207.073, 58.349, 377.0, 0.823, -0.15, 0.55, 0.0],
        [287.356, 273.15, 350.147, 195.375, 72.150, 392.4, 0.843, -0.20, 0.50, 0.0],
        [296.341, 264.903, 350.822, 220.12, 33.807, 333.0, 0.758, -0.05, 0.65, 0.0],
        [346.459, 308.792, 263.091, -116.446, -169.831, 395.7, 0.847, 0.40, -0.35, 0.0],
        [376.653, 283.193, 270.914, -28.924, -251.544, 357.2, 0.794, 0.60, -0.10, 0.0],
    ]
)
PAPER_TABLE2_COLUMNS = ("r1", "r2", "r3", "x_E", "y_E", "z_E", "q0", "q1", "q2", "q3")

#: Table 3 as printed: r1, r2, r3 (mm), then x_E, y_E, z_E (mm), q1, q2, q3 of
#: the true (perturbed) manipulator at these commanded lengths.
PAPER_TABLE3 = np.array(
    [
        [314.292, 262.268, 335.145, 192.582, -49.6373, 369.397, 0.154879, 0.564173, 0.0],
        [320.946, 264.256, 330.823, 184.582, -77.5489, 323.506, 0.264831, 0.613548, 0.0],
        [339.239, 262.179, 315.004, 137.102, -146.751, 388.413, 0.359163, 0.412386, 0.0],
        [349.929, 263.507, 306.072, 107.704, -180.687, 394.056, 0.423459, 0.326984, 0.0],
    ]
)
PAPER_TABLE3_COLUMNS = ("r1", "r2", "r3", "x_E", "y_E", "z_E", "q1", "q2", "q3")

#: Iterations the paper reports for its calibration of Section 3.2 (Fig. 5).
PAPER_CALIBRATION_ITERATIONS = 7
#: Threshold on ``|dE_S|`` of the paper's successive approximation (eq. 23).
PAPER_CALIBRATION_TOL = 0.01
#: Decimals printed in Table 2 for each column.
PAPER_TABLE2_DECIMALS = {"r1": 3, "r2": 3, "r3": 3, "x_E": 3, "y_E": 3, "z_E": 1, "q0": 3, "q1": 2, "q2": 2, "q3": 1}


def table3_lengths(geometry: Geometry | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Commanded lengths for Table 3: printed r2, r3; r1 from the nominal inverse
    kinematics of the printed ``(z_E, q1, q2)`` (the printed r1 is inconsistent,
    see ``docs/paper-reproduction.md``).

    Returns
    -------
    lengths : ndarray, shape (4, 3)
        mm.
    poses : ndarray, shape (4, 7)
        The nominal poses of the printed ``(z_E, q1, q2)``.

    Parameters
    ----------
    geometry : Geometry, optional
        The nominal geometry (default ``Geometry.paper()``).
    """
    geometry = geometry or Geometry.paper()
    poses = pose_from_tilt(geometry, PAPER_TABLE3[:, 5], PAPER_TABLE3[:, 6], PAPER_TABLE3[:, 7])
    lengths = PAPER_TABLE3[:, :3].copy()
    lengths[:, 0] = inverse_kinematics(geometry, poses)[:, 0]
    return lengths, poses
