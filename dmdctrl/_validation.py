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


# --- analysis ---
#: Relative tolerance ``max|A - A'| <= SYMMETRY_TOL max|A|`` under which a
#: state matrix counts as symmetric (and its eigenbasis as orthogonal).
SYMMETRY_TOL = 1e-10

#: What makes an object a reduced (DMD) model: ``x ~ basis z``, ``z+ = A z + B u``.
DMD_MODEL_ATTRIBUTES = ("A", "B", "basis", "ss")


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
