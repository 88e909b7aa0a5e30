"""Controllability, observability and output Gramians (discrete time).

A system with a modal form (a plate, or any symmetric ``A``) gets the exact
closed form in its eigenbasis (see the package docstring); other small
systems a dense Lyapunov solver (SLICOT or SciPy); other large ones the
low-rank Smith iteration, which only applies ``A`` to blocks of columns.
"""

import numpy as np
import scipy.linalg
import scipy.linalg.blas
import scipy.sparse as sp

from .._linalg import _dst_matrix, as_dense
from .._validation import integer_argument
from ..systems import as_linear_system

__all__ = ["controllability_gramian", "observability_gramian",
           "controllability_gramian_factor", "observability_gramian_factor",
           "output_controllability_gramian"]

#: States above which ``method='auto'`` leaves the dense Lyapunov solvers.
DENSE_LYAPUNOV_LIMIT = 1500

_METHODS = ("auto", "modal", "slycot", "scipy", "smith")


def _horizon(horizon):
    return None if horizon is None else integer_argument(horizon, "horizon")


def _require_stable(radius, name, horizon):
    if horizon is None and not radius < 1.0:
        raise ValueError(
            f"{name} is not asymptotically stable (spectral radius "
            f"{radius:.6g} >= 1): the infinite-horizon Gramian does not exist;"
            f" pass horizon=N for the finite-horizon Gramian")


def _modal_weights(eigenvalues, horizon, rows=slice(None), columns=slice(None)):
    """``sum_{k<N} (l_i l_j)^k`` for `rows` x `columns` (N = inf if None)."""
    product = np.multiply.outer(eigenvalues[rows], eigenvalues[columns])
    if horizon is None:
        # In place: the same values as 1 / (1 - product), one array.
        np.subtract(1.0, product, out=product)
        return np.divide(1.0, product, out=product)
    with np.errstate(divide="ignore", invalid="ignore"):
        weights = (1.0 - product ** horizon) / (1.0 - product)
    # l_i l_j = 1 exactly: the geometric sum is N.
    return np.where(np.isclose(product, 1.0, rtol=0, atol=1e-14), float(horizon),
                    weights)


def _modal_gramian(gram, eigenvalues, horizon, block=512, offset=0, columns=slice(None)):
    """``K = Q_m .* weights`` in place, in row blocks to bound temporaries.

    `gram` holds the modal rows ``offset, offset + 1, ...`` and `columns`.
    """
    for start in range(0, gram.shape[0], block):
        stop = min(start + block, gram.shape[0])
        gram[start:stop] *= _modal_weights(eigenvalues, horizon,
                                           slice(offset + start, offset + stop),
                                           columns)
    return gram


def _dense_lyapunov(a, q, horizon, method):
    """Solve ``W = A W A' + Q`` (or its N-term sum) densely."""
    if horizon is not None:
        # Doubling: W_{2N} = W_N + A^N W_N A^N', W_{N+1} = A W_N A' + Q.
        total = np.zeros_like(q)
        power = np.eye(a.shape[0])
        block, block_power, remaining = q.copy(), a.copy(), horizon
        while remaining:
            if remaining & 1:
                total += power @ block @ power.T
                power = power @ block_power
            remaining >>= 1
            if remaining:
                block = block + block_power @ block @ block_power.T
                block_power = block_power @ block_power
        return 0.5 * (total + total.T)
    if method == "slycot":
        import control

        solution = control.dlyap(a, q, method="slycot")
    else:
        solution = scipy.linalg.solve_discrete_lyapunov(a, q)
    return 0.5 * (solution + solution.T)


#: Least factor by which the infinite-horizon Smith tolerance is tightened
#: against the Gramian's scale (``||S||_F^2 / ||Z||_F^2``, see _smith_factor).
_MIN_TOLERANCE_SCALE = 1e-3


def _smith_factor(apply_a, start, horizon, tol, max_steps, compress_every=8,
                  radius=0.0):
    """Low-rank Smith iteration: ``Z`` with ``Z Z' = sum_k A^k S S' A'^k``.

    The factor is kept as ``Z = Q diag(sigma)`` with orthonormal ``Q``.  New
    blocks ``A^k S`` are appended in batches (at least `compress_every`
    blocks, and at least as many columns as the current rank): orthogonalised
    against ``Q`` (block Gram-Schmidt, twice), QR'd, and the small core is
    re-diagonalised by an SVD, dropping singular values below
    ``sqrt(tol) * sigma_max`` (Gramian eigenvalues below ``tol *
    lambda_max``).  Memory stays ``O(n * rank)``; each step costs one product
    of ``A`` with ``q`` columns.

    Infinite horizon: the tolerance is adaptive against the Gramian's scale,
    ``tol_k = tol * max(||S||_F^2 / ||Z_k||_F^2, 1e-3)``: a slow system
    (``rho(A)`` near one) has ``||W|| >> ||S S'||``, so errors of ``tol
    ||W||`` in the dropped directions and in the tail would dominate the
    Stein residual ``A W A' - W + S S'`` (which is of the size of ``S
    S'``); and the tail ``sum_{j>=k} ||A^j S||^2`` is bounded geometrically
    with the spectral radius, ``||A^k S||_F^2 / (1 - rho^2)``.  Stop once
    three successive tails are at most ``tol_k ||Z||_F^2``.
    """
    steps = max_steps if horizon is None else horizon
    basis, weights = np.zeros((start.shape[0], 0)), np.zeros(0)
    blocks, block, small = [], start, 0
    start_sq = np.linalg.norm(start) ** 2
    tail_factor = 1.0 / (1.0 - min(radius, 1.0 - 1e-12) ** 2)
    step_tol = tol
    for step in range(steps):
        blocks.append(block)
        pending = len(blocks) * start.shape[1]
        if (len(blocks) >= compress_every and pending >= weights.size) or step == steps - 1:
            basis, weights = _compress(basis, weights, np.hstack(blocks), step_tol)
            blocks = []
        if horizon is None:
            scale_sq = np.sum(weights ** 2) if weights.size else start_sq
            if scale_sq > 0:
                step_tol = tol * max(start_sq / scale_sq, _MIN_TOLERANCE_SCALE)
            tail = tail_factor * np.linalg.norm(block) ** 2
            small = small + 1 if tail <= step_tol * scale_sq else 0
            if small >= 3:
                if blocks:
                    basis, weights = _compress(basis, weights, np.hstack(blocks),
                                               step_tol)
                return basis * weights
        block = apply_a(block)
    if horizon is None:
        raise RuntimeError(f"Smith iteration did not converge in max_steps = "
                           f"{max_steps} steps (||A^k B|| still above tol)")
    return basis * weights


def _compress(basis, weights, columns, tol):
    """Orthonormal ``Q``, ``sigma`` of ``[Q diag(w), columns]``, truncated."""
    coefficients = np.zeros((basis.shape[1], columns.shape[1]))
    residual = columns
    for _ in range(2):
        step = basis.T @ residual
        coefficients += step
        residual = residual - basis @ step
    new_basis, triangle = np.linalg.qr(residual)
    k, m = weights.size, columns.shape[1]
    core = np.zeros((k + new_basis.shape[1], k + m))
    core[:k, :k] = np.diag(weights)
    core[:k, k:] = coefficients
    core[k:, k:] = triangle
    left, singular, _ = np.linalg.svd(core, full_matrices=False)
    if singular.size == 0 or singular[0] == 0:
        return basis[:, :0], weights[:0]
    keep = singular > np.sqrt(tol) * singular[0]
    left = left[:, keep]
    return basis @ left[:k] + new_basis @ left[k:], singular[keep]


def controllability_gramian_factor(system, horizon=None, tol=1e-12,
                                   max_steps=100000, output="window"):
    """A low-rank factor ``Z`` of the controllability Gramian, ``W ~ Z Z'``.

    Low-rank Smith iteration with recompression: for large stable systems
    whose Gramian has low numerical rank, without any ``O(n^3)`` step and
    without forming ``W``.  Each step costs one product of ``A`` with the
    ``q`` input columns (a pair of fast transforms for a plate in its sine eigenbasis).

    Parameters
    ----------
    system : control.StateSpace or DMD model or plate
        A discrete-time system.
    horizon : int, optional
        ``None``: infinite horizon (requires ``rho(A) < 1``; iterate until
        the new blocks are below `tol`); ``N``: exactly ``N`` terms.
    tol : float, optional
        Relative accuracy target of the Gramian: eigenvalues of ``Z Z'``
        below ``tol * lambda_max`` are dropped, and the iteration stops once
        the remaining terms change the Gramian by less than `tol`
        (relative).  With the infinite horizon `tol` is tightened against
        the Gramian's scale, by ``||B||_F^2 / ||Z||_F^2`` (at most a factor
        1000): a slow system has ``||W|| >> ||B B'||``, and the Stein
        residual ``A W A' - W + B B'`` stays below ``1e-10 ||W||`` at the
        default.
    max_steps : int, optional
        Iteration limit for the infinite horizon.
    output : {'window', 'full'}, optional
        Ignored (a plate's state Gramian does not depend on its outputs).

    Returns
    -------
    numpy.ndarray, shape (n, k)
        ``Z`` with ``W ~ Z Z'`` (this library's convention: a tall factor on
        the left).  ``C Z`` is a factor of the output Gramian ``C W C'``.
        python-control's ``gram(sys, 'cf')`` returns instead an upper
        triangular ``R`` with ``W = R' R``: convert with
        :func:`~dmdctrl.upper_cholesky_factor` (``factor=Z``), the ``R`` of
        the QR decomposition ``Z' = Q R``.

    Raises
    ------
    ValueError
        For an unstable ``A`` with ``horizon=None``.
    RuntimeError
        If the iteration does not converge in `max_steps`.

    Examples
    --------
    >>> import control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5, 0.2], [0.0, 0.3]], [[1.0], [1.0]],
    ...                  [[1.0, 0.0]], 0, 1.0)
    >>> Z = dc.controllability_gramian_factor(sys)
    >>> bool(abs(Z @ Z.T - dc.controllability_gramian(sys)).max() < 1e-12)
    True
    """
    horizon = _horizon(horizon)
    view = as_linear_system(system, output)
    return _view_factor(view, view.apply_A, view.B, horizon, tol, max_steps)


def observability_gramian_factor(system, horizon=None, tol=1e-12,
                                 max_steps=100000, output="window"):
    """A low-rank factor ``Z`` of the observability Gramian, ``W_o ~ Z Z'``.

    The controllability factor of the dual pair ``(A', C')``
    (:func:`controllability_gramian_factor`, the same Smith iteration and
    tolerances), so ``W_o = sum_k A'^k C' C A^k`` and ``A' W_o A - W_o + C' C
    ~ 0``.  Each step applies ``A'`` to the ``p`` output columns: cheap for
    few outputs, costly for a plate's 2500 pixels (use
    :func:`observability_gramian` there, exact in the sine eigenbasis).

    Parameters
    ----------
    system : control.StateSpace or DMD model or plate
        A discrete-time system.
    horizon : int, optional
        ``None``: infinite horizon (requires ``rho(A) < 1``); ``N``: exactly
        ``N`` terms.
    tol : float, optional
        As in :func:`controllability_gramian_factor`.
    max_steps : int, optional
        Iteration limit for the infinite horizon.
    output : {'window', 'full'}, optional
        Output selection of a system offering ``modal_form(output)`` (a plate).

    Returns
    -------
    numpy.ndarray, shape (n, k)
        ``Z`` with ``W_o ~ Z Z'``; python-control's ``gram(sys, 'of')`` is
        ``upper_cholesky_factor(factor=Z)``.

    Raises
    ------
    ValueError
        For an unstable ``A`` with ``horizon=None`` (the dual has the same
        spectrum).
    RuntimeError
        If the iteration does not converge in `max_steps`.

    Examples
    --------
    A two-output system (python-control's ``'of'`` needs SLICOT):

    >>> import numpy as np, control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.6, 0.1], [0.0, 0.2]], [[1.0], [0.0]],
    ...                  [[1.0, 1.0], [0.0, 2.0]], 0, 1.0)
    >>> Z = dc.observability_gramian_factor(sys)
    >>> bool(abs(Z @ Z.T - dc.observability_gramian(sys)).max() < 1e-12)
    True
    >>> R = dc.upper_cholesky_factor(factor=Z)      # python-control's 'of'
    >>> bool(np.allclose(R, control.gram(sys, 'of')))
    True
    """
    horizon = _horizon(horizon)
    view = as_linear_system(system, output)
    return _view_factor(view, view.apply_At, as_dense(view.C).T, horizon, tol,
                        max_steps)


def _view_factor(view, apply_a, start, horizon, tol=1e-12, max_steps=100000):
    radius = 0.0
    if horizon is None:
        radius = view.spectral_radius
        _require_stable(radius, "system", horizon)
    return _smith_factor(apply_a, start, horizon, tol, max_steps, radius=radius)


def _gramian(system, kind, horizon, method, output, project=False):
    """The state (or, `project`, output) Gramian of kind ``'c'`` or ``'o'``."""
    horizon = _horizon(horizon)
    if method not in _METHODS:
        raise ValueError(f"method must be one of {_METHODS}, got {method!r}")
    view = as_linear_system(system, output)
    if method == "auto" and view.modal is None and view.n_states > DENSE_LYAPUNOV_LIMIT:
        method = "modal" if view.symmetric else "smith"
    if method == "smith":
        return _smith_gramian(view, kind, horizon, project)
    if method == "modal" or (method == "auto" and view.modal is not None):
        return _modal_gramian_of(view.symmetric_modal_form(), kind, horizon, project)
    if method == "auto":
        method = "slycot" if _slycot_available() else "scipy"
    return _dense_gramian(view, kind, horizon, method, project)


def _modal_gramian_of(modal, kind, horizon, project, separable=True):
    _require_stable(modal.spectral_radius, "system", horizon)
    window = _window_selection(modal) if separable and project and kind == "c" else None
    if window is not None:
        return _window_output_gramian(modal, horizon, *window)
    if kind == "c":
        product = modal.input_modal @ modal.input_modal.T
    elif sp.issparse(modal.output_matrix):
        # C'C of a pixel selection is diagonal: two fast transforms give
        # V'C'CV without forming the dense (p, n) matrix C V.
        product = modal.modal_congruence(
            (modal.output_matrix.T @ modal.output_matrix).toarray())
    else:
        rows = modal.output_modal()
        product = rows.T @ rows
    return modal.congruence(_modal_gramian(product, modal.eigenvalues, horizon),
                            modal.output_matrix if project else None)


#: Bytes of the per-block temporaries of :func:`_window_output_gramian`.
WINDOW_BLOCK_BYTES = 256 * 2 ** 20


def _window_selection(modal):
    """``(rows, cols, scale)`` if ``C`` picks a rectangle of a DST-I grid, else None.

    ``C`` must select (with one entry per row, or an empty row for a pixel on
    the boundary) the pixels ``(rows[a], cols[b])`` of the interior grid,
    row-major over the image; ``rows``/``cols`` are -1 for a boundary line.
    Then ``C V = (S1[rows] kron S2[cols]) diag-scaled``: separable.
    """
    selection, shape = modal.output_matrix, modal.image_shape
    if modal.sine_grid is None or not sp.issparse(selection) or shape is None:
        return None
    selection = sp.csr_array(selection)
    counts = np.diff(selection.indptr)
    if counts.max(initial=0) > 1 or int(np.prod(shape)) != selection.shape[0]:
        return None
    index = np.full(selection.shape[0], -1)
    index[counts == 1] = selection.indices
    index = index.reshape(shape)
    cols_of = modal.sine_grid[1]
    # The first selected pixel of each image row / column names its grid line.
    rows = np.array([line[line >= 0][0] // cols_of if (line >= 0).any() else -1
                     for line in index])
    cols = np.array([line[line >= 0][0] % cols_of if (line >= 0).any() else -1
                     for line in index.T])
    expected = np.where((rows[:, None] >= 0) & (cols[None, :] >= 0),
                        rows[:, None] * cols_of + cols[None, :], -1)
    if not np.array_equal(expected, index):
        return None
    scale = np.zeros(selection.shape[0])
    scale[counts == 1] = selection.data
    return rows, cols, scale


def _window_output_gramian(modal, horizon, rows, cols, scale,
                           block_bytes=WINDOW_BLOCK_BYTES):
    """``C V K V' C'`` for a window ``C`` of a DST-I grid, in blocks of modes.

    With ``C V = R kron Q`` (``R = S1[rows]``, ``Q = S2[cols]``) and
    ``K[(i, j), (k, l)] = (V'B B'V)[(i, j), (k, l)] w[(i, j), (k, l)]``,
    ``G[(x, y), (z, w)] = sum R[x, i] Q[y, j] K[(i, j), (k, l)] R[z, k] Q[w, l]``.
    The modal rows of a few first indices ``i`` at a time are formed,
    contracted with ``Q``, ``R``, ``Q`` by matrix products and folded into
    ``G`` by an in-place rank-update (BLAS ``dgemm`` with ``beta = 1``);
    by the symmetry of ``K`` only its block upper triangle is formed, so
    neither the ``(n, n)`` matrix ``K`` nor a ``(p, n)`` or second ``(p, p)``
    array ever exists: peak memory is ``G`` plus `block_bytes`.
    """
    (n1, n2), n = modal.sine_grid, modal.n_states

    def lines(indices, size):
        matrix = _dst_matrix(size)[np.maximum(indices, 0)]
        matrix[indices < 0] = 0.0   # boundary pixels are identically zero
        return matrix

    first, second = lines(rows, n1), lines(cols, n2)
    p1, p2 = first.shape[0], second.shape[0]
    gramian = np.zeros((p1 * p2, p1 * p2))
    # G as (p1, p2 p) row-major is a Fortran (p2 p, p1) array: dgemm's C.
    target = gramian.reshape(p1, p2 * p1 * p2).T
    # Per first index: its modal rows, then two contracted copies at once.
    per_line = 8 * (n2 * n + 2 * n2 * n1 * p2)
    # Temporaries at most the result's size (the bound users can plan on)
    # and `block_bytes`; more lines per block mean fewer passes over G.
    budget = min(block_bytes, max(gramian.nbytes, 2 ** 24))
    step = max(1, min(n1, budget // per_line))
    inputs = modal.input_modal
    for start in range(0, n1, step):
        lines_here = slice(start, min(n1, start + step))
        count = lines_here.stop - lines_here.start
        modes = slice(lines_here.start * n2, lines_here.stop * n2)
        # K is symmetric: only the columns of lines k >= start, the ones
        # past this block doubled; H = sum of these terms has H + H' = 2 G.
        later = slice(modes.start, n)
        block = _modal_gramian(inputs[modes] @ inputs[later].T, modal.eigenvalues,
                               horizon, offset=modes.start, columns=later)
        block[:, count * n2:] *= 2.0
        # [i, j, k, l] -> [i, j, k, w] -> [i, j, z, w] -> [i, y, z, w].
        block = block.reshape(-1, n2) @ second.T
        block = np.matmul(first[:, start:], block.reshape(count * n2, n1 - start, p2))
        block = np.matmul(second, block.reshape(count, n2, p1 * p2))
        scipy.linalg.blas.dgemm(1.0, block.reshape(count, -1).T,
                                np.asfortranarray(first[:, lines_here].T),
                                beta=1.0, c=target, overwrite_c=True)
    if not np.all(scale[scale != 0] == 1.0):
        gramian *= scale[:, None]
        gramian *= scale[None, :]
    # G = (H + H') / 2 (which also makes the result exactly symmetric).
    return _symmetrize_in_place(gramian)


def _symmetrize_in_place(matrix, block=1024):
    """``(M + M') / 2`` without a second full-size array."""
    for start in range(0, matrix.shape[0], block):
        stop = min(matrix.shape[0], start + block)
        upper = matrix[start:stop, start:]
        mean = 0.5 * (upper + matrix[start:, start:stop].T)
        matrix[start:stop, start:] = mean
        matrix[start:, start:stop] = mean.T
    return matrix


def _dense_gramian(view, kind, horizon, method, project):
    a = view.A
    _require_stable(view.spectral_radius if horizon is None else 0.0,
                    "system", horizon)
    c = as_dense(view.C)
    if kind == "c":
        gramian = _dense_lyapunov(a, view.B @ view.B.T, horizon, method)
        return c @ gramian @ c.T if project else gramian
    return _dense_lyapunov(a.T, c.T @ c, horizon, method)


def _smith_gramian(view, kind, horizon, project):
    if kind == "o":
        # The observability Gramian of (A, C) is the controllability Gramian
        # of the dual pair (A', C').
        factor = _view_factor(view, view.apply_At, as_dense(view.C).T, horizon)
    else:
        factor = _view_factor(view, view.apply_A, view.B, horizon)
    if project:
        rows = np.asarray(view.C @ factor)
        return rows @ rows.T
    return factor @ factor.T


def _slycot_available():
    try:
        import slycot  # noqa: F401
    except ImportError:
        return False
    return True


def controllability_gramian(system, horizon=None, method="auto", output="window"):
    """The discrete controllability Gramian ``sum_k A^k B B' A'^k``.

    Parameters
    ----------
    system : control.StateSpace or DMD model or plate or SymmetricModalSystem
        A discrete-time system (see :func:`~dmdctrl.systems.as_linear_system`).
        For a DMD model this is the reduced ``r x r`` Gramian of ``(A~, B~)``.
    horizon : int, optional
        ``None`` (default): infinite horizon, the solution of
        ``W = A W A' + B B'`` (requires ``rho(A) < 1``).  ``N``: the finite
        sum over ``k = 0..N-1`` (any ``A``).
    method : {'auto', 'modal', 'slycot', 'scipy', 'smith'}, optional
        ``'modal'``: exact closed form in the eigenbasis of a symmetric ``A``
        (DST-I for a plate, no dense cubic work); ``'slycot'``: SLICOT
        ``SB03MD`` via ``control.dlyap``; ``'scipy'``:
        ``scipy.linalg.solve_discrete_lyapunov``; ``'smith'``: low-rank Smith
        iteration (see :func:`controllability_gramian_factor`).  A finite
        horizon with a dense method is summed by doubling.  ``'auto'``: modal
        for systems offering a modal form and for large symmetric ``A``,
        smith for other large systems (more than ``DENSE_LYAPUNOV_LIMIT``
        states), else slycot (scipy if slycot is missing).
    output : {'window', 'full'}, optional
        Output selection of a system offering ``modal_form(output)`` (irrelevant for the
        state Gramian; kept for a uniform signature).

    Returns
    -------
    numpy.ndarray, shape (n, n)
        Symmetric positive semidefinite Gramian.

    Raises
    ------
    ValueError
        For an unstable ``A`` with ``horizon=None``, a continuous-time system
        or an asymmetric ``A`` with ``method='modal'``.

    Examples
    --------
    >>> import control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5]], [[1.0]], [[1.0]], 0, 1.0)
    >>> float(dc.controllability_gramian(sys)[0, 0])  # 1 / (1 - 0.25)
    1.3333333333333333
    >>> float(dc.controllability_gramian(sys, horizon=2)[0, 0])  # 1 + 0.25
    1.25
    """
    return _gramian(system, "c", horizon, method, output)


def observability_gramian(system, horizon=None, method="auto", output="window"):
    """The discrete observability Gramian ``sum_k A'^k C' C A^k``.

    Parameters
    ----------
    system : control.StateSpace or DMD model or plate or SymmetricModalSystem
        A discrete-time system.
    horizon : int, optional
        ``None`` for the infinite horizon (``W = A' W A + C' C``), or ``N``
        for the sum over ``k = 0..N-1``.
    method : {'auto', 'modal', 'slycot', 'scipy', 'smith'}, optional
        As in :func:`controllability_gramian`.
    output : {'window', 'full'}, optional
        Output selection of a system offering ``modal_form(output)`` (a plate).

    Returns
    -------
    numpy.ndarray, shape (n, n)

    Examples
    --------
    >>> import control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5]], [[1.0]], [[2.0]], 0, 1.0)
    >>> float(dc.observability_gramian(sys)[0, 0])  # 4 / (1 - 0.25)
    5.333333333333333
    """
    return _gramian(system, "o", horizon, method, output)


def output_controllability_gramian(system, horizon=None, method="auto",
                                   output="window"):
    """The output controllability Gramian ``C W C'``.

    ``y' (C W C')^+ y`` is the least input energy that steers the output to
    ``y`` (over `horizon` steps, or asymptotically).  For a plate with
    ``output='window'`` this is the 2500 x 2500 Gramian of the camera pixels;
    for a DMD model it is ``U_r W~ U_r'`` in pixel space.

    For a plate whose outputs are a rectangular window (its camera), the
    modal closed form is evaluated separably (``C V`` is a Kronecker product
    of two rows-of-DST matrices) in blocks of modes, accumulated in place:
    no ``(n, n)`` or second ``(p, p)`` array, peak memory about the result
    plus at most its own size (at 10,000 pixels: 0.75 GB result, 1.1 GB
    peak; see benchmarks/bench_gramian.py ``--window-side``).

    Parameters
    ----------
    system : control.StateSpace or DMD model or plate or SymmetricModalSystem
        A discrete-time system.
    horizon : int, optional
        ``None`` (infinite) or the number of steps.
    method : {'auto', 'modal', 'slycot', 'scipy', 'smith'}, optional
        As in :func:`controllability_gramian`.
    output : {'window', 'full'}, optional
        Output selection of a system offering ``modal_form(output)`` (a plate).

    Returns
    -------
    numpy.ndarray, shape (p, p)

    Examples
    --------
    >>> import dmdctrl as dc
    >>> plant = dc.HeatPlant2D(grid_shape=9, heater_positions=[[3, 3], [5, 5]],
    ...                        window=((2, 7), (2, 7)))
    >>> dc.output_controllability_gramian(plant).shape
    (25, 25)
    """
    return _gramian(system, "c", horizon, method, output, project=True)
