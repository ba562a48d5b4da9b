"""Running campaigns: the runner (resume, the campaign loop, one run in a
worker, :mod:`.runner`), the launchers that spread runs over workers (loky,
Dask, sequential: :mod:`.launchers`) and the work of each kind of run
(:mod:`.kinds`).

May import :mod:`ucr3core`, :mod:`pipeline.config`, :mod:`pipeline.tracking`
and :mod:`pipeline.io`. Kept free of imports here, so that the config can read
the launcher names without loading the runner.
"""
