"""Input checks shared by the modules: every bad input gets a ``ValueError`` that names it."""

import numpy as np


def finite_rows(values, width: int, name: str) -> np.ndarray:
    """``values`` as a float array of shape ``(width,)`` or ``(N, width)``, all finite; ``ValueError`` otherwise."""
    values = np.asarray(values, dtype=float)
    if values.ndim not in (1, 2) or values.shape[-1] != width:
        raise ValueError(f"{name} must have shape ({width},) or (N, {width}), got {values.shape}")
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{name} contains NaN or inf")
    return values
