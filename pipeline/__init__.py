"""pipeline: the edge of ucr3 — experiment configs in, tracked runs out.

The numerics live in :mod:`ucr3core`; this package calls them and does no
numerics of its own, with one exception: :mod:`pipeline.paper.compute`, to
check the paper's printed numbers, fits what its Table 2 implies (scipy's
least squares) and finds the tilt where the workspace meets a singularity
(scipy's brentq): arithmetic about the paper's text, kept beside the report
that prints it. Each subpackage owns one role and may import only the ones below it that
``tests/test_layout.py`` allows (``ALLOWED``: views and execution do not import each other):

==========================  ===========================================================
:mod:`pipeline.cli`         the ``ucr3`` command: argparse, one call each, printing
:mod:`pipeline.paper`       ``ucr3 paper``: the paper's numbers, claims and report (views, io)
:mod:`pipeline.views`       read-only views of the logs root: status, show, table,
                            replay, compare, figures (kinds, tracking, io)
:mod:`pipeline.execution`   the campaign runner and resume, one run in a worker,
                            progress, launchers, ``ucr3 calibrate`` (config, kinds, tracking, io)
:mod:`pipeline.config`      experiment files into typed, frozen objects (kinds, io)
:mod:`pipeline.kinds`       one module per run kind: its section and the constraints of its
                            fields, computation, metric rows, recording and comparison; the
                            registry (tracking, io)
:mod:`pipeline.tracking`    the run store and its layout, the catalog, the MCAP and
                            rerun sinks, the Foxglove messages (io)
:mod:`pipeline.io`          atomic files, JSON, units, measurement and geometry files
:mod:`pipeline.options`     the launcher backends (imports nothing of the pipeline)
==========================  ===========================================================
"""

import ucr3core  # noqa: F401  first, before numpy: its defaults for how idle OpenMP and OpenBLAS threads wait
