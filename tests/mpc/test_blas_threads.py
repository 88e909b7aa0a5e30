"""The MPC step, the target solve and the plant step choose their own BLAS
threading (``blas_threads``); None leaves the caller's setting alone."""

import contextlib

import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

import dmdctrl as dc
from dmdctrl.mpc import _layout
from dmdctrl.mpc._active_set import _ActiveSetPredictor
from dmdctrl.mpc._working_set import _OutputBoundQP


def blas_threads_now():
    """The thread count of each loaded BLAS library, by file."""
    return {info["filepath"]: info["num_threads"] for info in threadpool_info()
            if info["user_api"] == "blas"}


@pytest.fixture
def caller_two_threads():
    """The caller runs BLAS with two threads (whatever the environment).

    Returns the per-library counts the caller set (a single-threaded build,
    e.g. the OpenBLAS bundled with SCS, stays at 1).
    """
    with threadpool_limits(limits=2, user_api="blas"):
        caller = blas_threads_now()
        if 2 not in caller.values():
            pytest.skip("the BLAS here cannot run two threads")
        yield caller


def expected_inside(caller, blas_threads):
    """None: the caller's counts; else at most `blas_threads` per library."""
    if blas_threads is None:
        return caller
    return {path: min(count, blas_threads) for path, count in caller.items()}


def record_threads(monkeypatch, cls, name, seen):
    """Wrap the real `cls.name` so that each call records the BLAS threads."""
    original = getattr(cls, name)

    def recording(*args, **kwargs):
        seen.append(blas_threads_now())
        return original(*args, **kwargs)

    monkeypatch.setattr(cls, name, recording)


@pytest.mark.parametrize("blas_threads", [1, None, 2])
def test_mpc_step_and_target_run_with_blas_threads(system, reference, monkeypatch,
                                                   caller_two_threads,
                                                   blas_threads):
    inside = expected_inside(caller_two_threads, blas_threads)
    qp_calls, predictor_calls = [], []
    record_threads(monkeypatch, _OutputBoundQP, "solve", qp_calls)
    record_threads(monkeypatch, _ActiveSetPredictor, "solve", predictor_calls)
    mpc = dc.MPC(system, horizon=8, u_min=-1.0, u_max=1.0, y_min=-0.5,
                 y_max=0.8, blas_threads=blas_threads)
    assert mpc.blas_threads == blas_threads == mpc.solver_options.blas_threads
    mpc.set_target(reference)
    assert qp_calls == [inside]                        # the target QP
    y = mpc.C @ (1.1 * mpc.target.x)
    u_first = mpc.control(y)
    mpc.control(y)
    assert len(qp_calls) >= 2 and len(predictor_calls) >= 2
    assert all(threads == inside for threads in qp_calls + predictor_calls)
    # The caller's setting is back after each call.
    assert blas_threads_now() == caller_two_threads
    assert u_first.shape == (mpc.n_inputs,)


@pytest.mark.parametrize("method", ["working_set", "dual_active_set",
                                    "interior_point"])
@pytest.mark.parametrize("blas_threads", [1, None])
def test_products_with_every_pixel_row_run_on_the_callers_threads(
        system, reference, monkeypatch, caller_two_threads, blas_threads,
        method):
    # From _THREADED_PRODUCT multiply-adds (here every product: lowered to
    # 1) a product that reads every pixel row runs on the threads the
    # caller had, the rest of the step on blas_threads; with None the
    # caller's threads are everywhere already, nothing is raised.  A hot
    # start: the dual method's box ranges too.
    monkeypatch.setattr(_layout, "_THREADED_PRODUCT", 1)
    raised, real = [], _layout.limited_blas

    @contextlib.contextmanager
    def recording(threads):
        with real(threads):
            raised.append(blas_threads_now())
            yield

    monkeypatch.setattr(_layout, "limited_blas", recording)
    predictor_calls = []
    record_threads(monkeypatch, _ActiveSetPredictor, "solve", predictor_calls)
    mpc = dc.MPC(system, horizon=8, u_min=-1.0, u_max=1.0, y_min=-0.5,
                 y_max=0.8, blas_threads=blas_threads, method=method)
    mpc.set_target(reference)
    for scale in (3.0, 1.1):
        mpc.control(mpc.C @ (scale * mpc.target.x))
    inside = expected_inside(caller_two_threads, blas_threads)
    assert all(threads == inside for threads in predictor_calls)
    if blas_threads is None:
        assert raised == []
    else:
        assert raised and all(threads == caller_two_threads
                              for threads in raised)
    assert blas_threads_now() == caller_two_threads


@pytest.mark.parametrize("blas_threads", [1, None])
def test_closed_loop_plant_step_runs_with_blas_threads(monkeypatch,
                                                       caller_two_threads,
                                                       blas_threads):
    inside = expected_inside(caller_two_threads, blas_threads)
    plant = dc.HeatPlant2D(grid_shape=9, length=4.0, alpha=0.5,
                           heater_positions=[[4, 4]], window=((2, 7), (2, 7)))
    steps = []
    record_threads(monkeypatch, dc.HeatPlant2D, "step", steps)

    class Constant:
        def control(self, image):
            return np.array([1.0])

    dc.closed_loop(plant, Constant(), steps=3, reference=np.zeros((5, 5)),
                   blas_threads=blas_threads)
    assert steps == [inside] * 3
    assert blas_threads_now() == caller_two_threads


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "1"])
def test_bad_blas_threads(system, bad):
    with pytest.raises(ValueError, match="blas_threads"):
        dc.MPC(system, blas_threads=bad)
    with pytest.raises(ValueError, match="blas_threads"):
        dc.MPCSolverOptions(blas_threads=bad)
    plant = dc.HeatPlant2D(grid_shape=9, length=4.0, alpha=0.5,
                           heater_positions=[[4, 4]], window=((2, 7), (2, 7)))
    with pytest.raises(ValueError, match="blas_threads"):
        dc.closed_loop(plant, dc.MPC(system), reference=np.zeros((5, 5)),
                       blas_threads=bad)
    assert dc.MPC(system, blas_threads=np.int64(2)).blas_threads == 2


def test_a_blas_loaded_after_the_first_limit_is_limited_too():
    # A fresh interpreter: the limit is entered once before `import
    # control`, which loads another OpenBLAS; inside the next limit every
    # loaded BLAS must run one thread (each starts at two).
    import os
    import subprocess
    import sys

    script = (
        "from threadpoolctl import threadpool_info\n"
        "from dmdctrl._threads import limited_blas\n"
        "def counts():\n"
        "    return sorted((i['filepath'], i['num_threads'])\n"
        "                  for i in threadpool_info() if i['user_api'] == 'blas')\n"
        "with limited_blas(1):\n"
        "    pass\n"
        "before = len(counts())\n"
        "import control\n"
        "with limited_blas(1):\n"
        "    inside = counts()\n"
        "print(before, len(inside), max(n for _, n in inside))\n")
    env = dict(os.environ, OPENBLAS_NUM_THREADS="2")
    out = subprocess.run([sys.executable, "-c", script], env=env, text=True,
                         capture_output=True, check=True).stdout.split()
    before, after, most = map(int, out)
    assert after >= before and most == 1
