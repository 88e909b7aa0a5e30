"""Working set on a large image: the steps the prediction does not certify
go to the dual active-set method before PIQP -- the same optimum as PIQP
with every output row."""

import numpy as np

from dmdctrl.mpc import _controller
from mpc_helpers import controllers, hot_start_against, random_system

ALL_ROWS = {"constraints": "all", "active_set_prediction": False}
OPTIONS = dict(horizon=6, u_min=-0.3, u_max=0.3, y_min=-0.5, y_max=0.5)


def _hot_loop(monkeypatch, large_from, steps=12):
    """The hot-start loop of 400 pixels with the large-image path from
    `large_from` pixels; the statuses of the steps."""
    monkeypatch.setattr(_controller, "_LARGE_IMAGE_PIXELS", large_from)
    system = random_system(11, p=400)
    rng = np.random.default_rng(1)
    reference = system.C @ rng.uniform(-0.2, 0.2, 4)
    ours, peer = controllers(system, reference, {}, ALL_ROWS, **OPTIONS)
    x = 40.0 * np.linalg.lstsq(system.C, np.ones(400), rcond=None)[0]
    return [record.status for record, _ in
            hot_start_against(ours, peer, system, x, steps)]


def test_uncertified_steps_of_a_large_image_by_the_dual_method(monkeypatch):
    small = _hot_loop(monkeypatch, 4096)
    large = _hot_loop(monkeypatch, 399)
    # Below the threshold the steps that follow the hot ones need PIQP; above
    # it the dual method takes them (each equal to all-rows PIQP above).
    assert "PIQP_SOLVED" in small and "PIQP_SOLVED" not in large
    hot = small.index(next(s for s in small if s != "DUAL_ACTIVE_SET"))
    assert large[:hot] == small[:hot]
    assert "DUAL_ACTIVE_SET" in large[hot:]
    # The dual optimum is the next step's prediction: certified again.
    assert large[-1] == small[-1] == "ACTIVE_SET_VERIFIED"
