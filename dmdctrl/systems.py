"""One conversion from what a user hands in to what the algorithms use.

:func:`as_linear_system` is the only place of the library that asks "what
kind of system is this?".  It accepts

- a discrete-time ``control.StateSpace`` or ``control.TransferFunction``
  (converted with ``control.ss``),
- a DMD model (anything with ``A``, ``B``, ``basis`` and ``ss``, such as
  :class:`~dmdctrl.dmd.DMDcModel`): the reduced state space ``(A~, B~, U_r)``
  whose outputs are the full field reconstructed through the DMD basis,
- anything offering ``modal_form(output)``, such as a
  :class:`~dmdctrl.plant.HeatPlant2D` (its exact sine eigenbasis) or a
  :class:`~dmdctrl.modal.SymmetricModalSystem`,
- a dense or sparse matrix or a SciPy ``LinearOperator`` ``A`` together with
  an input matrix ``B`` (outputs = states),

and returns a :class:`LinearSystemView`.  Algorithms branch on what the view
offers (its size, a modal form, a reduced basis), never on concrete classes.
"""

import functools
import numbers
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ._linalg import as_dense, spectral_radius
from ._validation import SYMMETRY_TOL, is_dmd_model, is_symmetric, signal_names
from .modal import SymmetricModalSystem

__all__ = ["LinearSystemView", "as_linear_system", "symmetric_modal_form"]


@dataclass(frozen=True, eq=False)
class LinearSystemView:
    """A discrete LTI system ``x+ = A x + B u``, ``y = C x + D u`` as algorithms see it.

    Built by :func:`as_linear_system`.  ``A`` is applied through
    :meth:`apply_A` / :meth:`apply_At` (fast transforms when a modal form is
    present); its dense matrix :attr:`A`, the spectral radius and the
    symmetry flag are computed on first use.  The view pickles.

    Parameters
    ----------
    B : numpy.ndarray, shape (n, q)
        Input matrix.
    C : numpy.ndarray or scipy.sparse array, shape (p, n)
        Output matrix.
    D : numpy.ndarray, shape (p, q)
        Feedthrough.
    dt : float
        Sampling time.
    state_matrix : numpy.ndarray or scipy.sparse array or LinearOperator, optional
        ``A`` itself; None when `modal` carries it.
    modal : SymmetricModalSystem, optional
        The system in the eigenbasis of its symmetric ``A`` (None if not
        offered).
    image_shape : (int, int), optional
        Shape of an output image, when the outputs are one.
    state_shape : (int, int), optional
        Shape of the state as an image (a plate's interior grid).
    reduced_basis : numpy.ndarray, shape (p, n), optional
        For a DMD model, the orthonormal basis ``U_r = C`` that lifts the
        reduced state to the field.
    offset : numpy.ndarray, shape (n,), optional
        The constant term ``c`` of an affine model ``x+ = A x + B u + c``
        (:attr:`~dmdctrl.DMDcModel.offset`); the view's matrices are the
        linear part.

    Attributes
    ----------
    n_states, n_inputs, n_outputs : int
        ``n``, ``q`` and ``p``.
    A : numpy.ndarray, shape (n, n)
        Dense state matrix (formed on first use).
    spectral_radius : float
        ``rho(A)``.
    symmetric : bool
        Whether ``A`` is symmetric (always True with a modal form).
    outputs_are_states : bool
        Whether ``C`` is the identity.

    Examples
    --------
    >>> import control
    >>> import dmdctrl as dc
    >>> view = dc.as_linear_system(control.ss([[0.5]], [[1.0]], [[2.0]], 0, 1.0))
    >>> view.n_states, view.n_inputs, view.n_outputs, view.spectral_radius
    (1, 1, 1, 0.5)
    >>> plant = dc.HeatPlant2D(grid_shape=9, heater_positions=[[3, 3]],
    ...                        window=((1, 8), (1, 8)))
    >>> plate = dc.as_linear_system(plant)
    >>> plate.modal is not None, plate.symmetric, plate.image_shape
    (True, True, (7, 7))
    """

    B: np.ndarray
    C: object
    D: np.ndarray
    dt: float
    state_matrix: object = None
    modal: SymmetricModalSystem = None
    image_shape: tuple = None
    state_shape: tuple = None
    reduced_basis: np.ndarray = None
    offset: np.ndarray = None
    _statespace: object = None

    def __post_init__(self):
        if (self.state_matrix is None) == (self.modal is None):
            raise ValueError("give exactly one of state_matrix and modal")

    @property
    def n_states(self):
        """Number of states ``n``."""
        return self.B.shape[0]

    @property
    def n_inputs(self):
        """Number of inputs ``q``."""
        return self.B.shape[1]

    @property
    def n_outputs(self):
        """Number of outputs ``p``."""
        return self.C.shape[0]

    @functools.cached_property
    def A(self):
        """Dense state matrix ``A`` (formed on first use)."""
        if self.modal is not None:
            return self.modal.congruence(np.diag(self.modal.eigenvalues))
        if isinstance(self.state_matrix, spla.LinearOperator):
            return np.asarray(self.state_matrix @ np.eye(self.n_states), dtype=float)
        return as_dense(self.state_matrix)

    @functools.cached_property
    def spectral_radius(self):
        """``rho(A)``: closed form with a modal form, else eigenvalues or ARPACK."""
        if self.modal is not None:
            return self.modal.spectral_radius
        return spectral_radius(self.state_matrix)

    @functools.cached_property
    def symmetric(self):
        """Whether ``A`` is symmetric (to :data:`~dmdctrl._validation.SYMMETRY_TOL`)."""
        if self.modal is not None:
            return True
        if isinstance(self.state_matrix, spla.LinearOperator):
            return False
        return is_symmetric(self.state_matrix)

    @property
    def outputs_are_states(self):
        """Whether ``C`` is the identity (the outputs are the states)."""
        n = self.n_states
        if self.C.shape != (n, n):
            return False
        if not sp.issparse(self.C):
            return bool(np.array_equal(self.C, np.eye(n)))
        c = sp.csr_array(self.C)
        c.sum_duplicates()
        return bool(c.nnz == n and np.array_equal(c.indices, np.arange(n))
                    and np.all(c.data == 1))

    def apply_A(self, x):
        """``A x`` for a vector or a block of columns.

        Parameters
        ----------
        x : numpy.ndarray, shape (n,) or (n, k)
            States.

        Returns
        -------
        numpy.ndarray
            Same shape as `x`.
        """
        if self.modal is not None:
            return self.modal.apply_state_matrix(x)
        return self.state_matrix @ x

    def apply_At(self, x):
        """``A' x`` for a vector or a block of columns.

        Parameters
        ----------
        x : numpy.ndarray, shape (n,) or (n, k)
            States.

        Returns
        -------
        numpy.ndarray
            Same shape as `x`.
        """
        if self.modal is not None:
            return self.modal.apply_state_matrix(x)
        if isinstance(self.state_matrix, spla.LinearOperator):
            return self.state_matrix.H @ x
        return self.state_matrix.T @ x

    def to_statespace(self):
        """The system as a dense ``control.StateSpace``.

        Returns
        -------
        control.StateSpace
            The one the view was made from, if any.
        """
        if self._statespace is not None:
            return self._statespace
        import control

        return control.StateSpace(self.A, self.B, as_dense(self.C), self.D, self.dt)

    def symmetric_modal_form(self, symmetry_tol=SYMMETRY_TOL):
        """The modal form: the offered one, else one dense ``eigh`` of a symmetric ``A``.

        Parameters
        ----------
        symmetry_tol : float, optional
            Relative tolerance ``max|A - A'| <= tol max|A|``.

        Returns
        -------
        SymmetricModalSystem

        Raises
        ------
        ValueError
            If ``A`` is not symmetric.
        """
        if self.modal is not None:
            return self.modal
        return SymmetricModalSystem.from_matrices(
            self.A, self.B, as_dense(self.C), self.dt, self.image_shape,
            symmetry_tol)

    def steady_state_gain(self):
        """The DC gain ``C (I - A)^-1 B + D`` (entry by entry in a modal form).

        Returns
        -------
        numpy.ndarray, shape (p, q)
            With a pole at ``z = 1`` (``I - A`` singular): as
            ``control.dcgain``, ``inf`` entries, ``nan`` if ``z = 1`` is
            also a zero.
        """
        if self.modal is not None:
            modal = self.modal
            if np.any(modal.eigenvalues == 1.0):
                return self._gain_at_pole()
            inner = modal.to_state(modal.input_modal
                                   / (1.0 - modal.eigenvalues)[:, None])
            return np.asarray(modal.output_matrix @ inner) + self.D
        import warnings

        import scipy.linalg

        # rcond(I - A) below eps counts as singular: control.ss of a
        # TransferFunction with a pole at 1 leaves I - A singular only up to
        # roundoff, and a 1e15 "gain" would be noise.
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error", scipy.linalg.LinAlgWarning)
                inner = scipy.linalg.solve(np.eye(self.n_states) - self.A, self.B)
        except (np.linalg.LinAlgError, scipy.linalg.LinAlgWarning):
            return self._gain_at_pole()
        return as_dense(self.C) @ inner + self.D

    def _gain_at_pole(self):
        # python-control's rule at a pole (StateSpace.__call__): inf, or nan
        # if z = 1 is also a zero, so the two libraries agree.
        try:
            zeros = np.asarray(self.to_statespace().zeros())
        except Exception:  # noqa: BLE001 - no zeros computable: report inf
            zeros = np.zeros(0)
        cancelled = np.any(np.isclose(zeros, 1.0, rtol=0.0, atol=1e-8))
        return np.full((self.n_outputs, self.n_inputs),
                       np.nan if cancelled else np.inf)


def as_linear_system(system, output="window", B=None, name="system"):
    """Convert any accepted system to a :class:`LinearSystemView`.

    Parameters
    ----------
    system : control.StateSpace or control.TransferFunction or DMD model or object with ``modal_form`` or array_like or scipy.sparse array or LinearOperator
        A discrete-time system (see the module docstring); a matrix or
        operator is the state matrix ``A`` and needs `B`.
    output : {'window', 'full'}, optional
        Passed to ``system.modal_form(output)`` when offered (a plate's
        output selection); ignored otherwise.
    B : array_like, shape (n, q), optional
        Input matrix when `system` is a matrix or operator ``A`` (then the
        outputs are the states and ``dt = 1``).
    name : str, optional
        Argument name used in error messages.

    Returns
    -------
    LinearSystemView
        `system` itself when it already is one.

    Raises
    ------
    TypeError
        For an unsupported type (including a matrix without `B`).
    ValueError
        For a continuous-time system, `B` given with a system that defines
        its own, or inconsistent shapes.

    Examples
    --------
    >>> import control
    >>> import dmdctrl as dc
    >>> view = dc.as_linear_system(control.tf([1.0], [1.0, -0.5], 1.0))
    >>> view.n_states, round(view.spectral_radius, 12)
    (1, 0.5)
    >>> dc.as_linear_system([[0.9, 0.0], [0.0, 0.1]], B=[[1.0], [0.0]]).outputs_are_states
    True
    """
    if isinstance(system, LinearSystemView):
        return system
    if _is_matrix_like(system):
        return _from_matrices(system, B, name)
    if B is not None:
        raise ValueError(f"B must be None when {name} is a system that defines "
                         f"its own B (got a {type(system).__name__})")
    if callable(getattr(system, "modal_form", None)):
        return _from_modal(system.modal_form(output),
                           getattr(system, "interior_shape", None))
    if is_dmd_model(system):
        return _from_reduced_model(system, name)
    return _from_statespace(_discrete_statespace(system, name))


def symmetric_modal_form(system, output="window", symmetry_tol=SYMMETRY_TOL):
    """The modal (eigenbasis) form of a system with a symmetric ``A``.

    Parameters
    ----------
    system : HeatPlant2D or control.StateSpace or DMD model or SymmetricModalSystem
        A system offering ``modal_form(output)`` (a plate: exact DST-I
        eigenbasis, no dense algebra), or any system accepted by
        :func:`as_linear_system` whose ``A`` is symmetric (one dense ``eigh``).
    output : {'window', 'full'}, optional
        Output selection for a plate (see
        :meth:`~dmdctrl.plant.HeatPlant2D.output_matrix`); ignored otherwise.
    symmetry_tol : float, optional
        Relative tolerance of the symmetry check ``max|A - A'| <= tol max|A|``.

    Returns
    -------
    SymmetricModalSystem

    Raises
    ------
    ValueError
        If ``A`` is not symmetric or the system is not discrete-time.

    Examples
    --------
    >>> import control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5, 0.1], [0.1, 0.2]], [[1.0], [0.0]],
    ...                  [[1.0, 1.0]], 0, 1.0)
    >>> modal = dc.symmetric_modal_form(sys)
    >>> [round(float(v), 4) for v in sorted(modal.eigenvalues)]
    [0.1697, 0.5303]
    """
    return as_linear_system(system, output).symmetric_modal_form(symmetry_tol)


def _is_matrix_like(obj):
    return (isinstance(obj, (np.ndarray, list, tuple, spla.LinearOperator))
            or sp.issparse(obj))


def _from_matrices(A, B, name):
    if B is None:
        raise TypeError(
            f"{name} must be a control.StateSpace, a control.TransferFunction, a "
            "DMD model or a system offering modal_form(output) (such as "
            f"HeatPlant2D); a matrix {name} is accepted only together with B, got "
            f"{type(A).__name__}")
    if isinstance(A, spla.LinearOperator):
        operator = A
    elif sp.issparse(A):
        operator = sp.csr_array(A)
    else:
        operator = np.asarray(A, dtype=float)
    n = operator.shape[0] if len(operator.shape) == 2 else -1
    if operator.shape != (n, n):
        raise ValueError(f"{name} must be a square matrix, got shape {operator.shape}")
    B = np.asarray(B.toarray() if sp.issparse(B) else B, dtype=float)
    if B.ndim != 2 or B.shape[0] != n:
        raise ValueError(f"B must have shape (n, q) = ({n}, q), got {B.shape}")
    return LinearSystemView(B=B, C=sp.eye_array(n, format="csr"),
                            D=np.zeros((n, B.shape[1])), dt=1.0,
                            state_matrix=operator)


def _from_modal(modal, state_shape):
    return LinearSystemView(
        B=modal.to_state(modal.input_modal), C=modal.output_matrix,
        D=np.zeros((modal.n_outputs, modal.n_inputs)), dt=float(modal.dt),
        modal=modal, image_shape=modal.image_shape,
        state_shape=None if state_shape is None else tuple(state_shape))


def _discrete_statespace(system, name):
    import control

    if isinstance(system, control.TransferFunction):
        system = control.ss(system)
    if not isinstance(system, control.StateSpace):
        raise TypeError(f"{name} must be a control.StateSpace, a "
                        "control.TransferFunction, a DMD model, a system offering "
                        "modal_form(output) (such as HeatPlant2D) or a "
                        f"SymmetricModalSystem, got {type(system).__name__}")
    if not system.isdtime(strict=True):
        raise ValueError(f"{name} must be a discrete-time system (dt > 0 or "
                         f"True), got dt = {system.dt!r}: discretise it first "
                         "with control.c2d (control.sample_system)")
    return system


def _from_reduced_model(model, name):
    # built from the parts (not model.ss), so that any (A, B, basis) object works
    A, B, basis = (np.asarray(getattr(model, part), dtype=float)
                   for part in ("A", "B", "basis"))
    dt = getattr(model, "dt", 1.0)
    if not (dt is True or (isinstance(dt, numbers.Real) and not isinstance(dt, bool)
                           and np.isfinite(dt) and dt > 0)):
        raise ValueError(f"{name} must be a discrete-time model (dt > 0 or "
                         f"True), got dt = {dt!r}")
    shape = getattr(model, "image_shape", None)
    return LinearSystemView(
        B=B, C=basis, D=np.zeros((basis.shape[0], B.shape[1] if B.ndim == 2 else 0)),
        dt=1.0 if dt is True else float(dt), state_matrix=A,
        image_shape=None if shape is None else tuple(shape), reduced_basis=basis,
        offset=(None if getattr(model, "offset", None) is None
                else np.asarray(model.offset, dtype=float)),
        _statespace=getattr(model, "ss", None))


def _from_statespace(state_space, image_shape=None, reduced_basis=None):
    dt = 1.0 if state_space.dt is True else float(state_space.dt)
    return LinearSystemView(
        B=np.asarray(state_space.B, dtype=float),
        C=np.asarray(state_space.C, dtype=float),
        D=np.asarray(state_space.D, dtype=float), dt=dt,
        state_matrix=np.asarray(state_space.A, dtype=float),
        image_shape=image_shape, reduced_basis=reduced_basis,
        _statespace=state_space)


@dataclass(frozen=True, eq=False)
class DenseModel:
    """Dense matrices of a small discrete model ``x+ = A x + B u + c``,
    ``y = C x`` (``c`` = the affine offset of a DMD model, zeros if none):
    what the per-step controllers and estimators need."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    offset: np.ndarray
    dt: float
    image_shape: tuple = None
    signal_names: tuple = ((), ())    # (input names, output names)


def dense_model(model, name="model"):
    """:class:`DenseModel` of a DMD model or a discrete ``StateSpace`` with
    ``D = 0``; ValueError/TypeError naming `name` otherwise."""
    view = as_linear_system(model, name=name)
    if view.modal is not None or not isinstance(view.state_matrix, np.ndarray):
        raise TypeError(f"{name} must be a DMDcModel (A, B, basis) or a discrete "
                        "control.StateSpace with dense matrices, got "
                        f"{type(model).__name__}")
    if np.any(view.D != 0):
        raise ValueError(f"{name} must have D = 0 (outputs must not depend "
                         "on the input applied in the same step)")
    A, B, C = (np.asarray(M, dtype=float) for M in (view.state_matrix, view.B, view.C))
    r = A.shape[0]
    if A.shape != (r, r) or B.ndim != 2 or B.shape[0] != r or C.ndim != 2 \
            or C.shape[1] != r:
        raise ValueError(f"{name} matrices have inconsistent shapes A {A.shape}, "
                         f"B {B.shape}, C {C.shape}")
    if not all(np.all(np.isfinite(M)) for M in (A, B, C)):
        raise ValueError(f"{name} matrices contain NaN or inf")
    offset = np.zeros(r) if view.offset is None else view.offset
    return DenseModel(A=A, B=B, C=C, offset=offset, dt=view.dt,
                      image_shape=view.image_shape,
                      signal_names=model_signal_names(model, B.shape[1], C.shape[0],
                                                      view.image_shape))


def same_signal_names(state_space):
    """``inputs=``/``outputs=`` keywords that give a new ``control.StateSpace``
    the signal names of `state_space` (reductions keep what they reduce)."""
    return dict(inputs=list(state_space.input_labels),
                outputs=list(state_space.output_labels))


def model_signal_names(model, n_inputs, n_outputs, image_shape):
    """``(input names, output names)`` of a model (its own, else ``u[i]`` /
    ``y[i]`` or ``y[row,col]``)."""
    if is_dmd_model(model) and callable(getattr(model, "_labels", None)):
        labels = model._labels()
        inputs, outputs = labels["inputs"], labels["outputs"]
    else:
        inputs = getattr(model, "input_labels", None)
        outputs = getattr(model, "output_labels", None)
    if inputs is None or len(inputs) != n_inputs:
        inputs = signal_names("u", n_inputs, "inputs", "u")
    if outputs is None or len(outputs) != n_outputs:
        outputs = signal_names("y", n_outputs, "outputs", "y", image_shape)
    return tuple(inputs), tuple(outputs)
