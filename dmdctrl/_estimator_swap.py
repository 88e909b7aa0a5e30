"""Carry a :class:`~dmdctrl.KalmanFilter`'s estimate to an updated model.

:meth:`KalmanFilter.for_model <dmdctrl.KalmanFilter.for_model>` builds a
filter of the same settings on the new model and maps the estimate ``[x;
d]`` (and its covariance) by one linear map ``L``, ``[x; d]_new = L [x;
d]_old``, ``P_new = L P L'``:

- the reduced state by ``T = C_new^+ C_old`` (``C_new' C_old`` for the
  orthonormal pixel bases of DMDc models): the old field's part outside the
  new basis is lost (the least-squares projection);
- input-space disturbances (the heater offsets of 'input' and 'combined',
  the relative gains of 'input_gain' and 'combined') unchanged;
- the output offset of 'output' (reduced coordinates) by ``T``;
- the output offsets ``d_o`` of 'combined' live in the directions ``N`` no
  steady input reaches, which depend on ``A`` and ``B``: the mapped offset
  ``T N_old d_o`` is split into its part in the new ``N`` (``d_o_new =
  N_new' T N_old d_o``) and the rest, which lies in the range of the new
  ``G = (I - A)^-1 B``: that rest becomes the heater offsets ``G^+ rest``
  that hold it at steady state, with the state moved by ``rest``.  The
  measured reduced state ``x + N d_o`` is then carried exactly (``T`` times
  the old one), and a steady estimate stays steady under the new model.
"""

import numpy as np

from ._disturbance import steady_state_map


def estimate_map(old, new):
    """The matrix ``L`` with ``[x; d]_new = L [x; d]_old`` (module docstring)."""
    r, q = old.n_states, old.n_inputs
    T = np.linalg.lstsq(new.C, old.C, rcond=None)[0]
    L = np.zeros((r + new.n_disturbances, r + old.n_disturbances))
    L[:r, :r] = T
    model = old.disturbance_model
    if model in ("input", "input_gain"):
        L[r:, r:] = np.eye(q)
    elif model == "output":
        L[r:, r:] = T
    elif model == "combined":
        L[r:r + 2 * q, r:r + 2 * q] = np.eye(2 * q)
        N_old = old.disturbance_output[:, 2 * q:]
        N_new = new.disturbance_output[:, 2 * q:]
        mapped = T @ N_old
        inside = N_new.T @ mapped
        rest = mapped - N_new @ inside           # in the range of the new G
        G = steady_state_map(new.A, new.B)
        L[r + 2 * q:, r + 2 * q:] = inside
        L[:r, r + 2 * q:] = rest
        L[r + q:r + 2 * q, r + 2 * q:] = np.linalg.lstsq(G, rest, rcond=None)[0]
    return L


def carried_filter(old, model):
    """:meth:`KalmanFilter.for_model` (module docstring)."""
    new = type(old)(model, **old._settings)
    sizes = (("states", old.n_states, new.n_states),
             ("inputs", old.n_inputs, new.n_inputs),
             ("outputs", old.n_outputs, new.n_outputs))
    for label, mine, theirs in sizes:
        if mine != theirs:
            raise ValueError(f"model has {label} {theirs}, this filter's model "
                             f"{mine}: build a new KalmanFilter for it")
    L = estimate_map(old, new)
    if old._x0 is not None:
        new._x0 = L @ old._x0
    new.reset()
    if old.state is not None:
        new.state = L @ old.state
        if not new.steady_state:
            P = L @ old.covariance @ L.T
            new.covariance = 0.5 * (P + P.T)
    new.valid_pixels = old.valid_pixels
    if old.output_residual is not None:
        new.output_residual = old.output_residual.copy()
    return new
