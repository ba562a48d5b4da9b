"""Files at the boundary: atomic writes (:mod:`.files`), the JSON helper for
numpy values (:mod:`.jsonio`), units and the shape of a metric's row (:mod:`.units`),
measurement and geometry files (:mod:`.measurements`), the simulated example
measurement file (:mod:`.simulate`) and a calibrated geometry's provenance
(:mod:`.calibrate`). The checks of measurements and calibrating from them are the
calibration kind's.

May import :mod:`ucr3core` only; every other subpackage may import it.
"""
