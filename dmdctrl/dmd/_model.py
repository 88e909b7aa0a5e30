"""The identified model: :class:`DMDcModel` (and its ``.npz`` storage).

A model is plain arrays (``A~``, ``B~``, the POD basis ``U_r`` and what the
fit learnt about the spectra), so it can be saved, loaded and rebuilt from
its parts; :func:`~dmdctrl.fit_dmdc` builds one.
"""

import dataclasses
import functools
import numbers
import os
import zipfile

import numpy as np

from .._files import write_file_atomically
from .._validation import (integer_argument, real_array, signal_names,
                           system_name)
from ._snapshots import _real_finite_array
from ._svd import _ENERGY_CONVENTIONS, _cumulative_energy

_FORMAT_VERSION = 1
#: What every model file holds (the rest has defaults).
_REQUIRED_FIELDS = ("A", "B", "basis", "dt")


class UnstableModelWarning(RuntimeWarning):
    """The identified reduced model has spectral radius above one.

    Emitted (not raised) by :func:`fit_dmdc`: the model is still returned,
    but the paper's prediction-error analysis assumes a stable plant.  Also
    emitted by :func:`steady_state_gain` for any system with spectral radius
    at least one (its steady states are never reached).

    Examples
    --------
    >>> import warnings
    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> growing = np.array([[1.0, 1.1, 1.21, 1.331]])      # x+ = 1.1 x
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     model = dc.fit_dmdc(growing, np.zeros((1, 3)), r=1, s=1)
    >>> caught[0].category.__name__, round(model.spectral_radius, 6)
    ('UnstableModelWarning', 1.1)
    """



def _frozen(value, name):
    """A read-only float copy of `value` (real and finite, else ValueError)."""
    array = np.array(real_array(value, name, finite=True), dtype=float)
    array.flags.writeable = False
    return array


def _item(value):
    """A Python scalar from a scalar or a 0-d array (as stored in a file)."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        return value.item()
    return value


def _positive_dt(value):
    # dt <= 0 would make .ss a continuous-time system holding a discrete A.
    value = _item(value)
    if (isinstance(value, bool) or not isinstance(value, numbers.Real)
            or not np.isfinite(value) or value <= 0):
        raise ValueError(f"dt must be a positive finite sampling time, got "
                         f"{value!r}")
    return float(value)


def _checked_image_shape(value, n_pixels):
    if value is None:
        return None
    entries = real_array(value, "image_shape").ravel()
    if entries.size == 0:
        return None
    if (entries.size != 2 or np.any(entries < 1)
            or np.any(entries != np.round(entries))):
        raise ValueError(f"image_shape must be two positive integers (H, W), "
                         f"got {value!r}")
    shape = tuple(int(v) for v in entries)
    if shape[0] * shape[1] != n_pixels:
        raise ValueError(f"image_shape {shape} does not hold {n_pixels} pixels")
    return shape


@dataclasses.dataclass(frozen=True, eq=False)
class DMDcModel:
    """A reduced linear model ``z+ = A z + B u``, ``x ~ basis z``, from DMDc.

    Built by :func:`fit_dmdc`; the fields are plain arrays so a model can be
    saved, loaded and rebuilt from its parts.

    Parameters
    ----------
    A : numpy.ndarray, shape (r, r)
        Reduced state matrix ``A~ = U_r' Y V_s S_s^-1 U_1s' U_r``.
    B : numpy.ndarray, shape (r, q)
        Reduced input matrix ``B~ = U_r' Y V_s S_s^-1 U_2s'``.
    basis : numpy.ndarray, shape (n, r)
        Orthonormal POD basis ``U_r`` (leading left singular vectors of ``Y``).
    dt : float
        Sampling time carried by :attr:`ss` and :attr:`reduced_ss`.
    s : int, optional
        Truncation rank of ``Omega = [X; U]`` (None if unknown).
    image_shape : tuple of int or None
        ``(H, W)`` when the snapshots were images (pixels flattened row-major).
    exact_mode_basis : numpy.ndarray, shape (n, r), optional
        ``Y V_s S_s^-1 U_1s' U_r``; :attr:`exact_modes` is this times the
        eigenvectors of ``A``.
    singular_values_omega, singular_values_y : numpy.ndarray, optional
        Leading (or all, see `full_spectrum`) singular values of ``Omega`` and
        ``Y``.
    total_energy_omega, total_energy_y : (float, float), optional
        ``(sum sigma_i^2, sum sigma_i)`` over *all* singular values (the
        denominators of the cumulative energy); the plain sum is NaN when only
        leading singular values were computed.
    svd_methods : (str, str), optional
        Method that produced the SVDs of ``Omega`` and ``Y`` ('exact' or
        'randomized').
    offset : numpy.ndarray, shape (r,), optional
        Constant term ``c`` of an affine model ``z+ = A z + B u + c``
        (``fit_dmdc(..., affine=True)``); None (default) for a linear one.
        :meth:`predict` and :meth:`predict_reduced` include it; :attr:`ss`,
        :attr:`reduced_ss` and :meth:`markov_parameters` are the linear part.
    inputs, outputs : tuple of str, optional
        Signal names of the inputs and of the full-field outputs, kept by
        :attr:`ss`, :meth:`save` and :meth:`load` (``fit_dmdc(...,
        inputs=, outputs=)``; a prefix string ``'u'`` means ``u[0], u[1],
        ...``).  Default None: python-control's ``u[i]``, and ``y[row,col]``
        (image coordinates) for the outputs of an image model, ``y[i]``
        otherwise.
    name : str, optional
        System name of :attr:`ss` and :attr:`reduced_ss` (default None:
        python-control's ``sys[i]``).
    streaming : StreamingState, optional
        The thin factors that make the model updatable by :meth:`update`
        (set by :class:`StreamingDMDc`; default None: not updatable).  Kept
        by :meth:`save` and :meth:`load`.

    Attributes
    ----------
    r, n_states_full, n_inputs : int
        Reduced order, full (pixel) dimension ``n`` and number of inputs ``q``.
    ss, reduced_ss : control.StateSpace
        ``(A, B, basis, 0, dt)`` with full-field outputs, and ``(A, B, I, 0,
        dt)`` with reduced outputs.
    eigs, modes, exact_modes, spectral_radius
        Eigenvalues of ``A``, projected modes ``U_r W``, exact (Proctor / Tu)
        modes ``Y V_s S_s^-1 U_1s' U_r W``, and ``max |eigs|``.

    Methods
    -------
    project(x), reconstruct(z)
        Full fields (or images) to reduced coordinates and back.
    predict(x0, U), predict_reduced(z0, U)
        Open-loop simulation from any initial field, any input length.
    markov_parameters(count)
        Basis-independent ``U_r A^k B`` for comparing models.
    cumulative_energy(matrix, convention)
        Energy curves of the two SVDs.
    save(path), load(path)
        ``.npz`` storage without pickle.
    update(images, inputs)
        Fold a new trajectory segment in (a model with `streaming`).

    Examples
    --------
    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> rng = np.random.default_rng(0)
    >>> A, B = np.diag([0.9, 0.5]), np.array([[1.0], [0.5]])
    >>> C = np.linalg.qr(rng.standard_normal((6, 2)))[0]
    >>> u = rng.standard_normal((1, 40))
    >>> z = np.zeros((2, 41))
    >>> for k in range(40):
    ...     z[:, k + 1] = A @ z[:, k] + B @ u[:, k]
    >>> model = dc.fit_dmdc(C @ z, u, r=2, s=3)
    >>> model.r, model.s, model.n_states_full, model.n_inputs
    (2, 3, 6, 1)
    >>> np.sort(model.eigs.real).round(6)
    array([0.5, 0.9])
    >>> np.allclose(model.predict(C @ z[:, 0], u), C @ z)
    True
    """

    A: np.ndarray
    B: np.ndarray
    basis: np.ndarray
    dt: float = 1.0
    s: int = None
    image_shape: tuple = None
    exact_mode_basis: np.ndarray = None
    singular_values_omega: np.ndarray = None
    singular_values_y: np.ndarray = None
    total_energy_omega: tuple = (np.nan, np.nan)
    total_energy_y: tuple = (np.nan, np.nan)
    svd_methods: tuple = ("exact", "exact")
    offset: np.ndarray = None
    inputs: tuple = None
    outputs: tuple = None
    name: str = None
    streaming: object = None

    def __post_init__(self):
        # Every field is checked and copied into read-only storage: the
        # cached eigen-decomposition, spectral radius and .ss can never go
        # stale, and the caller's arrays stay theirs.
        set_ = functools.partial(object.__setattr__, self)
        A = _frozen(self.A, "A")
        if A.ndim != 2 or A.shape[0] != A.shape[1]:
            raise ValueError(f"A must be square (r, r), got shape {A.shape}")
        r = A.shape[0]
        B = _frozen(self.B, "B")
        if B.ndim != 2 or B.shape[0] != r:
            raise ValueError(f"B must have shape (r, q) = ({r}, q), got {B.shape}")
        basis = _frozen(self.basis, "basis")
        if basis.ndim != 2 or basis.shape[1] != r:
            raise ValueError(f"basis must have shape (n, r) = (n, {r}), got "
                             f"{basis.shape}")
        image_shape = _checked_image_shape(self.image_shape, basis.shape[0])
        if self.exact_mode_basis is not None:
            exact = _frozen(self.exact_mode_basis, "exact_mode_basis")
            if exact.shape != basis.shape:
                raise ValueError(f"exact_mode_basis must have the shape of basis "
                                 f"{basis.shape}, got {exact.shape}")
            set_("exact_mode_basis", exact)
        set_("A", A)
        set_("B", B)
        set_("basis", basis)
        set_("dt", _positive_dt(self.dt))
        set_("s", None if self.s is None else integer_argument(
            _item(self.s), "s", why=" (the rank of Omega)"))
        set_("image_shape", image_shape)
        for name in ("singular_values_omega", "singular_values_y"):
            value = getattr(self, name)
            values = _frozen(np.empty(0) if value is None else value, name)
            if values.ndim != 1 or np.any(values < 0):
                raise ValueError(f"{name} must be a 1-D array of non-negative "
                                 f"singular values, got {value!r}")
            set_(name, values)
        for name in ("total_energy_omega", "total_energy_y"):
            # NaN is legitimate here: the plain total of a partial spectrum.
            totals = real_array(getattr(self, name), name)
            if totals.shape != (2,) or np.any(totals < 0) or np.any(np.isinf(totals)):
                raise ValueError(f"{name} must be two non-negative numbers (or "
                                 f"NaN), got {getattr(self, name)!r}")
            set_(name, tuple(float(v) for v in totals))
        methods = tuple(np.ravel(self.svd_methods).tolist())
        if len(methods) != 2 or not all(isinstance(v, str) for v in methods):
            raise ValueError(f"svd_methods must be two method names, got "
                             f"{self.svd_methods!r}")
        set_("svd_methods", methods)
        if self.offset is not None:
            offset = _frozen(self.offset, "offset")
            if offset.shape != (r,):
                raise ValueError(f"offset must have shape (r,) = ({r},), got "
                                 f"{offset.shape}")
            set_("offset", offset)
        set_("inputs", signal_names(self.inputs, B.shape[1], "inputs", "u"))
        set_("outputs", signal_names(self.outputs, basis.shape[0], "outputs",
                                     "y", image_shape if self.outputs else None))
        set_("name", system_name(_item(self.name)))
        if self.streaming is not None:
            _check_streaming_state(self.streaming, basis.shape[0], B.shape[1],
                                   r, self.s, self.offset is not None)

    def _labels(self):
        """``inputs=``, ``outputs=``, ``name=`` keywords of :attr:`ss`."""
        outputs = self.outputs or signal_names(None, self.n_states_full,
                                               "outputs", "y", self.image_shape)
        return dict(inputs=self.inputs, outputs=outputs, name=self.name)

    # ------------------------------------------------------------ sizes
    @property
    def r(self):
        """Reduced order ``r``."""
        return self.A.shape[0]

    @property
    def n_states_full(self):
        """Dimension ``n`` of the full (pixel) space."""
        return self.basis.shape[0]

    @property
    def n_inputs(self):
        """Number of inputs ``q``."""
        return self.B.shape[1]

    # ------------------------------------------------------------ systems
    @functools.cached_property
    def ss(self):
        """``control.StateSpace(A, B, basis, 0, dt)``: full-field outputs."""
        import control

        return control.StateSpace(self.A, self.B, self.basis,
                                  np.zeros((self.n_states_full, self.n_inputs)),
                                  self.dt, **self._labels())

    @functools.cached_property
    def reduced_ss(self):
        """``control.StateSpace(A, B, I, 0, dt)``: reduced-state outputs."""
        import control

        return control.StateSpace(self.A, self.B, np.eye(self.r),
                                  np.zeros((self.r, self.n_inputs)), self.dt,
                                  inputs=self.inputs, name=self.name)

    # ------------------------------------------------------------ spectrum
    @functools.cached_property
    def _eig(self):
        return np.linalg.eig(self.A)

    @property
    def eigs(self):
        """Eigenvalues of ``A`` (discrete-time), shape (r,)."""
        return self._eig[0]

    @property
    def spectral_radius(self):
        """``max |eigs|``; the paper's error bound assumes it is below one."""
        return float(np.max(np.abs(self.eigs)))

    @property
    def modes(self):
        """Projected DMD modes ``U_r W``, shape (n, r), complex."""
        return self.basis @ self._eig[1]

    @property
    def exact_modes(self):
        """Exact DMDc modes ``Y V_s S_s^-1 U_1s' U_r W`` (Tu et al.; Proctor et al.)."""
        if self.exact_mode_basis is None:
            raise ValueError("this model was built without exact_mode_basis")
        return np.asarray(self.exact_mode_basis) @ self._eig[1]

    def cumulative_energy(self, matrix="omega", convention="squared"):
        """Cumulative energy ``p_v`` of the singular values of ``Omega`` or ``Y``.

        ``p_v = sum_{i<=v} w_i / sum_i w_i`` with ``w = sigma^2`` (squared,
        the paper's criterion) or ``w = sigma`` (plain), for the singular
        values that were computed; the denominator always covers all of them.

        Parameters
        ----------
        matrix : {'omega', 'y'}
            Which SVD.
        convention : {'squared', 'plain'}
            Energy convention.

        Returns
        -------
        numpy.ndarray
            ``p_1, p_2, ...``; ``p[s - 1]`` (or ``p[r - 1]``) is the energy
            kept by the model.

        Examples
        --------
        >>> import numpy as np
        >>> import dmdctrl as dc
        >>> rng = np.random.default_rng(1)
        >>> model = dc.fit_dmdc(rng.standard_normal((5, 30)),
        ...                     rng.standard_normal((2, 29)), r=3, s=4)
        >>> p = model.cumulative_energy("y", "plain")
        >>> p.shape, round(float(p[-1]), 12)
        ((5,), 1.0)
        """
        if matrix not in ("omega", "y"):
            raise ValueError(f"matrix must be 'omega' or 'y', got {matrix!r}")
        if convention not in _ENERGY_CONVENTIONS:
            raise ValueError(f"convention must be one of {_ENERGY_CONVENTIONS}, "
                             f"got {convention!r}")
        values = getattr(self, f"singular_values_{matrix}")
        total = getattr(self, f"total_energy_{matrix}")[
            _ENERGY_CONVENTIONS.index(convention)]
        if not np.isfinite(total):
            raise ValueError(f"the plain-energy total of {matrix} is unknown: "
                             "only leading singular values were computed; refit "
                             "with full_spectrum=True")
        return _cumulative_energy(values, convention, total)

    # ------------------------------------------------------------ maps
    def _as_columns(self, x, name):
        """Full-space data -> ((n, k) matrix, whether it was one snapshot)."""
        x = _real_finite_array(x, name)
        n = self.n_states_full
        if x.ndim == 1 and x.shape[0] == n:
            return x[:, None], True
        if self.image_shape is not None:
            if x.shape == self.image_shape:
                return x.reshape(n, 1), True
            if x.ndim == 3 and x.shape[1:] == self.image_shape:
                return x.reshape(x.shape[0], n).T, False
        if x.ndim == 2 and x.shape[0] == n:
            return x, False
        expected = f"({n},) or ({n}, k)"
        if self.image_shape is not None:
            expected += f", an image {self.image_shape} or a stack (k, *{self.image_shape})"
        raise ValueError(f"{name} must have shape {expected}, got {x.shape}")

    def project(self, x):
        """Reduced coordinates ``z = U_r' x`` of full fields.

        Parameters
        ----------
        x : array_like
            One field ``(n,)`` or image ``(H, W)``, or several ``(n, k)`` /
            ``(k, H, W)``.

        Returns
        -------
        numpy.ndarray, shape (r,) or (r, k)

        Examples
        --------
        >>> import numpy as np
        >>> import dmdctrl as dc
        >>> model = dc.DMDcModel(A=np.eye(1), B=np.ones((1, 1)),
        ...                      basis=np.full((4, 1), 0.5), image_shape=(2, 2))
        >>> model.project(np.ones((2, 2)))
        array([2.])
        """
        columns, single = self._as_columns(x, "x")
        z = self.basis.T @ columns
        return z[:, 0] if single else z

    def reconstruct(self, z):
        """Full fields ``U_r z`` from reduced coordinates (images if shaped).

        Parameters
        ----------
        z : array_like, shape (r,) or (r, k)

        Returns
        -------
        numpy.ndarray
            ``(H, W)`` / ``(k, H, W)`` when the model knows its image shape,
            else ``(n,)`` / ``(n, k)``.

        Examples
        --------
        >>> import numpy as np
        >>> import dmdctrl as dc
        >>> model = dc.DMDcModel(A=np.eye(1), B=np.ones((1, 1)),
        ...                      basis=np.full((4, 1), 0.5), image_shape=(2, 2))
        >>> model.reconstruct([2.0])
        array([[1., 1.],
               [1., 1.]])
        """
        z = _real_finite_array(z, "z")
        if z.ndim not in (1, 2) or z.shape[0] != self.r:
            raise ValueError(f"z must have shape ({self.r},) or ({self.r}, k), "
                             f"got {z.shape}")
        x = self.basis @ z
        if self.image_shape is None:
            return x
        if z.ndim == 1:
            return x.reshape(self.image_shape)
        return x.T.reshape((z.shape[1],) + self.image_shape)

    def predict_reduced(self, z0, U):
        """Open-loop reduced trajectory ``z_(k+1) = A z_k + B u_k (+ offset)``.

        Parameters
        ----------
        z0 : array_like, shape (r,)
            Initial reduced state.
        U : array_like, shape (q, T)
            Inputs, any length ``T >= 0``.

        Returns
        -------
        numpy.ndarray, shape (r, T + 1)

        Examples
        --------
        >>> import numpy as np
        >>> import dmdctrl as dc
        >>> model = dc.DMDcModel(A=[[0.5]], B=[[1.0]], basis=[[1.0]])
        >>> model.predict_reduced([1.0], [[0.0, 1.0]])
        array([[1.  , 0.5 , 1.25]])
        """
        z0 = _real_finite_array(z0, "z0")
        if z0.shape != (self.r,):
            raise ValueError(f"z0 must have shape ({self.r},), got {z0.shape}")
        U = _real_finite_array(U, "U")
        if U.ndim != 2 or U.shape[0] != self.n_inputs:
            raise ValueError(f"U must have shape ({self.n_inputs}, T), got "
                             f"{U.shape}")
        forcing = self.B @ U
        if self.offset is not None:
            forcing += self.offset[:, None]
        z = np.empty((self.r, U.shape[1] + 1))
        z[:, 0] = z0
        for k in range(U.shape[1]):
            z[:, k + 1] = self.A @ z[:, k] + forcing[:, k]
        return z

    def predict(self, x0, U):
        """Open-loop full-field prediction from any initial field.

        The initial field is projected (``z0 = U_r' x0``), the reduced model
        is run with the inputs and lifted back with ``U_r``.

        Parameters
        ----------
        x0 : array_like
            Initial field ``(n,)`` or image ``(H, W)``.
        U : array_like, shape (q, T)
            Inputs, any length ``T >= 0``.

        Returns
        -------
        numpy.ndarray, shape (n, T + 1)
            Column 0 is the projection of `x0`.

        Examples
        --------
        >>> import numpy as np
        >>> import dmdctrl as dc
        >>> model = dc.DMDcModel(A=[[0.5]], B=[[1.0]], basis=[[0.6], [0.8]])
        >>> model.predict([0.6, 0.8], np.zeros((1, 2)))
        array([[0.6 , 0.3 , 0.15],
               [0.8 , 0.4 , 0.2 ]])
        """
        columns, single = self._as_columns(x0, "x0")
        if not single:
            raise ValueError("x0 must be one field (n,) or one image, got "
                             f"shape {np.shape(x0)}")
        return self.basis @ self.predict_reduced(self.basis.T @ columns[:, 0], U)

    def markov_parameters(self, count):
        """Full-space Markov parameters ``U_r A^k B``, ``k = 0 .. count-1``.

        Basis-independent (invariant under any orthogonal change of reduced
        coordinates), so two fits can be compared through them.

        Parameters
        ----------
        count : int
            Number of parameters.

        Returns
        -------
        numpy.ndarray, shape (count, n, q)

        Examples
        --------
        >>> import numpy as np
        >>> import dmdctrl as dc
        >>> model = dc.DMDcModel(A=[[0.5]], B=[[2.0]], basis=[[1.0]])
        >>> model.markov_parameters(3)[:, 0, 0]
        array([2. , 1. , 0.5])
        """
        count = integer_argument(count, "count")
        blocks = np.empty((count, self.r, self.n_inputs))
        blocks[0] = self.B
        for k in range(1, count):
            blocks[k] = self.A @ blocks[k - 1]
        return np.einsum("nr,krq->knq", self.basis, blocks)

    # ------------------------------------------------------------ streaming
    def update(self, images, inputs, *, new_trajectory=False,
               warn_unstable=True):
        """The model updated with a new trajectory segment (streaming DMDc).

        The segment is a trajectory as :func:`fit_dmdc` takes it (``m``
        frames, ``m - 1`` inputs) and continues the recording: its first
        frame is the last frame already seen (checked against the one the
        model keeps), so a model of frames ``0..k`` updated with frames
        ``k..m`` is the model of frames ``0..m``.  The new pairs are folded
        into :attr:`streaming` by Brand's incremental SVD,
        ``O(n (s + k)^2)`` for ``k`` frames; ranks, forgetting factor and
        buffer are the state's (:class:`StreamingDMDc` explains them and
        the approximation under truncation).  This model is unchanged.

        Parameters
        ----------
        images : array_like
            ``(m, H, W)`` image stack or ``(n, m)`` snapshots, ``m >= 2``.
        inputs : array_like, shape (q, m - 1) or (m - 1,)
            Inputs between the frames.
        new_trajectory : bool, optional
            The segment is a separate trajectory (its frame 0 need not be
            the last frame seen; no pair joins the two).  Default False.
        warn_unstable : bool, optional
            Emit :class:`UnstableModelWarning` when the updated model's
            spectral radius exceeds 1 (default True).

        Returns
        -------
        DMDcModel
            The model of all data seen, with the new :attr:`streaming`
            state; ``dt``, image shape and signal names are this model's.

        Raises
        ------
        ValueError
            The model has no :attr:`streaming` state (made by
            :class:`StreamingDMDc`), or the segment is unlike the data:
            another pixel count, image shape or input count, fewer than 2
            frames, a first frame other than the last frame seen.

        Examples
        --------
        >>> import numpy as np
        >>> import dmdctrl as dc
        >>> rng = np.random.default_rng(0)
        >>> X, U = rng.standard_normal((4, 61)), rng.standard_normal((2, 60))
        >>> first = dc.StreamingDMDc(r=4, s=6).update(X[:, :31], U[:, :30])
        >>> model = first.update(X[:, 30:], U[:, 30:])     # frames 30..60
        >>> batch = dc.fit_dmdc(X, U, r=4, s=6, svd_method="exact")
        >>> bool(np.allclose(model.markov_parameters(4),
        ...                  batch.markov_parameters(4), atol=1e-10))
        True
        """
        from ._streaming import updated_model

        return updated_model(self, images, inputs, new_trajectory,
                             warn_unstable)

    # ------------------------------------------------------------ storage
    def save(self, path):
        """Write the model to a ``.npz`` file (plain arrays, no pickle), atomically.

        The file is written under a temporary name in the same directory,
        flushed to disk and renamed over `path` in one step: a crash, a kill
        or a full disk during the write leaves the previous file intact
        (at worst a hidden ``.NAME.npz.*.partial`` next to it).  A symbolic
        link at `path` is replaced, not written through.

        Parameters
        ----------
        path : str or path-like
            Target file; ``.npz`` is appended if missing, as NumPy does
            (:meth:`load` accepts the same name).

        Raises
        ------
        IsADirectoryError
            `path` (or `path` + ``.npz``) is an existing directory.

        Examples
        --------
        >>> import os, tempfile
        >>> import numpy as np
        >>> import dmdctrl as dc
        >>> model = dc.DMDcModel(A=[[0.5]], B=[[2.0]], basis=[[1.0]], dt=0.1)
        >>> path = os.path.join(tempfile.mkdtemp(), "model")
        >>> model.save(path)                       # writes model.npz
        >>> dc.DMDcModel.load(path).dt
        0.1
        """
        name = os.fspath(path)
        if os.path.isdir(name):
            raise IsADirectoryError(f"path {name!r} is a directory, not a model file")
        if not str(name).endswith(".npz"):
            name = f"{name}.npz"
        fields = {}
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if field.name == "image_shape":
                value = np.asarray(value if value is not None else (), dtype=np.int64)
            elif field.name in ("svd_methods", "inputs", "outputs", "name"):
                if value is None:
                    continue
                value = np.asarray(value, dtype=str)
            elif field.name == "s":
                if value is None:
                    continue
                value = np.asarray(value, dtype=np.int64)
            elif value is None:
                continue
            elif field.name == "streaming":
                fields.update(value._file_fields())
                continue
            else:
                # Real floats only: an object array would need pickle to load.
                value = np.asarray(value, dtype=float)
            fields[field.name] = value
        # (No allow_pickle=False here: NumPy < 2.1 would store it as an array;
        # the conversions above leave nothing to pickle.)
        write_file_atomically(name, lambda handle: np.savez(
            handle, format_version=_FORMAT_VERSION, **fields))

    @classmethod
    def load(cls, path):
        """Read a model written by :meth:`save` (``allow_pickle=False``).

        The content is validated as on construction; every error names the
        file and the field.

        Parameters
        ----------
        path : str or path-like
            The file; when it does not exist, the name with ``.npz`` appended
            (what :meth:`save` wrote).

        Returns
        -------
        DMDcModel

        Raises
        ------
        ValueError
            Not a model file of this format, a missing field, or invalid
            content (NaN, complex data, ``dt <= 0``, bad shapes, ...).

        Examples
        --------
        See :meth:`save`.
        """
        name = os.fspath(path)
        if not os.path.exists(name) and os.path.isfile(f"{name}.npz"):
            name = f"{name}.npz"
        try:
            data = np.load(name, allow_pickle=False)
        except (zipfile.BadZipFile, EOFError) as error:
            raise ValueError(f"path {name!r} is not a complete DMDcModel file "
                             f"({error})") from None
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise ValueError(f"path {name!r} is not a DMDcModel file (.npz)")
        with data:
            version = _item(data["format_version"]) if "format_version" in data else None
            if version != _FORMAT_VERSION:
                raise ValueError(f"path {name!r} is not a DMDcModel file of "
                                 f"format {_FORMAT_VERSION} (found {version!r})")
            kwargs = {}
            state = _stored_streaming_state(data, name)
            if state is not None:
                kwargs["streaming"] = state
            for field in dataclasses.fields(cls):
                if field.name not in data:
                    continue
                try:
                    kwargs[field.name] = data[field.name]
                except ValueError as error:   # an object array: pickle refused
                    raise ValueError(f"path {name!r}: field {field.name}: "
                                     f"{error}") from None
        missing = [field for field in _REQUIRED_FIELDS if field not in kwargs]
        if missing:
            raise ValueError(f"path {name!r} lacks the field(s) {', '.join(missing)}")
        for field in ("dt", "s"):
            if field in kwargs:
                kwargs[field] = _item(kwargs[field])
        for field in ("svd_methods", "inputs", "outputs"):
            if field in kwargs:
                kwargs[field] = tuple(np.ravel(kwargs[field]).tolist())
        try:
            return cls(**kwargs)
        except (TypeError, ValueError) as error:
            raise ValueError(f"path {name!r}: {error}") from None


def _check_streaming_state(state, n, q, r, s, affine):
    """Refuse a :class:`StreamingState` that is not this model's."""
    from ._streaming import StreamingState

    if not isinstance(state, StreamingState):
        raise TypeError(f"streaming must be a StreamingState or None, got "
                        f"{type(state).__name__}")
    mine = (n, q, r, s, affine)
    theirs = (state.n_states, state.n_inputs, state.r, state.s, state.affine)
    if mine != theirs:
        raise ValueError(f"streaming state is of another model: (n, q, r, s, "
                         f"affine) = {theirs}, the model's {mine}")


def _stored_streaming_state(data, name):
    from ._streaming import _state_from_file

    try:
        return _state_from_file(data, name)
    except (TypeError, ValueError) as error:
        raise ValueError(f"path {name!r}: {error}") from None
