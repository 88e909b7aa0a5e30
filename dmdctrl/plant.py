"""The 2D heated plate of the reference case study.

A square (or rectangular) plate with Dirichlet boundary at 0, a handful of
single-node heaters and a camera that sees a rectangular window of the grid.
Time is discretised with backward Euler and space with the 5-point Laplacian,
exactly as in the published reference scripts::

    (1 + 2 F_x + 2 F_y) x_ij - F_x (x_i,j-1 + x_i,j+1) - F_y (x_i-1,j + x_i+1,j)
        = x_ij(prev) + f_ij

with ``F_x = alpha dt / dx^2`` and ``F_y = alpha dt / dy^2``.  As an LTI system,
``x+ = M^-1 x + M^-1 E u``.

The implicit operator ``M`` is diagonalised by the type-I discrete sine
transform (DST-I), so every solve is two fast transforms and a division; the
whole simulation is done in the sine basis, where each mode is a scalar
first-order recursion.  Nothing is ever refactored per step.
"""

import numpy as np
import scipy.sparse as sp

from ._linalg import _dirichlet_laplacian_eigenvalues, _dst2, _dst_matrix
from ._validation import (as_pair, boundary_values, check_real, grid_size,
                          positive_float, real_array, signal_names,
                          source_field, system_name, window_slice)
from .modal import SymmetricModalSystem
from .units import celsius_to_scaled, scaled_to_celsius  # noqa: F401 (re-exported)

__all__ = ["HeatPlant2D", "scaled_to_celsius", "celsius_to_scaled"]

def _border(field):
    return np.concatenate([field[0], field[-1], field[1:-1, 0], field[1:-1, -1]])


class HeatPlant2D:
    """Backward-Euler 2D heat plate with point heaters and a camera window.

    The defaults are the reference plate of the case study: 71 x 71 nodes
    (boundary included) on a 40 x 40 domain, ``alpha = 5.95``, ``dt = 1``,
    Dirichlet boundary at 0, 36 single-node heaters at rows and columns
    ``{15, 23, 31, 37, 45, 54}`` and a 50 x 50 camera window at rows and
    columns ``10..59``.  All values are in scaled deviation units
    (0 = 20 °C, 1 = 30 °C).

    Parameters
    ----------
    grid_shape : int or (int, int), optional
        Number of nodes ``(rows, cols)``, boundary included (default 71).
    length : float or (float, float), optional
        Domain length ``(L_y, L_x)`` along rows and columns (default 40); the
        node spacing is ``length / (nodes - 1)``.
    alpha : float, optional
        Diffusion coefficient (default 5.95).
    dt : float, optional
        Time step (default 1.0).
    heater_rows, heater_cols : sequence of int, optional
        Rows and columns of a lattice of heaters; heater ``k`` sits at
        ``(heater_rows[k // len(heater_cols)], heater_cols[k % len(heater_cols)])``
        (row-major order).  Default: the reference lattice.
    heater_positions : array_like of int, shape (q, 2), optional
        Explicit ``(row, col)`` positions on the full grid, in input order.
        Mutually exclusive with `heater_rows` / `heater_cols`.
    window : (slice, slice) or ((int, int), (int, int)), optional
        Camera window ``(rows, cols)`` on the full grid (default rows and
        columns ``10..59``).
    boundary : float, (top, bottom, left, right) or dict, optional
        Dirichlet boundary temperature (scaled units, default 0): one value,
        or one per edge as a 4-tuple or a dict with keys ``'top'``,
        ``'bottom'``, ``'left'``, ``'right'`` (missing keys are 0).  The top
        and bottom rows include the corners (which no interior node sees).
    source : float or array_like, optional
        Constant heat load added to every node's right-hand side each step,
        in heater-input units (default None: none): one value for every
        interior node, or a field of shape `interior_shape` or `grid_shape`
        (then its boundary entries must be 0).

    Attributes
    ----------
    grid_shape : (int, int)
        Full grid shape, boundary included.
    interior_shape : (int, int)
        Shape of the interior (the state) ``grid_shape - 2``.
    n_states : int
        Number of interior nodes (4761 by default).
    heater_positions : numpy.ndarray, shape (q, 2)
        Heater ``(row, col)`` on the full grid, in input order.
    window : (slice, slice)
        Camera window on the full grid.
    image_shape : (int, int)
        Shape of a camera image.
    n_inputs : int
        Number of heaters ``q``.
    dt : float
        Time step.
    fourier_number : (float, float)
        Mesh Fourier numbers ``(F_y, F_x) = alpha dt / (dy^2, dx^2)``
        (18.2219 each by default).
    boundary : (float, float, float, float)
        ``(top, bottom, left, right)`` boundary temperatures.
    source : numpy.ndarray, shape interior_shape, or None
        The constant heat load per interior node.
    is_affine : bool
        Whether the boundary or the source makes the plate affine,
        ``x+ = A x + B u + c`` (:meth:`affine_term`).

    Notes
    -----
    A plant is immutable: its attributes cannot be set and its arrays are
    read-only, because the operators derived from them at construction
    would otherwise go stale.  Build a new plant to change a parameter.

    A non-zero `boundary` or a `source` adds a constant term to the
    recursion, ``M x+ = x + E u + d`` with ``d`` = the source plus the
    boundary values the 5-point stencil reaches (``F_y`` times the top and
    bottom values on the first and last interior rows, ``F_x`` times the
    left and right ones on the first and last columns).  :meth:`simulate`
    stays on the DST path (``d`` is one constant modal forcing vector);
    :meth:`to_statespace`, :meth:`steady_state_gain` and :meth:`modal_form`
    export the linear part, and the constant is exported separately:
    :meth:`affine_term` (``c = M^-1 d``) and :attr:`steady_state_offset`
    (the steady field at zero input).

    Examples
    --------
    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> plant = dc.HeatPlant2D()
    >>> plant.grid_shape, plant.image_shape, plant.n_inputs, plant.n_states
    ((71, 71), (50, 50), 36, 4761)
    >>> u = np.full((plant.n_inputs, 5), 2.0)
    >>> fields = plant.simulate(u)
    >>> fields.shape
    (6, 71, 71)
    >>> plant.observe(fields).shape
    (6, 50, 50)
    """

    _REFERENCE_HEATER_LINES = (15, 23, 31, 37, 45, 54)

    def __init__(self, grid_shape=71, length=40.0, alpha=5.95, dt=1.0,
                 heater_rows=None, heater_cols=None, heater_positions=None,
                 window=(slice(10, 60), slice(10, 60)), boundary=0.0,
                 source=None):
        self.grid_shape = as_pair(grid_shape, "grid_shape", grid_size)
        self.length = as_pair(length, "length", positive_float)
        self.alpha = positive_float(alpha, "alpha")
        self.dt = positive_float(dt, "dt")
        rows, cols = self.grid_shape
        self.interior_shape = (rows - 2, cols - 2)
        self.n_states = self.interior_shape[0] * self.interior_shape[1]
        self.spacing = (self.length[0] / (rows - 1), self.length[1] / (cols - 1))
        # Fourier numbers that underflow (M = I in floating point: no steady
        # state, NaN gains) or overflow are refused rather than computed with.
        try:
            self.fourier_number = (self.alpha * self.dt / self.spacing[0] ** 2,
                                   self.alpha * self.dt / self.spacing[1] ** 2)
        except (OverflowError, ZeroDivisionError):
            self.fourier_number = (0.0, 0.0)
        if not all(1e-12 < f < 1e12 for f in self.fourier_number):
            raise ValueError(f"alpha * dt / spacing**2 = {self.fourier_number} "
                             "(from alpha, dt and length) must lie in "
                             "(1e-12, 1e12)")

        self.heater_positions = self._heater_positions(
            heater_rows, heater_cols, heater_positions)
        self.n_inputs = self.heater_positions.shape[0]

        try:
            row_window, col_window = window
        except (TypeError, ValueError):
            raise ValueError("window must be a (rows, cols) pair of slices or "
                             f"(start, stop) pairs, got {window!r}") from None
        self.window = (window_slice(row_window, rows, "window[0]"),
                       window_slice(col_window, cols, "window[1]"))
        self.image_shape = (self.window[0].stop - self.window[0].start,
                            self.window[1].stop - self.window[1].start)

        # Eigenvalues of M in the DST-I basis: 1 + F_y mu_i + F_x mu_j with
        # mu_k = 2 - 2 cos(k pi / (N + 1)), the Dirichlet 1D Laplacian spectrum.
        self._operator_eigenvalues = (
            1.0
            + self.fourier_number[0]
            * _dirichlet_laplacian_eigenvalues(rows - 2)[:, None]
            + self.fourier_number[1]
            * _dirichlet_laplacian_eigenvalues(cols - 2)[None, :])
        # Heater k in the sine basis: the DST of a unit impulse at its node.
        impulses = np.zeros((self.n_inputs,) + self.interior_shape)
        impulses[np.arange(self.n_inputs),
                 self.heater_positions[:, 0] - 1,
                 self.heater_positions[:, 1] - 1] = 1.0
        self._heaters_modal = _dst2(impulses).reshape(self.n_inputs, -1)
        self.boundary = boundary_values(boundary)
        self.source = source_field(source, self.grid_shape,
                                   self.interior_shape)
        self.is_affine = self.source is not None or any(self.boundary)
        # The constant forcing d of M x+ = x + E u + d in the sine basis
        # (None for the linear plate, whose recursion stays as it was).
        self._constant_modal = None
        if self.is_affine:
            self._constant_modal = _dst2(
                self._constant_forcing().reshape(self.interior_shape)).ravel()
        for array in (self.heater_positions, self._operator_eigenvalues,
                      self._heaters_modal, self.source, self._constant_modal):
            if array is not None:
                array.flags.writeable = False
        self._constructed = True

    # ------------------------------------------------------------------ set-up
    def _heater_positions(self, heater_rows, heater_cols, heater_positions):
        rows, cols = self.grid_shape
        if heater_positions is not None:
            if heater_rows is not None or heater_cols is not None:
                raise ValueError("give either heater_positions or "
                                 "heater_rows/heater_cols, not both")
            positions = np.asarray(heater_positions)
            if positions.ndim != 2 or positions.shape[1] != 2 or len(positions) == 0:
                raise ValueError("heater_positions must have shape (q, 2) with "
                                 f"q >= 1, got shape {positions.shape}")
            if not np.issubdtype(positions.dtype, np.integer):
                raise ValueError("heater_positions must be integers, got dtype "
                                 f"{positions.dtype}")
            name = "heater_positions"
        else:
            line_rows = self._heater_lines(heater_rows, "heater_rows")
            line_cols = self._heater_lines(heater_cols, "heater_cols")
            positions = np.array([(r, c) for r in line_rows for c in line_cols])
            name = "heater_rows/heater_cols"
        positions = positions.astype(int)
        inside = ((positions[:, 0] >= 1) & (positions[:, 0] <= rows - 2)
                  & (positions[:, 1] >= 1) & (positions[:, 1] <= cols - 2))
        if not inside.all():
            bad = positions[~inside][0]
            raise ValueError(f"{name}: heater at {tuple(bad)} is not an interior "
                             f"node of the {rows} x {cols} grid (rows 1..{rows - 2},"
                             f" cols 1..{cols - 2})")
        if len(np.unique(positions, axis=0)) != len(positions):
            raise ValueError(f"{name}: heater positions must be distinct")
        return positions

    def _heater_lines(self, lines, name):
        if lines is None:
            return self._REFERENCE_HEATER_LINES
        lines = np.asarray(lines)
        if lines.ndim != 1 or lines.size == 0 or not np.issubdtype(
                lines.dtype, np.integer):
            raise ValueError(f"{name} must be a non-empty 1-D sequence of "
                             f"integers, got {lines!r}")
        return tuple(int(v) for v in lines)

    def __repr__(self):
        return (f"HeatPlant2D(grid_shape={self.grid_shape}, length={self.length}, "
                f"alpha={self.alpha}, dt={self.dt}, n_inputs={self.n_inputs}, "
                f"window=({self.window[0].start}:{self.window[0].stop}, "
                f"{self.window[1].start}:{self.window[1].stop}))")

    _CONSTRUCTOR_ARGUMENTS = ("grid_shape", "length", "alpha", "dt",
                              "heater_rows", "heater_cols", "heater_positions",
                              "window", "boundary", "source")

    def __setattr__(self, name, value):
        # Private names stay settable: they are caches of derived operators.
        if name.startswith("_") or not getattr(self, "_constructed", False):
            object.__setattr__(self, name, value)
            return
        hint = (f"HeatPlant2D(..., {name}={value!r})"
                if name in self._CONSTRUCTOR_ARGUMENTS
                else "HeatPlant2D(...) with other arguments")
        raise AttributeError(f"HeatPlant2D is immutable: cannot set {name!r} "
                             f"(the simulation operators are built from the "
                             f"constructor arguments); build a new plant, e.g. "
                             f"{hint}")

    def __delattr__(self, name):
        if name.startswith("_"):
            object.__delattr__(self, name)
            return
        raise AttributeError(f"HeatPlant2D is immutable: cannot delete {name!r}")

    def __reduce__(self):
        # Rebuild from the constructor arguments: the copy gets fresh
        # read-only arrays instead of writeable unpickled ones.
        return (type(self), (self.grid_shape, self.length, self.alpha, self.dt,
                             None, None, np.array(self.heater_positions),
                             self.window, self.boundary,
                             None if self.source is None
                             else np.array(self.source)))

    # Callers inside dmdctrl that are not migrated to the new names yet (they
    # belong to the analysis refactor): a user of their public functions must
    # not be warned about a call they never wrote.  Remove when they are.
    @staticmethod
    def _warn_deprecated(old, new, why):
        import warnings

        warnings.warn(f"HeatPlant2D.{old} is deprecated and will be removed "
                      f"in the next release; use HeatPlant2D.{new} ({why})",
                      DeprecationWarning, stacklevel=3)

    @property
    def courant(self):
        """Deprecated alias of :attr:`fourier_number`.

        .. deprecated:: 0.2
           ``alpha dt / h^2`` is a (mesh) Fourier number, not a Courant
           number; use :attr:`fourier_number`.
        """
        self._warn_deprecated("courant", "fourier_number",
                              "alpha dt / h^2 is a Fourier number")
        return self.fourier_number

    # ------------------------------------------------------------ conversions
    @property
    def heater_positions_in_window(self):
        """Heater ``(row, col)`` in camera-image coordinates, shape (q, 2).

        Heaters outside the window get coordinates outside ``image_shape``.
        """
        return self.heater_positions - np.array(
            [self.window[0].start, self.window[1].start])

    def grid_to_state(self, fields):
        """Interior nodes of full-grid fields as state vectors.

        Parameters
        ----------
        fields : array_like, shape (..., rows, cols)
            Full-grid fields.

        Returns
        -------
        numpy.ndarray, shape (..., n_states)
            Interior nodes, row-major: the state ordering of
            :meth:`to_statespace`.
        """
        fields = self._check_fields(fields, "fields")
        return fields[..., 1:-1, 1:-1].reshape(fields.shape[:-2] + (self.n_states,))

    def state_to_grid(self, states):
        """Full-grid fields (boundary = :attr:`boundary`) from interior states.

        Parameters
        ----------
        states : array_like, shape (..., n_states)
            Interior state vectors (row-major interior nodes).

        Returns
        -------
        numpy.ndarray, shape (..., rows, cols)
        """
        states = np.asarray(states, dtype=float)
        if states.ndim == 0 or states.shape[-1] != self.n_states:
            raise ValueError(f"states must have last dimension n_states = "
                             f"{self.n_states}, got shape {states.shape}")
        fields = np.zeros(states.shape[:-1] + self.grid_shape)
        fields[..., 1:-1, 1:-1] = states.reshape(states.shape[:-1]
                                                 + self.interior_shape)
        self._fill_boundary(fields)
        return fields

    def observe(self, fields):
        """Crop full-grid fields to camera images.

        Parameters
        ----------
        fields : array_like, shape (..., rows, cols)
            Full-grid fields, e.g. the output of :meth:`simulate`.

        Returns
        -------
        numpy.ndarray, shape (..., H, W)
            Camera images (a copy, so later edits do not alias the fields).
        """
        fields = self._check_fields(fields, "fields")
        return fields[..., self.window[0], self.window[1]].copy()

    def read_sensors(self, fields, positions=None):
        """Values of full-grid fields at point sensors.

        Parameters
        ----------
        fields : array_like, shape (..., rows, cols)
            Full-grid fields.
        positions : array_like of int, shape (p, 2), optional
            Sensor ``(row, col)`` on the full grid; default the heater nodes
            (the proxy sensors of the standard MPC).

        Returns
        -------
        numpy.ndarray, shape (..., p)
        """
        fields = self._check_fields(fields, "fields")
        positions = self.sensor_positions(positions)
        return fields[..., positions[:, 0], positions[:, 1]]

    def sensor_positions(self, positions=None):
        """Checked ``(row, col)`` grid nodes of point sensors.

        Parameters
        ----------
        positions : array_like of int, shape (p, 2), optional
            Nodes of the full grid, ``0 <= row < rows``, ``0 <= col < cols``
            (no negative indices: ``-1`` would silently wrap to the last
            node); default the heater nodes.

        Returns
        -------
        numpy.ndarray of int, shape (p, 2)

        Examples
        --------
        >>> import dmdctrl as dc
        >>> plant = dc.HeatPlant2D(grid_shape=(5, 5), heater_positions=[[2, 2]],
        ...                        window=((1, 4), (1, 4)))
        >>> plant.sensor_positions([[0, 4]]).tolist()
        [[0, 4]]
        """
        if positions is None:
            return self.heater_positions
        array = np.asarray(positions)
        if (array.ndim != 2 or array.shape[1] != 2
                or not np.issubdtype(array.dtype, np.integer)):
            raise ValueError("positions must be an integer (p, 2) array of (row, "
                             f"col) grid nodes, got {positions!r}")
        rows, cols = self.grid_shape
        inside = ((array[:, 0] >= 0) & (array[:, 0] < rows)
                  & (array[:, 1] >= 0) & (array[:, 1] < cols))
        if not inside.all():
            raise ValueError(f"positions: sensor at {tuple(array[~inside][0])} "
                             f"is outside the {rows} x {cols} grid")
        return array.astype(int)

    def _check_fields(self, fields, name):
        fields = real_array(fields, name)
        if fields.ndim < 2 or fields.shape[-2:] != self.grid_shape:
            raise ValueError(f"{name} must have trailing shape grid_shape = "
                             f"{self.grid_shape}, got shape {fields.shape}")
        return fields

    def _check_inputs(self, u, name="u"):
        u = np.asarray(u)
        check_real(u, name)
        u = u.astype(float)
        if u.ndim != 2 or u.shape[0] != self.n_inputs:
            raise ValueError(f"{name} must have shape (n_inputs, T) = "
                             f"({self.n_inputs}, T), got shape {u.shape}")
        if not np.all(np.isfinite(u)):
            raise ValueError(f"{name} contains NaN or inf")
        return u

    def _initial_state(self, x0):
        if x0 is None:
            return np.zeros(self.n_states)
        x0 = real_array(x0, "x0")
        if x0.shape == self.grid_shape:
            expected = self._fill_boundary(np.zeros(self.grid_shape))
            if np.any(_border(x0) != _border(expected)):
                what = (f"the boundary values {self.boundary}"
                        if any(self.boundary) else "0")
                raise ValueError(f"x0 must be {what} on the boundary (Dirichlet "
                                 "condition); pass the interior state vector "
                                 "instead if that is what you mean")
            x0 = x0[1:-1, 1:-1].ravel()
        elif x0.shape != (self.n_states,):
            raise ValueError(f"x0 must be a full-grid field {self.grid_shape} or"
                             f" an interior state vector ({self.n_states},), got "
                             f"shape {x0.shape}")
        if not np.all(np.isfinite(x0)):
            raise ValueError("x0 contains NaN or inf")
        return x0

    # -------------------------------------------------------------- dynamics
    def solve(self, rhs, shift=0.0):
        """Solve ``(M - shift I) x = rhs`` on the interior with two DSTs.

        Parameters
        ----------
        rhs : array_like, shape (..., n_states)
            Right-hand sides (interior state ordering).
        shift : float, optional
            Spectral shift; ``shift = 1`` gives the steady-state operator
            ``M - I = -dt alpha Laplacian``.

        Returns
        -------
        numpy.ndarray, shape (..., n_states)
        """
        rhs = np.asarray(rhs, dtype=float)
        lead = rhs.shape[:-1]
        modal = _dst2(rhs.reshape(lead + self.interior_shape))
        modal /= self._operator_eigenvalues - shift
        return _dst2(modal).reshape(lead + (self.n_states,))

    def operator_eigenvalues(self):
        """Eigenvalues of the implicit-Euler operator ``M`` (closed form).

        Returns
        -------
        numpy.ndarray, shape (n_states,)
            ``1 + F_y (2 - 2 cos(i pi / (N_y + 1))) + F_x (2 - 2 cos(j pi /
            (N_x + 1)))`` for ``i = 1..N_y, j = 1..N_x``, row-major; the
            eigenvalues of the state matrix ``A = M^-1`` are their inverses.
        """
        return self._operator_eigenvalues.ravel().copy()

    def implicit_euler_matrix(self):
        """The sparse implicit-Euler operator ``M`` of ``M x+ = x + E u``.

        Not the state matrix: ``to_statespace().A`` is ``M^-1``
        (:meth:`state_matrix`).

        Returns
        -------
        scipy.sparse.csr_array, shape (n_states, n_states)
            ``I - alpha dt L_h``, with ``L_h`` the 5-point Dirichlet Laplacian.
        """
        ny, nx = self.interior_shape
        fy, fx = self.fourier_number
        lap_y = sp.diags_array([-np.ones(ny - 1), 2 * np.ones(ny), -np.ones(ny - 1)],
                               offsets=[-1, 0, 1])
        lap_x = sp.diags_array([-np.ones(nx - 1), 2 * np.ones(nx), -np.ones(nx - 1)],
                               offsets=[-1, 0, 1])
        operator = (sp.eye_array(self.n_states)
                    + fy * sp.kron(lap_y, sp.eye_array(nx))
                    + fx * sp.kron(sp.eye_array(ny), lap_x))
        return sp.csr_array(operator)

    def implicit_euler_input_matrix(self):
        """The sparse heater placement ``E`` of ``M x+ = x + E u``.

        Not the input matrix of the state space: ``to_statespace().B`` is
        ``M^-1 E``.

        Returns
        -------
        scipy.sparse.csr_array, shape (n_states, n_inputs)
            One 1 per column, at the heater's interior node.
        """
        index = ((self.heater_positions[:, 0] - 1) * self.interior_shape[1]
                 + self.heater_positions[:, 1] - 1)
        return sp.csr_array((np.ones(self.n_inputs),
                             (index, np.arange(self.n_inputs))),
                            shape=(self.n_states, self.n_inputs))

    def system_matrix(self):
        """Deprecated alias of :meth:`implicit_euler_matrix`.

        .. deprecated:: 0.2
           The name suggested ``to_statespace().A``; this is ``M``.

        Returns
        -------
        scipy.sparse.csr_array, shape (n_states, n_states)
        """
        self._warn_deprecated("system_matrix()", "implicit_euler_matrix()",
                              "it is the implicit-Euler M, not A = M^-1")
        return self.implicit_euler_matrix()

    def input_matrix(self):
        """Deprecated alias of :meth:`implicit_euler_input_matrix`.

        .. deprecated:: 0.2
           The name suggested ``to_statespace().B``; this is ``E``.

        Returns
        -------
        scipy.sparse.csr_array, shape (n_states, n_inputs)
        """
        self._warn_deprecated("input_matrix()", "implicit_euler_input_matrix()",
                              "it is the implicit-Euler E, not B = M^-1 E")
        return self.implicit_euler_input_matrix()

    def step(self, x, u):
        """Advance one full-grid field by one time step.

        Parameters
        ----------
        x : array_like, shape (rows, cols)
            Current full-grid field (0 on the boundary).
        u : array_like, shape (q,)
            Heater inputs applied during the step.

        Returns
        -------
        numpy.ndarray, shape (rows, cols)
        """
        u = self._check_inputs(np.reshape(u, (-1, 1)) if np.ndim(u) == 1 else u)
        if u.shape[1] != 1:
            raise ValueError(f"u must have shape (n_inputs,) = ({self.n_inputs},)"
                             f" for one step, got shape {np.shape(u)}")
        # One step of the same modal recursion as simulate (no sparse E per call).
        return self.simulate(u, x0=x)[1]

    def simulate(self, u, x0=None):
        """Simulate the plate under a heater input sequence.

        Parameters
        ----------
        u : array_like, shape (q, T)
            Heater inputs; column ``k`` acts between fields ``k`` and ``k+1``.
        x0 : array_like, optional
            Initial full-grid field ``(rows, cols)`` (0 on the boundary) or
            interior state vector ``(n_states,)``; default all zeros.

        Returns
        -------
        numpy.ndarray, shape (T + 1, rows, cols)
            Full-grid fields, ``fields[0]`` the initial one.

        Notes
        -----
        The recursion runs in the DST-I eigenbasis of ``M`` where it is
        diagonal: ``z+ = (z + P u) / lambda``.  Cost: one matrix product for
        the inputs, ``T`` vector updates and one batched inverse DST; the result
        equals step-by-step sparse solves to round-off.
        """
        u = self._check_inputs(u)
        state = self._initial_state(x0)
        steps = u.shape[1]
        gain = 1.0 / self._operator_eigenvalues.ravel()
        modal = np.empty((steps + 1, self.n_states))
        modal[0] = _dst2(state.reshape(self.interior_shape)).ravel()
        forcing = u.T @ self._heaters_modal
        if self._constant_modal is not None:
            forcing += self._constant_modal
        for k in range(steps):
            np.add(modal[k], forcing[k], out=modal[k + 1])
            modal[k + 1] *= gain
        fields = np.zeros((steps + 1,) + self.grid_shape)
        fields[:, 1:-1, 1:-1] = _dst2(modal.reshape((steps + 1,)
                                                    + self.interior_shape),
                                      overwrite=True)
        # Finite inputs can still overflow (u ~ 1e308): never return inf fields.
        if not np.isfinite(fields).all():
            raise ValueError("u (with x0) overflows the simulation: the fields "
                             "are not finite; scale the inputs down")
        self._fill_boundary(fields)
        return fields

    # ------------------------------------------------------------ affine part
    def _fill_boundary(self, fields):
        """Write the boundary values into full-grid `fields` (in place)."""
        if any(self.boundary):
            top, bottom, left, right = self.boundary
            fields[..., 1:-1, 0] = left
            fields[..., 1:-1, -1] = right
            fields[..., 0, :] = top
            fields[..., -1, :] = bottom
        return fields

    def _constant_forcing(self):
        """``d`` of ``M x+ = x + E u + d``: source plus boundary stencil terms."""
        top, bottom, left, right = self.boundary
        fy, fx = self.fourier_number
        forcing = (np.zeros(self.interior_shape) if self.source is None
                   else np.array(self.source))
        forcing[0] += fy * top
        forcing[-1] += fy * bottom
        forcing[:, 0] += fx * left
        forcing[:, -1] += fx * right
        return forcing.ravel()

    def affine_term(self):
        """The constant ``c = M^-1 d`` of ``x+ = A x + B u + c``.

        ``d`` is the source plus the boundary values the stencil reaches
        (class Notes); zero for the default plate.  :meth:`to_statespace`
        is the linear part ``(A, B)``; this is the rest.

        Returns
        -------
        numpy.ndarray, shape (n_states,)

        Examples
        --------
        >>> import numpy as np
        >>> import dmdctrl as dc
        >>> plant = dc.HeatPlant2D(grid_shape=9, heater_positions=[[3, 3]],
        ...                        window=((1, 8), (1, 8)), boundary=0.5)
        >>> x = np.zeros(plant.n_states)
        >>> step = plant.grid_to_state(plant.simulate(np.zeros((1, 1)), x0=x))
        >>> bool(np.allclose(step[1], plant.affine_term()))
        True
        """
        return self.solve(self._constant_forcing())

    @property
    def steady_state_offset(self):
        """The steady full-grid field at zero input (boundary and source only).

        ``(M - I)^-1 d`` on the interior, the boundary values on the
        boundary; the steady field under constant inputs ``u`` is this plus
        the linear part's, ``steady_state_gain(output='full') @ u`` on the
        interior.  Zero for the default plate.

        Examples
        --------
        >>> import dmdctrl as dc
        >>> plant = dc.HeatPlant2D(grid_shape=9, heater_positions=[[3, 3]],
        ...                        window=((1, 8), (1, 8)), boundary=0.5)
        >>> bool(abs(plant.steady_state_offset - 0.5).max() < 1e-12)
        True
        """
        return self.state_to_grid(self.solve(self._constant_forcing(),
                                              shift=1.0))

    # ------------------------------------------------------------ LTI export
    def _output_indices(self, output):
        if output == "full":
            return np.arange(self.n_states), self.interior_shape
        if output != "window":
            raise ValueError(f"output must be 'window' or 'full', got {output!r}")
        rows = np.arange(self.window[0].start, self.window[0].stop)
        cols = np.arange(self.window[1].start, self.window[1].stop)
        rr, cc = np.meshgrid(rows, cols, indexing="ij")
        on_boundary = ((rr == 0) | (rr == self.grid_shape[0] - 1)
                       | (cc == 0) | (cc == self.grid_shape[1] - 1))
        index = (rr - 1) * self.interior_shape[1] + (cc - 1)
        index[on_boundary] = -1
        return index.ravel(), self.image_shape

    def output_matrix(self, output="window"):
        """Selection matrix from interior states to the chosen outputs.

        Parameters
        ----------
        output : {'window', 'full'}
            ``'window'``: camera pixels row-major (boundary pixels in the window
            are identically 0 and get zero rows); ``'full'``: all interior nodes.

        Returns
        -------
        scipy.sparse.csr_array, shape (n_outputs, n_states)
        """
        index, _ = self._output_indices(output)
        keep = np.flatnonzero(index >= 0)
        return sp.csr_array((np.ones(keep.size), (keep, index[keep])),
                            shape=(index.size, self.n_states))

    def state_matrix(self):
        """The dense state matrix ``A = M^-1`` (symmetric).

        ``A = S diag(1 / lambda) S`` with ``S = S_y kron S_x`` the (symmetric,
        orthogonal) 2D DST-I matrix: one explicit Kronecker product and one
        batched fast transform, never a dense inverse.

        Returns
        -------
        numpy.ndarray, shape (n_states, n_states)
        """
        sine = np.kron(_dst_matrix(self.interior_shape[0]),
                       _dst_matrix(self.interior_shape[1]))
        sine /= self._operator_eigenvalues.reshape(1, -1)
        return _dst2(sine.reshape((self.n_states,) + self.interior_shape),
                     overwrite=True).reshape(self.n_states, self.n_states)

    def to_statespace(self, output="window", *, inputs=None, outputs=None,
                      name=None):
        """The plate as a discrete-time ``control.StateSpace``.

        States are the interior nodes (row-major), inputs the heaters,
        outputs the window pixels row-major (``output='window'``) or all
        interior nodes (``output='full'``); ``dt`` is the plant's time step
        and ``D = 0``.  The linear part only: a non-zero `boundary` or a
        `source` adds :meth:`affine_term` to the state update (and the
        boundary values to boundary pixels in the window), exported
        separately.

        Parameters
        ----------
        output : {'window', 'full'}
            Output selection, see :meth:`output_matrix`.
        inputs, outputs : str or list of str, optional
            Signal names, python-control style: a prefix or one name per
            signal.  Default ``u[i]`` (heater ``i``, matching the inputs of
            a default :func:`~dmdctrl.fit_dmdc` model and of
            :meth:`MPC.to_iosystem <dmdctrl.MPC.to_iosystem>`; pass
            ``inputs='heater'`` for ``heater[i]``) and ``y[row,col]``
            (image coordinates of the window; interior-node coordinates for
            ``output='full'``).
        name : str, optional
            System name (default python-control's ``sys[i]``).

        Returns
        -------
        control.StateSpace
            With the default plate: 4761 states, 36 inputs, 2500 outputs.
            ``A`` is dense 4761 x 4761 (181 MB); prefer :meth:`simulate` for
            simulation.

        Examples
        --------
        >>> import dmdctrl as dc
        >>> plant = dc.HeatPlant2D(grid_shape=11, length=40 * 10 / 70,
        ...                        heater_positions=[[3, 3], [6, 7]],
        ...                        window=((2, 9), (2, 9)))
        >>> sys = plant.to_statespace()
        >>> sys.nstates, sys.ninputs, sys.noutputs, sys.dt
        (81, 2, 49, 1.0)
        >>> sys.input_labels, sys.output_labels[:2]
        (['u[0]', 'u[1]'], ['y[0,0]', 'y[0,1]'])
        """
        import control

        state_matrix = self.state_matrix()
        # B = M^-1 E: the heater columns of the (symmetric) A.
        index = ((self.heater_positions[:, 0] - 1) * self.interior_shape[1]
                 + self.heater_positions[:, 1] - 1)
        input_matrix = state_matrix[:, index].copy()
        output_matrix = self.output_matrix(output).toarray()
        feedthrough = np.zeros((output_matrix.shape[0], self.n_inputs))
        _, shape = self._output_indices(output)
        return control.StateSpace(
            state_matrix, input_matrix, output_matrix, feedthrough, self.dt,
            inputs=signal_names(inputs, self.n_inputs, "inputs", "u"),
            outputs=signal_names(outputs, output_matrix.shape[0], "outputs",
                                 "y", shape), name=system_name(name))

    def steady_state_gain(self, output="window"):
        """The map from constant heater inputs to the steady-state outputs.

        ``G = C (I - A)^-1 B = C (M - I)^-1 E``, computed exactly with the DST
        solver (no dense inverse).

        Parameters
        ----------
        output : {'window', 'full'}
            Output selection, see :meth:`output_matrix`.

        Returns
        -------
        numpy.ndarray, shape (n_outputs, n_inputs)
            Column ``k``: the steady output (image flattened row-major) under
            heater ``k`` held at 1.

        Examples
        --------
        >>> import dmdctrl as dc
        >>> plant = dc.HeatPlant2D()
        >>> gain = plant.steady_state_gain()
        >>> gain.shape
        (2500, 36)
        """
        response = self.solve(self.implicit_euler_input_matrix().toarray().T,
                              shift=1.0)
        index, _ = self._output_indices(output)
        gain = np.zeros((index.size, self.n_inputs))
        keep = index >= 0
        gain[keep] = response[:, index[keep]].T
        return gain

    def modal_form(self, output="window"):
        """The plate in its sine eigenbasis, as a :class:`~dmdctrl.modal.SymmetricModalSystem`.

        ``A = M^-1 = S diag(1 / lambda) S`` with ``S`` the 2D DST-I, so the
        modal form is exact and costs no dense algebra: the eigenvalues are
        closed-form and ``V' B = diag(1 / lambda) S E``.

        Parameters
        ----------
        output : {'window', 'full'}
            Output selection, see :meth:`output_matrix`.

        Returns
        -------
        SymmetricModalSystem
            Eigenvalues ``1 / lambda`` (row-major over the interior grid),
            ``sine_grid = interior_shape`` and the image shape of the outputs.

        Examples
        --------
        >>> import dmdctrl as dc
        >>> plant = dc.HeatPlant2D(grid_shape=9, heater_positions=[[3, 3]],
        ...                        window=((1, 8), (1, 8)))
        >>> modal = plant.modal_form()
        >>> modal.n_states, modal.n_inputs, modal.image_shape
        (49, 1, (7, 7))
        """
        operator = self.operator_eigenvalues()
        _, image_shape = self._output_indices(output)
        return SymmetricModalSystem(
            1.0 / operator, self._heaters_modal.T / operator[:, None],
            self.output_matrix(output), self.dt, sine_grid=self.interior_shape,
            image_shape=image_shape)
