"""Reductions keep the signal names of what they reduce (python-control habit)."""

import control
import numpy as np

import dmdctrl as dc


def _named_system():
    rng = np.random.default_rng(3)
    a = np.diag([0.9, 0.7, 0.4, 0.1])
    return control.ss(a, rng.standard_normal((4, 2)), rng.standard_normal((3, 4)),
                      np.zeros((3, 2)), 1.0, inputs=["heater[0]", "heater[1]"],
                      outputs=["y[0,0]", "y[0,1]", "y[1,0]"], name="plate")


def test_balanced_truncation_and_balred_keep_signal_names():
    system = _named_system()
    for method in ("sqrt", "slycot"):
        reduced = dc.balanced_truncation(system, 2, method=method).system
        assert reduced.input_labels == system.input_labels
        assert reduced.output_labels == system.output_labels
    for method in ("truncate", "matchdc"):
        reduced = dc.balred(system, 2, method=method)
        assert reduced.input_labels == system.input_labels
        assert reduced.output_labels == system.output_labels
        assert reduced.nstates == 2
