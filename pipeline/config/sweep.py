"""Sweep expansion, run identity and seeds.

A :class:`Sweep` behaves like scikit-learn's ``ParameterGrid``: a list of
grids (sorted keys, Cartesian product each), minus the ``exclude``
combinations, times the seeds, with ``len()`` and index access. Each index is
a :class:`RunSpec`: the resolved config of that run, its swept values and
seed, and its identity, the SHA-256 of the canonical JSON of the resolved
config (``config_hash``; the run id is ``<campaign>-<first 12 hex digits>``).
Each run's random stream is ``SeedSequence([campaign seed, seed])`` spawned at
the index of its sweep point, so results depend neither on the number of
workers nor on their order.
"""

import copy
import dataclasses
import functools
import hashlib
import itertools
from dataclasses import dataclass

import numpy as np

from ..io.jsonio import canonical_json
from . import schema
from .schema import RunConfig


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign: its resolved config, parameters, seed and identity."""

    campaign: str
    index: int
    config: RunConfig
    params: tuple  # ((dotted key, value), ...) of the swept values, sorted
    seed: int  # the seed value (from the sweep's seeds / repeats)
    seed_entropy: tuple  # (campaign seed, seed value); spawn key (point index,)
    point_index: int
    config_hash: str

    @property
    def run_id(self):
        return f"{self.campaign}-{self.config_hash[:12]}"

    @property
    def params_dict(self):
        return dict(self.params)

    def seed_sequence(self):
        """The run's random stream: ``SeedSequence([campaign seed, seed]).spawn(n)[point_index]``."""
        return np.random.SeedSequence(list(self.seed_entropy), spawn_key=(self.point_index,))

    def resolved(self):
        """The resolved config as plain data (what the hash covers)."""
        return {
            "campaign": self.campaign,
            "params": dict(self.params),
            "seed": self.seed,
            "seed_entropy": list(self.seed_entropy),
            "spawn_key": [self.point_index],
            "config": self.config.to_dict(),
        }


# --------------------------------------------------------------------------- sweep expansion
@dataclass(frozen=True)
class Sweep:
    """Like scikit-learn's ``ParameterGrid``: a list of grids (sorted keys,
    Cartesian product each), minus the ``exclude`` combinations, times the seeds."""

    grids: tuple  # of tuples ((key, values), ...)
    exclude: tuple  # of dicts
    seeds: tuple

    @functools.cached_property
    def _points(self):
        """The points in expansion order, each once (a set finds the repeats across grids)."""
        out, seen = [], set()
        excludes = [tuple(ex.items()) for ex in self.exclude]
        for grid in self.grids:
            keys = [k for k, _ in grid]
            for values in itertools.product(*(v for _, v in grid)):
                point = tuple(zip(keys, values))
                as_dict = dict(point)
                if any(all(k in as_dict and as_dict[k] == v for k, v in ex) for ex in excludes):
                    continue
                key = canonical_json(point)
                if key not in seen:
                    seen.add(key)
                    out.append(point)
        return out or [()]

    def points(self):
        """The swept points, ``[((key, value), ...), ...]`` in expansion order (computed once)."""
        return self._points

    def __len__(self):
        return len(self._points) * len(self.seeds)

    def __getitem__(self, i):
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"sweep index {i} out of range for {n} runs")
        i %= n
        return self._points[i // len(self.seeds)], self.seeds[i % len(self.seeds)], i // len(self.seeds)

    def spec(self, campaign, i):
        point, seed, point_index = self[i]
        cfg = copy.deepcopy({k: v for k, v in campaign.raw.items() if k != "sweep"})  # the sweep table is not a run's
        for key, value in point:
            set_dotted(cfg, key, value)
        run_config = schema.run_config(cfg, campaign.path)
        spec = RunSpec(campaign.name, i, run_config, tuple(point), int(seed), (int(campaign.seed), int(seed)), point_index, "")
        digest = hashlib.sha256(canonical_json(spec.resolved()).encode()).hexdigest()
        return dataclasses.replace(spec, config_hash=digest)


def set_dotted(cfg: dict, key: str, value) -> None:
    """Set ``cfg["a"]["b"] = value`` for ``key = "a.b"`` (tables created as needed)."""
    parts = key.split(".")
    node = cfg
    for p in parts[:-1]:
        node = node.setdefault(p, {})
    node[parts[-1]] = value
