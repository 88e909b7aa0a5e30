"""The MPC as a python-control I/O system (:meth:`MPC.to_iosystem`).

python-control's discrete ``NonlinearIOSystem`` computes its output from
its state and the *current* input, ``u_k = h(x_k, y_k)``, and its next state
``x_{k+1} = f(x_k, y_k)``.  The MPC's input at step ``k`` is
``mpc.control(y_k)``, so it is the output function (a feedthrough term; the
plant's ``D = 0`` keeps the loop free of algebraic loops), and the state is
the input applied last.

python-control calls the output function several times per sample, not
only with the loop's measurement: ``control.interconnect`` finds the
signals by a fixed-point iteration that starts from zero internal signals,
and ``input_output_response`` runs that iteration for the output and again
for the update.  The controller is stateful (carried working set,
active-set prediction, the Kalman filter of offset-free tracking), so
:class:`_ControlOncePerSample` solves each distinct measurement of a sample
once as a *trial* that leaves the controller as it was
(:class:`_ControllerState`), and *commits* the measurement that the update
function receives, the one the loop settled on: the controller then
advances exactly once per sample, with the same sequence of ``control``
calls as :func:`~dmdctrl.closed_loop`.  The price is one more QP per
sample, for python-control's zero first guess
(``benchmarks/bench_iosystem.py``).
"""

import numpy as np

from .._validation import signal_names, system_name


def _copy(array):
    return None if array is None else np.array(array, dtype=float)


def _same(first, second):
    if first is None or second is None:
        return first is second
    return np.array_equal(first, second)


class _ControllerState:
    """What a ``control`` call changes that its users read or its next
    result depends on: the record ``last``, the offset-free estimator and
    the target's predicted active set (whose certified solve backs off the
    bounds by ``_BACKOFF`` tolerances, a 1e-6 difference to PIQP's); the
    tracking QP's carried working set only speeds the next solve up."""

    def __init__(self, mpc):
        self.last = mpc.last
        self.estimator = None if mpc.estimator is None else self._estimator(mpc)

    @staticmethod
    def _estimator(mpc):
        estimator = mpc.estimator
        return (_copy(estimator.state), _copy(estimator.covariance),
                estimator.valid_pixels, _copy(mpc._offset_free.last_input),
                mpc._offset_free._active_set.active)

    def restore(self, mpc):
        mpc.last = self.last
        if self.estimator is not None:
            state, covariance, valid, last_input, active = self.estimator
            estimator = mpc.estimator
            estimator.state, estimator.covariance = _copy(state), _copy(covariance)
            estimator.valid_pixels = valid
            mpc._offset_free.last_input = _copy(last_input)
            mpc._offset_free._active_set.active = active

    def holds(self, mpc):
        """Whether `mpc` is still in this state (nothing ran since)."""
        if mpc.last is not self.last:
            return False
        if self.estimator is None:
            return True
        now = self._estimator(mpc)
        return (all(_same(mine, theirs) for mine, theirs in zip(
            self.estimator[:2] + self.estimator[3:4], now[:2] + now[3:4]))
                and self.estimator[2] == now[2] and self.estimator[4] is now[4])


class _ControlOncePerSample:
    """``mpc.control`` behind python-control's repeated calls (module
    docstring): trials memoised per sample, the settled one committed."""

    def __init__(self, mpc):
        self.mpc = mpc
        # (t, measurement bytes) -> (u, error, record, state after the trial)
        self._trials = {}
        self._start = None           # the controller's state before the trials
        self._latest = None          # the key of the last trial

    def _control(self, y):
        """``(u, None, record)``, or ``(None, exception, record)``."""
        try:
            return self.mpc.control(y), None, self.mpc.last
        except Exception as exception:  # re-raised if this is the loop's y
            return None, exception, self.mpc.last

    def _key(self, t, y):
        return float(t), np.asarray(y, dtype=float).tobytes()

    def _trial(self, t, y):
        if self._start is None or not self._start.holds(self.mpc):
            # A new sample, or the controller was used directly since (its
            # estimator reset, a control call): earlier trials are stale.
            self._trials.clear()
            self._start, self._latest = _ControllerState(self.mpc), None
        key = self._key(t, y)
        if key not in self._trials:
            u, error, last = self._control(y)
            self._trials[key] = (u, error, last, _ControllerState(self.mpc))
            self._start.restore(self.mpc)        # a trial changes nothing
            self._latest = key
        return key, self._trials[key]

    def output(self, t, x, y, params=None):
        """``u_k``: the control of measurement `y` (a trial: the controller
        is left as it was)."""
        u = self._trial(t, y)[1][0]
        # A failed trial may be python-control's zero first guess: any finite
        # value lets its iteration go on; the update raises if it was not.
        return np.array(x, dtype=float) if u is None else u

    def update(self, t, x, y, params=None):
        """Commit `y` (the loop's measurement); the state is its input."""
        key, (u, error, _, after) = self._trial(t, y)
        if key == self._latest:
            # The QP's working set and target are this trial's already.
            after.restore(self.mpc)
        else:
            # Another trial ran after this one: run it again from the
            # sample's start, so that the controller's state is its own.
            u, error, _ = self._control(y)
        self._trials.clear()
        self._start = self._latest = None
        if error is not None:
            raise error
        return u


def mpc_iosystem(mpc, name=None, inputs=None, outputs=None):
    """The ``control.NonlinearIOSystem`` of :meth:`MPC.to_iosystem`."""
    import control

    model_outputs, model_inputs = (mpc._signal_names[1], mpc._signal_names[0])
    inputs = signal_names(inputs, mpc.n_outputs, "inputs", "y",
                          mpc.image_shape) or model_outputs
    outputs = signal_names(outputs, mpc.n_inputs, "outputs", "u") or model_inputs
    stepper = _ControlOncePerSample(mpc)
    return control.NonlinearIOSystem(
        stepper.update, stepper.output, inputs=list(inputs),
        outputs=list(outputs), states=mpc.n_inputs, dt=mpc.dt,
        name=system_name(name))


def create_image_mpc_iosystem(model, reference, *, name=None, inputs=None,
                              outputs=None, **mpc_options):
    """An MPC of `model` tracking `reference`, as a python-control I/O system.

    The one-call form of ``MPC(model, **mpc_options)``,
    :meth:`~dmdctrl.MPC.set_target` and :meth:`~dmdctrl.MPC.to_iosystem`,
    after python-control's ``create_mpc_iosystem``.

    Parameters
    ----------
    model : DMDcModel or control.StateSpace
        The discrete-time model (see :class:`~dmdctrl.MPC`).
    reference : array_like
        The reference output (image or ``(p,)`` vector) of ``set_target``.
    name : str, optional
        System name (default python-control's ``sys[i]``).
    inputs, outputs : str or list of str, optional
        Signal names (default: the model's outputs, e.g. ``y[row,col]``
        for an image model, and the model's inputs, ``u[i]``).
    **mpc_options
        Keywords of :class:`~dmdctrl.MPC` (``horizon``, ``Q``, ...,
        ``estimator``).

    Returns
    -------
    control.NonlinearIOSystem
        As :meth:`~dmdctrl.MPC.to_iosystem` returns it (build the
        :class:`~dmdctrl.MPC` yourself to read its records, ``mpc.last``).

    Examples
    --------
    A model of a 2 x 2 image with two modes and one input:

    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> basis = np.array([[1.0, 1.0, 1.0, 1.0], [1.0, -1.0, 1.0, -1.0]]).T / 2
    >>> model = dc.DMDcModel(A=np.diag([0.9, 0.5]), B=[[1.0], [0.2]],
    ...                      basis=basis, image_shape=(2, 2))
    >>> controller = dc.create_image_mpc_iosystem(
    ...     model, np.full((2, 2), 0.2), horizon=5, u_max=5.0, name="mpc")
    >>> controller.ninputs, controller.noutputs, controller.dt
    (4, 1, 1.0)
    >>> controller.input_labels, controller.output_labels
    (['y[0,0]', 'y[0,1]', 'y[1,0]', 'y[1,1]'], ['u[0]'])
    >>> u = controller.output(0.0, [0.0], np.zeros(4))
    >>> bool(0.0 <= u[0] <= 5.0)
    True
    """
    from ._controller import MPC

    mpc = MPC(model, **mpc_options)
    mpc.set_target(reference)
    return mpc.to_iosystem(name=name, inputs=inputs, outputs=outputs)
