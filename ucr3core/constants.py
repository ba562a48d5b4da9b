"""Constants of the 3-UCR manipulator and of the paper (Table 1, eq. 13, Tables 2-3).

All lengths are in millimetres. The nominal geometry follows ``MECHANISM.md``:
base joints ``A_i`` on a circle of radius ``R_B = eta * R_m``, platform joints
``a_i`` on a circle of radius ``R_m = L_m / sqrt(3) = 50``, at the angles
``t_i`` = 90, -30 and 210 degrees, and the end-effector point ``E`` at
``L_O'E = 220`` on the platform normal.
"""

import numpy as np

#: Platform triangle side ``L_m`` (Table 1), mm.
PLATFORM_SIDE = 50.0 * np.sqrt(3.0)
#: Platform joint circle radius ``R_m = L_m / sqrt(3)``, mm.
PLATFORM_RADIUS = 50.0
#: Base joint circle radius ``R_B`` of the paper (``L_B = 68 sqrt(3)``), mm.
BASE_RADIUS = 68.0
#: The paper's structure scale ``eta = R_B / R_m``.
PAPER_ETA = BASE_RADIUS / PLATFORM_RADIUS
#: Range of the structure scale accepted by :class:`~ucr3core.Geometry`.
#: Below 0.5 the base is so small that the limbs cross near the axis; above 4
#: the limbs lie almost flat over the whole workspace.
ETA_RANGE = (0.5, 4.0)
#: End-effector length ``L_O'E`` (Table 1), mm.
END_EFFECTOR_LENGTH = 220.0
#: Angular positions ``t_i`` of the joints of limbs 1, 2, 3 on their circles, rad.
JOINT_ANGLES = np.deg2rad([90.0, -30.0, 210.0])

#: Names of the 23 kinematic parameter errors in the order of eq. (13).
PARAM_NAMES = (
    "L_OE",
    "L_m",
    *(
        name
        for i in (1, 2, 3)
        for name in (
            f"r{i}",
            f"a{i}_x",
            f"a{i}_y",
            f"a{i}_z",
            f"A{i}_x",
            f"A{i}_y",
            f"A{i}_z",
        )
    ),
)
N_PARAMS = len(PARAM_NAMES)

#: Index of the first parameter of limb ``i`` (0-based) in eq. (13) order:
#: ``r_i`` at ``LIMB_OFFSET + 7 i``, then ``a_i`` (3), then ``A_i`` (3).
LIMB_OFFSET = 2
LIMB_STRIDE = 7

#: Tolerances of Table 1 (the "error values"), mm, in eq. (13) order.
TOLERANCES = np.array([0.1, 0.1] + [0.05] + [0.08] * 6 + [0.05] + [0.08] * 6 + [0.05] + [0.08] * 6)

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
