"""Sweep expansion, run identity and seeds.

A :class:`Sweep` behaves like scikit-learn's ``ParameterGrid``: a list of
grids (sorted keys, Cartesian product each), minus the ``exclude``
combinations, times the seeds, with ``len()`` and index access. Each index is
a :class:`RunSpec`: the resolved config of that run, its swept values and
seed, and its identity, the SHA-256 of the canonical JSON of the resolved
config (``config_hash``; the run id is ``<campaign>-<first 12 hex digits>``).
Each run's random stream is ``SeedSequence([campaign seed, seed])`` spawned at
its stream index, so results depend neither on the number of workers nor on
their order. With common random numbers (``[sweep] common_random_numbers``, the
default) the stream index is that of the run's values of the keys that are not
design keys (:func:`~pipeline.config.schema.is_design_key`: the sizes, the
kind, ...): runs that differ only in design keys share their streams (the same
standardized error draws, the same workspace candidates), and the first such
point of the sweep is their **reference**, whose workspace sample sets the
candidates every design of the group is scored on. Without, the stream index
is the point's index (independent streams).
"""

import copy
import dataclasses
import functools
import hashlib
import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..io.jsonio import canonical_json
from . import schema
from .groups import resolve as resolve_groups
from .overrides import parse_override
from .schema import RunConfig, set_dotted


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign: its resolved config, parameters, seed and identity."""

    campaign: str
    index: int
    config: RunConfig
    params: tuple  # ((dotted key, value), ...) of the swept values, sorted
    seed: int  # the seed value (from the sweep's seeds / repeats)
    seed_entropy: tuple  # (campaign seed, seed value); spawn key (stream index,)
    point_index: int
    config_hash: str
    stream_index: int = 0  # the point index, or with common random numbers that of its stream group
    common_random_numbers: bool = True
    reference: RunConfig | None = None  # with common random numbers, the config of the group's first point
    reference_params: tuple = ()
    overridden: tuple = ()  # ((dotted key, value), ...) the command line set (one value each, not swept); not in the hash
    groups: tuple = ()  # ((group, choice), ...) the config groups the run took (pipeline.config.groups); not in the hash

    @property
    def run_id(self):
        return f"{self.campaign}-{self.config_hash[:12]}"

    @property
    def params_dict(self):
        return dict(self.params)

    @property
    def shown_params(self) -> dict:
        """The swept values and the command line's overrides, sorted by key: what tells this run
        apart from the campaign's other runs (``plan``, ``status``, the catalog, the recording)."""
        return dict(sorted((*self.params, *self.overridden)))

    def seed_sequence(self):
        """The run's random stream: ``SeedSequence([campaign seed, seed], spawn_key=(stream index,))``."""
        return np.random.SeedSequence(list(self.seed_entropy), spawn_key=(self.stream_index,))

    def identity(self):
        """What the hash covers: :meth:`resolved`, its config as :meth:`RunConfig.identity` has it."""
        out = self.resolved()
        out.pop("defaults", None)
        out["config"] = self.config.identity(out["config"])
        return out

    def resolved(self):
        """The resolved config as plain data (``config.json``): with common random numbers, the
        reference's swept values too (they set the workspace candidates)."""
        out = {
            "campaign": self.campaign,
            "params": dict(self.params),
            "seed": self.seed,
            "seed_entropy": list(self.seed_entropy),
            "spawn_key": [self.stream_index],
            "common_random_numbers": self.common_random_numbers,
            "config": self.config.to_dict(),
        }
        if self.common_random_numbers:
            out["reference"] = dict(self.reference_params)
        if self.groups:  # what the run took; its identity is the resolved config (identity() leaves this out)
            out["defaults"] = dict(self.groups)
        return out


# --------------------------------------------------------------------------- sweep expansion
@dataclass(frozen=True)
class Sweep:
    """Like scikit-learn's ``ParameterGrid``: a list of grids (sorted keys,
    Cartesian product each), minus the ``exclude`` combinations, times the seeds."""

    grids: tuple  # of tuples ((key, values), ...)
    exclude: tuple  # of dicts
    seeds: tuple
    common_random_numbers: bool = True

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
                key = canonical_json([(k, float(v) if _plain_number(v) else v) for k, v in point])  # 2 and 2.0 are one point
                if key not in seen:
                    seen.add(key)
                    out.append(point)
        return out or [()]

    def points(self):
        """The swept points, ``[((key, value), ...), ...]`` in expansion order (computed once)."""
        return self._points

    @functools.cached_property
    def _streams(self):
        """Each point's stream index and the index of its reference point: with common random
        numbers, the points with the same values of the keys that are not design keys form a
        group (in order of first appearance), whose first point is the reference."""
        if not self.common_random_numbers:
            return [(i, i) for i in range(len(self._points))]
        groups: dict = {}
        out = []
        for i, point in enumerate(self._points):
            key = canonical_json([(k, v) for k, v in point if not schema.is_design_key(k)])
            stream, first = groups.setdefault(key, (len(groups), i))
            out.append((stream, first))
        return out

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
        stream, first = self._streams[point_index]
        run_config = self._config(campaign, point)
        data = run_config.to_dict()  # once per run: dataclasses.asdict is most of a large sweep's expansion
        reference_config, reference_data = (run_config, data) if first == point_index else self._reference(campaign, first)
        point = typed(point, data)
        reference = typed(self._points[first], reference_data)
        spec = RunSpec(
            campaign.name,
            i,
            run_config,
            tuple(point),
            int(seed),
            (int(campaign.seed), int(seed)),
            point_index,
            "",
            stream_index=stream,
            common_random_numbers=self.common_random_numbers,
            reference=reference_config if self.common_random_numbers else None,
            reference_params=tuple(reference) if self.common_random_numbers else (),
        )
        digest = hashlib.sha256(canonical_json(spec.identity()).encode()).hexdigest()
        groups = group_choices(campaign, self._points[point_index]) if "defaults" in campaign.raw or any(k.startswith("defaults.") for k, _ in point) else ()
        return dataclasses.replace(spec, config_hash=digest, overridden=overridden_values(campaign, data, dict(point)), groups=groups)

    def _reference(self, campaign, first):
        """The run config of the reference point ``first`` and its plain data (``to_dict()``),
        built once per campaign."""
        cache = self._references
        if (id(campaign), first) not in cache:
            config = self._config(campaign, self._points[first])
            cache[(id(campaign), first)] = (config, config.to_dict())
        return cache[(id(campaign), first)]

    @functools.cached_property
    def _references(self) -> dict:
        return {}

    def _config(self, campaign, point):
        """The run config of a point: the file's contents with the point's values set, the
        fragments of its config groups merged under them (:mod:`.groups`)."""
        return schema.run_config(resolve_groups(_contents(campaign, point), campaign.path)[0], campaign.path)


def _contents(campaign, point) -> dict:
    """The file's contents with the point's values set (the sweep table is not a run's)."""
    cfg = copy.deepcopy({k: v for k, v in campaign.raw.items() if k != "sweep"})
    for key, value in point:
        set_dotted(cfg, key, value)
    return cfg


def group_choices(campaign, point) -> tuple:
    """``((group, choice), ...)`` of the config groups a point's run takes (its ``defaults``)."""
    chosen = _contents(campaign, point).get("defaults")
    return tuple(sorted((str(g), str(c)) for g, c in chosen.items())) if isinstance(chosen, dict) else ()


def _plain_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def typed(point: tuple, resolved: dict) -> tuple:
    """``point`` with each number as the run config holds it (``resolved``: its
    :meth:`~pipeline.config.schema.RunConfig.to_dict`; ``2`` for a float key is ``2.0``, ``48.0``
    for an integer key ``48``), so that the same computation has one identity however its
    numbers were written (``[2, 2.0]``, ``scale=0.5,1``)."""
    out = []
    for key, value in point:
        node: object = resolved
        for part in key.split("."):
            node = node.get(part) if isinstance(node, dict) else None
        if _plain_number(value) and _plain_number(node) and node == value:
            value = node
        out.append((key, value))
    return tuple(out)


def overridden_values(campaign, data: dict, swept: dict) -> tuple:
    """The keys a campaign's command-line overrides set to one value (not the sweep's, not a
    swept key) with the value the run's config holds (``data``: its
    :meth:`~pipeline.config.schema.RunConfig.to_dict`), ``((dotted key, value), ...)``."""
    out = []
    for text in getattr(campaign, "overrides", ()) or ():
        o = parse_override(text)
        if o.sweeps or o.key.split(".")[0] == "sweep" or o.key in swept:
            continue
        value: Any = data
        for part in o.key.split("."):
            value = value.get(part) if isinstance(value, dict) else None
        out.append((o.key, o.values[0] if value is None else value))
    return tuple(sorted(out))
