"""The reproduction of the paper (``ucr3 paper``).

Owns the numbers recomputed from the paper's model (:mod:`.compute`), the
checks of its claims, each a predicate over its evidence (:mod:`.claims`),
and the report: CSV tables, PNG figures and ``paper-reproduction.md``, whose
prose is a template that receives only computed values (:mod:`.report`).
It may import :mod:`ucr3core`, :mod:`pipeline.io` and the figure helpers of
:mod:`pipeline.views`; nothing in the pipeline imports it but the CLI.
"""

from .compute import eq9_as_printed, reproduce, table2
from .report import run_paper

__all__ = ["eq9_as_printed", "reproduce", "run_paper", "table2"]
