"""Read-only views of the logs root: ``ucr3 status``, ``show`` and ``table``
(:mod:`.queries`), ``ucr3 replay`` (:mod:`.replay`), ``ucr3 compare``
(:mod:`.compare`, its paired differences :mod:`.paired` and its helper process
:mod:`.drawer`) and the figure helpers (:mod:`.figures`).

May import :mod:`ucr3core`, :mod:`pipeline.kinds` (each kind's metrics, plots
and topic, asked by name), :mod:`pipeline.tracking` and :mod:`pipeline.io`;
never writes into a run folder.
"""

#: Output formats of ``ucr3 table`` (the first is the default).
TABLE_FORMATS = ("text", "csv", "markdown")
