"""BLAS threading of the per-step hot paths (MPC step, target solve, plant step).

Why one thread, and the ``blas_threads`` option: the ``dmdctrl.mpc``
package docstring.  The loaded BLAS libraries are found once, and again when a new module has
been imported since (an import can load another BLAS; threadpoolctl scans
the process, about a millisecond); entering the limit then costs about five
microseconds, so the hot paths enter it on every call.
"""

import contextlib
import sys

from threadpoolctl import ThreadpoolController

from ._validation import integer_argument

#: The loaded BLAS libraries' controllers and the number of imported modules
#: when they were found: an import can load another BLAS (``import control``
#: brings a third OpenBLAS), so a new module count means a new scan.
_BLAS_LIBRARIES = None


def blas_threads_argument(value):
    """None, or a positive int; a ``ValueError`` naming ``blas_threads``."""
    if value is None:
        return None
    return integer_argument(value, "blas_threads", why=" or None")


class _BlasThreads:
    """Set every loaded BLAS to `threads` threads; restore on exit.

    The loaded libraries' controllers are found once, and again after an
    import (threadpoolctl scans the process, about a millisecond); entering
    then reads and sets each
    library's count directly (about 5 microseconds, a third of
    ``ThreadpoolController.limit``'s, which rebuilds its view on every
    call) and skips a library already at the wanted count.
    """

    __slots__ = ("threads", "restore", "caller")

    def __init__(self, threads):
        self.threads = threads
        self.restore = ()
        # The most threads a loaded BLAS had on entry (None: none reports
        # a count): what the caller set, for the products large enough to
        # use them (dmdctrl.mpc._layout.RowThreads).
        self.caller = None

    def __enter__(self):
        global _BLAS_LIBRARIES
        modules = len(sys.modules)
        if _BLAS_LIBRARIES is None or _BLAS_LIBRARIES[0] != modules:
            _BLAS_LIBRARIES = (modules, tuple(ThreadpoolController().select(
                user_api="blas").lib_controllers))
        restore = []
        self.caller = None
        for library in _BLAS_LIBRARIES[1]:
            current = library.get_num_threads()
            if current is not None:
                self.caller = max(current, self.caller or 0)
            if current is not None and current != self.threads:
                library.set_num_threads(self.threads)
                restore.append((library, current))
        self.restore = restore
        return self

    def __exit__(self, *exc_info):
        for library, count in self.restore:
            library.set_num_threads(count)
        self.restore = ()
        return False


def limited_blas(threads):
    """Context in which BLAS uses `threads` threads (None: as the caller set)."""
    if threads is None:
        return contextlib.nullcontext()
    return _BlasThreads(threads)
