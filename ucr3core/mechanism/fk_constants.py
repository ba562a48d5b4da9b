"""Status codes and solver constants of forward kinematics, in one place for the
Python solver (:mod:`ucr3core.mechanism.forward`, :mod:`ucr3core.mechanism.perturbed`) and the
compiled kernels (:mod:`ucr3core.mechanism._fk_newton`, :mod:`ucr3core.mechanism._fk_lanes`,
:mod:`ucr3core.mechanism._fk_continuation`), which take them as compile-time constants.
Imports nothing.
"""

#: Status codes of :func:`~ucr3core.forward_kinematics`, indexed by ``FKInfo.status``.
FK_STATUS = (
    "converged",
    "no convergence (lengths unreachable, or the guess is on another branch)",
    "singular constraint Jacobian",
    "converged to another assembly mode (platform below the base, upside down, or beyond a forward singularity from the home pose)",
    "does not assemble: the motion from the home pose meets a singularity (a fold) before these lengths",
    "beyond the actuator stroke",
)
FK_CONVERGED, FK_MAX_ITER, FK_SINGULAR, FK_WRONG_BRANCH, FK_NO_ASSEMBLY, FK_STROKE = range(6)

#: The home pose: the level platform with every commanded length at
#: ``HOME_LENGTH`` mm, the middle of the default actuator stroke [250, 400] of
#: :class:`~ucr3core.Workspace` (a home inside the stroke, so that the motion from
#: it to any commanded lengths within the stroke stays within it).
HOME_LENGTH = 325.0

# Continuation (the pose of a perturbed robot, see forward_kinematics):
#: a Newton or chord iteration certifies its root when every step is at most
#: this fraction of the one before;
CONTRACTION = 0.5
#: and the signed Hadamard ratio of the constraint Jacobian keeps its sign and
#: changes by less than this factor (either way) from the nominal pose; the same
#: bound holds each continuation step.
RATIO_CHANGE = 3.0
#: First and smallest continuation step (in the path parameter s in [0, 1]: a
#: fold is located to STEP_MIN), corrector iterations per step. The deformation
#: of the geometry starts with the whole way (its tangent is the linear
#: prediction), the motion from home with a quarter.
STEP0, STEP_MIN, MAX_CORRECTOR = 1.0, 1e-5, 8
MOTION_STEP0 = 0.25
#: The steps fell below STEP_MIN at a fold when the last two accepted points put a
#: quadratic fold (the squared Hadamard ratio linear in s) within FOLD_GAP ahead,
#: or the ratio is below FOLD_FRACTION of its value at the start; otherwise it is
#: a solver failure.
FOLD_GAP = 1e-3
FOLD_FRACTION = 0.05

#: Below this Hadamard ratio ``|det J| / prod(|row|)`` the constraint Jacobian
#: counts as singular.
SINGULAR_RATIO = 1e-12

#: Default tolerance on the constraint residuals of forward kinematics, mm.
FK_TOL = 1e-11

#: Below this Hadamard ratio of J at a root (typical workspace poses: 1e-5 to 1e-4)
#: a residual at the tolerance still leaves the pose uncertain by about
#: residual / ratio: up to three more Newton steps polish it.
POLISH_RATIO = 1e-6

#: A guess is the nominal pose of its lengths when the nominal constraints hold there to this, mm.
NOMINAL_GUESS_TOL = 1e-6

# The study kernel and the continuation:
# A study pair the fast path did not certify (continue_grid takes it on): its
# iteration converged, or it did not (then the deformation path is skipped).
UNCERTIFIED, DIVERGED = -1, -2
# How the study solved a (sample, pose): the certified Newton iteration from the
# linear prediction, the deformation path, the motion path from home.
BY_PREDICTION, BY_DEFORMATION, BY_MOTION = 0, 1, 2
