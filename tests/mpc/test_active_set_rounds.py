"""The certified prediction's guess for the next step: only the binding
constraints of the last certified solution, so that a step in steady
operation is certified by its first round, with the same optimum."""

import numpy as np
import pytest

import dmdctrl as dc
from mpc_helpers import reference_plate_steps
from dmdctrl.mpc._active_set import _ActiveSetPredictor


def counted_rounds(monkeypatch):
    """Count the all-rows checks (one per round) of each predictor solve."""
    counts = []
    excess, solve = _ActiveSetPredictor._excess, _ActiveSetPredictor.solve

    def counting_excess(self, states):
        if counts:      # (the cold start's own checks precede any solve)
            counts[-1] += 1
        return excess(self, states)

    def counting_solve(self, dx0, rounds=6):
        counts.append(0)
        return solve(self, dx0, rounds)

    monkeypatch.setattr(_ActiveSetPredictor, "_excess", counting_excess)
    monkeypatch.setattr(_ActiveSetPredictor, "solve", counting_solve)
    return counts


@pytest.mark.parametrize("horizon", [10, 40])
def test_certified_steps_equal_freshly_polished_ones(monkeypatch, horizon,
                                                     reference_model):
    # The README loop.  The peer forgets its prediction before every step,
    # so each of its steps is PIQP's answer polished to the exact optimum
    # of PIQP's active set: an independent route to the same (unique,
    # strictly convex) optimum.  The certified steps must equal it, and
    # once the field has settled (the second half of the loop) one round,
    # one all-rows check, must certify a step.
    counts = counted_rounds(monkeypatch)
    plant = dc.HeatPlant2D()
    target = dc.gaussian_field()
    ours = dc.MPC(reference_model, horizon=horizon)
    peer = dc.MPC(reference_model, horizon=horizon)
    ours.set_target(target)
    peer.set_target(target)
    # Without a prediction the peer's step would be searched by the cold
    # start; PIQP's answer polished is the independent route wanted here.
    monkeypatch.setattr(peer._predictor, "solve_cold", lambda dx0, start=None: None)
    x = np.zeros(plant.grid_shape)
    steps, rounds, polished = 36, [], 0
    for k in range(steps):
        y = plant.observe(x)
        counts.clear()
        u = ours.control(y)
        if ours.last.status == "ACTIVE_SET_VERIFIED":
            rounds.append((k, counts[0]))
        peer.reset()
        peer.control(y)
        # Exact against a polished step; against PIQP's own answer (its
        # active set not certified within the polish's rounds), to PIQP's
        # accuracy.
        exact = peer.last.polished and ours.last.status != "PIQP_SOLVED"
        polished += exact
        # The applied input exactly; the plan's last inputs move the cost
        # so little that two certified active sets (degenerate rows,
        # certificate tolerance 1e-9) differ there by ~1e-8.
        scale = max(1.0, np.abs(peer.last.inputs).max())
        np.testing.assert_allclose(ours.last.inputs[:, 0],
                                   peer.last.inputs[:, 0], rtol=0,
                                   atol=(1e-10 if exact else 1e-6) * scale)
        np.testing.assert_allclose(ours.last.inputs, peer.last.inputs,
                                   rtol=0, atol=1e-6 * scale)
        assert ours.last.objective == pytest.approx(
            peer.last.objective, rel=1e-10 if exact else 1e-8)
        x = plant.step(x, u)
    assert len(rounds) >= steps - 2 and polished >= steps // 2, polished
    settled = [count for k, count in rounds if k >= 26]
    assert settled and max(settled) == 1, rounds


def test_touching_rows_without_multiplier_are_not_predicted(monkeypatch,
                                                          reference_model):
    # A row at its bound with multiplier 0 does not bind: predicted as an
    # equality it would get a negative multiplier (a wasted round).  On the
    # README loop at N = 40, while the field
    # rises onto its bound, the last stage touches several rows, none
    # binding: the prediction holds none of them, and every predicted row
    # touches its bound in the certified solution, at its own stage or the
    # next.
    certified = []
    solve = _ActiveSetPredictor.solve

    def keeping_solve(self, dx0, rounds=6):
        certified.append(solve(self, dx0, rounds))
        return certified[-1]

    monkeypatch.setattr(_ActiveSetPredictor, "solve", keeping_solve)
    mpc = dc.MPC(reference_model, horizon=40)
    mpc.set_target(dc.gaussian_field())
    reference_plate_steps(mpc, 12)
    assert mpc.last.status == "ACTIVE_SET_VERIFIED"
    predictor = mpc._predictor
    touching = certified[-1].excess >= -1e3 * predictor.tolerance
    _, rows = predictor.prediction
    assert touching[-1].sum() >= 2 and not rows[-1].any()
    touching_next = np.concatenate([touching[1:], touching[-1:]])
    assert not (rows & ~(touching | touching_next)).any()
    assert 0 < rows.sum() < (touching | touching_next).sum()
