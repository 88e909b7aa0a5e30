"""Disturbance models of :class:`~dmdctrl.KalmanFilter`: matrices, checks, noise levels.

The shapes of ``B_d`` and ``C_d`` per model (:func:`disturbance_matrices`),
the directions no steady input reaches (:func:`unreachable_directions`,
where the ``'combined'`` model puts its output offsets), the detectability
test with a message that names its cause (:func:`check_detectable`), and
the random walks' noise levels (:func:`random_walk_gain`,
:func:`residual_walk_std`, :func:`default_disturbance_std`).  Separate
from :mod:`dmdctrl.estimation` (which re-exports every name) so that the
filter itself stays one readable module.
"""

import numpy as np

#: Disturbance models accepted by :class:`KalmanFilter`.
DISTURBANCE_MODELS = (None, "input", "input_gain", "output", "combined")

#: The models whose first ``q`` disturbances are relative heater gains
#: ``theta`` (a time-varying filter; an MPC plans ``v = (1 + theta) u``).
GAIN_MODELS = ("input_gain", "combined")

#: Relative size of the smallest eigenvalue of ``C' W C`` below which the
#: valid rows of a measurement no longer determine the state.
_RANK_TOL = 1e-10


def _std_vector(value, size, name, allow_zero=False):
    """A positive scalar or ``(size,)`` standard deviation as a vector."""
    array = np.asarray(value, dtype=float) if not isinstance(value, bool) else None
    if array is not None and array.ndim == 0:
        array = np.full(size, float(array))
    if array is not None and array.size == size:
        array = array.ravel()
    if (array is None or array.shape != (size,) or not np.all(np.isfinite(array))
            or np.any(array < 0) or (not allow_zero and np.any(array == 0))):
        kind = "non-negative" if allow_zero else "positive"
        raise ValueError(f"{name} must be a {kind} finite scalar or {size} such "
                         f"numbers, got {value!r}")
    return array


def disturbance_matrices(A, B, disturbance):
    """``(B_d, C_d)`` of a disturbance model in the reduced coordinates.

    ``x+ = A x + B u + B_d d`` and the measured reduced state ``x + C_d d``
    (for the gain models the first ``q`` columns of ``B_d`` are ``B``, the
    value of ``B diag(u)`` at ``u = 1`` where detectability is checked).
    """
    r, q = B.shape
    if disturbance in ("input", "input_gain"):
        # 'input_gain': B diag(u), checked (and started) at u = 1.
        return B.copy(), np.zeros((r, q))
    if disturbance == "output":
        return np.zeros((r, r)), np.eye(r)
    if disturbance == "combined":
        # [theta; c; d_o]: gains (B diag(u)), heater offsets (B), output
        # offsets in the directions no steady input reaches (N).
        N = unreachable_directions(A, B)
        return (np.hstack([B, B, np.zeros((r, N.shape[1]))]),
                np.hstack([np.zeros((r, 2 * q)), N]))
    return np.zeros((r, 0)), np.zeros((r, 0))


def unreachable_directions(A, B, tol=1e-9):
    """Orthonormal basis of the reduced states no steady input reaches.

    The steady states of ``x+ = A x + B u`` are the range of ``G = (I -
    A)^-1 B``; the returned ``N`` (``r x (r - rank G)``) spans its
    orthogonal complement.  The ``'combined'`` disturbance model puts its
    output offsets there: heater gains explain the part of a disturbance
    inside the range of ``G``, the offsets the rest, and together they
    are ``r`` disturbances, as many as the measured coordinates, so the
    augmented model stays detectable (:func:`check_detectable`).

    Parameters
    ----------
    A : numpy.ndarray, shape (r, r)
        State matrix without an eigenvalue 1.
    B : numpy.ndarray, shape (r, q)
    tol : float, optional
        Singular values of ``G`` below ``tol`` times the largest count as
        zero (default 1e-9).

    Returns
    -------
    numpy.ndarray, shape (r, r - rank G)

    Examples
    --------
    One input reaching the first of two decoupled states:

    >>> import numpy as np
    >>> N = unreachable_directions(np.diag([0.5, 0.8]), np.array([[1.0], [0.0]]))
    >>> np.abs(N).round(12).tolist()
    [[0.0], [1.0]]
    """
    U, values, _ = np.linalg.svd(steady_state_map(A, B), full_matrices=True)
    rank = int(np.sum(values > tol * values.max(initial=0.0))) if values.size else 0
    return U[:, rank:]


def steady_state_map(A, B):
    """``G = (I - A)^-1 B``, the steady reduced state per unit input; a
    ``ValueError`` when ``A`` has an eigenvalue 1."""
    try:
        return np.linalg.solve(np.eye(A.shape[0]) - A, B)
    except np.linalg.LinAlgError:
        raise ValueError("disturbance: the model has an eigenvalue 1 (I - A is "
                         "singular), so its steady states are not defined; "
                         "'combined' needs a model without integrators") from None


def check_detectable(A, B_d, C_d, n_outputs, B=None):
    """Raise ``ValueError`` unless the disturbance model keeps ``[x; d]`` detectable.

    Pannocchia and Rawlings (2003): with ``(A, C)`` observable (here ``C``
    has full column rank), the augmented model is detectable iff ``n_d <= p``
    and ``rank [[I - A, -B_d], [I, C_d]] = r + n_d`` (in the reduced
    coordinates, where the output matrix is ``I``).  With the model's `B`
    given, the message says when the failure is ``B``'s rank (an input
    disturbance needs ``rank B = q``).
    """
    r, n_d = B_d.shape
    if n_d == 0:
        return
    if n_d > n_outputs:
        raise ValueError(f"disturbance: {n_d} disturbances cannot be detected "
                         f"from {n_outputs} outputs (n_d <= p is required)")
    test = np.block([[np.eye(r) - A, -B_d], [np.eye(r), C_d]])
    values = np.linalg.svd(test, compute_uv=False)
    # Relative to the largest singular value: directions 1e10 times weaker
    # than the rest are not detectable in floating point (the Riccati
    # equation would fail on them).
    tol = max(values.max(initial=0.0) * max(test.shape) * np.finfo(float).eps,
              _RANK_TOL * values.max(initial=0.0))
    rank = int(np.sum(values > tol))
    if rank < r + n_d:
        why = ("for 'input' B must have full column rank, for 'output' A must "
               "have no eigenvalue 1")
        if B is not None and B.shape[1] and np.any(B_d):
            # B's numerical rank on its own scale (and at least the test's).
            b_values = np.linalg.svd(B, compute_uv=False)
            b_tol = max(tol, _RANK_TOL * b_values.max(initial=0.0))
            rank_B = int(np.sum(b_values > b_tol))
            if rank_B < B.shape[1]:
                why = (f"B has numerical rank {rank_B} < q = {B.shape[1]} inputs "
                       f"(singular values {b_values.max():.1e} down to "
                       f"{b_values.min():.1e}): some "
                       "heaters act on the reduced state in nearly the same "
                       "directions, so their offsets cannot be told apart "
                       "(data with fewer input changes than heaters give such "
                       "a B); "
                       "identify from more (or richer) data, lower r only "
                       "if it keeps B's rank, or use disturbance='output'")
        raise ValueError(
            "disturbance: the augmented model is not detectable (rank "
            f"[[I - A, -B_d], [C, C_d]] = {rank} < n + n_d = {r + n_d}); {why}")


def random_walk_gain(walk_std, measurement_std):
    """Steady-state Kalman gain of a random walk seen through white noise.

    For ``rho+ = rho + w``, ``y = rho + v`` (``w``, ``v`` white with stds
    `walk_std`, `measurement_std`), elementwise: the a-priori variance
    solves ``P = P sigma^2 / (P + sigma^2) + w^2``, i.e. ``P = (w^2 +
    sqrt(w^4 + 4 w^2 sigma^2)) / 2``, and the gain is ``P / (P + sigma^2)``.

    Parameters
    ----------
    walk_std, measurement_std : array_like
        Non-negative stds (broadcast together).

    Returns
    -------
    numpy.ndarray
        Gains in [0, 1] (1 where ``sigma = 0``, 0 where ``w = 0``).

    Examples
    --------
    Equal to the scalar DARE's gain:

    >>> import numpy as np, scipy.linalg
    >>> P = scipy.linalg.solve_discrete_are([[1.0]], [[1.0]], [[0.02 ** 2]], [[0.1 ** 2]])
    >>> bool(np.isclose(random_walk_gain(0.02, 0.1), P[0, 0] / (P[0, 0] + 0.1 ** 2)))
    True
    """
    w2 = np.asarray(walk_std, dtype=float) ** 2
    s2 = np.asarray(measurement_std, dtype=float) ** 2
    P = 0.5 * (w2 + np.sqrt(w2 * w2 + 4.0 * w2 * s2))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(P + s2 > 0, P / np.where(P + s2 > 0, P + s2, 1.0), 1.0)


def residual_walk_std(accuracy, measurement_std):
    """The random-walk std whose steady filter has posterior std `accuracy`.

    The inverse of :func:`random_walk_gain` for ``residual_std``: the gain
    ``g = (a / sigma)^2`` gives the posterior std ``sigma sqrt(g) = a``, and
    ``w = g sigma / sqrt(1 - g)`` is the walk with that steady gain.  A
    fixed accuracy passes the same noise into an MPC's adapted bounds at
    every camera noise level (a noisier camera adapts more slowly).

    Parameters
    ----------
    accuracy : float or array_like
        Wanted posterior std ``a``, positive and below `measurement_std`.
    measurement_std : float or array_like
        Camera noise std ``sigma``.

    Returns
    -------
    numpy.ndarray or float

    Examples
    --------
    >>> import numpy as np
    >>> w = residual_walk_std(2.5e-3, 0.03)
    >>> bool(np.isclose(0.03 * np.sqrt(random_walk_gain(w, 0.03)), 2.5e-3))
    True
    """
    a = np.asarray(accuracy, dtype=float)
    sigma = np.asarray(measurement_std, dtype=float)
    if not (np.all(np.isfinite(a)) and np.all(a > 0) and np.all(a < sigma)):
        raise ValueError("accuracy must be positive, finite and below "
                         f"measurement_std ({measurement_std!r}), got {accuracy!r}")
    g = (a / sigma) ** 2
    return g * sigma / np.sqrt(1.0 - g)


def default_disturbance_std(disturbance, process_std, measurement_std,
                            n_inputs, n_disturbances):
    """The disturbance random walk's std when ``disturbance_std`` is None.

    ``'input'``, ``'input_gain'`` and ``'output'``: the mean
    `process_std` ``w`` (one number for all).  ``'combined'``: its gains
    ``theta`` do not walk (constant parameters with a prior,
    ``initial_disturbance_std``); its heater offsets walk with ``k_c w^2 / sigma``
    and its output offsets with ``k_o w^2 / sigma`` (``sigma`` the rms
    `measurement_std`, ``k_c = COMBINED_OFFSET_WALK``, ``k_o =
    COMBINED_OUTPUT_WALK``).  The ``1 / sigma`` keeps what a walk passes
    into the MPC fixed when the camera gets noisier (a random walk of step
    ``v`` seen through noise ``sigma`` has the posterior std about
    ``sqrt(v sigma)``): a noisy camera adapts more slowly instead of
    following its noise, the ``'output'`` model's failure under camera
    noise.  The constants were chosen on the reference plate's robustness
    study (:ref:`constraint-adaptation`), not per scenario.

    Parameters
    ----------
    disturbance : str or None
        The disturbance model.
    process_std, measurement_std : array_like
        The filter's stds (``(r,)`` and ``(p,)``).
    n_inputs, n_disturbances : int
        ``q`` and ``n_d``.

    Returns
    -------
    float or numpy.ndarray
        One std for all disturbances, or ``(n_d,)`` stds for 'combined'.

    Examples
    --------
    Two heaters, 3 states: gains, offsets, one output offset; a camera three
    times noisier makes the offsets walk three times slower:

    >>> default_disturbance_std("combined", [0.01] * 3, [0.01] * 5, 2, 5).tolist()
    [0.0, 0.0, 0.01, 0.01, 0.001]
    >>> default_disturbance_std("combined", [0.01] * 3, [0.03] * 5, 2, 5)[2:].round(5).tolist()
    [0.00333, 0.00333, 0.00033]
    """
    base = float(np.mean(process_std))
    if disturbance != "combined":
        return base
    sigma = float(np.sqrt(np.mean(np.asarray(measurement_std) ** 2)))
    ratio = base ** 2 / sigma
    return np.concatenate([
        np.zeros(n_inputs), np.full(n_inputs, COMBINED_OFFSET_WALK * ratio),
        np.full(n_disturbances - 2 * n_inputs, COMBINED_OUTPUT_WALK * ratio)])


#: Default prior std of the ``'combined'`` relative heater gains (heaters
#: within some 20-40 % of the model's).
INITIAL_GAIN_STD = 0.2

#: Default prior std of the ``'combined'`` heater offsets, in input units.
INITIAL_OFFSET_STD = 0.3

#: ``k_c`` of the ``'combined'`` heater offsets' walk (:func:`default_disturbance_std`).
COMBINED_OFFSET_WALK = 1.0

#: ``k_o`` of the ``'combined'`` output offsets' walk (:func:`default_disturbance_std`).
COMBINED_OUTPUT_WALK = 0.1
