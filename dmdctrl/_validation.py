"""Argument checks shared by every stage (a leaf module: imports nothing of dmdctrl)."""

import numbers

import numpy as np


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


#: Relative tolerance ``max|A - A'| <= SYMMETRY_TOL max|A|`` under which a
#: state matrix counts as symmetric (and its eigenbasis as orthogonal).
SYMMETRY_TOL = 1e-10

#: What makes an object a reduced (DMD) model: ``x ~ basis z``, ``z+ = A z + B u``.
DMD_MODEL_ATTRIBUTES = ("A", "B", "basis")


def is_dmd_model(obj):
    """Whether `obj` offers the attributes of a DMD model (such as DMDcModel)."""
    return all(hasattr(obj, name) for name in DMD_MODEL_ATTRIBUTES)


def relative_asymmetry(matrix):
    """``max|A - A'| / max|A|`` of a dense or sparse square matrix (0 for A = 0)."""
    if matrix.shape[0] == 0:
        return 0.0
    difference = abs(matrix - matrix.T).max()
    scale = abs(matrix).max()
    return float(difference / scale) if scale > 0 else 0.0


def is_symmetric(matrix, tol=SYMMETRY_TOL):
    """Whether a dense or sparse square matrix is symmetric to relative `tol`."""
    return relative_asymmetry(matrix) <= tol


def check_symmetric(matrix, name, tol=SYMMETRY_TOL):
    """Raise ``ValueError`` naming `name` unless `matrix` is symmetric to `tol`."""
    asymmetry = relative_asymmetry(matrix)
    if not asymmetry <= tol:
        raise ValueError(f"{name}: A is not symmetric (relative asymmetry "
                         f"{asymmetry:.2e} > symmetry_tol = {tol:g})")


def real_scalar(value, name, allow_inf=False):
    """Return ``float(value)`` for a real (finite unless `allow_inf`) number.

    Booleans and NaN are refused; the ``ValueError`` names `name`.
    """
    if (isinstance(value, bool) or not isinstance(value, numbers.Real)
            or np.isnan(value) or (not allow_inf and not np.isfinite(value))):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    return float(value)


def nonnegative_or_none(value, name):
    """None, or ``float(value)`` for a finite real ``value >= 0``.

    Booleans, NaN and infinities are refused; the ``ValueError`` names
    `name`.
    """
    if value is None:
        return None
    if (isinstance(value, bool) or not isinstance(value, numbers.Real)
            or not np.isfinite(value) or value < 0):
        raise ValueError(f"{name} must be None or a non-negative finite "
                         f"number, got {value!r}")
    return float(value)


def bound_vector(value, size, name, default, flatten=False):
    """A scalar or per-element bound as a new ``(size,)`` float array.

    None means `default` everywhere (e.g. ``-inf`` for no lower bound);
    ``inf`` entries are kept, NaN and booleans are refused.  With `flatten`,
    any array of `size` entries is accepted (e.g. an image of pixel bounds).
    """
    if value is None:
        return np.full(size, default)
    array = real_array(value, name) if not isinstance(value, bool) else None
    if array is None or np.any(np.isnan(array)):
        raise ValueError(f"{name} must be a real scalar or a ({size},) array, "
                         f"got {value!r}")
    if array.ndim == 0:
        return np.full(size, float(array))
    if flatten:
        array = array.ravel()
    if array.shape != (size,):
        raise ValueError(f"{name} must be a scalar or a ({size},) array, got "
                         f"shape {array.shape}")
    return array.copy()


def check_real(array, name):
    """Raise ``ValueError`` naming `name` if `array` holds complex numbers.

    The one check behind every real-valued argument: ``np.asarray(z,
    dtype=float)`` would drop the imaginary part with only a ComplexWarning.
    """
    complex_objects = array.dtype == object and any(
        isinstance(item, complex) or np.iscomplexobj(item) for item in array.flat)
    if np.iscomplexobj(array) or complex_objects:
        raise ValueError(f"{name} must be real, got complex data (dtype "
                         f"{array.dtype})")


def real_array(value, name, finite=False):
    """`value` as a float array; complex, non-numeric (or, with `finite`,
    NaN/inf) data raise ``ValueError`` naming `name`.

    Object arrays of real numbers are converted (a float array results, so
    nothing downstream needs pickle); strings are refused.
    """
    try:
        array = np.asarray(value)
    except (TypeError, ValueError):     # ragged nesting
        raise ValueError(f"{name} must be a real numeric array, got "
                         f"{value!r}") from None
    check_real(array, name)
    if array.dtype.kind not in "biufO":
        raise ValueError(f"{name} must be a real numeric array, got dtype "
                         f"{array.dtype}")
    try:
        array = array.astype(float, copy=False)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real numeric array, got entries "
                         "that are not numbers") from None
    if finite and not np.all(np.isfinite(array)):
        raise ValueError(f"{name} contains NaN or inf values")
    return array


def bound_pair(lower, upper, names):
    """Check a pair of bound vectors: no lower bound at ``+inf``, no upper
    bound at ``-inf`` (nothing satisfies them; before, they ended in an
    unclear solver failure or read as "no bound"), lower <= upper.

    `names` are the two argument names, e.g. ``("u_min", "u_max")``.
    """
    for values, name, bad in ((lower, names[0], np.inf), (upper, names[1], -np.inf)):
        if np.any(values == bad):
            raise ValueError(f"{name} must not be {bad} (no value satisfies "
                             f"it); use {-bad} or None for no bound")
    if np.any(lower > upper):
        raise ValueError(f"{names[0]} must not exceed {names[1]}")


def magnitude_within(values, scale, name, factor=1e6):
    """Refuse `values` larger than `factor` times `scale` in magnitude.

    The MPC solves to tolerances of about 1e-9 of its bounds' scale; a
    measurement a million times larger (a wrong unit, an overflowed sensor)
    cannot be solved meaningfully and once ran for a minute before failing.
    """
    largest = float(np.max(np.abs(values), initial=0.0))
    if largest > factor * scale:
        raise ValueError(f"{name} has magnitude {largest:.3g}, beyond "
                         f"{factor:.0e} times the scale of the bounds and "
                         f"reference ({scale:.3g}); check its units")


_EDGES = ("top", "bottom", "left", "right")


def boundary_values(value):
    """HeatPlant2D's `boundary`: a scalar, a (top, bottom, left, right)
    tuple or a dict -> 4 floats."""
    if isinstance(value, dict):
        unknown = set(value) - set(_EDGES)
        if unknown:
            raise ValueError(f"boundary keys must be among {_EDGES}, got "
                             f"{sorted(map(str, unknown))}")
        value = tuple(value.get(edge, 0.0) for edge in _EDGES)
    elif np.ndim(value) == 0:
        value = (value,) * 4
    elif np.ndim(value) != 1 or len(value) != 4:
        raise ValueError("boundary must be a number, a (top, bottom, left, "
                         f"right) 4-tuple or a dict, got {value!r}")
    values = []
    for edge, v in zip(_EDGES, value):
        if (isinstance(v, bool) or not isinstance(v, numbers.Real)
                or not np.isfinite(v)):
            raise ValueError(f"boundary ({edge}) must be a finite real number,"
                             f" got {v!r}")
        values.append(float(v))
    return tuple(values)


def source_field(value, grid_shape, interior_shape):
    """HeatPlant2D's `source`: None, a scalar or a field -> None or an
    interior-shaped array."""
    if value is None:
        return None
    field = np.asarray(value)
    if field.dtype == object or np.iscomplexobj(field) or not (
            np.issubdtype(field.dtype, np.number)):
        raise ValueError(f"source must be a real number or array, got "
                         f"{value!r}")
    field = field.astype(float)
    if not np.all(np.isfinite(field)):
        raise ValueError("source contains NaN or inf")
    if field.ndim == 0:
        return np.full(interior_shape, float(field))
    if field.shape == tuple(grid_shape):
        inner = np.zeros(field.shape, bool)
        inner[1:-1, 1:-1] = True
        if np.any(field[~inner] != 0.0):
            raise ValueError("source as a full-grid field must be 0 on the "
                             "boundary (boundary nodes are not simulated)")
        return field[1:-1, 1:-1].copy()
    if field.shape == tuple(interior_shape):
        return field.copy()
    raise ValueError(f"source must be a number or a field of shape "
                     f"interior_shape {interior_shape} or grid_shape "
                     f"{grid_shape}, got shape {field.shape}")


def positive_float(value, name):
    if (isinstance(value, bool) or not isinstance(value, numbers.Real)
            or not np.isfinite(value) or value <= 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return float(value)


def as_pair(value, name, kind):
    """Return ``(rows, cols)`` from a scalar or a pair."""
    try:
        value = value if np.ndim(value) == 0 else tuple(value)
    except (TypeError, ValueError):
        value = None
    if not isinstance(value, tuple):
        return kind(value, name), kind(value, name)
    if len(value) != 2:
        raise ValueError(f"{name} must be a scalar or a (rows, cols) pair, "
                         f"got {value!r}")
    return kind(value[0], f"{name}[0]"), kind(value[1], f"{name}[1]")


def grid_size(value, name):
    return integer_argument(value, name, minimum=3, why=(
        " (two boundary nodes and at least one interior node)"))


def window_slice(value, size, name):
    """Normalise one axis of the camera window to a ``slice`` with step 1."""
    if isinstance(value, slice):
        if value.step not in (None, 1):
            raise ValueError(f"{name} must have step 1, got {value!r}")
        start, stop = value.start, value.stop
        start = 0 if start is None else start
        stop = size if stop is None else stop
    else:
        try:
            start, stop = value
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a slice or a (start, stop) pair, "
                             f"got {value!r}") from None
    for bound in (start, stop):
        if isinstance(bound, bool) or not isinstance(bound, numbers.Integral):
            raise ValueError(f"{name} bounds must be integers, got {value!r}")
    start, stop = int(start), int(stop)
    if not 0 <= start < stop <= size:
        raise ValueError(f"{name} must satisfy 0 <= start < stop <= {size}, "
                         f"got ({start}, {stop})")
    return slice(start, stop)


# --- iosys ---
def signal_names(value, count, name, prefix, shape=None):
    """Signal names, python-control style, or None for python-control's own.

    `value` None: None when `shape` is None (python-control then names them
    ``prefix[i]``), else ``prefix[row,col]`` over the image `shape`; a
    string without brackets: that prefix; a list of `count` distinct
    strings: those names.  Anything else raises naming `name`.
    """
    if value is None:
        if shape is None:
            return None
        value = prefix
    if isinstance(value, str):
        if not value or "[" in value or "]" in value:
            raise ValueError(f"{name} as a string must be a non-empty prefix "
                             f"without brackets (e.g. 'u'), got {value!r}")
        if shape is not None and shape[0] * shape[1] == count:
            return tuple(f"{value}[{row},{col}]" for row in range(shape[0])
                         for col in range(shape[1]))
        return tuple(f"{value}[{i}]" for i in range(count))
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)) or not all(
            isinstance(entry, str) and entry for entry in value):
        raise TypeError(f"{name} must be None, a prefix string or a list of "
                        f"{count} names, got {value!r}")
    if len(value) != count:
        raise ValueError(f"{name} must have {count} names (one per signal), "
                         f"got {len(value)}")
    if len(set(value)) != len(value):
        raise ValueError(f"{name} must be distinct names, got {value!r}")
    return tuple(value)


def system_name(value, name="name"):
    """None or a non-empty string."""
    if value is not None and (not isinstance(value, str) or not value):
        raise TypeError(f"{name} must be None or a non-empty string, got "
                        f"{value!r}")
    return value
