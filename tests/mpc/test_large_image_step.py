"""Working set on a large image: the steps the prediction does not certify
go to the dual active-set method before PIQP -- the same optimum as PIQP
with every output row."""

import control
import numpy as np

from dmdctrl.mpc import _controller
from mpc_helpers import controllers, hot_start_against, random_system

ALL_ROWS = {"constraints": "all", "active_set_prediction": False}
OPTIONS = dict(horizon=6, u_min=-0.3, u_max=0.3, y_min=-0.5, y_max=0.5)


def _hot_loop(monkeypatch, large_from, steps=12, after_hot=True):
    """The hot-start loop of 400 pixels with the large-image path from
    `large_from` pixels (without the dual method's step after the hot ones,
    unless `after_hot`); the statuses of the steps."""
    monkeypatch.setattr(_controller, "_LARGE_IMAGE_PIXELS", large_from)
    if not after_hot:
        monkeypatch.setattr(_controller.MPC, "_after_hot_step",
                            lambda self, dx0: None)
    system = random_system(11, p=400)
    rng = np.random.default_rng(1)
    reference = system.C @ rng.uniform(-0.2, 0.2, 4)
    ours, peer = controllers(system, reference, {}, ALL_ROWS, **OPTIONS)
    x = 40.0 * np.linalg.lstsq(system.C, np.ones(400), rcond=None)[0]
    return [record.status for record, _ in
            hot_start_against(ours, peer, system, x, steps)]


def test_uncertified_steps_of_a_large_image_by_the_dual_method(monkeypatch):
    small = _hot_loop(monkeypatch, 4096, after_hot=False)
    large = _hot_loop(monkeypatch, 399, after_hot=False)
    # Below the threshold the steps that follow the hot ones need PIQP; above
    # it the dual method takes them (each equal to all-rows PIQP above).
    assert "PIQP_SOLVED" in small and "PIQP_SOLVED" not in large
    hot = small.index(next(s for s in small if s != "DUAL_ACTIVE_SET"))
    assert large[:hot] == small[:hot]
    assert "DUAL_ACTIVE_SET" in large[hot:]
    # The dual optimum is the next step's prediction: certified again.
    assert large[-1] == small[-1] == "ACTIVE_SET_VERIFIED"


def _assert_rounded_up(table, exact):
    """`table` is `exact` in single precision, rounded up (to round-off in
    forming `exact` here and there)."""
    assert table.dtype == np.float32
    assert np.all(table >= exact - 1e-13)
    assert np.all(table <= exact * (1 + 2.0 ** -23) + 1e-13)


def test_the_step_after_the_hot_ones_by_the_dual_method(monkeypatch):
    # At any size the first step after hot-start steps (no prediction: their
    # optimum is relaxed) is the dual method's, warm from the last hot
    # step's sets, not relaxed, and equal to all-rows PIQP; its optimum
    # predicts the next step, which is certified.
    calls = []
    original = _controller.MPC._after_hot_step

    def counted(self, dx0):
        step = original(self, dx0)
        calls.append(step)
        return step

    monkeypatch.setattr(_controller.MPC, "_after_hot_step", counted)
    statuses = _hot_loop(monkeypatch, 4096)
    taken = [step for step in calls if step is not None]
    assert len(taken) == 1 and not taken[0].relaxed
    assert "PIQP_SOLVED" not in statuses
    assert statuses[-1] == "ACTIVE_SET_VERIFIED"


def test_large_image_tables_formed_at_set_target_and_kept(monkeypatch):
    """Above the large-image threshold `set_target` forms the dual method's
    tables of the model (not the first hot step); a new target keeps them,
    a new model or weights form them again, and the hot loop still equals
    all-rows PIQP."""
    monkeypatch.setattr(_controller, "_LARGE_IMAGE_PIXELS", 399)
    system = random_system(11, p=400)
    rng = np.random.default_rng(1)
    reference = system.C @ rng.uniform(-0.2, 0.2, 4)
    ours, peer = controllers(system, reference, {}, ALL_ROWS, **OPTIONS)
    tables = ours._working_set_dual().tables
    absolute = tables["gains"]["absolute"]
    dual = ours._hot._markov_gains()
    np.testing.assert_array_equal(dual["absolute"], absolute)
    # |C A^d B| of every delay, against the model's matrices: single
    # precision rounded up (never below, at most one unit above).
    A, B, C = ours.A, ours.B, ours.C
    markov = [C @ np.linalg.matrix_power(A, d) @ B for d in range(6)]
    _assert_rounded_up(absolute, np.abs(np.hstack(markov)))
    assert "spread" in tables
    ours.set_target(reference * 0.5)
    assert ours._working_set_dual().tables is tables
    assert ours._working_set_dual().tables["gains"]["absolute"] is absolute
    x = 40.0 * np.linalg.lstsq(system.C, np.ones(400), rcond=None)[0]
    ours.set_target(reference)
    hot_start_against(ours, peer, system, x, 4)
    # Another model of the same sizes: formed again, for it.
    other = control.ss(0.9 * A, B, C, 0, 1.0)
    ours.update_model(other)
    renewed = ours._working_set_dual().tables
    assert renewed is not tables
    _assert_rounded_up(renewed["gains"]["absolute"],
                       np.abs(np.hstack([C @ np.linalg.matrix_power(0.9 * A, d) @ B
                                         for d in range(6)])))
    monkeypatch.setattr(_controller, "_LARGE_IMAGE_PIXELS", 4096)
    small, = controllers(system, reference, {}, **OPTIONS)
    assert small._hot is None                 # nothing formed below it
