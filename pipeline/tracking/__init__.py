"""What a run leaves behind, and reading it back: the layout of the logs root
and the results tables (:mod:`.store`), the SQLite catalog (:mod:`.catalog`),
the per-iteration logger (:mod:`.logger`) and its sinks (:mod:`.sink`,
:mod:`.mcap_sink`, :mod:`.rerun_sink`), a recording's layout (:mod:`.blueprints`), the
comparison recording (:mod:`.rerun_merge`), reading recordings back (:mod:`.rrd`), what a recording shows at the end of a run (:mod:`.view`), the
Foxglove protobuf messages of the manipulator in metres (:mod:`.foxglove`),
live streaming to a viewer (:mod:`.live`), the core's fingerprint
(:mod:`.fingerprint`) and the MLflow export (:mod:`.mlflow_export`).

May import :mod:`ucr3core` (names and quaternions only) and :mod:`pipeline.io`;
it knows nothing of configs beyond the run spec it is handed, and nothing of
kinds beyond the kind object it is handed (its topic, what it draws, its layout).
"""
