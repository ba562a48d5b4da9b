"""ucr3 from Python (notebooks, scripts): run campaigns and read their results.

>>> import ucr3
>>> report = ucr3.run_campaign("experiments/tolerance_sweep.toml", overrides=["tolerance.n_samples=200"])
>>> report.table[["run_id", "param_geometry.eta", "position_p95"]]      # a pandas DataFrame
>>> ucr3.load_results("tolerance_sweep")                                # the same table, later

``run_campaign`` takes an experiment file, a dict of the same structure, or a
:class:`Campaign` (:func:`load_campaign`); the numerics themselves are
:mod:`ucr3core`.
"""

import ucr3core  # noqa: F401  first, before numpy (pandas): its defaults for how idle OpenMP and OpenBLAS threads wait

# isort: split
import pandas as pd

from pipeline.config import Campaign, ConfigError, load_campaign
from pipeline.execution.runner import CampaignReport, PlannedRun, plan_campaign, run_campaign
from pipeline.io.files import PathLike, default_logs
from pipeline.tracking.store import load_table

__all__ = ["Campaign", "CampaignReport", "ConfigError", "PlannedRun", "load_campaign", "load_results", "plan_campaign", "run_campaign"]


def load_results(campaign: "str | Campaign", logs: "PathLike | None" = None, last: bool = False) -> pd.DataFrame:
    """The results table of a campaign (one row per run: ``param_<key>`` columns, seed,
    status, metrics, ``latest``), from ``logs`` (default ``$UCR3_LOGS``, else ``logs``): every
    complete run of the campaign, whichever ``ucr3 run`` made it, with a ``param_`` column for
    every config key that differs between them (an override included); ``last``: only the
    runs of the latest invocation.

    Raises ValueError when the campaign has no table there (it has not run)."""
    name = campaign.name if isinstance(campaign, Campaign) else str(campaign)
    return load_table(logs if logs is not None else default_logs(), name, last=last)
