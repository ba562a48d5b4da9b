"""Files at the boundary: atomic writes (:mod:`.files`), the JSON helper for
numpy values (:mod:`.jsonio`), the unit of every metric (:mod:`.units`),
measurement and geometry files (:mod:`.measurements`), the simulated example
measurement file (:mod:`.simulate`) and ``ucr3 calibrate`` from a file
(:mod:`.calibrate`).

May import :mod:`ucr3core` only; every other subpackage may import it.
"""
