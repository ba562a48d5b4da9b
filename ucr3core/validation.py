"""Argument checks shared by the core's public functions: a bad argument gets a
``ValueError`` that names it, the expected and the received value."""


def check_choice(value, choices, name):
    """``value`` if it is one of ``choices``, else a ``ValueError`` naming the parameter ``name``."""
    if value not in choices:
        raise ValueError(f"The '{name}' parameter must be one of {tuple(choices)}; got {value!r}")
    return value
