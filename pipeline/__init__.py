"""pipeline: the edge of ucr3 — configs in, runs out (experiment configs, runner,
logging sinks, the ``ucr3`` command). The numerics live in :mod:`ucr3core`."""
