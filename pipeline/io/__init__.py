"""Files at the boundary: atomic writes (:mod:`.files`), the JSON helper for
numpy values (:mod:`.jsonio`), measurement and geometry files
(:mod:`.measurements`) and ``ucr3 calibrate`` from a file (:mod:`.calibrate`).

May import :mod:`ucr3core` only; every other subpackage may import it.
"""
