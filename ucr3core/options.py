"""Every option and range of the core's public functions, declared once.

Each option list is a ``typing.Literal`` (what the type hints say) and the
tuple of its names derived from it (what the checks, the experiment-file
schema and the CLI ``choices`` use); each numeric range an
:class:`~ucr3core.validation.Interval`. The modules that take these arguments
import them from here, and so does :mod:`pipeline`, which never retypes them.
This module imports nothing heavy, so a command line can read it at once.
"""

from typing import Literal

from .validation import Interval, literal_options

# kinematics
#: Implementations of the forward-kinematics iteration: the compiled kernel
#: (``"numba"``), the batched NumPy reference (``"numpy"``), or the kernel when
#: numba is installed (``"auto"``).
Backend = Literal["auto", "numba", "numpy"]
BACKENDS = literal_options(Backend)
#: Which solutions :func:`~ucr3core.forward_kinematics` accepts.
Branch = Literal["home", "any"]
BRANCHES = literal_options(Branch)

# geometry
#: Range of the structure scale ``eta = R_B / R_m`` accepted by
#: :class:`~ucr3core.Geometry`. Below 0.5 the base is so small that the limbs
#: cross near the axis; above 4 the limbs lie almost flat over the whole workspace.
ETA_RANGE = Interval(0.5, 4.0)

# workspace
#: How :meth:`~ucr3core.Workspace.sample` draws candidate points.
Sampling = Literal["sobol", "random"]
SAMPLINGS = literal_options(Sampling)
#: Independently scrambled Sobol sequences (randomized QMC replicates) that the workspace
#: candidates of ``"sobol"`` sampling interleave: candidate ``k`` is point ``k // R`` of replicate
#: ``k mod R`` (:meth:`~ucr3core.Workspace.sample`); they are the pose groups of the intervals
#: (:data:`~ucr3core.uncertainty.intervals.POSE_GROUPS`). Chosen from ``python -m benchmarks.bench_pose_groups``
#: (``docs/statistics.md``).
POSE_REPLICATES = 32
#: Range of ``Workspace.max_tilt``, degrees.
MAX_TILT_RANGE = Interval(0, 180, "neither")
#: Range of ``Workspace.min_conditioning``.
MIN_CONDITIONING_RANGE = Interval(0, 1, "left")

# sensitivity
#: Definitions of the sensitivity coefficients of eq. (20).
Definition = Literal["paper", "unit"]
DEFINITIONS = literal_options(Definition)

# distributions and Monte Carlo
#: Distributions of a parameter error.
Distribution = Literal["normal", "uniform", "truncnorm"]
DISTRIBUTIONS = literal_options(Distribution)
#: Range of the global tolerance scale.
SCALE_RANGE = Interval(0, None, "neither")  # > 0: zero tolerances everywhere leave nothing to study (single ones: overrides)
#: Range of ``n_samples`` of :func:`~ucr3core.tolerance_study`.
N_SAMPLES_RANGE = Interval(2, None, integer=True)
#: Range of ``stop_half_width`` of :func:`~ucr3core.tolerance_study` (relative half-width of a 95 % interval).
STOP_HALF_WIDTH_RANGE = Interval(0, 1, "neither")
#: The workspace statistics a study can be run to a precision of (``stop_metric``): each has a 95 % interval.
STOP_METRICS = (
    *(f"{m}_{s}" for m in ("position", "orientation") for s in ("mean", "std", "rms", "p50", "p95", "p99")),
    "p_no_assembly",
)

# allocation
#: Position-error statistics a tolerance allocation can target.
Metric = Literal["rms", "p50", "p95", "p99"]
METRICS = literal_options(Metric)

# calibration
#: Solvers of :func:`~ucr3core.calibrate`.
Method = Literal["paper", "lm", "map"]
METHODS = literal_options(Method)
#: Losses of the ``"lm"`` solver (``scipy.optimize.least_squares``).
Loss = Literal["linear", "soft_l1", "huber", "cauchy", "arctan"]
LOSSES = literal_options(Loss)
#: How :func:`~ucr3core.calibrate` gets ``J_R``: analytic or finite differences.
JacobianMode = Literal["analytic", "2-point", "3-point"]
JACOBIANS = literal_options(JacobianMode)
#: The least-squares solver of ``"lm"`` and ``"map"`` (linear loss, analytic ``J_R``): on the
#: reduced system (memory linear in the poses) or scipy's MINPACK on the whole Jacobian.
Solver = Literal["reduced", "minpack"]
SOLVERS = literal_options(Solver)

# identifiability
#: Observability indices of :func:`~ucr3core.observability` and :func:`~ucr3core.select_poses`.
Index = Literal["O1", "O2", "O3", "O4"]
INDICES = literal_options(Index)

# compensation
#: What :func:`~ucr3core.compensate` matches.
Match = Literal["pose", "position"]
MATCHES = literal_options(Match)
