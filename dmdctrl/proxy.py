"""The standard ("proxy") MPC of the reference: point sensors, no camera.

The comparison controller of the case study sees the plate only through
point sensors at the heater nodes.  Its model is a DMDc fit of the sensor
readings from its own random-step experiment, and it tracks the reference
sampled at the sensors; weights, horizon and bounds are those of the
DMD-MPC.  Only the model and the measurement differ, so it is the same
:class:`~dmdctrl.mpc.MPC`.

Rank of the identification (as in the reference scripts): with ``p = 36`` sensors and
``q = 36`` heaters, ``Omega = [X; U]`` has rank 72.  The default keeps it
all (``rank='full'``: ``s = 72``, ``r = 36``, no reduction).  The reference
script truncated ``Omega`` to rank 36 without projecting (``rank=
'reference'``), which leaves a nearly static model.  With ``r = p`` the
projected DMDc used here differs from the unprojected one only by the
orthogonal change of coordinates ``U_r``, so it has the same input-output
behaviour.

Two things of the comparison live here rather than in the MPC: the sensor
readout a proxy controller measures with (its ``measure``, used by
:func:`~dmdctrl.closedloop.closed_loop`), and the reference script's target
QP quirk, :func:`script_target_weight` (defined beside the MPC's problem
data, which needs it for its ``drop_last_target_coordinate`` shortcut).
"""

import functools

import numpy as np

from .dmd import fit_dmdc
from ._validation import integer_argument
from .mpc import MPC
from .mpc._options import script_target_weight
from .signals import random_steps

__all__ = ["proxy_model", "proxy_mpc", "sensor_reference"]


def _sensor_positions(plant, positions):
    # Checked before the experiment: an off-grid sensor must not wrap around.
    return plant.sensor_positions(positions)


def proxy_model(plant, steps=4000, hold=50, training_pairs=3000, rank="full",
                positions=None, seed=1):
    """DMDc model of the sensor readings of a random-step experiment.

    Parameters
    ----------
    plant : HeatPlant2D
        The plant to identify.
    steps : int, optional
        Length of the experiment (default 4000).
    hold : int, optional
        Steps each random input level is held (default 50).
    training_pairs : int, optional
        Snapshot pairs used for the fit, from the start (default 3000).
    rank : {'full', 'reference'}, optional
        ``'full'`` (default): ``s = p + q``, ``r = p`` (no reduction);
        ``'reference'``: ``s = p``, the reference script's choice.
    positions : array_like of int, shape (p, 2), optional
        Sensor nodes on the full grid (default the heater nodes).
    seed : int or numpy.random.Generator, optional
        Seed of the excitation (default 1; the camera experiment of the
        case study uses 0).

    Returns
    -------
    DMDcModel
        Outputs = the ``p`` sensor readings (``basis`` is ``p x p``).

    Examples
    --------
    >>> import dmdctrl as dc
    >>> plant = dc.HeatPlant2D(grid_shape=12, length=40 * 11 / 70,
    ...                        heater_rows=[4, 7], heater_cols=[4, 7],
    ...                        window=((1, 11), (1, 11)))
    >>> model = dc.proxy_model(plant, steps=400, training_pairs=300)
    >>> model.r, model.s, model.n_inputs
    (4, 8, 4)
    """
    if rank not in ("full", "reference"):
        raise ValueError(f"rank must be 'full' or 'reference', got {rank!r}")
    positions = _sensor_positions(plant, positions)
    why = f" in 1..steps = {steps}"
    steps = integer_argument(steps, "steps")
    training_pairs = integer_argument(training_pairs, "training_pairs", why=why)
    if training_pairs > steps:
        raise ValueError(f"training_pairs must be an integer{why}, got "
                         f"{training_pairs!r}")
    inputs = random_steps(plant.n_inputs, steps, hold=hold, seed=seed)
    readings = plant.read_sensors(plant.simulate(inputs), positions)
    p = positions.shape[0]
    s = p + plant.n_inputs if rank == "full" else p
    return fit_dmdc(readings[:training_pairs + 1].T,
                    inputs[:, :training_pairs], r=p, s=s, dt=plant.dt)


def sensor_reference(plant, reference, positions=None):
    """A reference image sampled at the sensor nodes.

    Parameters
    ----------
    plant : HeatPlant2D
        Gives the camera window.
    reference : array_like, shape image_shape
        Reference image.
    positions : array_like of int, shape (p, 2), optional
        Sensor nodes on the full grid (default the heater nodes); they must
        lie in the camera window.

    Returns
    -------
    numpy.ndarray, shape (p,)

    Examples
    --------
    >>> import dmdctrl as dc
    >>> plant = dc.HeatPlant2D()
    >>> dc.sensor_reference(plant, dc.constant_field()).shape
    (36,)
    """
    reference = np.asarray(reference, dtype=float)
    if reference.shape != plant.image_shape:
        raise ValueError(f"reference must have shape {plant.image_shape}, got "
                         f"{reference.shape}")
    local = _sensor_positions(plant, positions) - np.array(
        [plant.window[0].start, plant.window[1].start])
    inside = ((local >= 0) & (local < np.array(plant.image_shape))).all(axis=1)
    if not inside.all():
        raise ValueError(f"positions: sensor {tuple(local[~inside][0])} (window "
                         "coordinates) is outside the camera window")
    return reference[local[:, 0], local[:, 1]]


def _sensor_readout(plant, positions):
    """The proxy's measurement: the plate's temperatures at the sensors."""
    return functools.partial(plant.read_sensors, positions=positions)


def proxy_mpc(plant, reference, model=None, positions=None, **mpc_options):
    """The standard MPC: a sensor model tracking the sampled reference.

    Parameters
    ----------
    plant : HeatPlant2D
        The plant.
    reference : array_like, shape image_shape
        Reference image; the controller tracks its values at the sensors.
    model : DMDcModel, optional
        Sensor model (default :func:`proxy_model` of `plant`).
    positions : array_like of int, shape (p, 2), optional
        Sensor nodes (default the heater nodes).
    **mpc_options
        Passed to :class:`~dmdctrl.mpc.MPC` (horizon, weights, bounds...).

    Returns
    -------
    MPC
        Target set; its ``measure`` reads the sensors, so
        ``closed_loop(plant, mpc, reference=reference)`` runs it and measures
        the error on the whole camera window.

    Examples
    --------
    >>> import dmdctrl as dc
    >>> plant = dc.HeatPlant2D(grid_shape=12, length=40 * 11 / 70,
    ...                        heater_rows=[4, 7], heater_cols=[4, 7],
    ...                        window=((1, 11), (1, 11)))
    >>> model = dc.proxy_model(plant, steps=400, training_pairs=300)
    >>> mpc = dc.proxy_mpc(plant, dc.constant_field((10, 10), 0.5), model)
    >>> mpc.control(mpc.measure(plant.simulate([[0.0]] * 4)[-1])).shape
    (4,)
    """
    positions = _sensor_positions(plant, positions)
    if model is None:
        model = proxy_model(plant, positions=positions)
    mpc_options.setdefault("measure", _sensor_readout(plant, positions))
    controller = MPC(model, **mpc_options)
    controller.set_target(sensor_reference(plant, reference, positions))
    return controller
