from collections.abc import Callable

"""Per-iteration records of iterative computations (calibration steps, Monte
Carlo batches): a list that can also hand each record to an observer as it is
made, so that a caller (the pipeline's loggers) can write it out while the
computation runs. The core itself never writes anything."""


class History(list):
    """A list of iteration records; ``callback(record)`` is called on each append.

    Keys starting with ``_`` are private to the algorithm and not passed on.
    """

    def __init__(self, callback: Callable[[dict], None] | None = None) -> None:
        super().__init__()
        if callback is not None and not callable(callback):
            raise ValueError(f"The 'callback' argument must be callable or None; got {callback!r}")
        self._callback = callback

    def append(self, record: dict) -> None:
        super().append(record)
        if self._callback is not None:
            self._callback({k: v for k, v in record.items() if not k.startswith("_")})
