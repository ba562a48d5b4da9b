"""Public names of :mod:`ucr3core.design`, loaded on first use (``lazy_loader``)."""

from .allocation import ToleranceAllocation, allocate_tolerances
from .costs import COSTS, PARAM_GROUPS, CostModel, CostName, ProcessTable, lagrange_tolerances
from .linear import LinearModel, metric_unit
from .search import DESIGN_METRICS, DesignMetric, ToleranceDesign, design_tolerances, upper_confidence_bound

__all__ = [
    "CostName",
    "DesignMetric",
    "COSTS",
    "DESIGN_METRICS",
    "PARAM_GROUPS",
    "CostModel",
    "LinearModel",
    "ProcessTable",
    "ToleranceAllocation",
    "ToleranceDesign",
    "allocate_tolerances",
    "design_tolerances",
    "lagrange_tolerances",
    "metric_unit",
    "upper_confidence_bound",
]
