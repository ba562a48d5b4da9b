"""Experiment configs: TOML in, frozen typed objects out.

Owns the experiment-file schema and its checks (:mod:`.schema`: the shared
sections, the checker, the assembly of a run's config from them and the
kinds' own sections), Hydra-style command-line overrides (:mod:`.overrides`),
sweep expansion, run identity and seeds (:mod:`.sweep`) and the loading of a
file into a :class:`~.load.Campaign` (:mod:`.load`). It may import
:mod:`ucr3core` (whose option lists and defaults it derives its checks from),
:mod:`pipeline.kinds` (each kind's section and checks, asked by name),
:mod:`pipeline.io` and :mod:`pipeline.options` (the launcher backends);
nothing past the loader sees a string-keyed config dict.
"""

from .load import Campaign, load_campaign
from .schema import ConfigError, RunConfig
from .sweep import RunSpec, Sweep

__all__ = ["Campaign", "ConfigError", "RunConfig", "RunSpec", "Sweep", "load_campaign"]
