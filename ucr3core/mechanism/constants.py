"""Constants of the 3-UCR manipulator (Table 1, eq. 13) and the names of its parameters.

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


def parameter_limb(name: str) -> int:
    """0, 1, 2 for the parameters of limbs 1, 2, 3 (0 for ``L_OE`` and ``L_m``).

    Parameters
    ----------
    name : str
        One of :data:`PARAM_NAMES`.

    Returns
    -------
    int
        The limb index, 0-2.
    """
    digits = [c for c in name if c.isdigit()]
    return int(digits[0]) - 1 if digits else 0


def parameter_part(name: str) -> str:
    """The parameter name without its limb number (``A2_z`` -> ``A_z``).

    Parameters
    ----------
    name : str
        One of :data:`PARAM_NAMES`.

    Returns
    -------
    str
        The name with its digit removed.
    """
    return "".join(c for c in name if not c.isdigit())
