"""Property-based checks of the public constructors and DMDcModel.load.

Each test starts from a valid set of arguments and replaces ONE of them by a
hostile-but-plausible value (NaN, inf, complex, negative, wrong shape, wrong
type, ...).  Either the object is accepted, and then it must be
self-consistent (shapes agree, a round trip reproduces it, a simulation or a
solve gives finite numbers), or it is refused with ValueError or TypeError
whose message names the replaced argument (or the argument it contradicts).
"""

import dataclasses
import re

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import dmdctrl as dc

FAST = settings(max_examples=60, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])

# Values any argument may receive from a careless or hostile caller.
ODD = st.sampled_from([None, True, False, -1, 0, 1, 2, 0.5, -2.5, np.nan, np.inf,
                       -np.inf, 1j, "x", (), (1,), (2, 3), [[1, 2]],
                       np.array([1.0, np.nan]), np.array([[1j]]),
                       np.array([[1.0]], dtype=object)])
NUMBERS = st.one_of(st.integers(-3, 12), st.floats(allow_nan=True,
                                                   allow_infinity=True), ODD)


def real_or_complex_arrays(max_side=5):
    return hnp.arrays(
        dtype=st.sampled_from([np.float64, np.complex128, np.int64, np.bool_]),
        shape=hnp.array_shapes(min_dims=0, max_dims=3, min_side=0,
                               max_side=max_side),
        elements={"allow_nan": True, "allow_infinity": True})


def names_one_of(error, names):
    """Whether the message of `error` names one of `names` (as a word)."""
    message = str(error)
    return any(re.search(rf"(?<![A-Za-z_]){re.escape(name)}(?![A-Za-z_])", message)
               for name in names)


def refused_or_consistent(build, names, check):
    """``build()`` raises ValueError/TypeError naming one of `names`, or
    ``check(result)`` holds."""
    try:
        result = build()
    except (ValueError, TypeError) as error:
        assert names_one_of(error, names), f"{names} not named in: {error}"
        return None
    check(result)
    return result


# ------------------------------------------------------------------ plant
PLANT = dict(grid_shape=(8, 9), length=(3.0, 4.0), alpha=1.0, dt=0.5,
             heater_positions=[[2, 3], [5, 5]], window=((1, 7), (2, 8)))
PLANT_RELATED = {"grid_shape": ("grid_shape", "heater_positions", "window"),
                 # None selects the default heater lines (maybe off this grid)
                 "heater_positions": ("heater_positions", "heater_rows"),
                 "window": ("window",)}

PAIRS = st.lists(st.tuples(st.integers(-2, 10), st.integers(-2, 10)), max_size=3)
PLANT_VALUES = {
    "grid_shape": st.one_of(st.integers(-2, 12),
                            st.tuples(st.integers(-2, 12), st.integers(-2, 12)),
                            ODD),
    "length": st.one_of(NUMBERS, st.tuples(NUMBERS, NUMBERS)),
    "alpha": NUMBERS,
    "dt": NUMBERS,
    "heater_positions": st.one_of(PAIRS, real_or_complex_arrays(), ODD),
    "window": st.one_of(st.tuples(st.tuples(st.integers(-2, 10), st.integers(-2, 10)),
                                  st.tuples(st.integers(-2, 10), st.integers(-2, 10))),
                        ODD),
}


def check_plant(plant):
    rows, cols = plant.grid_shape
    q = plant.n_inputs
    assert plant.n_states == (rows - 2) * (cols - 2)
    assert plant.heater_positions.shape == (q, 2)
    fields = plant.simulate(np.ones((q, 3)))
    assert fields.shape == (4, rows, cols) and np.isfinite(fields).all()
    assert not fields[:, 0].any() and not fields[:, :, -1].any()   # Dirichlet
    np.testing.assert_allclose(plant.step(fields[1], np.ones(q)), fields[2],
                               atol=1e-12)
    images = plant.observe(fields)
    assert images.shape == (4,) + plant.image_shape
    gain = plant.steady_state_gain()
    assert gain.shape == (int(np.prod(plant.image_shape)), q)
    assert np.isfinite(gain).all() and (gain >= -1e-12).all()   # heating heats


@FAST
@given(name=st.sampled_from(sorted(PLANT_VALUES)), data=st.data())
def test_plant_constructor(name, data):
    value = data.draw(PLANT_VALUES[name], label=name)
    arguments = {**PLANT, name: value}
    refused_or_consistent(lambda: dc.HeatPlant2D(**arguments),
                          PLANT_RELATED.get(name, (name,)), check_plant)


# ------------------------------------------------------------------ model
MODEL = dict(A=np.diag([0.9, 0.5]), B=np.array([[1.0], [0.5]]),
             basis=np.linalg.qr(np.arange(8.0).reshape(4, 2) + np.eye(4, 2))[0],
             dt=0.5, s=3, image_shape=(2, 2), exact_mode_basis=np.ones((4, 2)),
             singular_values_omega=[3.0, 2.0, 1.0], singular_values_y=[2.0, 1.0],
             total_energy_omega=(14.0, 6.0), total_energy_y=(5.0, np.nan),
             svd_methods=("exact", "randomized"))
# Changing r (the size of A) contradicts the other shapes.
MODEL_RELATED = {"A": ("A", "B", "basis", "exact_mode_basis", "image_shape"),
                 "B": ("B",),
                 "basis": ("basis", "exact_mode_basis", "image_shape")}
MODEL_VALUES = {name: st.one_of(real_or_complex_arrays(), ODD) for name in MODEL}
MODEL_VALUES.update(
    dt=NUMBERS, s=NUMBERS,
    image_shape=st.one_of(st.tuples(st.integers(-4, 5), st.integers(-4, 5)), ODD),
    svd_methods=st.one_of(st.tuples(st.text(max_size=3), st.text(max_size=3)), ODD),
)


def check_model(model, tmp_path):
    r, q, n = model.r, model.n_inputs, model.n_states_full
    assert model.A.shape == (r, r) and model.B.shape == (r, q)
    assert model.basis.shape == (n, r) and model.dt > 0
    for array in (model.A, model.B, model.basis):
        assert array.dtype == np.float64 and not array.flags.writeable
    assert model.ss.dt == model.dt
    assert model.predict(np.zeros(n), np.ones((q, 2))).shape == (n, 3)
    model.save(tmp_path / "m.npz")
    loaded = dc.DMDcModel.load(tmp_path / "m.npz")
    for field in dataclasses.fields(dc.DMDcModel):
        np.testing.assert_equal(getattr(loaded, field.name),
                                getattr(model, field.name))


@FAST
@given(name=st.sampled_from(sorted(MODEL_VALUES)), data=st.data())
def test_model_constructor(name, data, tmp_path):
    value = data.draw(MODEL_VALUES[name], label=name)
    arguments = {**MODEL, name: value}
    refused_or_consistent(lambda: dc.DMDcModel(**arguments),
                          MODEL_RELATED.get(name, (name,)),
                          lambda model: check_model(model, tmp_path))


@FAST
@given(name=st.sampled_from(sorted(MODEL_VALUES)), data=st.data(),
       drop=st.booleans())
def test_model_load(name, data, drop, tmp_path):
    """A file is loaded iff its content would be accepted by the constructor."""
    value = data.draw(MODEL_VALUES[name], label=name)
    arguments = {**MODEL, name: value}
    if drop:
        del arguments[name]
    stored = {key: np.asarray(v) for key, v in arguments.items() if v is not None}
    path = tmp_path / "file.npz"
    np.savez(path, format_version=1, **stored)     # may pickle: load must refuse
    try:
        expected = dc.DMDcModel(**{key: v for key, v in arguments.items()
                                   if key in stored})
    except (ValueError, TypeError):
        expected = None
    try:
        loaded = dc.DMDcModel.load(path)
    except ValueError as error:
        assert "file.npz" in str(error)
        assert names_one_of(error, MODEL_RELATED.get(name, (name,)))
        return
    assert expected is not None, "load accepted what the constructor refuses"
    np.testing.assert_array_equal(loaded.A, expected.A)
    assert (loaded.dt, loaded.s, loaded.image_shape) == (
        expected.dt, expected.s, expected.image_shape)


# ------------------------------------------------------------------ MPC
SMALL_MODEL = dc.DMDcModel(A=np.diag([0.9, 0.5]), B=np.array([[1.0], [0.5]]),
                           basis=np.eye(4)[:, :2])
MPC_ARGUMENTS = dict(horizon=4, Q=1.0, QN=2.0, R=0.1, u_min=0.0, u_max=10.0,
                     y_min=0.0, y_max=1.0, penalty=1e5, tolerance=1e-9)
BOUNDS = ("u_min", "u_max", "y_min", "y_max")
MPC_VALUES = {name: st.one_of(NUMBERS, real_or_complex_arrays(max_side=4))
              for name in MPC_ARGUMENTS}
MPC_VALUES["horizon"] = st.one_of(st.integers(-2, 12), ODD)


def check_mpc(mpc):
    try:
        mpc.set_target(np.full(4, 0.2))
        u = mpc.control(np.zeros(4))
    except dc.MPCError as error:
        # Extreme but valid weights or bounds (Q ~ 1e13, u_max ~ 4e7) can
        # exhaust PIQP's iterations: loud, not silent.
        assert "PIQP" in str(error)
        return
    assert u.shape == (1,) and np.isfinite(u).all()
    assert mpc.u_min - 1e-6 <= u[0] <= mpc.u_max + 1e-6


@FAST
@given(name=st.sampled_from(sorted(MPC_VALUES)), data=st.data())
def test_mpc_constructor(name, data):
    value = data.draw(MPC_VALUES[name], label=name)
    arguments = {**MPC_ARGUMENTS, name: value}
    related = BOUNDS if name in BOUNDS else (name,)
    refused_or_consistent(lambda: dc.MPC(SMALL_MODEL, **arguments), related,
                          check_mpc)


# ------------------------------------------------------------------ config
# (reports and full_spectrum are flags: any value is truthy or falsy.)
CONFIG_VALUES = {
    field.name: st.one_of(NUMBERS, st.tuples(st.integers(-2, 5000)))
    for field in dataclasses.fields(dc.CaseStudyConfig)
    if field.name not in ("reports", "full_spectrum")}
CONFIG_VALUES.update(
    references=st.one_of(st.lists(st.sampled_from(
        ["gaussian", "sliced", "constant", "ring"]), max_size=3), ODD),
    sweep_reference=st.one_of(st.sampled_from(["gaussian", "ring"]), ODD))
CONFIG_RELATED = {
    "experiment_steps": ("experiment_steps", "training_pairs", "data_lengths"),
    "training_pairs": ("training_pairs", "experiment_steps", "orders"),
    "r": ("r", "s"), "s": ("r", "s"),
    "references": ("references",), "sweep_reference": ("references",),
    **{name: BOUNDS for name in BOUNDS}}


def check_config(config):
    assert 1 <= config.r <= config.s
    assert 1 <= config.training_pairs < config.experiment_steps
    assert config.u_min <= config.u_max and config.y_min <= config.y_max
    assert all(1 <= order <= config.training_pairs for order in config.orders)
    assert all(1 <= m < config.experiment_steps for m in config.data_lengths)
    assert config.references and set(config.references) <= set(dc.REFERENCE_FIELDS)
    assert dataclasses.replace(config) == config


@settings(FAST, max_examples=150)
@given(name=st.sampled_from(sorted(CONFIG_VALUES)), data=st.data())
def test_case_study_config(name, data):
    value = data.draw(CONFIG_VALUES[name], label=name)
    refused_or_consistent(lambda: dc.CaseStudyConfig(**{name: value}),
                          CONFIG_RELATED.get(name, (name,)), check_config)
