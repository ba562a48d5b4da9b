"""pipeline: the edge of ucr3 — experiment configs in, tracked runs out.

The numerics live in :mod:`ucr3core`; this package calls them and does no
numerics of its own, with one exception: :mod:`pipeline.paper.compute`, to
check the paper's printed numbers, fits what its Table 2 implies (scipy's
least squares) and finds the tilt where the workspace meets a singularity
(scipy's brentq): arithmetic about the paper's text, kept beside the report
that prints it. Each subpackage owns one role and may import only those below it:

========================  ===========================================================
:mod:`pipeline.cli`       the ``ucr3`` command: argparse, one call each, printing
:mod:`pipeline.paper`     ``ucr3 paper``: the paper's numbers, claims and report
:mod:`pipeline.views`     read-only views of the logs root: status, show, table,
                          replay, compare, figures
:mod:`pipeline.execution` the campaign runner and resume, one run in a worker,
                          progress, launchers
:mod:`pipeline.tracking`  the run store and its layout, the catalog, the MCAP and
                          rerun sinks, the Foxglove messages
:mod:`pipeline.config`    experiment files into typed, frozen objects
:mod:`pipeline.kinds`     one module per run kind: its section, computation,
                          recording and comparison; the registry
:mod:`pipeline.io`        atomic files, JSON, measurement and geometry files,
                          ``ucr3 calibrate``
========================  ===========================================================
"""

import ucr3core  # noqa: F401  first, before numpy: its defaults for how idle OpenMP and OpenBLAS threads wait
