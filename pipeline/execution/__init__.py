"""Running campaigns: the runner (resume, the campaign loop, :mod:`.runner`),
one run in a worker and its watchdog (:mod:`.worker`), the progress inside
runs and the campaign's progress bar (:mod:`.progress`), the launchers that spread runs over workers (loky,
Dask, sequential: :mod:`.launchers`), the states a run can be in and what
``--rerun`` redoes (:mod:`.states`), ``ucr3 verify`` (:mod:`.verify`) and
``ucr3 calibrate`` as a one-run campaign (:mod:`.calibrate`). The work of each
kind of run is its kind's (:mod:`pipeline.kinds`).

May import :mod:`ucr3core`, :mod:`pipeline.config`, :mod:`pipeline.kinds`,
:mod:`pipeline.tracking` and :mod:`pipeline.io`. Kept free of imports here, so that the config can read
the launcher names without loading the runner.
"""
