"""State estimation on the reduced state of a model: a Kalman filter for cameras.

:class:`KalmanFilter` estimates the reduced state ``x`` of a discrete model
``x+ = A x + B u``, ``y = C x + v`` (a :class:`~dmdctrl.dmd.DMDcModel`, whose
``C`` is the orthonormal basis ``U_r``, or a discrete ``control.StateSpace``
whose ``C`` has full column rank) from camera images, optionally together
with a constant disturbance for offset-free tracking (Pannocchia and
Rawlings, 2003):

- ``disturbance="input"``: unknown constant heater offsets ``d`` (one per
  input), ``x+ = A x + B (u + d)``, ``y = C x``;
- ``disturbance="input_gain"``: unknown constant relative heater gain
  errors ``theta`` (heater ``i`` delivers ``(1 + theta_i) u_i``), ``x+ = A x
  + B u + B diag(u) theta``: the equivalent input offset ``theta * u``
  follows the input at once instead of lagging it when the input changes
  (a drifted or weak heater).  The model is linear time-varying (``B_d = B
  diag(u)``), so the covariance is propagated every step (``steady_state``
  does not apply);
- ``disturbance="output"``: a constant offset ``d`` of the field in the
  reduced coordinates, ``x+ = A x + B u``, ``y = C (x + d)``;
- ``disturbance="combined"``: all three kinds of mismatch at once, ``d =
  [theta; c; d_o]`` with ``x+ = A x + B ((1 + theta) u + c)``, ``y = C (x
  + N d_o)``: relative heater gains ``theta`` (a gain error, exact when
  the input changes), heater offsets ``c`` (a heat load, an ambient
  change: additive, whatever the input) and output offsets ``d_o`` in the
  ``r - rank G`` reduced directions ``N`` that no steady input reaches
  (:func:`unreachable_directions`, ``G = (I - A)^-1 B``).  The offsets
  ``[c; d_o]`` are ``r`` random walks, as many as the measured
  coordinates, and the augmented model without ``theta`` is detectable
  (checked).  The gains are constant parameters with the prior
  ``initial_disturbance_std``, told apart from ``c`` only by changes of the input
  (at a constant input only ``theta * u + c`` is seen: without a walk
  of their own the gains' variance stays at most the prior, and with one
  it is kept there).  A time-varying filter, as
  ``'input_gain'``; the noise levels of the walks follow the camera noise
  (:func:`default_disturbance_std`);
- ``None``: no disturbance.

The disturbance is a random walk driven by ``disturbance_std``.  In all
cases the augmented state ``[x; d]`` is seen through ``y = C H [x; d]`` with
a small ``H`` (``[I 0]``, ``[I I]`` or ``[I 0 0 N]``), so every pixel-sized product is
``C' W C`` (``r x r``, ``W = R^-1``) or ``C' W y`` (``r``): the filter never
forms a ``p x p`` matrix.  With a scalar ``measurement_std`` ``sigma`` and an
orthonormal ``C``, ``C' W C = I / sigma^2``; per-pixel stds give
``(C * w[:, None]).T @ C`` once.  The pixel measurement is then equivalent
to the reduced measurement ``(C'WC)^-1 C'W y = H [x; d] + e`` with
covariance ``(C'WC)^-1``, which is what the Riccati equation sees.

Missing pixels (NaN or inf in the image, or ``mask=False``) drop their rows:
``C' W C`` loses their rank-one terms (a downdate over the missing rows
only) and the update is the information-form update on the remaining rows,
i.e. weighted least squares on the valid pixels combined with the prior.  A
measurement whose valid rows do not determine the state (fewer than ``r``,
or rank deficient) raises a ``ValueError``.

The output residual (``residual_std``): the reduced model explains only the
part of an image inside the span of ``C``, and near the heaters it misses
the field by more than the camera noise.  With `residual_std` the filter
also tracks, per pixel, the residual ``rho = y - C (x + C_d d)`` of each
corrected estimate as a random walk seen through the camera noise: a
scalar Kalman filter per pixel with the steady-state gain
``g = P / (P + sigma^2)``, ``P = (w^2 + sqrt(w^4 + 4 w^2 sigma^2)) / 2``
(``w`` = `residual_std`, ``sigma`` = `measurement_std`), run after the
reduced update (a two-stage approximation of the joint filter: the
residual does not feed back into ``[x; d]``).  An MPC with such an
estimator bounds ``C x_k + rho`` instead of ``C x_k`` (constraint
adaptation): the true pixels, not the model's, meet ``y_max`` at steady
state (:ref:`constraint-adaptation`).

The uncertainty back-off (``uncertainty_backoff``): at a constant input
``u`` the model with the disturbance ``d`` settles at ``G u + J(u) d`` in
the measured coordinates, so the error of the estimate ``d`` (covariance
``P_dd``) moves the steady pixels by ``C J(u) e``, of per-pixel variance
``C_i J P_dd J' C_i'`` -- an ``r x r`` matrix ``S = J P_dd J'`` and a
row-wise product with ``C``, never a ``p x p`` matrix
(:meth:`KalmanFilter.steady_output_std`).  Minus the steady filter's own
``P_dd`` it is the uncertainty the filter has not yet shed: for
``'combined'`` the split between a heater's gain and its offset before
the input has changed.  An MPC with such an estimator lowers its upper
output bounds by ``uncertainty_backoff`` times that std at its target's
input: tight while the filter is learning, free once it has converged.
"""

import dataclasses

import numpy as np
import scipy.linalg

from ._disturbance import (COMBINED_OFFSET_WALK, COMBINED_OUTPUT_WALK,  # noqa: F401
                           DISTURBANCE_MODELS, GAIN_MODELS, INITIAL_GAIN_STD,
                           INITIAL_OFFSET_STD, _RANK_TOL, _std_vector,
                           check_detectable, default_disturbance_std,
                           disturbance_matrices, random_walk_gain,
                           residual_walk_std, steady_state_map,
                           unreachable_directions)
from ._estimator_swap import carried_filter
from ._threads import blas_threads_argument, limited_blas
from ._validation import (nonnegative_or_none, real_scalar, signal_names,
                          system_name)
from .systems import dense_model

__all__ = ["KalmanFilter", "NoiseEstimate", "noise_from_residuals"]

@dataclasses.dataclass(frozen=True)
class NoiseEstimate:
    """Noise levels identified from a fit's residuals (:func:`noise_from_residuals`).

    Attributes
    ----------
    measurement_std : numpy.ndarray, shape (p,)
        Per-pixel std of the part of the images the model's basis does not
        represent, ``(I - C C^+) y``.
    process_std : numpy.ndarray, shape (r,)
        Per-coordinate std of the one-step residuals ``C^+ y_{t+1} - A C^+ y_t
        - B u_t`` in the reduced coordinates.

    Examples
    --------
    >>> import numpy as np, control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5]], [[1.0]], [[1.0], [0.0]], 0, 1.0)
    >>> noise = dc.NoiseEstimate(measurement_std=np.array([0.1, 0.1]),
    ...                          process_std=np.array([0.01]))
    >>> kf = dc.KalmanFilter(sys, **noise.as_kwargs())
    >>> kf.n_states
    1
    """

    measurement_std: np.ndarray
    process_std: np.ndarray

    def as_kwargs(self):
        """The two stds as keyword arguments of :class:`KalmanFilter`.

        Returns
        -------
        dict
            ``{'measurement_std': ..., 'process_std': ...}``.
        """
        return {"measurement_std": self.measurement_std,
                "process_std": self.process_std}


def noise_from_residuals(model, X, U, floor=1e-3):
    """Measurement and process noise levels from the one-step residuals of a fit.

    Parameters
    ----------
    model : DMDcModel or control.StateSpace
        The fitted model (``C`` of full column rank).
    X : array_like, shape (m + 1, H, W) or (p, m + 1)
        Snapshots (images or columns), e.g. the training or validation data.
    U : array_like, shape (q, m)
        Inputs between the snapshots.
    floor : float, optional
        Smallest measurement std, relative to their root mean square
        (default 1e-3): pixels the basis represents exactly would otherwise
        get an infinite weight.

    Returns
    -------
    NoiseEstimate

    Examples
    --------
    Data of the model itself plus pixel noise of std 0.05 on 2 pixels beyond
    the model's one state:

    >>> import numpy as np, control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5]], [[1.0]], [[1.0], [0.0], [0.0]], 0, 1.0)
    >>> rng = np.random.default_rng(0)
    >>> u = rng.standard_normal((1, 4000))
    >>> x = np.zeros(4001)
    >>> for t in range(4000):
    ...     x[t + 1] = 0.5 * x[t] + u[0, t]
    >>> Y = np.vstack([x, np.zeros((2, 4001))]) + 0.05 * rng.standard_normal((3, 4001))
    >>> noise = dc.noise_from_residuals(sys, Y, u)
    >>> np.round(noise.measurement_std[1:], 2).tolist()
    [0.05, 0.05]
    """
    parts = dense_model(model)
    A, B, C = parts.A, parts.B, parts.C
    p, r = C.shape
    X = np.asarray(X, dtype=float)
    if X.ndim == 3:
        X = X.reshape(X.shape[0], -1).T
    U = np.asarray(U, dtype=float)
    if U.ndim == 1:
        U = U[None, :]
    if X.ndim != 2 or X.shape[0] != p or X.shape[1] < 3:
        raise ValueError(f"X must be at least 3 snapshots of {p} outputs "
                         f"(images or columns), got shape {np.shape(X)}")
    if U.shape != (B.shape[1], X.shape[1] - 1):
        raise ValueError(f"U must have shape ({B.shape[1]}, {X.shape[1] - 1}), "
                         f"got {U.shape}")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(U))):
        raise ValueError("X and U must be finite")
    floor = real_scalar(floor, "floor")
    Z = np.linalg.lstsq(C, X, rcond=None)[0]
    process = Z[:, 1:] - A @ Z[:, :-1] - B @ U - parts.offset[:, None]
    outside = X - C @ Z
    measurement = outside.std(axis=1)
    rms = np.sqrt(np.mean(measurement ** 2))
    measurement = np.maximum(measurement, floor * rms if rms > 0 else 1e-12)
    return NoiseEstimate(measurement_std=measurement,
                         process_std=np.maximum(process.std(axis=1), 1e-12))


class KalmanFilter:
    """Kalman filter on the reduced state of a model, with a disturbance model.

    The model, the disturbance models, the information-form update on the
    valid pixels and why no ``p x p`` matrix is formed: the
    :mod:`dmdctrl.estimation` module docstring.  Each :meth:`update` is a
    prediction with the input applied since the last image, then the
    correction with the new image.

    Parameters
    ----------
    model : DMDcModel or control.StateSpace
        Discrete-time model with ``D = 0`` and ``C`` of full column rank.
    measurement_std : float or array_like, optional
        Camera noise std, scalar or per pixel (default 0.01).
    process_std : float or array_like, optional
        Std of the process noise on each reduced coordinate (default 0.01;
        it also stands for the model error).
    disturbance : {None, 'input', 'input_gain', 'output', 'combined'}, optional
        Disturbance model (default None; module docstring).
    disturbance_std : float or array_like, optional
        Std of the disturbance's random walk per step, scalar or one per
        disturbance (default :func:`default_disturbance_std`: `process_std`'s
        mean; for 'combined' no walk of the gains and offsets' walks from
        the camera noise); larger tracks offsets faster, noisier.
    residual_std : float or array_like, optional
        Std per step of the random walk of the per-pixel output residual
        (module docstring); default None: no residual estimate.  Larger
        follows a changing residual faster and passes more camera noise
        (posterior std :attr:`output_residual_std`).
    steady_state : bool or None, optional
        Use the steady-state gain from the discrete algebraic Riccati
        equation (default None: True, except for ``'input_gain'``); False
        propagates the covariance every step (time-varying gain).
    x0 : array_like, optional
        Initial reduced state estimate; default: the least-squares state of
        the first image (disturbance 0).
    blas_threads : int or None, optional
        BLAS threads inside :meth:`update` (default 1; None keeps the
        caller's setting; why: the ``dmdctrl.mpc`` package docstring).
    initial_disturbance_std : float or array_like, optional
        Prior std of the disturbance at the start of a time-varying filter,
        added to the walk's steady covariance: disturbances present from the
        start are then found fast while a slow walk keeps the camera noise
        out later.  Default None: none, except for 'combined':
        ``INITIAL_GAIN_STD`` (0.2) for its gains -- also the bound of their
        variance (module docstring) -- and ``INITIAL_OFFSET_STD`` (0.3, in
        input units) for its heater offsets.
    uncertainty_backoff : float or None, optional
        An MPC with this filter lowers its upper output bounds by this
        factor times :meth:`steady_output_std` at its target's input: the
        part of the predicted steady pixels' std that the filter has not
        yet shed (module docstring).  Large while the disturbance is
        still being learnt, about 0 once the filter has converged.
        Default None: no back-off; needs a disturbance model and a
        time-varying filter.  The robustness study uses 2
        (``dmdctrl.robustness.UNCERTAINTY_BACKOFF``,
        :ref:`constraint-adaptation`).

    Attributes
    ----------
    A, B, C : numpy.ndarray
        Model matrices.
    disturbance_input, disturbance_output : numpy.ndarray
        ``B_d`` (r, n_d) and ``C_d`` (r, n_d): ``x+ = A x + B u + B_d d``,
        ``y = C (x + C_d d)``.
    state : numpy.ndarray, shape (r + n_d,)
        Current estimate ``[x; d]`` (after the last correction).
    covariance : numpy.ndarray, shape (r + n_d, r + n_d)
        Its error covariance.
    steady_covariance : numpy.ndarray
        A-priori steady-state covariance (the DARE solution; for
        'combined', of ``[x; c; d_o]``, zero for the gains).
    initial_covariance : numpy.ndarray
        The covariance after :meth:`reset`: `steady_covariance` plus the
        prior of `initial_disturbance_std`.
    valid_pixels : int or None
        Valid pixels of the last image.
    output_residual : numpy.ndarray, shape (p,) or None
        The per-pixel residual estimate ``rho`` (None without
        `residual_std`); a missing pixel keeps its last value.
    residual_gain, output_residual_std : numpy.ndarray, shape (p,) or None
        Its steady-state gain ``g`` and posterior std ``sigma sqrt(g)``.
    uncertainty_backoff : float or None
        The back-off factor (:meth:`output_backoff`).

    Examples
    --------
    A constant heater offset ``d = 0.3`` on a 2-state model seen by 3 pixels:
    the input-disturbance filter finds it.

    >>> import numpy as np, control
    >>> import dmdctrl as dc
    >>> C = np.linalg.qr(np.random.default_rng(0).standard_normal((3, 2)))[0]
    >>> sys = control.ss([[0.8, 0.1], [0.0, 0.7]], [[1.0], [0.5]], C, 0, 1.0)
    >>> kf = dc.KalmanFilter(sys, measurement_std=0.01, process_std=1e-4,
    ...                      disturbance="input", disturbance_std=0.01)
    >>> x, u = np.zeros(2), np.array([1.0])
    >>> for _ in range(200):
    ...     x = sys.A @ x + sys.B @ (u + 0.3)
    ...     _ = kf.update(C @ x, u)
    >>> round(float(kf.disturbance[0]), 3)
    0.3

    ``'combined'`` on a 3-state model with 2 heaters: gains 0.8 and 1.15
    and a load in all three states (no single model of the others holds
    both); the filter finds the gains from changing inputs and the rest as
    offsets, so its one-step prediction is exact:

    >>> C3 = np.linalg.qr(np.random.default_rng(1).standard_normal((5, 3)))[0]
    >>> A3 = [[0.8, 0.1, 0.0], [0.0, 0.7, 0.1], [0.0, 0.0, 0.6]]
    >>> B3 = np.array([[1.0, 0.2], [0.3, 0.5], [0.1, 0.4]])
    >>> plant = control.ss(A3, B3, C3, 0, 1.0)
    >>> kf3 = dc.KalmanFilter(plant, measurement_std=1e-3, process_std=1e-5,
    ...                       disturbance="combined",
    ...                       disturbance_std=[0, 0, 1e-3, 1e-3, 1e-3])
    >>> kf3.n_disturbances        # theta (2), c (2), d_o (3 - 2)
    5
    >>> rng, x3 = np.random.default_rng(2), np.zeros(3)
    >>> load = np.array([0.05, -0.03, 0.04])
    >>> _ = kf3.update(C3 @ x3)
    >>> for _ in range(400):
    ...     u3 = rng.uniform(0.5, 2.0, 2)
    ...     x3 = plant.A @ x3 + B3 @ (np.array([0.8, 1.15]) * u3) + load
    ...     _ = kf3.update(C3 @ x3, u3)
    >>> np.round(1 + kf3.gain_error, 2).tolist()
    [0.8, 1.15]

    A dead pixel (NaN) is skipped; two of three dead pixels leave too few
    rows for the 2 states:

    >>> _ = kf.update(np.array([np.nan, *(C @ x)[1:]]), u)
    >>> kf.valid_pixels
    2
    >>> kf.update(np.array([np.nan, np.nan, 1.0]), u)
    Traceback (most recent call last):
    ...
    ValueError: y: 1 valid pixels cannot determine the 2 states ...
    """

    def __init__(self, model, measurement_std=0.01, process_std=0.01, *,
                 disturbance=None, disturbance_std=None, residual_std=None,
                 steady_state=None, x0=None, blas_threads=1,
                 initial_disturbance_std=None, uncertainty_backoff=None):
        parts = dense_model(model)
        # The settings as given: for_model builds a filter of the same ones.
        self._settings = dict(
            measurement_std=measurement_std, process_std=process_std,
            disturbance=disturbance, disturbance_std=disturbance_std,
            residual_std=residual_std, steady_state=steady_state,
            blas_threads=blas_threads,
            initial_disturbance_std=initial_disturbance_std,
            uncertainty_backoff=uncertainty_backoff)
        A, B, C = parts.A, parts.B, parts.C
        self.A, self.B, self.C, self.image_shape = A, B, C, parts.image_shape
        p, r = C.shape
        self.n_states, self.n_inputs, self.n_outputs = r, B.shape[1], p
        if not isinstance(disturbance, (str, type(None))) or (
                disturbance not in DISTURBANCE_MODELS):
            raise ValueError(f"disturbance must be one of {DISTURBANCE_MODELS}, "
                             f"got {disturbance!r}")
        self.disturbance_model = disturbance
        B_d, C_d = disturbance_matrices(A, B, disturbance)
        self.disturbance_input, self.disturbance_output = B_d, C_d
        n_d = B_d.shape[1]
        self.n_disturbances = n_d
        self.blas_threads = blas_threads_argument(blas_threads)
        self._gain_model = disturbance in GAIN_MODELS
        if steady_state is None:
            steady_state = not self._gain_model
        elif steady_state and self._gain_model:
            raise ValueError("steady_state=True is not possible with disturbance="
                             f"{disturbance!r} (its B_d = B diag(u) changes with u)")
        self.steady_state = bool(steady_state)
        self._sigma = _std_vector(measurement_std, p, "measurement_std")
        process = _std_vector(process_std, r, "process_std")
        if disturbance_std is None:
            disturbance_std = default_disturbance_std(
                disturbance, process, self._sigma, self.n_inputs, n_d)
        d_std = (_std_vector(disturbance_std, n_d, "disturbance_std", allow_zero=True)
                 if n_d else np.zeros(0))
        self._weights = 1.0 / self._sigma ** 2
        self._information = self._full_information()
        self._root = (float(np.sqrt(self._information[0, 0]))
                      if self._scalar_information else None)
        if np.linalg.eigvalsh(self._information).min() <= _RANK_TOL * np.abs(
                self._information).max():
            raise ValueError("model: C must have full column rank (the state "
                             "must be determined by one image)")
        # The gains of 'combined' are parameters told from its offsets only
        # by input changes: detectability is the walking part's.
        walking = self._walking_disturbances()
        if np.any(d_std[walking] == 0):
            raise ValueError("disturbance_std must be positive (zero is allowed "
                             "only for the gains of 'combined'), got "
                             f"{disturbance_std!r}")
        check_detectable(A, B_d[:, walking], C_d[:, walking], p, B=B)
        # Augmented model [x; d]: d is a random walk; y = C H [x; d].
        self.A_aug = np.block([[A, B_d], [np.zeros((n_d, r)), np.eye(n_d)]])
        self.B_aug = np.vstack([B, np.zeros((n_d, B.shape[1]))])
        # An affine model's constant term (x+ = A x + B u + c) is known drift.
        self.offset_aug = np.concatenate([parts.offset, np.zeros(n_d)])
        self.H = np.hstack([np.eye(r), C_d])
        self._output_columns = np.flatnonzero(np.any(C_d != 0, axis=0))
        self._output_block = C_d[:, self._output_columns]
        self._process_variance = np.concatenate([process, d_std]) ** 2
        self.process_covariance = np.diag(self._process_variance)
        self.steady_covariance = self._walk_covariance(walking)
        prior = self._initial_disturbance_std(initial_disturbance_std)
        self.initial_covariance = self.steady_covariance.copy()
        self.initial_covariance[r + np.arange(n_d), r + np.arange(n_d)] += prior ** 2
        # The gains of 'combined' never get more uncertain than their prior.
        # Only a gain given a walk needs the check: without one its
        # variance never grows (the prediction adds nothing to it and a
        # correction only lowers a diagonal), the default.
        self._bounded_gains = self._gain_prior = None
        if disturbance == "combined":
            walking_gains = np.flatnonzero(d_std[:self.n_inputs] > 0)
            if walking_gains.size:
                self._bounded_gains = r + walking_gains
                self._gain_prior = prior[walking_gains]
        self._steady_gain = self._reduced_gain(self.steady_covariance,
                                               self._information)
        self.residual_gain = self.output_residual_std = None
        if residual_std is not None:
            self.residual_gain = random_walk_gain(
                _std_vector(residual_std, p, "residual_std"), self._sigma)
            self.output_residual_std = self._sigma * np.sqrt(self.residual_gain)
        self.uncertainty_backoff = self._backoff_argument(uncertainty_backoff)
        self._steady_response = self._single_basis = None
        self._measured_output = None
        self._x0 = None if x0 is None else self._initial_state(x0)
        self._dt = parts.dt
        self._signal_names = parts.signal_names
        self.reset()

    # ----------------------------------------------------------- set-up
    def _backoff_argument(self, value):
        """The checked ``uncertainty_backoff`` (None: no back-off)."""
        value = nonnegative_or_none(value, "uncertainty_backoff")
        if value is None:
            return None
        if self.n_disturbances == 0 or self.steady_state:
            raise ValueError(
                "uncertainty_backoff needs a disturbance model and a time-varying "
                "filter (steady_state=False): a steady-state filter's covariance "
                "is its steady value, so the back-off would always be 0")
        return value

    def _walking_disturbances(self):
        """Indices of the disturbances that are random walks (all but the
        gains ``theta`` of 'combined', which are constant parameters)."""
        n_d, q = self.n_disturbances, self.n_inputs
        if self.disturbance_model == "combined":
            return np.arange(q, n_d)
        return np.arange(n_d)

    def _initial_disturbance_std(self, value):
        """The checked prior stds of ``d`` at the start (zeros: none)."""
        n_d, q = self.n_disturbances, self.n_inputs
        if value is None:
            if self.disturbance_model != "combined":
                return np.zeros(n_d)
            return np.concatenate([np.full(q, INITIAL_GAIN_STD),
                                   np.full(q, INITIAL_OFFSET_STD),
                                   np.zeros(n_d - 2 * q)])
        prior = (_std_vector(value, n_d, "initial_disturbance_std", allow_zero=True)
                 if n_d else np.zeros(0))
        if self.steady_state and np.any(prior > 0):
            raise ValueError("initial_disturbance_std needs a time-varying filter "
                             "(steady_state=False): a steady-state filter has one "
                             "covariance")
        if self.disturbance_model == "combined" and np.any(prior[:q] == 0):
            raise ValueError("initial_disturbance_std: the gains of 'combined' "
                             "need a positive prior std (they do not walk)")
        return prior

    def _walk_covariance(self, walking):
        """The DARE covariance of ``[x; walking d]`` (the steady covariance
        of a steady-state filter), zero for the non-walking gains."""
        r = self.n_states
        keep = np.concatenate([np.arange(r), r + walking])
        A, H = self.A_aug[np.ix_(keep, keep)], self.H[:, keep]
        P = np.zeros((self.A_aug.shape[0],) * 2)
        try:
            P[np.ix_(keep, keep)] = scipy.linalg.solve_discrete_are(
                A.T, H.T, self.process_covariance[np.ix_(keep, keep)],
                np.linalg.inv(self._information))
        except (ValueError, np.linalg.LinAlgError) as error:
            raise ValueError(
                "disturbance: the Riccati equation of the augmented model has no "
                f"stabilising solution ({error}); the model with disturbance="
                f"{self.disturbance_model!r} is numerically not detectable") from None
        return P

    def _propagated(self, P):
        """``A_aug P A_aug' + Q`` by blocks: the disturbance rows of
        ``A_aug`` are ``[0 I]``, so only the ``r`` state rows are multiplied
        (``r n^2`` instead of ``2 n^3`` flops for ``n = r + n_d`` states)."""
        r = self.n_states
        T = self.A_aug[:r]
        TP = T @ P
        out = P.copy()
        out[:r] = TP
        out[r:, :r] = TP[:, r:].T
        out[:r, :r] = TP @ T.T
        # The diagonal as a strided view (an index array per step cost more
        # than the products).
        out.reshape(-1)[::out.shape[0] + 1] += self._process_variance
        return out

    def _bound_gain_covariance(self):
        """Scale the 'combined' gains' rows and columns of the covariance
        so that no gain variance exceeds its prior (a congruence, so the
        covariance stays positive semi-definite).

        At a constant input the split between a gain and its heater's
        offset is not observed; gains without a walk (the default) never
        exceed their prior variance, but a walk given to them in
        `disturbance_std` would feed that direction without bound.  The
        prior is what is known about the gains then.
        """
        index = self._bounded_gains
        P = self.covariance
        std = np.sqrt(np.maximum(np.diagonal(P)[index], 0.0))
        if np.any(std > self._gain_prior):
            scale = np.minimum(1.0, self._gain_prior / np.maximum(std, 1e-300))
            P[index, :] *= scale[:, None]
            P[:, index] *= scale[None, :]

    def _information_root(self, M):
        """``R`` with ``M = R' R``: the scalar ``1 / sigma`` for the full
        information of a uniform camera noise and an orthonormal ``C``
        (``M = I / sigma^2``), else the upper Cholesky factor."""
        if M is self._information and self._root is not None:
            return self._root
        factor, info = scipy.linalg.lapack.dpotrf(M, lower=0, clean=1)
        if info != 0:
            raise np.linalg.LinAlgError("C' W C is not positive definite")
        return factor

    def _full_information(self):
        """``C' W C`` with all pixels: ``I / sigma^2`` for an orthonormal C."""
        C, w = self.C, self._weights
        self._scalar_information = bool(
            np.all(w == w[0]) and np.allclose(C.T @ C, np.eye(C.shape[1]),
                                              rtol=0, atol=1e-10))
        if self._scalar_information:
            return w[0] * np.eye(C.shape[1])
        return (C * w[:, None]).T @ C

    def _reduced_gain(self, prior, information):
        """``G`` with ``x = x_bar + G (C'Wy - C'WC H x_bar)`` (push-through form
        of ``(P^-1 + H' M H)^-1 H'``, no inverse of P or M needed)."""
        HP, HPH = self._row_products(prior)
        inner = np.eye(self.n_states) + information @ HPH
        return np.linalg.solve(inner.T, HP).T

    def _row_products(self, prior):
        """``H P`` and ``H P H'``."""
        # H = [I C_d] with C_d zero outside the output offsets' columns:
        # H P and (H P) H' from row slices, not (r x n_a)(n_a x n_a) products.
        r, columns, C_d = self.n_states, self._output_columns, self._output_block
        HP = prior[:r] + C_d @ prior[r + columns] if columns.size else prior[:r]
        return HP, self._times_H(HP)

    def _times_H(self, X):
        """``X H'`` for ``X`` with ``r + n_d`` columns."""
        r, columns, C_d = self.n_states, self._output_columns, self._output_block
        return X[:, :r] + X[:, r + columns] @ C_d.T if columns.size else X[:, :r]

    def _initial_state(self, x0):
        x0 = np.asarray(x0, dtype=float).ravel()
        if x0.shape not in ((self.n_states,), (self.n_states + self.n_disturbances,)):
            raise ValueError(f"x0 must have {self.n_states} (or "
                             f"{self.n_states + self.n_disturbances}) entries, got "
                             f"shape {x0.shape}")
        if not np.all(np.isfinite(x0)):
            raise ValueError("x0 must be finite")
        return np.concatenate([x0, np.zeros(self.n_states + self.n_disturbances
                                            - x0.size)])

    def reset(self, x0=None):
        """Restart the filter (the state from `x0`, or from the next image).

        Parameters
        ----------
        x0 : array_like, optional
            Reduced state (or ``[x; d]``); default the constructor's `x0`.
        """
        start = self._x0 if x0 is None else self._initial_state(x0)
        self.state = None if start is None else start.copy()
        self.covariance = self.initial_covariance.copy()
        self.valid_pixels = None
        self.output_residual = (None if self.residual_gain is None
                                else np.zeros(self.n_outputs))

    def for_model(self, model):
        """This filter's settings on `model` (same ``r, q, p``), carrying the
        estimate ``[x; d]``, its covariance, the residual: the state by ``T
        = C_new' C_old`` (orthonormal bases; the old field's part outside
        the new basis is lost), input disturbances unchanged, the rest as
        in :mod:`dmdctrl._estimator_swap`.  This filter is not changed.

        Parameters
        ----------
        model : DMDcModel or control.StateSpace

        Returns
        -------
        KalmanFilter

        Examples
        --------
        >>> import numpy as np, control
        >>> import dmdctrl as dc
        >>> C = np.linalg.qr(np.random.default_rng(0).standard_normal((4, 2)))[0]
        >>> sys = control.ss([[0.8, 0.1], [0.0, 0.7]], [[1.0], [0.5]], C, 0, 1.0)
        >>> kf = dc.KalmanFilter(sys, disturbance="input", x0=[0.3, -0.2, 0.1])
        >>> Q = np.array([[0.0, 1.0], [-1.0, 0.0]])          # a rotated basis
        >>> turned = kf.for_model(control.ss(Q.T @ sys.A @ Q, Q.T @ sys.B,
        ...                                  C @ Q, 0, 1.0))
        >>> turned.x.round(12).tolist(), turned.disturbance.tolist()
        ([0.2, 0.3], [0.1])
        """
        return carried_filter(self, model)

    # ----------------------------------------------------------- access
    @property
    def x(self):
        """Reduced state estimate ``x`` (None before the first image)."""
        return None if self.state is None else self.state[:self.n_states].copy()

    @property
    def disturbance(self):
        """Disturbance estimate ``d`` (empty without a disturbance model)."""
        return (np.zeros(self.n_disturbances) if self.state is None
                else self.state[self.n_states:].copy())

    @property
    def gain_error(self):
        """Relative heater gain errors ``theta`` of a gain model ('input_gain',
        'combined'), shape (q,); None for the other models."""
        if not self._gain_model:
            return None
        return self.disturbance[:self.n_inputs]

    def input_disturbance(self, u):
        """The estimate as an input offset behind input `u` (the plate acts
        as if heater ``i`` delivered ``u_i`` plus it): ``d`` for 'input',
        ``theta * u`` for 'input_gain', ``theta * u + c`` for 'combined',
        else None.

        Parameters
        ----------
        u : array_like, shape (q,)
            The input sent.

        Returns
        -------
        numpy.ndarray, shape (q,), or None

        Examples
        --------
        >>> import numpy as np, control
        >>> import dmdctrl as dc
        >>> sys = control.ss([[0.5]], [[1.0]], [[1.0], [0.0]], 0, 1.0)
        >>> kf = dc.KalmanFilter(sys, disturbance="input_gain",
        ...                      x0=[0.0, -0.5])       # theta = -0.5
        >>> kf.input_disturbance([4.0]).tolist()
        [-2.0]
        """
        if self._gain_model:
            offset = self.gain_error * np.asarray(u, dtype=float)
            if self.disturbance_model == "combined":
                offset = offset + self.disturbance[self.n_inputs:2 * self.n_inputs]
            return offset
        return self.disturbance if self.disturbance_model == "input" else None

    @property
    def measured_state(self):
        """``x + C_d d``: the reduced state the image shows (x for 'input')."""
        return None if self.state is None else self.H @ self.state

    def steady_output_std(self, u, excess=True):
        """Per-pixel std of the steady state that the disturbance estimate
        predicts at input `u`.

        At a constant input ``u`` the model with the disturbance ``d`` settles
        at the measured reduced state ``G u + J(u) d`` (``G = (I - A)^-1 B``,
        ``J(u) = (I - A)^-1 B_d(u) + C_d``, with ``B_d(u) = B diag(u)`` for
        the gains of 'input_gain' and 'combined'), so the error ``e`` of
        the estimate ``d`` moves the steady pixels by ``C J(u) e``: the std
        of pixel ``i`` is ``sqrt(C_i J P_dd J' C_i')`` with ``P_dd`` the
        disturbance block of :attr:`covariance`.  With `excess` the steady
        filter's own posterior ``P_dd`` (from :attr:`steady_covariance`) is
        subtracted first and negative variances count as 0: what is left is
        the uncertainty the filter has not yet shed -- large while it is
        still learning the disturbance (the gains of 'combined' before the
        input has changed), 0 once it has converged to the steady filter.

        Cost per call: an ``r x n_d`` product with ``P_dd``, then ``C S``
        and a row-wise product (``p r^2 + p r``); no ``p x p`` matrix.

        Parameters
        ----------
        u : array_like, shape (q,)
            The input the prediction is for (for the gain models the gains'
            error acts through it).
        excess : bool, optional
            Subtract the steady filter's covariance (default True).

        Returns
        -------
        numpy.ndarray, shape (p,)

        Examples
        --------
        An input-offset filter on one state seen by two pixels (``C = [0.6,
        0.8]'``): the steady state per unit offset is ``1 / (1 - 0.5) = 2``,
        so its pixels move by ``2 C`` per unit offset error:

        >>> import numpy as np, control
        >>> import dmdctrl as dc
        >>> sys = control.ss([[0.5]], [[1.0]], [[0.6], [0.8]], 0, 1.0)
        >>> kf = dc.KalmanFilter(sys, disturbance="input", steady_state=False,
        ...                      initial_disturbance_std=0.1, x0=[0.0])
        >>> std = kf.steady_output_std([1.0], excess=False)
        >>> bool(np.allclose(std, 2 * np.array([0.6, 0.8])
        ...                  * np.sqrt(kf.covariance[1, 1])))
        True

        The excess is what the prior adds to the steady filter's posterior:

        >>> excess = kf.covariance[1, 1] - kf.steady_posterior[1, 1]
        >>> bool(np.allclose(kf.steady_output_std([1.0]),
        ...                  2 * np.array([0.6, 0.8]) * np.sqrt(excess)))
        True
        """
        S = self._steady_excess(u, excess)
        variance = np.einsum("ij,ij->i", self.C @ S, self.C)
        return np.sqrt(np.maximum(variance, 0.0))

    def _steady_excess(self, u, excess=True):
        """``S = J(u) P_dd J(u)'`` (``r x r``) of :meth:`steady_output_std`."""
        r, q = self.n_states, self.n_inputs
        u = np.asarray(u, dtype=float)
        if u.shape != (q,) or not np.all(np.isfinite(u)):
            raise ValueError(f"u must be {q} finite inputs, got {u!r}")
        response, reference, posterior = self._steady_response_terms()
        J = response.copy()
        if self._gain_model:
            J[:, :q] *= u
        P = (posterior if self.steady_state else self.covariance)[r:, r:]
        if excess:
            P = P - reference
        S = J @ P @ J.T
        return 0.5 * (S + S.T)

    def output_backoff(self, u, pixels=None):
        """The tightening of an MPC's upper output bounds:
        ``uncertainty_backoff`` times :meth:`steady_output_std`, or None
        without it.

        For every pixel the products (``p r^2``, most of the cost) run in
        single precision: half the time of :meth:`steady_output_std`, and a
        relative error of about ``1e-7`` of the largest variance is far
        below what a margin needs.  For a few `pixels` they run in double
        precision on those rows only (``len(pixels) r^2``).

        Parameters
        ----------
        u : array_like, shape (q,)
            The input of the MPC's current steady-state target.
        pixels : array_like of int, optional
            Only these pixels (flat indices); default all.

        Returns
        -------
        numpy.ndarray, shape (p,) or (len(pixels),), or None

        Examples
        --------
        Twice the excess std, to single precision:

        >>> import numpy as np, control
        >>> import dmdctrl as dc
        >>> sys = control.ss([[0.5]], [[1.0]], [[0.6], [0.8]], 0, 1.0)
        >>> kf = dc.KalmanFilter(sys, disturbance="input", steady_state=False,
        ...                      initial_disturbance_std=0.1, x0=[0.0],
        ...                      uncertainty_backoff=2.0)
        >>> bool(np.allclose(kf.output_backoff([1.0]),
        ...                  2 * kf.steady_output_std([1.0]), rtol=1e-6))
        True
        >>> bool(np.allclose(kf.output_backoff([1.0], pixels=[1]),
        ...                  2 * kf.steady_output_std([1.0])[1:], rtol=1e-12))
        True
        """
        if self.uncertainty_backoff is None:
            return None
        if pixels is not None:
            pixels = np.asarray(pixels)
            if (pixels.ndim != 1 or not np.issubdtype(pixels.dtype, np.integer)
                    or np.any(pixels < 0) or np.any(pixels >= self.n_outputs)):
                raise ValueError(f"pixels must be a 1-D array of indices below "
                                 f"{self.n_outputs}, got {pixels!r}")
        return self._backoff_of(self._steady_excess(u), pixels)

    def _backoff_of(self, S, pixels=None):
        """:meth:`output_backoff` from the excess ``S`` of
        :meth:`_steady_excess` (`pixels` checked)."""
        if pixels is not None:
            rows = self.C[pixels]
            variance = np.einsum("ij,ij->i", rows @ S, rows)
        else:
            if self._single_basis is None:
                self._single_basis = np.ascontiguousarray(self.C.T,
                                                          dtype=np.float32)
            CT = self._single_basis
            M = S.astype(np.float32) @ CT
            M *= CT
            # The column sums as a product with ones (BLAS gemv): a
            # reduction into float64 costs as much as the product itself.
            variance = (np.ones(M.shape[0], dtype=np.float32) @ M).astype(float)
        return self.uncertainty_backoff * np.sqrt(np.maximum(variance, 0.0))

    @property
    def steady_posterior(self):
        """Posterior covariance of the steady filter: :attr:`steady_covariance`
        after one correction with every pixel (computed once)."""
        return self._steady_response_terms()[2]

    def _steady_response_terms(self):
        """``(I - A)^-1 B_d + C_d`` (gain columns at ``u = 1``), the steady
        posterior's disturbance block and the steady posterior (once)."""
        if self._steady_response is None:
            r = self.n_states
            response = steady_state_map(self.A, self.disturbance_input)
            response = response + self.disturbance_output
            prior = self.steady_covariance
            gain = self._reduced_gain(prior, self._information)
            HP, _ = self._row_products(prior)
            posterior = prior - gain @ (self._information @ HP)
            posterior = 0.5 * (posterior + posterior.T)
            self._steady_response = (response, posterior[r:, r:].copy(), posterior)
        return self._steady_response

    @property
    def gain(self):
        """Steady-state gain on the pixel innovation, shape (r + n_d, p).

        ``[x; d] = [x; d]_prior + gain (y - C H [x; d]_prior)``, the standard
        ``P H'C' (C H P H'C' + R)^-1``; formed here on request only.
        """
        return self._steady_gain @ (self.C * self._weights[:, None]).T

    # --------------------------------------------------------- stepping
    def _as_measurement(self, y, mask):
        y = np.asarray(y, dtype=float)
        if y.size != self.n_outputs:
            raise ValueError(f"y must have {self.n_outputs} pixels (an image or "
                             f"a vector), got shape {y.shape}")
        y = y.ravel()
        valid = np.isfinite(y)
        if mask is not None:
            mask = np.asarray(mask)
            if mask.dtype != bool or mask.size != self.n_outputs:
                raise ValueError(f"mask must be a boolean array of {self.n_outputs}"
                                 f" pixels (True = valid), got {mask.dtype} of "
                                 f"shape {mask.shape}")
            valid &= mask.ravel()
        return y, valid

    def _information_of(self, valid):
        """``C' W C`` over the valid rows: a downdate by the missing rows."""
        missing = np.flatnonzero(~valid)
        if missing.size == 0:
            return self._information
        count = self.n_outputs - missing.size
        if count < self.n_states:
            raise ValueError(f"y: {count} valid pixels cannot determine the "
                             f"{self.n_states} states (at least {self.n_states} "
                             "needed)")
        if missing.size < count:
            Cm = self.C[missing]
            M = self._information - (Cm * self._weights[missing, None]).T @ Cm
        else:
            Cv = self.C[valid]
            M = (Cv * self._weights[valid, None]).T @ Cv
        M = 0.5 * (M + M.T)
        values = np.linalg.eigvalsh(M)
        if values.min() <= _RANK_TOL * values.max():
            raise ValueError(f"y: the {count} valid pixels do not determine the "
                             f"{self.n_states} states (C on the valid rows is rank"
                             " deficient)")
        return M

    def predict(self, u):
        """Time update with the input `u` applied since the last image.

        Parameters
        ----------
        u : array_like, shape (q,)
            The applied input.
        """
        if self.state is None:
            raise RuntimeError("predict() before the first image: call "
                               "update(y) first (or give x0)")
        u = np.asarray(u, dtype=float)
        if u.shape != (self.n_inputs,) or not np.all(np.isfinite(u)):
            raise ValueError(f"u must be {self.n_inputs} finite inputs, got "
                             f"{u!r}")
        if self._gain_model:
            r, q = self.n_states, self.n_inputs
            self.A_aug[:r, r:r + q] = self.B * u
        self.state = self.A_aug @ self.state + self.B_aug @ u + self.offset_aug
        if not self.steady_state:
            self.covariance = self._propagated(self.covariance)
            if self._bounded_gains is not None:
                self._bound_gain_covariance()

    def correct(self, y, mask=None):
        """Measurement update with image `y` (missing pixels skipped).

        Parameters
        ----------
        y : array_like
            Image or ``(p,)`` vector; NaN/inf pixels count as missing.
        mask : array_like of bool, optional
            True where a pixel is valid (default all).

        Returns
        -------
        numpy.ndarray, shape (r + n_d,)
            The estimate ``[x; d]``.
        """
        y, valid = self._as_measurement(y, mask)
        return self._correct(y, valid, self._information_of(valid))

    def _correct(self, y, valid, M):
        self.valid_pixels = int(np.count_nonzero(valid))
        every = self.valid_pixels == self.n_outputs
        weighted = (y if every else np.where(valid, y, 0.0)) * self._weights
        b = self.C.T @ weighted                                # C'W y, valid rows
        if self.state is None:
            # First image without a prior: the weighted least-squares state,
            # disturbance 0.
            self.state = np.concatenate([np.linalg.solve(M, b),
                                         np.zeros(self.n_disturbances)])
            return self.state.copy()
        prior = self.covariance if not self.steady_state else self.steady_covariance
        innovation = b - M @ (self.H @ self.state)
        if not self.steady_state:
            self.state, P = self._square_root_update(prior, M, innovation)
            self.covariance = 0.5 * (P + P.T)
            return self.state.copy()
        if M is self._information:
            G = self._steady_gain
        else:
            G = self._reduced_gain(prior, M)
        self.state = self.state + G @ innovation
        return self.state.copy()

    def _square_root_update(self, prior, M, innovation):
        """Posterior ``[x; d]`` and covariance of the time-varying filter.

        With ``M = R' R`` (:meth:`_information_root`), ``V = R H P`` and the
        Cholesky factor ``L`` of ``K = I + R (H P H') R'`` (``r x r``, at
        least ``I``): ``Z = L^-1 V``, the covariance is ``P - Z' Z`` (one
        symmetric rank-``r`` product) and the state moves by ``Z' L^-1
        R^-T nu`` (``nu = C'W y - M H x``, the reduced innovation).  The
        same update as the push-through gain of :meth:`_reduced_gain`
        (``P H' (H P H' + M^-1)^-1`` with ``M^-1 nu``), with an ``r x r``
        Cholesky factor instead of an LU solve with ``n`` right-hand sides
        and an ``n x r x n`` product.
        """
        r = self.n_states
        HP, HPH = self._row_products(prior)
        R = self._information_root(M)
        lapack = scipy.linalg.lapack
        if np.ndim(R) == 0:
            V, K, t = R * HP, (R * R) * HPH, innovation / R
        else:
            V = R @ HP
            K = self._times_H(V) @ R.T
            t, _ = lapack.dtrtrs(R, innovation, lower=0, trans=1)
        K.reshape(-1)[::r + 1] += 1.0
        L, info = lapack.dpotrf(K, lower=1, clean=1)
        if info == 0:
            # L^-1 once (K >= I is well conditioned): two products are
            # cheaper than triangular solves with n right-hand sides.
            L, info = lapack.dtrtri(L, lower=1)
        if info != 0:
            raise np.linalg.LinAlgError("I + R H P H' R' is not positive definite")
        Z = L @ V
        return self.state + Z.T @ (L @ t), prior - Z.T @ Z

    def update(self, y, u=None, mask=None):
        """Predict with `u` (the input applied since the last image), then correct.

        Parameters
        ----------
        y : array_like
            The new image (or ``(p,)`` vector); NaN/inf pixels are missing.
        u : array_like, shape (q,), optional
            Input applied since the previous image; None on the first call
            (no prediction).
        mask : array_like of bool, optional
            True where a pixel is valid.

        Returns
        -------
        numpy.ndarray, shape (r + n_d,)
            The estimate ``[x; d]``.

        Raises
        ------
        ValueError
            Bad shapes, or too few valid pixels for the state.
        """
        with limited_blas(self.blas_threads):
            return self._update(y, u, mask)

    def _update(self, y, u=None, mask=None):
        """:meth:`update` without the threading (the MPC enters its own)."""
        # The image is checked before the prediction: a refused image leaves
        # the filter as it was.
        y, valid = self._as_measurement(y, mask)
        M = self._information_of(valid)
        if u is not None and self.state is not None:
            self.predict(u)
        posterior = self._correct(y, valid, M)
        # C x of the measured state, when the residual needs it: the MPC's
        # step reads it instead of forming the product again.
        self._measured_output = None
        if self.residual_gain is not None:
            rho = self.output_residual
            self._measured_output = self.C @ (self.H @ posterior)
            innovation = y - self._measured_output - rho
            if self.valid_pixels == self.n_outputs:
                rho += self.residual_gain * innovation
            else:
                rho[valid] += self.residual_gain[valid] * innovation[valid]
        return posterior

    # --------------------------------------------------- python-control
    def to_iosystem(self, name=None, *, inputs=None, outputs=None):
        """This filter as a discrete ``control.NonlinearIOSystem``.

        After python-control's ``create_estimator_iosystem``, with this
        filter's order of work: at sample ``k`` the inputs are the image
        ``y_k`` and the input ``u_k`` applied after it; the output is the
        filtered estimate ``[x; d]`` of :meth:`update` (``y_k`` corrects
        the prior, a feedthrough term); the state is ``[started, prior,
        vec(P)]`` (``P`` only without `steady_state`) and the update
        predicts the next prior with ``u_k``.  The zero initial state means
        "no image yet": the first image gives the least-squares start, as
        after :meth:`reset` without `x0`.  The filter object itself is not
        changed by a simulation.

        Parameters
        ----------
        name : str, optional
            System name (default python-control's ``sys[i]``).
        inputs : str or list of str, optional
            Names of the ``p + q`` inputs (default: the model's output
            names, e.g. ``y[row,col]``, then its input names ``u[i]``).
        outputs : str or list of str, optional
            Names of the ``r + n_d`` outputs (default ``xhat[i]``).

        Returns
        -------
        control.NonlinearIOSystem

        Examples
        --------
        >>> import numpy as np, control
        >>> import dmdctrl as dc
        >>> sys = control.ss([[0.9, 0.0], [0.0, 0.7]], [[1.0], [0.5]],
        ...                  [[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], 0, 1.0)
        >>> kf = dc.KalmanFilter(sys, disturbance="output")
        >>> estimator = kf.to_iosystem("kf")
        >>> estimator.input_labels, estimator.noutputs
        (['y[0]', 'y[1]', 'y[2]', 'u[0]'], 4)
        >>> y = np.array([[1.0, 0.9, 0.8], [0.5, 0.4, 0.3], [1.5, 1.3, 1.1]])
        >>> u = np.array([[0.1, 0.2, 0.0]])
        >>> response = control.input_output_response(
        ...     estimator, np.arange(3.0), np.vstack([y, u]))
        >>> first = kf.update(y[:, 0])
        >>> second = kf.update(y[:, 1], u[:, 0])
        >>> bool(np.allclose(response.outputs[:, 1], second, atol=1e-12))
        True
        """
        import control

        p, q, n = self.n_outputs, self.n_inputs, self.n_states + self.n_disturbances
        model_inputs, model_outputs = self._signal_names
        inputs = signal_names(inputs, p + q, "inputs", "y") or (
            model_outputs + model_inputs)
        outputs = signal_names(outputs, n, "outputs", "xhat") or tuple(
            f"xhat[{i}]" for i in range(n))
        size = 1 + n + (0 if self.steady_state else n * n)
        return control.NonlinearIOSystem(
            lambda t, x, w, params=None: self._io_step(x, w, predict=True),
            lambda t, x, w, params=None: self._io_step(x, w, predict=False),
            inputs=list(inputs), outputs=list(outputs), states=size,
            dt=self._dt, name=system_name(name))

    def _io_step(self, x, w, predict):
        """The posterior of image ``w[:p]`` from I/O state `x` (or, with
        `predict`, the next I/O state), leaving the filter as it was."""
        n = self.n_states + self.n_disturbances
        x, w = np.asarray(x, dtype=float), np.asarray(w, dtype=float)
        saved = (self.state, self.covariance, self.valid_pixels,
                 None if self.output_residual is None else self.output_residual.copy())
        try:
            self.state = x[1:1 + n].copy() if x[0] > 0.5 else None
            self.covariance = (self.steady_covariance.copy() if self.steady_state
                               else self.initial_covariance.copy() if x[0] <= 0.5
                               else x[1 + n:].reshape(n, n).copy())
            with limited_blas(self.blas_threads):
                posterior = self._update(w[:self.n_outputs])
                if not predict:
                    return posterior
                self.predict(w[self.n_outputs:])
            covariance = ([] if self.steady_state
                          else self.covariance.ravel())
            return np.concatenate([[1.0], self.state, covariance])
        finally:
            (self.state, self.covariance, self.valid_pixels,
             self.output_residual) = saved
