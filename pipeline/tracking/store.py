"""The run store: the layout of the logs root, what makes a run complete, and
the results tables.

Layout under the logs root (``logs/`` by default)::

    catalog.sqlite                 one row per run (all campaigns)
    <campaign>/campaign.toml       the experiment file as run
    <campaign>/results.parquet     one row per run: run_id, status, param_<key>, seed, metrics
    <campaign>/results.csv
    <campaign>/<run_id>/config.json   the resolved config (what the hash covers)
    <campaign>/<run_id>/history.json  one record per iteration
    <campaign>/<run_id>/arrays.npz    arrays of the run
    <campaign>/<run_id>/run.mcap      per-iteration log (MCAP)
    <campaign>/<run_id>/run.rrd       per-iteration log (rerun)
    <campaign>/<run_id>/result.json   metrics and status, written last
    <campaign>/<run_id>/error.txt     the traceback of a failed run

Every file is written to a temporary name and renamed when whole; a run
counts as complete only when ``result.json`` says so for the same config hash
and its logs read back, so a campaign killed at any moment is completed by
running it again.
"""

import pathlib

import pandas as pd

from ..io.files import atomic_path
from ..io.jsonio import read_json
from .logger import logs_complete

CATALOG_NAME = "catalog.sqlite"
CONFIG_NAME = "config.json"
HISTORY_NAME = "history.json"
ARRAYS_NAME = "arrays.npz"
RESULT_NAME = "result.json"
ERROR_NAME = "error.txt"

def is_complete(run_dir, spec):
    """A run is complete when its ``result.json`` says so for this config hash and its logs verify."""
    result = read_json(pathlib.Path(run_dir) / RESULT_NAME)
    if not result or result.get("status") != "complete" or result.get("config_hash") != spec.config_hash:
        return False
    return logs_complete(run_dir)


def campaign_table(campaign, camp_dir):
    """The results table: one row per run (in expansion order), built from the run folders."""
    rows = []
    keys = sorted({k for s in campaign.sweep.grids for k, _ in s})
    for spec in campaign.runs():
        result = read_json(pathlib.Path(camp_dir) / spec.run_id / RESULT_NAME) or {}
        ok = result.get("status") == "complete" and result.get("config_hash") == spec.config_hash
        row = {"run_id": spec.run_id, "status": "complete" if ok else ("failed" if (pathlib.Path(camp_dir) / spec.run_id / ERROR_NAME).exists() else "missing")}
        row["kind"] = spec.config.kind
        params = spec.params_dict
        for k in keys:
            row[f"param_{k}"] = params.get(k)
        row["seed"] = spec.seed
        if ok:
            row.update({k: v for k, v in result["metrics"].items()})
        rows.append(row)
    return pd.DataFrame(rows)


def write_table(table, camp_dir):
    """Write ``results.parquet`` and ``results.csv`` atomically; returns the Parquet path."""
    camp_dir = pathlib.Path(camp_dir)
    with atomic_path(camp_dir / "results.parquet") as tmp:
        table.to_parquet(tmp, index=False)
    with atomic_path(camp_dir / "results.csv") as tmp:
        table.to_csv(tmp, index=False)
    return camp_dir / "results.parquet"


def load_table(logs_root, campaign):
    path = pathlib.Path(logs_root) / campaign / "results.parquet"
    if not path.exists():
        raise ValueError(f"no results table for campaign {campaign!r} under {logs_root} (run it first: ucr3 run experiments/{campaign}.toml)")
    return pd.read_parquet(path)
