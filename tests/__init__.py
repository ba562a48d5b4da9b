import ucr3core  # noqa: F401  before numpy (conftest's first import): its defaults for how idle OpenMP and OpenBLAS threads wait
