"""Model predictive control of a field on PIQP's sparse QP.

:class:`MPC` steers the outputs ``y = C x`` of a discrete-time linear model
``x+ = A x + B u`` (a :class:`~dmdctrl.dmd.DMDcModel` or any discrete
``control.StateSpace``) towards a reference, as in the reference scripts
(see the theory page of the documentation), with their quirks fixed:

1. ``set_target(y_ref)`` solves the steady-state target QP
   ``min ||x_s - C^+ y_ref||^2`` over ``(x_s, u_s)`` subject to
   ``x_s = A x_s + B u_s``, ``u_min <= u_s <= u_max`` and
   ``y_min <= C x_s <= y_max``.
2. ``control(y)`` projects the measurement, ``x_0 = C^+ y``, and solves the
   tracking QP over the horizon ``N``::

       min  sum_{k<N} (x_k - x_s)' Q (x_k - x_s) + (u_k - u_s)' R (u_k - u_s)
            + (x_N - x_s)' Q_N (x_N - x_s) + penalty * 1' (s+_k + s-_k)
       s.t. x_{k+1} = A x_k + B u_k,  u_min <= u_k <= u_max,
            y_min - s-_k <= C x_k <= y_max + s+_k,  s+-_k >= 0,  k = 1..N

   and returns ``u_0`` (only in the soft QP the slack vectors ``s+-_k``,
   one entry per output).  The variables are deviations from the target.

The measurement is mapped to the model state by least squares,
``x_0 = argmin ||C x - y||_2 = C^+ y``; for a DMDc model ``C`` is the
orthonormal basis ``U_r`` and ``C^+ y = U_r' y``, the projection of the
image.  The initial stage ``k = 0`` is data, not a decision, so its bounds
are not QP rows; its violation is reported in
:attr:`MPCSolveInfo.initial_violation`.

How the QPs are solved is explained once, on the theory page of the
documentation (section DMD-MPC): the output bounds are honoured exactly on
a working set of rows (:ref:`mpc-working-set`), soft bounds are an exact
L1 penalty tried only when the hard QP fails, with the violated rows priced
in the cost rather than given a slack each (:ref:`mpc-soft-bounds`), and
the previous step's active set is tried first and kept only when the KKT
conditions certify it, dependent active rows reduced to an independent
subset (:ref:`mpc-active-set`).  ``method='dual_active_set'`` solves the
condensed QP by a dual active-set method instead, whose active set stays
linearly independent however many pixels touch their bounds
(:ref:`mpc-dual-active-set`); ``method='interior_point'`` solves the steps
the prediction cannot certify by a primal-dual interior-point method on the
multistage QP, every pixel row in each iterate and Riccati Newton steps,
linear in the horizon and in the pixels (:ref:`mpc-interior-point`).

BLAS threads
------------
The step's products are small (``2500 x 40`` and smaller), so BLAS threads
only add hand-off and spin-wait cost, and far more when the cores are
shared with other processes (the normal case on a laptop or a control PC):
on two cores with one busy background process a step took about six times
as long with OpenBLAS's two threads as with one.  The per-step hot paths
therefore choose their own threading: :meth:`MPC.control` and
:meth:`MPC.set_target` run with ``blas_threads`` BLAS threads (default 1),
as does the plant step of :func:`~dmdctrl.closedloop.closed_loop`; the
limit is entered per call (about 5 microseconds: threadpoolctl finds the
loaded BLAS libraries once, on first use, and each call then reads and sets
their counts) and the caller's setting is restored on return.  ``blas_threads=None`` keeps the caller's
setting (e.g. to manage threads around a whole loop).  Large one-off work
(fits, Gramians) keeps all threads.  So do a step's products with every
pixel row once ``C`` holds ``2^19`` entries (4 MB: 6,554 pixels at ``r =
80``; the projection ``C^+ y``, the full checks, the dual method's box
centres): they run on the threads the caller had when the call began.
Each reads all of ``C`` (107 MB at 65,536 pixels and ``r = 205``: a check
of the 10 stages 12.0 ms on one thread, 6.8 ms on two), and a split that
large loses at most its one-thread time on a shared core.  Measured on two cores, hot-start medians:
65,536 pixels 66 -> 56 ms for the N-stage products alone (102 -> 79 ms
beside a busy process), 25,600 pixels 28.5 -> 24.7 ms; the
whole step on two threads was no faster at 65,536 pixels (69 ms) and twice
as slow at 10,000 (46 against 21 ms).  To keep
every product on one thread, run the caller itself on one
(``OPENBLAS_NUM_THREADS=1`` or ``threadpoolctl.threadpool_limits(1)``).

Single precision
----------------
From ``2^21`` entries of ``C`` on (16 MB: 26,000 pixels at ``r = 80``),
these products but the projection (the checks, the
box centres, the initial and the first stage's free outputs) multiply
``C`` rounded to single precision, half the bytes and flops (a check of
the 10 stages at 65,536 pixels 3.5 ms against 7.4 on two threads), with
the rigorous bound ``gamma_{r+4} ||C_i|| ||x_k||`` on each output's
error: every row within its bound of a decision is recomputed in double
precision, ranges widen by the bound, and the reported maxima and
objective are exact, so every step is the one the double products give
(to round-off).  It costs a single-precision copy of ``C`` (54 MB at
65,536 pixels and ``r = 205``), formed at :meth:`MPC.set_target`.  See
the theory page, "Large images: the products with every row in single
precision".  At every size the hot-start test's spreads (sums of the
pixels' absolute Markov parameters, single precision already) are
single-precision products bounded from the side that keeps them outer
bounds, so that test stays exact; up to 64 MB that table is also kept
column by column (14 MB at 10,000 pixels, 37 MB at 25,600).  After a hot
step the next step's small products (the initial and free first-stage
outputs, the test's first centres) are one single-precision product of
``N + 2`` states, which costs what one of ``N`` does.
"""

from ._controller import MPC
from ._iosystem import create_image_mpc_iosystem
from ._margins import ConstraintMargins, constraint_margins
from ._options import MPCProblem, MPCSolverOptions
from ._results import (MPCError, MPCInfeasibleError, MPCSolveInfo, SparseQP,
                       SteadyStateTarget)

__all__ = ["MPC", "MPCProblem", "MPCSolverOptions", "MPCSolveInfo",
           "create_image_mpc_iosystem", "SteadyStateTarget", "SparseQP", "MPCError", "MPCInfeasibleError",
           "ConstraintMargins", "constraint_margins"]

# The public classes show (and pickle) as dmdctrl.mpc.X, where users import them.
for _public in (MPC, MPCProblem, MPCSolverOptions, MPCSolveInfo,
                SteadyStateTarget, SparseQP, MPCError, MPCInfeasibleError,
                ConstraintMargins, constraint_margins,
                create_image_mpc_iosystem):
    _public.__module__ = __name__
del _public
