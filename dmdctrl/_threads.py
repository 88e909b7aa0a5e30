"""BLAS threading of the per-step hot paths (MPC step, target solve, plant step).

Why one thread, and the ``blas_threads`` option: the ``dmdctrl.mpc``
package docstring.  The threadpoolctl controller is made once (that scans
the loaded libraries, about a millisecond); entering its ``limit`` costs
about ten microseconds, so the hot paths enter it on every call.
"""

import contextlib

from threadpoolctl import ThreadpoolController

from ._validation import integer_argument

_CONTROLLER = None


def blas_threads_argument(value):
    """None, or a positive int; a ``ValueError`` naming ``blas_threads``."""
    if value is None:
        return None
    return integer_argument(value, "blas_threads", why=" or None")


def limited_blas(threads):
    """Context in which BLAS uses `threads` threads (None: as the caller set)."""
    global _CONTROLLER
    if threads is None:
        return contextlib.nullcontext()
    if _CONTROLLER is None:
        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER.limit(limits=threads, user_api="blas")
