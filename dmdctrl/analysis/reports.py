"""Controllability reports: a Gramian's spectrum, ranks and weakest directions.

:func:`controllability_report` summarises one system;
:func:`compare_controllability` sets a full plant's output Gramian against a
DMD model's.
"""

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .._linalg import as_dense
from .._validation import integer_argument
from ..systems import as_linear_system
from .gramians import (_horizon, controllability_gramian,
                       output_controllability_gramian)

__all__ = ["ControllabilityReport", "controllability_report",
           "ControllabilityComparison", "compare_controllability"]


@dataclass(eq=False)
class ControllabilityReport:
    """Summary of a (output) controllability Gramian.

    Attributes
    ----------
    space : str
        ``'output'`` (Gramian ``C W C'``) or ``'state'`` (``W``).
    dimension : int
        Size of the Gramian.
    horizon : int or None
        Horizon of the Gramian (None = infinite).
    eigenvalues : numpy.ndarray
        Gramian eigenvalues, descending (negative round-off clipped to 0).
    rank_tolerances : tuple of float
        Relative tolerances ``tol`` (eigenvalue > tol * max counts).
    ranks : dict
        Numerical rank at each relative tolerance.
    numerical_rank : int
        Rank at the default tolerance ``dimension * eps`` (relative).
    eigenvalue_max, eigenvalue_min : float
        Largest and smallest eigenvalue.
    condition_number : float
        ``max / min`` (inf when the Gramian is singular).
    trace : float
        Sum of eigenvalues: the average output energy of a unit white input.
    log_det : float
        ``log det`` (``-inf`` when singular).
    log_pseudo_det : float
        Sum of ``log`` of the eigenvalues within the numerical rank.
    directions_99, directions_999 : int
        Fewest directions holding 99 % / 99.9 % of the trace.
    weakest_eigenvalues : numpy.ndarray
        Smallest eigenvalues within the numerical rank (ascending).
    weakest_directions : numpy.ndarray
        The matching unit directions, shape ``(k, H, W)`` when the outputs are
        an image, else ``(k, dimension)``.
    krylov_rank : int or None
        Rank of the (output) Krylov matrix ``C [B, AB, ..., A^(n-1) B]`` via
        orthogonalised block Krylov iteration; None when not affordable.
    note : str or None
        Why fields are missing: for an unstable ``A`` without a `horizon`
        the infinite-horizon Gramian does not exist, so only the Krylov rank
        (which needs no Gramian) is reported; the Gramian's fields are then
        None (arrays, counts, ranks) or NaN (the scalars).

    Examples
    --------
    The 1-state system ``x+ = 0.5 x + u``, ``y = x`` has the output
    Gramian ``sum_k 0.25^k = 4/3``:

    >>> import control
    >>> import dmdctrl as dc
    >>> sys = control.ss([[0.5]], [[1.0]], [[1.0]], 0, 1.0)
    >>> report = dc.controllability_report(sys)
    >>> report.dimension, report.numerical_rank, report.krylov_rank
    (1, 1, 1)
    >>> round(report.trace, 12), round(report.condition_number, 12)
    (1.333333333333, 1.0)
    """

    space: str
    dimension: int
    horizon: object
    eigenvalues: np.ndarray
    rank_tolerances: tuple
    ranks: dict
    numerical_rank: int
    eigenvalue_max: float
    eigenvalue_min: float
    condition_number: float
    trace: float
    log_det: float
    log_pseudo_det: float
    directions_99: int
    directions_999: int
    weakest_eigenvalues: np.ndarray
    weakest_directions: np.ndarray
    krylov_rank: object = None
    note: object = None

    def summary(self):
        """A few lines of text describing the report.

        Returns
        -------
        str
            Five lines: the Gramian's size and horizon, its ranks, extreme
            eigenvalues and condition, trace and log determinants, and the
            energy directions and Krylov rank.

        Examples
        --------
        >>> import control
        >>> import dmdctrl as dc
        >>> sys = control.ss([[0.5]], [[1.0]], [[1.0]], 0, 1.0)
        >>> print(dc.controllability_report(sys).summary().splitlines()[0])
        output controllability Gramian (1 x 1, horizon inf)
        """
        if self.ranks is None:
            return (f"{self.space} controllability ({self.dimension} outputs"
                    f"{'' if self.space == 'output' else ' / states'}): "
                    f"Krylov rank {self.krylov_rank}\n  {self.note}")
        ranks = ", ".join(f"{tol:g}: {rank}" for tol, rank in self.ranks.items())
        return (f"{self.space} controllability Gramian ({self.dimension} x "
                f"{self.dimension}, horizon {self.horizon or 'inf'})\n"
                f"  numerical rank {self.numerical_rank}; rank at relative "
                f"tolerances {{{ranks}}}\n"
                f"  eigenvalues max {self.eigenvalue_max:.4g}, min "
                f"{self.eigenvalue_min:.4g}, condition {self.condition_number:.4g}\n"
                f"  trace {self.trace:.6g}, log det {self.log_det:.6g}, log "
                f"pseudo-det {self.log_pseudo_det:.6g}\n"
                f"  directions for 99% / 99.9% energy: {self.directions_99} / "
                f"{self.directions_999}; Krylov rank {self.krylov_rank}")


def _energy_directions(eigenvalues, fraction):
    total = eigenvalues.sum()
    if total <= 0:
        return 0
    cumulative = np.cumsum(eigenvalues) / total
    return int(min(np.searchsorted(cumulative, fraction - 1e-15) + 1,
                   eigenvalues.size))


def _krylov_rank(apply_a, start, output_rows, max_dimension, tol):
    """Rank of ``C [B, AB, ...]`` from an orthonormal block Krylov basis."""
    basis = np.zeros((start.shape[0], 0))
    block = start
    while block.shape[1] and basis.shape[1] < max_dimension:
        # Breakdown test relative to the new block itself (Arnoldi-style),
        # so the answer does not depend on the scaling of B.
        scale = np.linalg.norm(block, axis=0).max()
        if scale == 0:
            break
        for _ in range(2):  # re-orthogonalise: classical Gram-Schmidt twice
            block = block - basis @ (basis.T @ block)
        q, r, _ = scipy.linalg.qr(block, mode="economic", pivoting=True)
        keep = np.abs(np.diag(r)) > tol * scale if r.size else np.zeros(0, bool)
        q = q[:, keep]
        basis = np.hstack([basis, q])
        block = apply_a(q)
    if output_rows is None:
        return basis.shape[1]
    projected = output_rows @ basis
    if projected.size == 0:
        return 0
    singular = np.linalg.svd(np.asarray(projected), compute_uv=False)
    return int(np.sum(singular > tol * singular[0])) if singular[0] > 0 else 0


def _gramian_and_lift(view, horizon, method, space):
    """Gramian eigen-decomposition in the requested space, cheaply when possible.

    Returns eigenvalues (descending), eigenvectors (columns) and the image
    shape of the space.
    """
    if view.reduced_basis is not None:
        reduced = controllability_gramian(view, horizon=horizon, method=method)
        values, vectors = np.linalg.eigh(reduced)
        shape = None
        if space == "output":
            # C = U_r has orthonormal columns: C W C' shares W's nonzero
            # spectrum, with eigenvectors lifted by U_r.
            vectors = view.reduced_basis @ vectors
            shape = view.image_shape
        return values[::-1], vectors[:, ::-1], shape
    if space == "output":
        gramian = output_controllability_gramian(view, horizon, method)
        shape = view.image_shape
    else:
        gramian = controllability_gramian(view, horizon, method)
        shape = view.state_shape
    values, vectors = scipy.linalg.eigh(gramian, overwrite_a=True, driver="evr")
    return values[::-1], vectors[:, ::-1], shape


def controllability_report(system, horizon=None, space="output", method="auto",
                           output="window", rank_tolerances=(1e-6, 1e-9, 1e-12),
                           n_weakest=4, krylov_max_states=1000):
    """Controllability of a system at a glance, from its Gramian.

    Parameters
    ----------
    system : control.StateSpace or DMD model or plate or SymmetricModalSystem
        A discrete-time system: the full plate (outputs = window pixels) or a
        DMD model (outputs = the reconstructed field) alike.
    horizon : int, optional
        Gramian horizon (None = infinite).
    space : {'output', 'state'}, optional
        Analyse ``C W C'`` (what the outputs can reach, default) or ``W``.
    method : str, optional
        Gramian method, see :func:`controllability_gramian`.
    output : {'window', 'full'}, optional
        Output selection of a system offering ``modal_form(output)`` (a plate).
    rank_tolerances : sequence of float, optional
        Relative eigenvalue tolerances at which to count the rank.
    n_weakest : int, optional
        Number of weakest directions returned.
    krylov_max_states : int, optional
        Compute the Krylov rank only up to this many states (it costs up to
        ``O(n^2 (n + q))``).

    Returns
    -------
    ControllabilityReport
        For an unstable ``A`` with ``horizon=None``: the Krylov rank only,
        the Gramian's fields None / NaN and ``note`` saying why.

    Raises
    ------
    ValueError
        For an unstable ``A`` with ``horizon=None`` when the Krylov rank is
        not affordable either (more than `krylov_max_states` states).

    Examples
    --------
    >>> import dmdctrl as dc
    >>> plant = dc.HeatPlant2D(grid_shape=9, heater_positions=[[3, 3], [5, 5]],
    ...                        window=((2, 7), (2, 7)))
    >>> report = dc.controllability_report(plant)
    >>> report.dimension, report.weakest_directions.shape[1:]
    (25, (5, 5))
    >>> report.directions_99 <= report.numerical_rank <= 25
    True

    An unstable system still has a Krylov rank (no Gramian needed):

    >>> import control
    >>> unstable = control.ss([[1.2, 0.0], [0.0, 0.5]], [[1.0], [1.0]],
    ...                       [[1.0, 1.0]], 0, 1.0)
    >>> report = dc.controllability_report(unstable, space="state")
    >>> report.krylov_rank, report.numerical_rank, report.trace
    (2, None, nan)
    """
    if space not in ("output", "state"):
        raise ValueError(f"space must be 'output' or 'state', got {space!r}")
    n_weakest = integer_argument(n_weakest, "n_weakest")
    tolerances = tuple(float(t) for t in np.atleast_1d(rank_tolerances))
    if any(not 0 < t < 1 for t in tolerances):
        raise ValueError(f"rank_tolerances must lie in (0, 1), got {rank_tolerances!r}")
    horizon = _horizon(horizon)
    view = as_linear_system(system, output)
    krylov_rank = _report_krylov_rank(view, space, krylov_max_states)
    if horizon is None and krylov_rank is not None and not view.spectral_radius < 1.0:
        return _krylov_only_report(view, space, tolerances, krylov_rank)
    values, vectors, shape = _gramian_and_lift(view, horizon, method, space)
    return _report(values, vectors, shape, space, horizon, tolerances, n_weakest,
                   lifted=view.reduced_basis is not None and space == "output",
                   krylov_rank=krylov_rank)


def _krylov_only_report(view, space, tolerances, krylov_rank):
    """An unstable ``A`` without a horizon: the Krylov rank, no Gramian."""
    nan = float("nan")
    note = (f"A is not asymptotically stable (spectral radius "
            f"{view.spectral_radius:.6g} >= 1): the infinite-horizon Gramian "
            "does not exist, its fields are None / NaN; the Krylov rank needs "
            "no Gramian. Pass horizon=N for a finite-horizon Gramian.")
    return ControllabilityReport(
        space=space, dimension=view.n_outputs if space == "output" else view.n_states,
        horizon=None, eigenvalues=None, rank_tolerances=tolerances, ranks=None,
        numerical_rank=None, eigenvalue_max=nan, eigenvalue_min=nan,
        condition_number=nan, trace=nan, log_det=nan, log_pseudo_det=nan,
        directions_99=None, directions_999=None, weakest_eigenvalues=None,
        weakest_directions=None, krylov_rank=krylov_rank, note=note)


def _report(values, vectors, shape, space, horizon, tolerances, n_weakest, lifted,
            krylov_rank):
    """The report from the Gramian's eigen-decomposition (descending)."""
    values = np.clip(values, 0.0, None)
    dimension = vectors.shape[0]
    largest = float(values[0]) if values.size else 0.0
    default_tol = max(dimension, 1) * np.finfo(float).eps
    numerical_rank = int(np.sum(values > default_tol * largest))
    if lifted:
        # The lifted Gramian has dimension n_pixels but rank <= r; the rest of
        # its spectrum is exactly zero.
        values = np.concatenate([values, np.zeros(dimension - values.size)])
    smallest = float(values[-1])
    kept = values[:numerical_rank]
    count = min(n_weakest, numerical_rank)
    weakest = vectors[:, numerical_rank - count:numerical_rank][:, ::-1].T
    if shape is not None and int(np.prod(shape)) == dimension:
        weakest = weakest.reshape((count,) + tuple(shape))
    return ControllabilityReport(
        space=space, dimension=dimension, horizon=horizon, eigenvalues=values,
        rank_tolerances=tolerances,
        ranks={t: int(np.sum(values > t * largest)) for t in tolerances},
        numerical_rank=numerical_rank, eigenvalue_max=largest,
        eigenvalue_min=smallest,
        condition_number=largest / smallest if smallest > 0 else np.inf,
        trace=float(values.sum()),
        log_det=float(np.sum(np.log(values))) if smallest > 0 else -np.inf,
        log_pseudo_det=float(np.sum(np.log(kept))),
        directions_99=_energy_directions(values, 0.99),
        directions_999=_energy_directions(values, 0.999),
        weakest_eigenvalues=values[numerical_rank - count:numerical_rank][::-1].copy(),
        weakest_directions=weakest, krylov_rank=krylov_rank)


def _report_krylov_rank(view, space, max_states, tol=1e-10):
    if view.n_states > max_states:
        return None
    modal = view.modal
    if modal is not None:
        rows = modal.output_modal() if space == "output" else None
        return _krylov_rank(lambda z: modal.eigenvalues[:, None] * z,
                            modal.input_modal, rows, modal.n_states, tol)
    rows = as_dense(view.C) if space == "output" else None
    return _krylov_rank(view.apply_A, view.B, rows, view.n_states, tol)


@dataclass(eq=False)
class ControllabilityComparison:
    """The full plant's output Gramian seen through a DMD basis vs the model's.

    Attributes
    ----------
    projected_gramian : numpy.ndarray, shape (r, r)
        ``U_r' (C W C') U_r``: the full plant's output controllability
        Gramian restricted to the DMD subspace.
    reduced_gramian : numpy.ndarray, shape (r, r)
        The DMD model's Gramian ``W~`` of ``(A~, B~)``.
    relative_error : float
        ``||U_r' Wy U_r - W~||_F / ||U_r' Wy U_r||_F``.
    captured_energy : float
        ``trace(U_r' Wy U_r) / trace(Wy)``: share of the full plant's
        controllable output energy inside the DMD subspace.
    principal_angles : numpy.ndarray
        Principal angles (radians, ascending) between the dominant
        `n_directions`-dimensional eigenspaces of ``Wy`` (pixel space) and of
        ``U_r W~ U_r'``.
    full_eigenvalues : numpy.ndarray
        Leading eigenvalues of ``Wy`` (descending, length r).
    projected_eigenvalues : numpy.ndarray
        Eigenvalues of ``U_r' Wy U_r`` (descending).
    reduced_eigenvalues : numpy.ndarray
        Eigenvalues of ``W~`` (descending).
    n_directions : int
        Dimension of the compared dominant subspaces.

    Examples
    --------
    A rank-1 DMDc model of a 2-state system (outputs = states) keeps the
    dominant direction, which holds most but not all of the output energy:

    >>> import numpy as np, control
    >>> import dmdctrl as dc
    >>> plant = control.ss([[0.5, 0.1], [0.0, 0.3]], [[1.0], [0.5]],
    ...                    np.eye(2), 0, 1.0)
    >>> U = np.random.default_rng(0).standard_normal((1, 21))
    >>> X = control.forced_response(plant, U=U).states
    >>> model = dc.fit_dmdc(X, U[:, :-1], r=1, s=2)
    >>> comparison = dc.compare_controllability(plant, model)
    >>> comparison.projected_gramian.shape, comparison.n_directions
    ((1, 1), 1)
    >>> 0.98 < comparison.captured_energy < 1.0
    True
    >>> bool(comparison.relative_error < 1e-2)
    True
    """

    projected_gramian: np.ndarray
    reduced_gramian: np.ndarray
    relative_error: float
    captured_energy: float
    principal_angles: np.ndarray
    full_eigenvalues: np.ndarray
    projected_eigenvalues: np.ndarray
    reduced_eigenvalues: np.ndarray
    n_directions: int


def compare_controllability(full_system, model, horizon=None, n_directions=None,
                            method="auto", output="window"):
    """Compare a full plant's output controllability with a DMD model's.

    Parameters
    ----------
    full_system : plate or control.StateSpace or SymmetricModalSystem
        The full plant; its outputs must be the pixels the model was fitted
        on (``model.basis`` has one row per output).
    model : DMD model
        With ``.basis`` (p, r) orthonormal and ``.ss``.
    horizon : int, optional
        Gramian horizon (None = infinite).
    n_directions : int, optional
        Dimension of the dominant subspaces compared by principal angles
        (default ``min(10, r)``).
    method : str, optional
        Gramian method for the full plant.
    output : {'window', 'full'}, optional
        Output selection of a `full_system` offering ``modal_form(output)``.

    Returns
    -------
    ControllabilityComparison

    Raises
    ------
    ValueError
        If the model's basis does not live in the plant's output space.

    Examples
    --------
    On exact data of a 2-state system, a DMDc model of full order ``r = 2``
    captures all of the output controllability (outputs = states):

    >>> import numpy as np, control
    >>> import dmdctrl as dc
    >>> A, B = np.array([[0.5, 0.1], [0.0, 0.3]]), np.array([[1.0], [0.5]])
    >>> U = np.random.default_rng(0).standard_normal((1, 20))
    >>> X = np.zeros((2, 21))
    >>> for k in range(20):
    ...     X[:, k + 1] = A @ X[:, k] + B @ U[:, k]
    >>> model = dc.fit_dmdc(X, U, r=2, s=3)
    >>> comparison = dc.compare_controllability(control.ss(A, B, np.eye(2), 0, 1.0),
    ...                                         model)
    >>> round(comparison.captured_energy, 10), bool(comparison.relative_error < 1e-10)
    (1.0, True)
    >>> bool(np.all(comparison.principal_angles < 1e-8))
    True
    """
    reduced_view = as_linear_system(model, name="model")
    if reduced_view.reduced_basis is None:
        raise TypeError(f"model must be a DMD model (with .ss and .basis), got "
                        f"{type(model).__name__}")
    basis = reduced_view.reduced_basis
    full = output_controllability_gramian(full_system, horizon, method, output)
    if full.shape[0] != basis.shape[0]:
        raise ValueError(f"model.basis has {basis.shape[0]} rows but the full "
                         f"system has {full.shape[0]} outputs: the model must "
                         "be fitted on the full system's outputs")
    r = basis.shape[1]
    k = min(10, r) if n_directions is None else int(n_directions)
    if not 1 <= k <= r:
        raise ValueError(f"n_directions must be in 1..{r}, got {n_directions!r}")
    projected = basis.T @ full @ basis
    reduced = controllability_gramian(reduced_view, horizon=horizon)
    full_values, full_vectors = scipy.linalg.eigh(
        full, subset_by_index=(full.shape[0] - r, full.shape[0] - 1))
    reduced_values, reduced_vectors = np.linalg.eigh(reduced)
    angles = scipy.linalg.subspace_angles(full_vectors[:, ::-1][:, :k],
                                          basis @ reduced_vectors[:, ::-1][:, :k])
    return ControllabilityComparison(
        projected_gramian=projected, reduced_gramian=reduced,
        relative_error=float(np.linalg.norm(projected - reduced)
                             / np.linalg.norm(projected)),
        captured_energy=float(np.trace(projected) / np.trace(full)),
        principal_angles=np.sort(angles),
        full_eigenvalues=full_values[::-1],
        projected_eigenvalues=np.linalg.eigvalsh(projected)[::-1],
        reduced_eigenvalues=reduced_values[::-1], n_directions=k)
