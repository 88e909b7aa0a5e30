"""fit_dmdc warns when the identified B loses numerical rank (r >= q)."""

import warnings

import numpy as np
import pytest

import dmdctrl as dc

from dmd_helpers import low_rank_data  # noqa: E402


def _rank_warnings(record):
    return [str(w.message) for w in record
            if issubclass(w.category, UserWarning)
            and "numerical rank" in str(w.message)]


@pytest.mark.parametrize("second", ["copy", "zero"])
def test_inputs_that_move_together_or_not_at_all_warn(rng, second):
    _, _, _, _, u = low_rank_data(rng, n=60, order=4, q=1, steps=200)
    # two inputs whose effects the data cannot separate: the second is a
    # copy of the first, or never moves
    u2 = np.vstack([u, u if second == "copy" else np.zeros_like(u)])
    A = np.diag([0.9, 0.7, 0.5, 0.3])
    B = rng.standard_normal((4, 2))
    z = np.zeros((4, 201))
    for k in range(200):
        z[:, k + 1] = A @ z[:, k] + B @ u2[:, k]
    X = rng.standard_normal((60, 4)) @ z
    with pytest.warns(UserWarning, match=r"numerical rank 1 < q = 2 inputs"):
        model = dc.fit_dmdc(X, u2, r=4, s=5)
    # independently: the B it warned about has rank 1 at that tolerance
    values = np.linalg.svd(model.B, compute_uv=False)
    assert values[1] < np.sqrt(np.finfo(float).eps) * values[0]
    # the estimator it would otherwise surprise refuses the model
    with pytest.raises(ValueError, match="not detectable"):
        dc.KalmanFilter(model.ss, disturbance="input")


def test_reference_fit_does_not_warn_and_few_pairs_do(reference_experiment):
    images, inputs = reference_experiment.images, reference_experiment.inputs
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        reference = dc.fit_dmdc(images[:3001], inputs[:, :3000], r=40, s=50)
    assert _rank_warnings(record) == []
    assert np.linalg.matrix_rank(reference.B) == 36
    # the case that surprised a user: r = 40 from only 1,500 pairs
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        few = dc.fit_dmdc(images[:1501], inputs[:, :1500], r=40, s=50)
    (message,) = _rank_warnings(record)
    rank = int(np.count_nonzero(np.linalg.svd(few.B, compute_uv=False)
                                > np.sqrt(np.finfo(float).eps)
                                * np.linalg.norm(few.B, 2)))
    assert f"numerical rank {rank} < q = 36" in message
    assert "more pairs" in message and "smaller r" in message


def test_fewer_states_than_inputs_do_not_warn(rng):
    A, B, C, X, u = low_rank_data(rng, n=50, order=2, q=3, steps=150)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        dc.fit_dmdc(X, u, r=2, s=5)
    assert _rank_warnings(record) == []
