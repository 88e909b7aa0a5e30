"""Argument checks shared by every stage (a leaf module: imports nothing of dmdctrl)."""

import numbers


def integer_argument(value, name, minimum=1, why=""):
    """Return ``int(value)``; raise ``ValueError`` naming `name` otherwise.

    Booleans are refused although they are integers: ``steps=True`` is a
    mistake, not one step.
    """
    if (isinstance(value, bool) or not isinstance(value, numbers.Integral)
            or value < minimum):
        expected = "a positive integer" if minimum == 1 else f"an integer >= {minimum}"
        raise ValueError(f"{name} must be {expected}{why}, got {value!r}")
    return int(value)


# --- mpc ---
# (imported here, not at the top, so that the areas append without conflicts)
import numpy as np  # noqa: E402


def real_scalar(value, name, allow_inf=False):
    """Return ``float(value)`` for a real (finite unless `allow_inf`) number.

    Booleans and NaN are refused; the ``ValueError`` names `name`.
    """
    if (isinstance(value, bool) or not isinstance(value, numbers.Real)
            or np.isnan(value) or (not allow_inf and not np.isfinite(value))):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    return float(value)


def bound_vector(value, size, name, default):
    """A scalar or per-element bound as a new ``(size,)`` float array.

    None means `default` everywhere (e.g. ``-inf`` for no lower bound);
    ``inf`` entries are kept, NaN and booleans are refused.
    """
    if value is None:
        return np.full(size, default)
    array = np.asarray(value, dtype=float) if not isinstance(value, bool) else None
    if array is None or np.any(np.isnan(array)):
        raise ValueError(f"{name} must be a real scalar or a ({size},) array, "
                         f"got {value!r}")
    if array.ndim == 0:
        return np.full(size, float(array))
    if array.shape != (size,):
        raise ValueError(f"{name} must be a scalar or a ({size},) array, got "
                         f"shape {array.shape}")
    return array.copy()
