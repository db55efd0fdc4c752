"""Sizes in MB that users set through environment variables, read with an error that names the variable."""

import math
import os


def megabytes_from_env(variable: str, default_mb: float, expected: str) -> float:
    """``variable``'s value, a number of MB >= 0 (``default_mb`` when unset); ``expected`` says in the error what
    the value should be."""
    value = os.environ.get(variable)
    if value is None:
        return default_mb
    try:
        megabytes = float(value)
    except ValueError:
        megabytes = -1.0
    if not (megabytes >= 0 and math.isfinite(megabytes)):  # also rejects nan
        raise ValueError(f"{variable}={value!r}: expected {expected}.")
    return megabytes
