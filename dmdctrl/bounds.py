"""The DMD prediction-error bound of the paper (Section 2), computable.

For a true stable system ``x+ = A x + B u`` on the same state space as the
snapshots and a projected-DMDc model ``(A~, B~, U_r)`` fitted on them,
the prediction error ``e_k = x_k - U_r x~_k`` obeys (Theorem 2, ``j = k - m``
steps after the start ``m``)::

    ||e_k|| <= M rho^j ||e_m|| + M j rho^(j-1) (M_s + M_r) ||x_m||
             + M (eps_s + eps_r) sum_{i=0}^{j-1} rho^(j-1-i) ||u_(m+i)||
             + M (M_s + M_r) sum_{i=0}^{j-2} (i+1) rho^i ||B u_(k-2-i)||

with ``rho = rho_bar`` and the constants (all operator 2-norms)

- ``M    = sup_{k>=0} ||Phi Lambda^k Phi_lf^-1|| / rho_bar^k``
  ``= sup_k ||A~^k|| / rho_bar^k``, since ``Phi Lambda^k Phi_lf^-1 =
  U_r A~^k U_r'`` and ``U_r`` has orthonormal columns (``k = 0`` gives 1:
  the ``k = 0`` term of the error recursion is the identity);
- ``M_s  = sup_{i>=0} ||(A - A_hat) A^i|| / rho_bar^i``;
- ``M_r  = sup_{i>=0} ||(A_hat - Phi Lambda Phi_lf^-1) A^i|| / rho_bar^i``;
- ``eps_s = ||B - B_hat||`` and ``eps_r = ||(I - U_r U_r') B_hat||``;

where ``A_hat = Y V_s S_s^-1 U_1s'`` and ``B_hat = Y V_s S_s^-1 U_2s'`` are
the full-order DMDc estimates (rank ``s``, kept factored) and
``rho_bar`` lies in ``(max(rho(A), rho(A~)), 1)`` (the paper states
``(rho(A), 1)``; ``M`` is finite only if also ``rho_bar > rho(A~)``).

The suprema are exact, not truncated: if ``p`` is the first power with
``||A^p|| <= rho_bar^p`` (it exists because ``rho(A) < rho_bar``), then by
submultiplicativity ``||T A^(a p + b)|| / rho_bar^(a p + b) <= ||T A^b|| /
rho_bar^b`` for every ``T``, so the supremum over all ``i`` is the maximum
over ``i < p``.  For a symmetric (normal) ``A`` such as the heated plate
``p = 1``: ``M_s = ||A - A_hat||`` and ``M_r = ||A_hat - U_r A~ U_r'||``.  The
same argument with ``A~`` gives ``M``.  The only knob is `max_power`, the
largest power tried before giving up with an error.

What is approximate, and how:

- Operator 2-norms of ``n x n`` operators are exact (dense SVD of the
  operator applied to the identity) up to `dense_limit` columns, and ARPACK
  (``svds``, tolerance 1e-12, fixed start vector) above; ``A_hat`` is only
  ever applied through its factors.  Norms involving ``A_hat - U_r A~ U_r'``
  (rank ``<= s + r``) are exact from two thin QR factorisations.
- ``rho(A)`` is exact for a system with a modal form such as a plate (closed
  form) and a dense matrix (``eigvals``), ARPACK (``eigs``) for sparse
  matrices and LinearOperators.
- ``A_hat``, ``B_hat`` are rebuilt from `X`, `U` with an exact SVD of
  ``Omega`` truncated at ``model.s``; a model fitted with the randomized SVD
  agrees with it to that SVD's accuracy, checked by ``U_r' A_hat U_r =
  model.A`` to `consistency_tol`.
- Default ``rho_bar = rho_max + rho_bar_margin (1 - rho_max)`` with
  ``rho_max = max(rho(A), rho(A~))`` (margin 0.25): any value in the open
  interval is valid; smaller values decay faster but make ``M`` (and the
  powers needed) larger for a non-normal ``A~``.
- ``||e_m||`` defaults to ``||(I - U_r U_r') x_m||``, the error of starting
  the model from the projection of the true state.
"""

from dataclasses import dataclass, field
from functools import partial

import numpy as np
import scipy.signal

from ._linalg import low_rank_norm, operator_norm
from .dmd import dmdc_factors
from .systems import LinearSystemView, as_linear_system

__all__ = ["ErrorBoundTerms", "error_bound_terms"]

#: Operators with at most this many columns get their 2-norm from a dense SVD
#: of the operator applied to the identity; larger ones use ARPACK (svds).
DENSE_NORM_LIMIT = 800


def _true_system(A, B):
    """The true system as a view whose outputs are its states."""
    system = as_linear_system(A, B=B, name="A")
    if not system.outputs_are_states:
        raise ValueError(
            f"A: the outputs must be the states for the bound ({system.n_outputs}"
            f" outputs of {system.n_states} states; a camera window of a larger "
            "plant is not a closed LTI system)")
    return system


def _power_supremum(term_norm, power_norm, rho_bar, max_power, name):
    """``sup_{i>=0} term_norm(i) / rho_bar^i`` made exact by submultiplicativity.

    `power_norm(l)` is ``||A^l||``.  With ``p`` the first ``l >= 1`` such that
    ``||A^l|| <= rho_bar^l``, the supremum is the maximum over ``i < p``.
    Returns ``(supremum, p)``.
    """
    values = [term_norm(0)]
    for power in range(1, max_power + 1):
        if power_norm(power) <= rho_bar ** power:
            return max(values), power
        values.append(term_norm(power) / rho_bar ** power)
    raise ValueError(
        f"{name}: ||A^l|| > rho_bar^l for every l <= max_power = {max_power};"
        " raise max_power or choose rho_bar closer to 1")


def _apply_power(apply, x, power):
    for _ in range(power):
        x = apply(x)
    return x


class _PowerNorms:
    """``||A^l||`` for ``l = 1, 2, ...``, each computed once.

    Exact for a symmetric ``A`` (``rho^l``), from dense powers for a small
    dense ``A``, else the operator norm of ``l`` products.
    """

    def __init__(self, system, dense_limit):
        self.system, self.dense_limit = system, dense_limit
        self.norms, self.powers = {}, None
        if not system.symmetric and isinstance(system.state_matrix, np.ndarray):
            self.powers = [np.eye(system.n_states)]

    def __call__(self, power):
        if power not in self.norms:
            self.norms[power] = self._norm(power)
        return self.norms[power]

    def _norm(self, power):
        system = self.system
        if system.symmetric:
            return system.spectral_radius ** power
        if self.powers is not None:
            while len(self.powers) <= power:
                self.powers.append(self.powers[-1] @ system.state_matrix)
            return float(np.linalg.norm(self.powers[power], 2))
        n = system.n_states
        return operator_norm(partial(_apply_power, system.apply_A, power=power),
                             partial(_apply_power, system.apply_At, power=power),
                             (n, n), self.dense_limit)


def _state_error_forward(v, system, factors, power):
    """``(A - G U1') A^i v``, with products only."""
    v = _apply_power(system.apply_A, v, power)
    return system.apply_A(v) - factors.G @ (factors.U1.T @ v)


def _state_error_adjoint(w, system, factors, power):
    """``A'^i (A' - U1 G') w``."""
    return _apply_power(system.apply_At,
                        system.apply_At(w) - factors.U1 @ (factors.G.T @ w), power)


def _state_error_norm(power, system, factors, dense_limit):
    n = system.n_states
    return operator_norm(
        partial(_state_error_forward, system=system, factors=factors, power=power),
        partial(_state_error_adjoint, system=system, factors=factors, power=power),
        (n, n), dense_limit)


def _projection_error_norm(power, system, left, right):
    """``||(A_hat - U_r A~ U_r') A^i||`` from the rank-(s + r) factors."""
    return low_rank_norm(left, _apply_power(system.apply_At, right, power))


def _reduced_power_norm(power, reduced):
    return float(np.linalg.norm(np.linalg.matrix_power(reduced, power), 2))


@dataclass(eq=False)
class ErrorBoundTerms:
    """The constants of Theorem 2 and the bound they give.

    Built by :func:`error_bound_terms`.

    Attributes
    ----------
    spectral_radius : float
        ``rho(A)`` of the true system.
    model_spectral_radius : float
        ``rho(A~)`` of the DMD model.
    rho_bar : float
        The decay rate used, in ``(max(rho(A), rho(A~)), 1)``.
    M : float
        ``sup_k ||Phi Lambda^k Phi_lf^-1|| / rho_bar^k`` (``>= 1``).
    M_s : float
        ``M_{s,m} = sup_i ||(A - A_hat) A^i|| / rho_bar^i``.
    M_r : float
        ``M_{r,m} = sup_i ||(A_hat - Phi Lambda Phi_lf^-1) A^i|| / rho_bar^i``.
    eps_B_s : float
        ``||B - B_hat||``.
    eps_B_r : float
        ``||(I - U_r U_r') B_hat||``.
    input_matrix_norm : float
        ``||B||``.
    r, s, m : int
        Model order, ``Omega`` truncation rank and number of snapshot pairs.
    powers_checked : dict
        For ``'M'``, ``'M_s'``, ``'M_r'``: the power ``p`` at which the
        supremum became exact (see the module docstring).

    Examples
    --------
    A rank-2 model of a 3-state system: ``rho(A) = 0.9`` is the largest,
    so the default decay rate is ``0.9 + 0.25 (1 - 0.9) = 0.925``:

    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> from dmdctrl.bounds import error_bound_terms
    >>> rng = np.random.default_rng(0)
    >>> A, B = np.diag([0.9, 0.5, 0.2]), rng.standard_normal((3, 1))
    >>> U = rng.standard_normal((1, 40))
    >>> X = np.zeros((3, 41))
    >>> for k in range(40):
    ...     X[:, k + 1] = A @ X[:, k] + B @ U[:, k]
    >>> terms = error_bound_terms(A, B, dc.fit_dmdc(X, U, r=2, s=3), X, U)
    >>> terms.spectral_radius, round(terms.rho_bar, 12), (terms.r, terms.s, terms.m)
    (0.9, 0.925, (2, 3, 40))

    The bound holds along a new prediction from the last snapshot:

    >>> u = rng.standard_normal((1, 10))
    >>> actual = terms.prediction_error(X[:, -1], u)
    >>> bool(np.all(actual <= terms.bound_curve(X[:, -1], u) + 1e-12))
    True
    """

    spectral_radius: float
    model_spectral_radius: float
    rho_bar: float
    M: float
    M_s: float
    M_r: float
    eps_B_s: float
    eps_B_r: float
    input_matrix_norm: float
    r: int
    s: int
    m: int
    powers_checked: dict
    # What bound_curve and prediction_error need: views that pickle, kept
    # out of the repr so that it shows the numbers.
    _system: LinearSystemView = field(default=None, repr=False)
    _model: object = field(default=None, repr=False)

    def summary(self):
        """The constants as a few lines of text.

        Returns
        -------
        str
            Four lines: the ranks, the spectral radii and ``rho_bar``, the
            constants ``M``, ``M_s``, ``M_r``, and the input terms.
        """
        return (f"DMD error-bound terms (r = {self.r}, s = {self.s}, m = {self.m})\n"
                f"  rho(A) = {self.spectral_radius:.6g}, rho(A~) = "
                f"{self.model_spectral_radius:.6g}, rho_bar = {self.rho_bar:.6g}\n"
                f"  M = {self.M:.4g}, M_s,m = {self.M_s:.4g}, M_r,m = {self.M_r:.4g}\n"
                f"  eps^B_s = {self.eps_B_s:.4g}, eps^B_r = {self.eps_B_r:.4g}, "
                f"||B|| = {self.input_matrix_norm:.4g}")

    def _check_run(self, x_start, inputs):
        n, q = self._system.n_states, self._system.n_inputs
        x_start = np.asarray(x_start, dtype=float).ravel()
        if x_start.size != n:
            raise ValueError(f"x_start must have n = {n} entries, got {x_start.size}")
        inputs = np.asarray(inputs, dtype=float)
        if inputs.ndim != 2 or inputs.shape[0] != q:
            raise ValueError(f"inputs must have shape (q, T) = ({q}, T), got "
                             f"{inputs.shape}")
        return x_start, inputs

    def bound_curve(self, x_start, inputs, error_start=None):
        """Theorem 2's bound on ``||e_(m+j)||`` for ``j = 0 .. T``.

        Parameters
        ----------
        x_start : array_like, shape (n,)
            True state ``x_m`` at the start of the prediction (image
            snapshots flattened row-major).
        inputs : array_like, shape (q, T)
            Inputs ``u_m .. u_(m+T-1)``.
        error_start : float, optional
            ``||e_m||``; default ``||(I - U_r U_r') x_m||``, the error of the
            projected start used by :meth:`prediction_error`.

        Returns
        -------
        numpy.ndarray, shape (T + 1,)
        """
        x_start, inputs = self._check_run(x_start, inputs)
        if error_start is None:
            basis = self._model.basis
            error_start = np.linalg.norm(x_start - basis @ (basis.T @ x_start))
        rho = self.rho_bar
        steps = np.arange(inputs.shape[1] + 1)
        input_norms = np.linalg.norm(inputs, axis=0)
        forced_norms = np.linalg.norm(self._system.B @ inputs, axis=0)
        # sum_{i<j} rho^(j-1-i) a_i and sum_{i<=j-2} (i+1) rho^i b_(j-2-i) as
        # causal filters 1/(1 - rho z^-1) and 1/(1 - rho z^-1)^2.
        geometric = np.concatenate(
            [[0.0], scipy.signal.lfilter([1.0], [1.0, -rho], input_norms)])
        weighted = np.concatenate(
            [[0.0, 0.0], scipy.signal.lfilter([1.0], [1.0, -2 * rho, rho ** 2],
                                              forced_norms)[:-1]])
        model_terms = self.M_s + self.M_r
        with np.errstate(divide="ignore"):
            state_term = steps * rho ** (steps - 1.0)
        state_term[0] = 0.0
        return self.M * (rho ** steps * error_start
                         + state_term * model_terms * np.linalg.norm(x_start)
                         + (self.eps_B_s + self.eps_B_r) * geometric
                         + model_terms * weighted)

    def bound(self, k, x_start, inputs, error_start=None):
        """Theorem 2's bound on ``||e_(m+k)||`` after `k` steps.

        Parameters
        ----------
        k : int
            Steps after the start, ``0 <= k <= inputs.shape[1]``.
        x_start, inputs, error_start
            As in :meth:`bound_curve`.

        Returns
        -------
        float

        Examples
        --------
        >>> import numpy as np
        >>> import dmdctrl as dc
        >>> from dmdctrl.bounds import error_bound_terms
        >>> plant = dc.HeatPlant2D(grid_shape=6, heater_positions=[[2, 2], [3, 4]],
        ...                        window=((1, 5), (1, 5)))
        >>> u = dc.random_steps(2, 200, hold=5, seed=0)
        >>> images = plant.observe(plant.simulate(u))
        >>> model = dc.fit_dmdc(images[:151], u[:, :150], r=10, s=14)
        >>> terms = error_bound_terms(plant, None, model, images[:151], u[:, :150])
        >>> x_m = images[150].ravel()
        >>> actual = terms.prediction_error(x_m, u[:, 150:])
        >>> bool(actual[50] <= terms.bound(50, x_m, u[:, 150:]))
        True
        """
        inputs = np.asarray(inputs, dtype=float)
        if not 0 <= int(k) <= (inputs.shape[1] if inputs.ndim == 2 else -1):
            raise ValueError(f"k must be in 0..T = inputs.shape[1], got {k!r}")
        return float(self.bound_curve(x_start, inputs[:, :int(k)], error_start)[-1])

    def limit(self, u_bar):
        """The ``k -> inf`` value of the bound for inputs with ``||u_i|| <= u_bar``.

        ``M u_bar (eps_s + eps_r) / (1 - rho_bar) + M ||B|| u_bar (M_s + M_r) /
        (1 - rho_bar)^2``.

        Parameters
        ----------
        u_bar : float
            Bound on the input 2-norm at every step.

        Returns
        -------
        float
        """
        u_bar = float(u_bar)
        if not u_bar >= 0:
            raise ValueError(f"u_bar must be a non-negative number, got {u_bar!r}")
        rho = self.rho_bar
        return self.M * u_bar * ((self.eps_B_s + self.eps_B_r) / (1 - rho)
                                 + self.input_matrix_norm * (self.M_s + self.M_r)
                                 / (1 - rho) ** 2)

    def prediction_error(self, x_start, inputs, reduced_start=None):
        """The actual ``||e_(m+j)|| = ||x_(m+j) - U_r x~_(m+j)||``, ``j = 0..T``.

        The true system runs from `x_start`; the model from
        ``x~_m = U_r' x_m`` (or `reduced_start`).

        Parameters
        ----------
        x_start : array_like, shape (n,)
            True start state ``x_m``.
        inputs : array_like, shape (q, T)
            Inputs ``u_m .. u_(m+T-1)``.
        reduced_start : array_like, shape (r,), optional
            Model start state (default the projection of `x_start`).

        Returns
        -------
        numpy.ndarray, shape (T + 1,)
        """
        x_start, inputs = self._check_run(x_start, inputs)
        model = self._model
        z0 = model.basis.T @ x_start if reduced_start is None else reduced_start
        predicted = model.basis @ model.predict_reduced(z0, inputs)
        true = np.empty((x_start.size, inputs.shape[1] + 1))
        true[:, 0] = x_start
        forcing = self._system.B @ inputs
        for k in range(inputs.shape[1]):
            true[:, k + 1] = self._system.apply_A(true[:, k:k + 1])[:, 0] + forcing[:, k]
        return np.linalg.norm(true - predicted, axis=0)


def error_bound_terms(A, B, model, X, U, rho_bar=None, *, rho_bar_margin=0.25,
                      max_power=10000, dense_limit=DENSE_NORM_LIMIT,
                      consistency_tol=1e-6):
    """The constants of the paper's DMD error bound (Theorem 2), matrix-free.

    Parameters
    ----------
    A : array_like or scipy.sparse array or LinearOperator or system
        True state matrix (n, n), on the same state space as the snapshots,
        or a system accepted by :func:`~dmdctrl.systems.as_linear_system`
        whose outputs are its states (e.g. a plate whose camera window is its
        whole interior: ``A = M^-1`` through its sine eigenbasis); then `B`
        must be None.
    B : array_like, shape (n, q) or None
        True input matrix when `A` is a matrix or operator.
    model : DMDcModel
        The model fitted on `X`, `U` (its ``s`` is used to rebuild ``A_hat``).
    X : array_like
        The snapshots ``(n, m+1)`` or image stack ``(m+1, H, W)`` the model
        was fitted on (or a list of trajectories, as :func:`fit_dmdc`).
    U : array_like, shape (q, m)
        The inputs of the fit.
    rho_bar : float, optional
        Decay rate in ``(max(rho(A), rho(A~)), 1)``; default
        ``rho_max + rho_bar_margin * (1 - rho_max)``.
    rho_bar_margin : float, optional
        See `rho_bar` (default 0.25).
    max_power : int, optional
        Largest power of ``A`` (and ``A~``) tried to make the suprema exact.
    dense_limit : int, optional
        Operators with at most this many columns are normed by a dense SVD,
        larger ones by ARPACK.  ``A_hat`` is never formed as an ``n x n``
        matrix (it is used as its rank-``s`` factors).
    consistency_tol : float, optional
        Relative tolerance for the check ``U_r' A_hat U_r == model.A``
        (that `X`, `U` and ``model.s`` are the data of the fit).

    Returns
    -------
    ErrorBoundTerms

    Raises
    ------
    ValueError
        If the dimensions of `A`, `B`, the model and the data do not match
        (e.g. a camera window of a larger plant), if the system or the
        model is unstable, if `rho_bar` is out of range, or if the model was
        not fitted on `X`, `U`.

    Examples
    --------
    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> from dmdctrl.bounds import error_bound_terms
    >>> rng = np.random.default_rng(0)
    >>> A, B = np.diag([0.9, 0.5, 0.2]), rng.standard_normal((3, 2))
    >>> U = rng.standard_normal((2, 60))
    >>> X = np.zeros((3, 61))
    >>> for k in range(60):
    ...     X[:, k + 1] = A @ X[:, k] + B @ U[:, k]
    >>> terms = error_bound_terms(A, B, dc.fit_dmdc(X, U, r=3, s=5), X, U)
    >>> bool(terms.M_s < 1e-10 and terms.eps_B_s < 1e-10)  # s = n + q: exact
    True
    """
    system = _true_system(A, B)
    factors = _fit_factors(model, X, U)
    basis, reduced = _check_model(system, model, factors, consistency_tol)
    model_radius = float(np.abs(np.linalg.eigvals(reduced)).max())
    rho_bar = _decay_rate(system.spectral_radius, model_radius, rho_bar, rho_bar_margin)
    suprema = _suprema(system, factors, basis, reduced, rho_bar, max_power, dense_limit)
    b_hat = factors.B_hat
    return ErrorBoundTerms(
        spectral_radius=system.spectral_radius, model_spectral_radius=model_radius,
        rho_bar=rho_bar, M=suprema["M"][0], M_s=suprema["M_s"][0],
        M_r=suprema["M_r"][0],
        eps_B_s=float(np.linalg.norm(system.B - b_hat, 2)),
        eps_B_r=float(np.linalg.norm(b_hat - basis @ (basis.T @ b_hat), 2)),
        input_matrix_norm=float(np.linalg.norm(system.B, 2)),
        r=basis.shape[1], s=factors.s, m=factors.n_pairs,
        powers_checked={name: power for name, (_, power) in suprema.items()},
        _system=system, _model=model)


def _fit_factors(model, X, U):
    """The full-order DMDc factors of ``A_hat = G U1'`` and ``B_hat`` at ``model.s``."""
    if getattr(model, "s", None) is None:
        raise ValueError("model.s is unknown (a model built from parts): the "
                         "bound needs the Omega truncation rank s of the fit")
    try:
        return dmdc_factors(X, U, s=model.s)
    except ValueError as error:
        if "rank" not in str(error) and "s must" not in str(error):
            raise
        raise ValueError(f"model.s = {model.s} is not a valid rank for the "
                         "data") from error


def _check_model(system, model, factors, consistency_tol):
    """``(U_r, A~)`` of a model that lives on the system's space and fits the data."""
    basis = np.asarray(model.basis, dtype=float)
    n, q = system.n_states, system.n_inputs
    if factors.n_states != n or basis.shape[0] != n:
        raise ValueError(
            f"A has {n} states but the snapshots have {factors.n_states} and the "
            f"model basis {basis.shape[0]} rows: the bound needs the true system"
            " on the snapshot space (a window of a larger plant is not a closed"
            " LTI system)")
    if factors.n_inputs != q or model.n_inputs != q:
        raise ValueError(f"B has {q} inputs but U has {factors.n_inputs} and the "
                         f"model {model.n_inputs}")
    reduced = np.asarray(model.A, dtype=float)
    check = basis.T @ factors.G @ (factors.U1.T @ basis)
    if np.linalg.norm(check - reduced) > consistency_tol * max(np.linalg.norm(reduced), 1e-300):
        raise ValueError("model.A differs from U_r' A_hat U_r rebuilt from X, U "
                         "and model.s: pass the data the model was fitted on")
    return basis, reduced


def _decay_rate(radius, model_radius, rho_bar, margin):
    """``rho_bar`` in ``(max(rho(A), rho(A~)), 1)``, checked or defaulted."""
    if radius >= 1:
        raise ValueError(f"A is not stable (spectral radius {radius:.6g} >= 1): "
                         "Theorem 2 needs rho(A) < 1")
    if model_radius >= 1:
        raise ValueError(f"the model is not stable (rho(A~) = {model_radius:.6g}"
                         " >= 1): no rho_bar < 1 bounds its powers")
    floor = max(radius, model_radius)
    if rho_bar is None:
        if not 0 < margin < 1:
            raise ValueError(f"rho_bar_margin must be in (0, 1), got {margin!r}")
        rho_bar = floor + margin * (1 - floor)
    rho_bar = float(rho_bar)
    if not floor < rho_bar < 1:
        raise ValueError(f"rho_bar must lie in (max(rho(A), rho(A~)), 1) = "
                         f"({floor:.6g}, 1), got {rho_bar!r}")
    return rho_bar


def _suprema(system, factors, basis, reduced, rho_bar, max_power, dense_limit):
    """``{'M_s', 'M_r', 'M'}`` -> ``(supremum, power at which it became exact)``."""
    power_norms = _PowerNorms(system, dense_limit)
    # A_hat - U_r A~ U_r' = [G, U_r] [U1, -U_r A~']' : rank <= s + r.
    left = np.hstack([factors.G, basis])
    right = np.hstack([factors.U1, -basis @ reduced.T])
    reduced_norm = partial(_reduced_power_norm, reduced=reduced)
    return {
        "M_s": _power_supremum(
            partial(_state_error_norm, system=system, factors=factors,
                    dense_limit=dense_limit),
            power_norms, rho_bar, max_power, "M_s"),
        "M_r": _power_supremum(
            partial(_projection_error_norm, system=system, left=left, right=right),
            power_norms, rho_bar, max_power, "M_r"),
        "M": _power_supremum(reduced_norm, reduced_norm, rho_bar, max_power, "M"),
    }
