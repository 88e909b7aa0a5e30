"""Fitting: :func:`fit_dmdc` (the reduced model) and :func:`dmdc_factors`.

Both read the data through ``_snapshots``; :func:`fit_dmdc` validates, asks
``_svd`` for the two truncated SVDs and projects (equations on the theory
page of the documentation, "DMD with control").
"""

import dataclasses
import numbers
import warnings

import numpy as np
import scipy.linalg

from .._validation import integer_argument
from . import _blocked
from ._model import DMDcModel, UnstableModelWarning
from ._snapshots import _trajectory_snapshots, _with_constant_input
from ._svd import (SVDOptions, _check_numerical_rank, _exact_svd,
                   float32_threading,
                   _rank_request, optimal_hard_threshold_rank, truncated_svds)


def fit_dmdc(X, U=None, r=None, s=None, *, dt=1.0, energy="squared",
             svd_method="auto", svd_tolerance=1e-6, svd_noise_tolerance=0.1,
             oversampling=20, max_iterations=30, full_spectrum=False, seed=0,
             warn_unstable=True, affine=False, inputs=None, outputs=None,
             name=None):
    """Identify a reduced linear model from snapshots by projected DMDc.

    Parameters
    ----------
    X : array_like or list of (X_i, U_i)
        Snapshots ``(n, m)`` (time along the last axis) or an image stack
        ``(m, H, W)`` (pixels flattened row-major; the model remembers
        ``(H, W)``).  Or a list of trajectories ``[(X_1, U_1), ...]`` (then
        `U` is None): snapshot pairs are formed inside each trajectory only.
        A ``dask.array`` (either layout, chunked along pixels) or an
        :class:`~dmdctrl.ImageStack` from :func:`~dmdctrl.read_images` is
        fitted out of core, never loaded whole (see Notes).
    U : array_like, shape (q, m - 1) or (m - 1,)
        Inputs; column ``k`` acts between snapshots ``k`` and ``k + 1`` (1-D:
        a single input).  Time-major data (``X`` (m, n), ``U`` (m - 1, q))
        is refused, or warned about when its shapes also fit, naming ``X.T``.
    r : int, float, 'auto' or None
        Order of the model = rank of the ``Y`` truncation.  An int is the
        rank, a float in (0, 1] the smallest rank whose cumulative energy
        ``p_v`` reaches it (1.0 = the numerical rank), None means the
        threshold :data:`DEFAULT_ENERGY` (0.9999) in the convention `energy`.
        'auto': the optimal hard threshold for noisy data (Gavish-Donoho,
        unknown noise level): the singular values of ``Y`` above
        ``omega(beta)`` times their median; costs one values-only SVD of
        ``Y`` more (theory page, "The noise floor").
    s : int, float or None
        Truncation rank of ``Omega = [X; U]``, same conventions as `r`.
    dt : float, keyword-only
        Sampling time of the returned systems.
    energy : {'squared', 'plain'}
        Convention for energy thresholds: ``p_v = sum_{i<=v} sigma_i^2 /
        sum sigma_i^2`` (the paper's) or the same with plain ``sigma_i``.
    svd_method : {'auto', 'exact', 'randomized', 'gram'}
        How the leading singular triplets are found: LAPACK's thin SVD
        ('exact'), a checked block Krylov approximation ('randomized'), or
        the latter on large problems with the former as fallback ('auto',
        default); see Notes.  'gram': the out-of-core engine on data in
        memory (the default for lazy `X`; 'auto' on its small factor):
        float32 data stay float32, peak memory is the data plus ``O(m^2 +
        n (2 s + r))``, accurate while the retained singular values stay
        above about ``sqrt(eps / svd_tolerance)`` times the largest (see
        Notes).  Float32 snapshots with more pixels than snapshots stay
        float32 under 'auto' and 'randomized' too: the Krylov SVD then runs
        its products with the data in single precision (the small factors
        in float64), an approximation accepted at the float32 data's own
        precision (see Notes); 'auto' takes it when the snapshots are at
        least 16 times the Krylov block (``max(r, s) + oversampling``)
        and the ranks are explicit, and else, or when it is not accepted
        within `max_iterations` steps, the Gram engine.  Float64 data are
        not affected.
    svd_tolerance : float
        Accuracy required by the acceptance check of the randomized SVD
        (default 1e-6; see Notes).
    svd_noise_tolerance : float or None
        The randomized SVD's test for noisy data (default 0.1): when the
        data outside the Krylov basis look like white noise (a flat tail),
        its triplets are also accepted once one more Krylov step changes
        their residual norms by at most this fraction of the noise's
        estimated norm -- the residual has reached the noise floor, which
        no affordable basis resolves.  None: only the `svd_tolerance` test
        (noisy data then usually fall back to the exact SVD).  See Notes.
    oversampling : int
        Extra columns in the Krylov block (default 20); also how many
        trailing Ritz values are not trusted for rank selection.
    max_iterations : int
        Krylov steps before giving up on the randomized SVD (default 30).
    full_spectrum : bool
        Also compute every singular value of ``Omega`` and ``Y`` (values only,
        costs about a thin SVD each) so that :meth:`DMDcModel.cumulative_energy`
        works in the plain convention after a randomized fit.
    seed : int or numpy.random.Generator
        Randomness of the randomized SVD (default 0: deterministic).
    warn_unstable : bool
        Emit :class:`UnstableModelWarning` when the spectral radius exceeds 1.
    affine : bool
        Also identify a constant term ``c`` (``z+ = A z + B u + c``), as the
        input matrix column of an extra input pinned to 1 (a row of ones in
        ``Omega``, which then has ``n + q + 1`` rows): data recorded with an
        ambient or bias offset.  The model carries it as
        :attr:`DMDcModel.offset`; its `B` and ``n_inputs`` are the physical
        inputs' only.  Default False.
    inputs, outputs : str or list of str, optional
        Signal names, python-control style (:attr:`DMDcModel.inputs`): a
        prefix ``'heater'`` (``heater[0], heater[1], ...``; image outputs
        ``prefix[row,col]``) or one name per input / pixel.  Kept by
        :attr:`DMDcModel.ss` and through :meth:`DMDcModel.save`.
    name : str, optional
        System name of :attr:`DMDcModel.ss`.

    Returns
    -------
    DMDcModel

    Warns
    -----
    UnstableModelWarning
        The spectral radius exceeds 1 (with `warn_unstable`).
    UserWarning
        ``B`` (with ``r >= q``) has numerical rank below ``q``: singular
        values under ``sqrt(eps)`` times the largest.  The data do not
        separate every input's effect (too few pairs, inputs that move
        together or not at all, or an ``r`` too large for the data), and
        ``KalmanFilter(disturbance='input')`` would later refuse the
        model as not detectable.

    Raises
    ------
    ValueError
        NaN/inf or complex data, 1-D arrays, mismatched lengths, ranks beyond
        ``min(rows, columns)`` or beyond the numerical rank of ``Omega`` /
        ``Y``, thresholds outside (0, 1], unknown options; with
        ``svd_method='randomized'``, a failed accuracy check.
    TypeError
        `r` or `s` neither an int, a float nor None.

    Notes
    -----
    The two truncated SVDs dominate the cost; no ``n x n`` (or ``m x m``)
    matrix is formed.  How 'randomized' works, what its acceptance check
    tests and when 'auto' falls back to 'exact' is explained on the theory
    page, :ref:`the two truncated SVDs <theory-truncated-svds>`.

    Lazy `X` (dask, or an image file; needs ``dmdctrl[dask]``) is read
    twice, one block of pixels over all frames per task, on the default
    dask scheduler or a ``dask.distributed`` client: a Gram pass ``D' D``
    (float64), whose small pivoted-Cholesky factor has the singular values
    and right vectors of ``Omega`` and ``Y`` (the SVD options above apply to
    it), and a pass for the left vectors.  The Gram matrix squares the
    condition number: a retained singular value ``sigma_k`` is resolved to
    about ``eps (sigma_1 / sigma_k)^2`` (relative), and a
    :class:`UserWarning` says when that exceeds `svd_tolerance`; on the
    reference plate the model equals the exact in-memory fit to 6e-13
    (:ref:`out-of-core identification <theory-out-of-core>`).  Peak memory
    is a block per thread plus ``O(m^2 + n (2 s + r))``: wrapping an
    in-memory float32 stack in ``dask.array.from_array`` is also the
    lean way to fit it in memory.

    Tall float32 `X` in memory under 'auto' (or 'randomized') is never
    copied to float64: each Krylov pass is a single-precision product
    ``D W`` or ``D' Q`` with a thin float64 factor cast to float32, about
    ``2 n m (max(r, s) + oversampling)`` flops per step instead of the
    Gram product's ``n m^2``.  Single precision limits the residuals
    ``R = M V - U S`` of the Ritz triplets to about the float32 rounding
    of the data, ``u ||M||_F`` (``u = 2^-24``), so besides the usual tests
    the triplets are accepted once ``||R||_2 <= u ||M||_F /
    svd_noise_tolerance``: they are then exact singular triplets of a
    matrix within ten times (by default) the data's own rounding of ``M``.
    The knobs are `svd_noise_tolerance` (None turns this test off, and
    'auto' then uses the Gram engine) and `max_iterations` (the Krylov
    steps, each two passes over the data).  On the benchmark plate
    (65,536 px x 4,000 frames) the model's Markov parameters differ from
    the Gram engine's by 3e-7 (relative) and its validation error is the
    same to five digits
    (:ref:`float32 snapshots <theory-float32-krylov>`).

    Examples
    --------
    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> plant = dc.HeatPlant2D(grid_shape=12, heater_positions=[[3, 3], [7, 8]],
    ...                        window=((1, 11), (1, 11)))
    >>> u = dc.random_steps(2, 300, hold=10, seed=0)
    >>> images = plant.observe(plant.simulate(u))
    >>> model = dc.fit_dmdc(images, u, r=6, s=8)
    >>> model.A.shape, model.B.shape, model.basis.shape, model.image_shape
    ((6, 6), (6, 2), (100, 6), (10, 10))
    >>> bool(model.spectral_radius < 1)
    True
    >>> named = dc.fit_dmdc(images, u, r=6, s=8, inputs="heater", name="plate")
    >>> named.ss.input_labels, named.ss.output_labels[:2], named.ss.name
    (['heater[0]', 'heater[1]'], ['y[0,0]', 'y[0,1]'], 'plate')

    Out of core: the same fit from a dask array chunked in bands of rows.

    >>> import dask.array as da
    >>> lazy = dc.fit_dmdc(da.from_array(images, chunks=(-1, 2, -1)), u, r=6, s=8)
    >>> bool(np.allclose(lazy.markov_parameters(5), model.markov_parameters(5)))
    True
    """
    options = SVDOptions(method=svd_method, energy=energy,
                         tolerance=svd_tolerance,
                         noise_tolerance=svd_noise_tolerance,
                         oversampling=oversampling,
                         max_iterations=max_iterations, seed=seed)
    if not (isinstance(dt, numbers.Real) and np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive finite number, got {dt!r}")
    if not isinstance(affine, (bool, np.bool_)):
        raise TypeError(f"affine must be True or False, got {affine!r}")
    if isinstance(r, str) and r != "auto":
        raise ValueError(f"r must be an int, a float in (0, 1], 'auto' or "
                         f"None, got {r!r}")
    data = _trajectory_snapshots(X, U, keep_float32=svd_method in (
        "auto", "gram", "randomized"))
    if affine:
        data = _with_constant_input(data)
    omega_shape, y_shape = data.shapes
    requests = None if isinstance(r, str) else (
        _rank_request(s, "s", min(omega_shape)),
        _rank_request(r, "r", min(y_shape)))
    data, route = _float32_route(data, requests, options)
    svds = None
    if route == "krylov32":
        # float32 kept: the Krylov SVD in single-precision products; 'auto'
        # falls back on the Gram engine (float32 too), not the exact SVDs
        with float32_threading():
            svds = truncated_svds(data, requests, options,
                                  fallback=svd_method != "auto")
        route = "gram" if svds is None else route
    lazy = route == "gram" or _blocked.is_lazy(data.D)
    if lazy:
        data = _blocked.GramSnapshots.from_snapshots(data)
    if requests is None:
        r = (data.hard_threshold_rank() if lazy
             else optimal_hard_threshold_rank(data.Y))
        requests = (_rank_request(s, "s", min(omega_shape)),
                    _rank_request(r, "r", min(y_shape)))
    if svds is None:
        svds = (_blocked.blocked_svds if lazy else truncated_svds)(
            data, requests, options)
    model = _model_from_svds(data, svds, dt, full_spectrum, bool(affine))
    if warn_unstable and model.spectral_radius > 1.0:
        warnings.warn(f"identified model is unstable: spectral radius "
                      f"{model.spectral_radius:.6g} > 1 (the DMD error bound "
                      "assumes a stable plant)", UnstableModelWarning,
                      stacklevel=2)
    _warn_if_input_rank_deficient(model.B)
    if inputs is not None or outputs is not None or name is not None:
        # The model's own checks name the argument (and run after the fit:
        # the counts are the data's).
        model = dataclasses.replace(model, inputs=inputs, outputs=outputs,
                                    name=name)
    return model


#: Singular values of B below this fraction of the largest count as lost.
INPUT_RANK_TOLERANCE = float(np.sqrt(np.finfo(float).eps))


def _warn_if_input_rank_deficient(B):
    """UserWarning when ``B`` (``r x q``, ``r >= q``) loses numerical rank.

    The data then do not separate the inputs' effects, and an input
    disturbance model (``KalmanFilter(disturbance='input')``) is later
    refused as not detectable.  Models with fewer states than inputs
    (``r < q``) cannot have full column rank by construction and are not
    warned about.  One SVD of the small ``B``.
    """
    r, q = B.shape
    if q == 0 or r < q:
        return
    values = np.linalg.svd(B, compute_uv=False)
    rank = int(np.count_nonzero(values > INPUT_RANK_TOLERANCE * values[0]))
    if rank < q:
        warnings.warn(
            f"the identified B ({r} x {q}) has numerical rank {rank} < q = "
            f"{q} inputs (singular values from {values[0]:.3g} down to "
            f"{values[-1]:.3g}): the data do not separate the effect of "
            f"every input, and an input disturbance model "
            f"(KalmanFilter(disturbance='input')) will not be detectable; "
            f"record more pairs, excite the inputs more richly (independent "
            f"steps per input), or choose a smaller r", UserWarning,
            stacklevel=3)


def _float32_route(data, requests, options):
    """``(data, route)``: how in-memory float32 `data` are fitted.

    'float64' (float64 or lazy data, as before, and 'exact': a float64
    copy), 'gram' (the Gram engine, float32 kept; ``svd_method='gram'``)
    or 'krylov32' (the Krylov SVD on the float32 snapshots, float32 kept,
    its products in single precision).  'randomized' takes 'krylov32';
    'auto' takes it for tall float32 snapshots (more pixels than
    snapshots) when :func:`_krylov_pays` and the ranks are explicit (an
    energy threshold in the plain convention or ``r='auto'`` needs every
    singular value: the Gram engine's small factor has them), and the Gram
    engine for other tall ones.  Their own precision (``6e-8`` relative)
    resolves no singular value below about ``1e-7 sigma_1``; both routes
    keep them float32 and peak near the data, where the exact engine needs
    a float64 copy and more.  Other float32 data are cast.
    """
    method = options.method
    if _blocked.is_lazy(data.D) or data.D.dtype != np.float32:
        return data, "gram" if method == "gram" else "float64"
    if method in ("gram", "randomized"):
        return data, "krylov32" if method == "randomized" else "gram"
    if method == "auto" and data.n_states > data.n_pairs:
        plain = options.energy == "plain" and requests is not None and any(
            kind == "energy" for kind, _ in requests)
        # without the noise-floor tests nothing accepts single-precision
        # residuals: straight to the Gram engine
        if (requests is None or plain or options.noise_tolerance is None
                or not _krylov_pays(data, requests, options)):
            return data, "gram"
        return data, "krylov32"
    return dataclasses.replace(data, D=data.D.astype(float)), "float64"


#: 'auto' prefers the float32 Krylov SVD to the Gram engine from this many
#: pairs per Krylov column on (measured: see :func:`_krylov_pays`).
_KRYLOV_MIN_PAIRS_PER_COLUMN = 16


def _krylov_pays(data, requests, options):
    """Whether the Krylov SVD beats the Gram product on tall float32 data.

    The Gram engine costs ``n m^2`` flops; a Krylov step two products of
    ``n m b`` (``b`` the block: the larger rank plus the oversampling),
    in single precision; a few steps are needed.  The Krylov SVD wins
    when ``m`` is many times ``b``: on a 16,384-pixel crop of the benchmark
    plate (``b = 70``, one BLAS thread) it takes 1.4 and 1.2 times the Gram
    engine's time at ``m = 10 b`` and ``14 b``, 0.65 times at ``20 b`` and
    0.29 times at ``57 b`` (the 4,000-frame benchmark).
    """
    wanted = max(value if kind == "rank" else options.initial_rank
                 for kind, value in requests) + options.oversampling
    return (min(data.n_states, data.n_pairs) >= options.auto_min_size
            and data.n_pairs >= _KRYLOV_MIN_PAIRS_PER_COLUMN * wanted)


def _model_from_svds(data, svds, dt, full_spectrum, affine=False):
    """The :class:`DMDcModel` of `data` from its :class:`~._svd.SVDResult`.

    With `affine`, the last input of `data` is the bias row of ones and its
    column of ``B~`` becomes the model's offset.
    """
    for name, svd, rank, label, shape in zip(
            "sr", (svds.omega, svds.y), (svds.s, svds.r), ("Omega", "Y"),
            data.shapes):
        _check_numerical_rank(svd.s, rank, name, label, shape, hint=(
            f"; choose a smaller {name} or an energy threshold"))
    omega_values, omega_energy = _spectrum(
        svds.omega, lambda: data.omega(), full_spectrum, data.squared_norms[0])
    y_values, y_energy = _spectrum(
        svds.y, lambda: data.Y, full_spectrum, data.squared_norms[1])
    basis = np.ascontiguousarray(svds.y.U)
    A, B, exact_mode_basis = _projected_operators(
        data.n_states, svds.omega.U, svds.omega.s[:svds.s], svds.Y_V, basis)
    offset = None
    if affine:
        B, offset = np.ascontiguousarray(B[:, :-1]), B[:, -1].copy()
    return DMDcModel(
        A=A, B=B, offset=offset, basis=basis, dt=dt, s=svds.s, image_shape=data.image_shape,
        exact_mode_basis=exact_mode_basis,
        singular_values_omega=omega_values, singular_values_y=y_values,
        total_energy_omega=omega_energy, total_energy_y=y_energy,
        svd_methods=(svds.omega.method, svds.y.method))


def _spectrum(svd, matrix, full_spectrum, squared_norm):
    """Singular values a model keeps and ``(sum sigma^2, sum sigma)`` of all.

    With `full_spectrum`, every singular value of ``matrix()`` (values only)
    when `svd` holds only leading ones; the plain sum is NaN when unknown.
    """
    values = svd.s
    if full_spectrum and not svd.complete:
        values = scipy.linalg.svd(matrix(), compute_uv=False, check_finite=False)
    complete = full_spectrum or svd.complete
    return values, (squared_norm, float(values.sum()) if complete else np.nan)


def _projected_operators(n_states, omega_U, omega_s, Y_V, basis):
    """``(A~, B~, Y V_s S_s^-1 U_1s' U_r)`` of projected DMDc, from thin factors.

    `omega_U`, `omega_s` are the leading ``s`` left singular vectors and values
    of ``Omega = [X; U]``, `Y_V` is ``Y V_s`` and `basis` the ``n x r``
    matrix ``U_r``.
    """
    lifted = Y_V / omega_s                      # Y V_s S_s^-1, (n, s)
    exact_mode_basis = lifted @ (omega_U[:n_states].T @ basis)
    A = basis.T @ exact_mode_basis
    B = (basis.T @ lifted) @ omega_U[n_states:].T
    return A, B, exact_mode_basis


@dataclasses.dataclass(frozen=True, eq=False)
class DMDcFactors:
    """The full-order DMDc estimates of a fit, as their rank-``s`` factors.

    With the thin SVD ``Omega = [X; U] ~ U_s Sigma_s V_s'`` truncated at
    rank ``s`` and ``U_s = [U1; U2]`` split after the ``n`` state rows,
    ``A_hat = G U1'`` and ``B_hat = G U2'`` where ``G = Y V_s Sigma_s^-1``
    (the paper, Section 2).  ``A_hat`` is ``n x n`` and never formed.

    Attributes
    ----------
    G : ndarray, shape (n, s)
        ``Y V_s Sigma_s^-1``.
    U1 : ndarray, shape (n, s)
        State rows of the left singular vectors of ``Omega``.
    U2 : ndarray, shape (q, s)
        Input rows of the left singular vectors of ``Omega``.
    singular_values : ndarray, shape (s,)
        The retained singular values of ``Omega``.
    n_pairs : int
        Number of snapshot pairs ``m`` in the data.
    image_shape : tuple of int or None
        ``(H, W)`` when the data were an image stack.

    Examples
    --------
    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> X, U = np.array([[1.0, 0.5, 0.25, 0.125]]), np.zeros((1, 3))
    >>> factors = dc.dmdc_factors(X, U, s=1)    # x+ = 0.5 x, no input effect
    >>> round(float(factors.apply_A_hat(np.ones(1))[0]), 12)
    0.5
    """

    G: np.ndarray
    U1: np.ndarray
    U2: np.ndarray
    singular_values: np.ndarray
    n_pairs: int
    image_shape: tuple = None

    @property
    def s(self):
        """Truncation rank of ``Omega``."""
        return self.G.shape[1]

    @property
    def n_states(self):
        """Rows of the snapshots ``n``."""
        return self.G.shape[0]

    @property
    def n_inputs(self):
        """Number of inputs ``q``."""
        return self.U2.shape[0]

    @property
    def B_hat(self):
        """The ``(n, q)`` input matrix estimate ``G U2'``."""
        return self.G @ self.U2.T

    def apply_A_hat(self, x):
        """``A_hat @ x`` through the factors, never forming ``A_hat``.

        Parameters
        ----------
        x : ndarray, shape (n,) or (n, k)
            Vector(s) to multiply.

        Returns
        -------
        ndarray
            ``G (U1' x)``, same shape as `x`.
        """
        return self.G @ (self.U1.T @ x)


def dmdc_factors(X, U=None, s=None):
    """Rank-``s`` factors of the full-order DMDc estimates ``A_hat``, ``B_hat``.

    The exact (LAPACK) thin SVD of ``Omega = [X; U]``, truncated at `s`:
    what :func:`fit_dmdc` projects onto its basis, kept at full order for
    analyses that need it (the error bound of :mod:`dmdctrl.bounds`).

    Parameters
    ----------
    X : array_like or list of (X_i, U_i)
        Snapshots, in any layout :func:`fit_dmdc` accepts.
    U : array_like, shape (q, m) or None
        Inputs (None when `X` is a list of trajectories).
    s : int
        Truncation rank of ``Omega``, ``1 <= s <= min(n + q, m)`` and at most
        its numerical rank.

    Returns
    -------
    DMDcFactors

    Raises
    ------
    ValueError
        Bad data (as :func:`fit_dmdc`) or `s` outside the valid range.

    Examples
    --------
    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> rng = np.random.default_rng(0)
    >>> A, B = np.diag([0.9, 0.5, 0.2]), rng.standard_normal((3, 2))
    >>> U = rng.standard_normal((2, 40))
    >>> X = np.zeros((3, 41))
    >>> for k in range(40):
    ...     X[:, k + 1] = A @ X[:, k] + B @ U[:, k]
    >>> factors = dc.dmdc_factors(X, U, s=5)     # s = n + q: the data are exact
    >>> bool(np.allclose(factors.apply_A_hat(np.eye(3)), A))
    True
    >>> bool(np.allclose(factors.B_hat, B))
    True
    """
    data = _trajectory_snapshots(X, U)
    rows, pairs = data.shapes[0]
    s = integer_argument(s, "s", why=f" (the Omega rank, at most "
                         f"min(n + q, m) = {min(rows, pairs)})")
    if s > min(rows, pairs):
        raise ValueError(f"s must be at most min(n + q, m) = {min(rows, pairs)},"
                         f" got {s}")
    omega = _exact_svd(data.omega())
    _check_numerical_rank(omega.s, s, "s", "Omega", (rows, pairs))
    G = (data.Y @ omega.Vt[:s].T) / omega.s[:s]
    return DMDcFactors(G=G, U1=omega.U[:data.n_states, :s],
                       U2=omega.U[data.n_states:, :s],
                       singular_values=omega.s[:s].copy(), n_pairs=pairs,
                       image_shape=data.image_shape)
