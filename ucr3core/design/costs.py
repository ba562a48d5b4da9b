"""Tolerance cost models, per parameter, and process tables.

Cost models (per parameter, ``t`` the tolerance in mm, ``k`` the coefficient, ``r`` the
reference tolerance; every model costs ``k`` at ``t = r`` with the default ``k = 1``):

* ``"reciprocal"``: ``k r / t`` (Chase and Greenwood 1988; Speckhart 1972 lists it among the
  classical tolerance-cost curves);
* ``"reciprocal_squared"``: ``k (r / t)^2`` (Spotts 1973);
* ``"exponential"``: ``k exp(1 - t / r)`` (Speckhart 1972);
* ``"process"``: a table of manufacturing processes per parameter group
  (:data:`PARAM_GROUPS`), each holding a tolerance at a cost (times ``k``); the design picks
  one process per parameter (Ostwald and Huang 1977: the least-cost selection of processes as
  an integer program), exactly, by :func:`scipy.optimize.milp` on the linear variance budget.
"""

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike

from ..mechanism.constants import N_PARAMS, PARAM_NAMES
from ..validation import check_choice

if TYPE_CHECKING:
    from .linear import LinearModel

CostName = Literal["reciprocal", "reciprocal_squared", "exponential", "process"]
COSTS: tuple[str, ...] = ("reciprocal", "reciprocal_squared", "exponential", "process")
#: The parameter groups of a process table (``[design.processes]``), in eq. (13) names.
PARAM_GROUPS: dict[str, tuple[str, ...]] = {
    "lengths": ("L_OE", "L_m"),
    "stroke": ("r1", "r2", "r3"),
    "platform_joints": tuple(f"a{i}_{c}" for i in (1, 2, 3) for c in "xyz"),
    "base_joints": tuple(f"A{i}_{c}" for i in (1, 2, 3) for c in "xyz"),
}


@dataclass(frozen=True)
class CostModel:
    """A per-parameter cost ``c_i(t_i)`` (module docstring): ``name``, coefficients ``k`` (23,)
    and reference tolerances ``reference`` (23,), mm."""

    name: str
    k: np.ndarray
    reference: np.ndarray

    def __post_init__(self) -> None:
        check_choice(self.name, COSTS, "cost")

    def of(self, t: ArrayLike) -> np.ndarray:
        """The cost of each parameter, (..., 23)."""
        x = np.asarray(t, dtype=float) / self.reference
        if self.name == "reciprocal":
            return self.k / x
        if self.name == "reciprocal_squared":
            return self.k / x**2
        return self.k * np.exp(1.0 - x)

    def derivative(self, t: ArrayLike) -> np.ndarray:
        """``d c_i / d t_i``, (..., 23), per mm."""
        x = np.asarray(t, dtype=float) / self.reference
        if self.name == "reciprocal":
            return -self.k / (x**2 * self.reference)
        if self.name == "reciprocal_squared":
            return -2.0 * self.k / (x**3 * self.reference)
        return -self.k * np.exp(1.0 - x) / self.reference

    def total(self, t: ArrayLike) -> float:
        """The cost of a design: the sum over the parameters that have a tolerance."""
        t = np.asarray(t, dtype=float)
        return float(np.sum(np.where(self.reference > 0, self.of(np.where(self.reference > 0, t, 1.0)), 0.0)))


def lagrange_tolerances(cost: CostModel, w: np.ndarray, lam: float, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """The tolerances minimising ``sum c_i(t_i) + lam sum w_i t_i^2`` within ``[lower, upper]``:
    the root of ``c_i'(t) + 2 lam w_i t`` per parameter (bisection, vectorised; the function rises in ``t``).

    Parameters
    ----------
    cost : CostModel
    w : ndarray, shape (23,)
        Weights of the mean squared error budget ``sum w_i t_i^2``, mm^2 per mm^2.
    lam : float
        The Lagrange multiplier (larger: tighter).
    lower, upper : ndarray, shape (23,)
        Bounds, mm.

    Returns
    -------
    ndarray, shape (23,)
        The tolerances, mm.
    """
    lo, hi = lower.astype(float).copy(), upper.astype(float).copy()
    grad = lambda t: cost.derivative(t) + 2.0 * lam * w * t  # noqa: E731
    at_lo, at_hi = grad(lo) >= 0, grad(hi) <= 0
    for _ in range(100):
        mid = np.sqrt(lo * hi)
        rising = grad(mid) > 0
        hi = np.where(rising, mid, hi)
        lo = np.where(rising, lo, mid)
    t = np.sqrt(lo * hi)
    return np.where(at_lo, lower, np.where(at_hi, upper, t))


@dataclass(frozen=True)
class ProcessTable:
    """The manufacturing processes each parameter can be made with, and the choice among them.

    Attributes
    ----------
    names, tolerances, costs : tuple of 23 tuples / arrays
        Per parameter its processes: name, the tolerance it holds (mm), its cost (times the
        parameter's ``k``); empty for a parameter that is not chosen (pinned, or with no tolerance).
    fixed : ndarray, shape (23,)
        The tolerance of a parameter that is not chosen, mm (NaN where chosen).
    """

    names: tuple
    tolerances: tuple
    costs: tuple
    fixed: np.ndarray

    @classmethod
    def of(cls, processes: dict, k: np.ndarray, lower: np.ndarray, upper: np.ndarray, pinned: np.ndarray) -> "ProcessTable":
        """From ``{group: [(name, tolerance mm, cost), ...]}`` (every group of :data:`PARAM_GROUPS`):
        each parameter's processes within ``[lower, upper]``, costs times ``k``; ``pinned`` (23,)
        holds the tolerance of a parameter that is not chosen (NaN where chosen)."""
        missing = [g for g in PARAM_GROUPS if not processes.get(g)]
        if missing:
            raise ValueError(f"The 'processes' argument must give processes for every group {tuple(PARAM_GROUPS)}; got none for {missing}")
        unknown = sorted(set(processes) - set(PARAM_GROUPS))
        if unknown:
            raise ValueError(f"The 'processes' argument must name groups among {tuple(PARAM_GROUPS)}; got {unknown}")
        group_of = {p: g for g, params in PARAM_GROUPS.items() for p in params}
        names: list[tuple] = []
        tols: list[np.ndarray] = []
        costs: list[np.ndarray] = []
        for i, param in enumerate(PARAM_NAMES):
            if np.isfinite(pinned[i]):
                names.append(())
                tols.append(np.zeros(0))
                costs.append(np.zeros(0))
                continue
            rows = [(str(n), float(t), float(c)) for n, t, c in processes[group_of[param]] if lower[i] * (1 - 1e-12) <= t <= upper[i] * (1 + 1e-12)]
            if not rows:
                raise ValueError(f"No process of the group {group_of[param]!r} holds a tolerance of {param} within [{lower[i]:g}, {upper[i]:g}] mm")
            names.append(tuple(r[0] for r in rows))
            tols.append(np.array([r[1] for r in rows]))
            costs.append(k[i] * np.array([r[2] for r in rows]))
        return cls(tuple(names), tuple(tols), tuple(costs), np.asarray(pinned, dtype=float))

    @property
    def chosen(self) -> np.ndarray:
        """Which parameters get a process, (23,) bool."""
        return ~np.isfinite(self.fixed)

    def tolerances_of(self, choice: list) -> np.ndarray:
        """The tolerances (23,) of a choice: one process index per parameter (None where not chosen)."""
        return np.array([self.fixed[i] if c is None else self.tolerances[i][c] for i, c in enumerate(choice)])

    def choice_of(self, t: np.ndarray) -> list:
        """The process index of each parameter of a design (None where not chosen)."""
        out: list = []
        for i, ti in enumerate(np.asarray(t, dtype=float)):
            if not self.chosen[i]:
                out.append(None)
                continue
            j = int(np.argmin(np.abs(self.tolerances[i] - ti)))
            if not np.isclose(self.tolerances[i][j], ti, rtol=1e-12, atol=0):
                raise ValueError(f"The tolerance {ti:g} mm of {PARAM_NAMES[i]} is none of its processes' {tuple(self.tolerances[i])}")
            out.append(j)
        return out

    def process_names(self, t: np.ndarray) -> tuple:
        """The process of each parameter of a design ("" where not chosen)."""
        return tuple("" if c is None else self.names[i][c] for i, c in enumerate(self.choice_of(t)))

    def total(self, t: ArrayLike) -> float:
        """The cost of a design: the sum of its processes' costs (a parameter not chosen costs nothing)."""
        return float(sum(self.costs[i][c] for i, c in enumerate(self.choice_of(np.asarray(t))) if c is not None))

    def extreme(self, tightest: bool) -> np.ndarray:
        """Every parameter at its tightest (or loosest) process, (23,) mm."""
        pick = np.argmin if tightest else np.argmax
        return self.tolerances_of([int(pick(self.tolerances[i])) if self.chosen[i] else None for i in range(N_PARAMS)])

    def holding(self, t: np.ndarray) -> np.ndarray:
        """Per parameter the cheapest process that holds ``t_i`` (tolerance at most it; the tightest if none does)."""
        choice: list = []
        for i, ti in enumerate(np.asarray(t, dtype=float)):
            if not self.chosen[i]:
                choice.append(None)
                continue
            ok = np.flatnonzero(self.tolerances[i] <= ti * (1 + 1e-12))
            choice.append(int(ok[np.argmin(self.costs[i][ok])]) if len(ok) else int(np.argmin(self.tolerances[i])))
        return self.tolerances_of(choice)

    def solve(self, w: np.ndarray, budget: float) -> np.ndarray | None:
        """The least-cost choice with ``sum w_i t_i^2 <= budget`` (mm^2, the fixed parameters'
        part included): an integer program over binary ``x_ip`` (:func:`scipy.optimize.milp`);
        None when even the tightest processes exceed the budget."""
        from scipy.optimize import Bounds, LinearConstraint, milp

        idx = np.flatnonzero(self.chosen)
        free_budget = budget - float(np.sum(np.where(self.chosen, 0.0, w * np.nan_to_num(self.fixed) ** 2)))
        sizes = [len(self.tolerances[i]) for i in idx]
        c = np.concatenate([self.costs[i] for i in idx])
        one = np.zeros((len(idx), len(c)))
        starts = np.cumsum([0, *sizes])
        for row, (a, b) in enumerate(zip(starts[:-1], starts[1:])):
            one[row, a:b] = 1.0
        variance = np.concatenate([w[i] * self.tolerances[i] ** 2 for i in idx])
        constraints = [LinearConstraint(one, 1, 1), LinearConstraint(variance[None], -np.inf, free_budget)]
        res = milp(c, constraints=constraints, integrality=np.ones(len(c)), bounds=Bounds(0, 1))
        if res.status != 0 or res.x is None:
            return None
        x = np.round(res.x).astype(bool)
        choice: list = [None] * N_PARAMS
        for i, a, b in zip(idx, starts[:-1], starts[1:]):
            choice[i] = int(np.flatnonzero(x[a:b])[0])
        return self.tolerances_of(choice)

    def design(self, linear: "LinearModel", goal: float, metric: str) -> np.ndarray:
        """The least-cost choice whose linear ``metric`` is at most ``goal``: for an RMS metric the
        integer program on the budget ``goal^2``; for a percentile, the largest budget (bisection,
        geometric) whose choice meets the goal; the tightest processes when even they miss it."""
        w = linear.weights(metric)
        tightest, loosest = self.extreme(True), self.extreme(False)
        if metric.endswith("_rms"):
            t = self.solve(w, goal**2)
            return tightest if t is None else t
        if linear.value(tightest, metric) > goal:
            return tightest
        if linear.value(loosest, metric) <= goal:
            return loosest
        a, b = float(np.sum(w * tightest**2)), float(np.sum(w * loosest**2))
        best = tightest
        while b > a * (1 + 1e-6):  # geometric bisection on the budget, to a part in a million
            mid = np.sqrt(a * b)
            t = self.solve(w, mid)
            if t is not None and linear.value(t, metric) <= goal:
                a, best = mid, t
            else:
                b = mid
        return best
