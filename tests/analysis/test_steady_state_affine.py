"""The controllability limit of affine systems (warm boundary, affine model)."""

import numpy as np

import dmdctrl as dc


def test_limit_of_a_plate_with_a_warm_boundary_is_its_simulated_steady_state():
    plant = dc.HeatPlant2D(grid_shape=12, heater_positions=[[3, 3], [7, 8]],
                           window=((1, 11), (1, 11)), boundary=0.3)
    reference = np.full(plant.image_shape, 0.6)
    limit = dc.steady_state_limit(plant, reference, u_min=0, u_max=10)
    # independent: hold the limit's input and let the true plate settle
    fields = plant.simulate(np.tile(limit.input[:, None], (1, 3000)))
    settled = plant.observe(fields[-1])
    np.testing.assert_allclose(limit.field, settled, atol=1e-8)
    assert np.isclose(limit.error, np.linalg.norm(settled - reference), atol=1e-8)
    # the linear part alone misses the boundary's contribution
    linear = dc.steady_state_limit(plant.steady_state_gain(), reference,
                                   u_min=0, u_max=10)
    assert abs(linear.error - limit.error) > 1e-3


def test_limit_of_an_affine_model_includes_its_offset():
    # x+ = 0.5 x + u + 0.2, y = x: y = 2 u + 0.4 at steady state
    model = dc.DMDcModel(A=[[0.5]], B=[[1.0]], basis=[[1.0]], dt=1.0, offset=[0.2])
    limit = dc.steady_state_limit(model, np.array([1.0]), u_min=0, u_max=0.2)
    np.testing.assert_allclose(limit.input, [0.2], atol=1e-7)   # on its bound
    np.testing.assert_allclose(limit.field, [0.8], atol=1e-7)   # 2 * 0.2 + 0.4
