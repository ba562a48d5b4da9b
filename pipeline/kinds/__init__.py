"""Run kinds: one module per kind of run, each a class of one :class:`RunKind`
protocol that owns everything that varies by kind.

========================  ==========================================================
:mod:`.base`              the protocol, the :class:`Kind` base class (its defaults),
                          :class:`RunOutput`, :class:`Plot`, shared limits
:mod:`.registry`          name -> kind object (shipped, ``UCR3_KINDS``, ``register``)
:mod:`.build`             the core's objects of the shared sections (geometry, workspace)
:mod:`.tolerance`         ``kind = "tolerance"``: Monte-Carlo tolerance study
:mod:`.sensitivity`       ``kind = "sensitivity"``: eq. (20)-(21) over the workspace
:mod:`.calibration`       ``kind = "calibration"``: structure calibration, eq. (22)-(29);
                          :mod:`.calibration_files` reads its files and words its checks
:mod:`.design`            ``kind = "design"``: least-cost tolerances for a target
:mod:`.metrics`           the metric rows several kinds report, the lookups over all rows
:mod:`.constraints`       the section fields' checks as data (``checked``, ``check_section``)
========================  ==========================================================

A kind owns its config section (dataclass, defaults, checks), its metric rows, its computation
(``run(spec, rng, observer)``), its iteration count, its MCAP topic, what its
recording draws of each record and its layout, its comparison metric, plots
and overlaid series. Outside this folder no code branches on a kind's name
(``tests/test_layout.py``); adding a kind is one module and a line of
:data:`.registry.KINDS` (``docs/kinds.md``).

May import :mod:`ucr3core`, :mod:`pipeline.tracking` and :mod:`pipeline.io`;
the config, the runner and the views ask it, through :mod:`.registry`.
"""

from .base import Kind, NullObserver, Plot, RunKind, RunOutput, section_of
from .registry import all_kinds, get, lookup, names, register, unregister

__all__ = ["Kind", "NullObserver", "Plot", "RunKind", "RunOutput", "all_kinds", "get", "lookup", "names", "register", "section_of", "unregister"]
