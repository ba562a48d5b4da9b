"""pipeline: the edge of ucr3 — experiment configs in, tracked runs out.

The numerics live in :mod:`ucr3core`; this package never does maths of its
own. Each subpackage owns one role and may import only those below it:

========================  ===========================================================
:mod:`pipeline.cli`       the ``ucr3`` command: argparse, one call each, printing
:mod:`pipeline.paper`     ``ucr3 paper``: the paper's numbers, claims and report
:mod:`pipeline.views`     read-only views of the logs root: status, show, table,
                          replay, compare, figures
:mod:`pipeline.execution` the campaign runner and resume, launchers, the run kinds
:mod:`pipeline.tracking`  the run store and its layout, the catalog, the MCAP and
                          rerun sinks, the Foxglove messages
:mod:`pipeline.config`    experiment files into typed, frozen objects
:mod:`pipeline.io`        atomic files, JSON, measurement and geometry files,
                          ``ucr3 calibrate``
========================  ===========================================================
"""
