"""Symmetric state matrices in their eigenbasis.

The heated plate has a symmetric state matrix ``A = M^-1`` that the 2D
type-I discrete sine transform ``S`` diagonalises, ``A = S diag(l) S``; in
that basis Gramians, Markov parameters and steady-state gains become entry
by entry closed forms (see :mod:`dmdctrl.analysis`).
:class:`SymmetricModalSystem` carries that structure: built by
:meth:`HeatPlant2D.modal_form <dmdctrl.plant.HeatPlant2D.modal_form>`, or
from any symmetric ``A`` through one dense ``eigh``
(:func:`~dmdctrl.systems.symmetric_modal_form`).
"""

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ._linalg import sine_transform
from ._validation import SYMMETRY_TOL, check_symmetric

__all__ = ["SymmetricModalSystem"]


@dataclass(frozen=True, eq=False)
class SymmetricModalSystem:
    """A discrete LTI system with symmetric ``A = V diag(l) V'``, in modal form.

    ``x+ = A x + B u``, ``y = C x`` with orthogonal ``V``.  Either ``V`` is a
    dense matrix (`eigenvectors`) or it is the orthonormal 2D DST-I on a grid
    of shape `sine_grid` (then ``V = V' = S`` and every product with it is a
    fast transform).

    Parameters
    ----------
    eigenvalues : numpy.ndarray, shape (n,)
        Eigenvalues ``l`` of ``A`` (real).
    input_modal : numpy.ndarray, shape (n, q)
        ``V' B``.
    output_matrix : numpy.ndarray or scipy.sparse array, shape (p, n)
        ``C`` in state coordinates.
    dt : float
        Sampling time.
    eigenvectors : numpy.ndarray, shape (n, n), optional
        Dense orthogonal ``V``; exclusive with `sine_grid`.
    sine_grid : (int, int), optional
        Interior grid shape of a DST-I eigenbasis (state ordering row-major).
    image_shape : (int, int), optional
        Shape of an output image, when the outputs are one.

    Examples
    --------
    >>> import dmdctrl as dc
    >>> plant = dc.HeatPlant2D(grid_shape=9, heater_positions=[[3, 3]],
    ...                        window=((1, 8), (1, 8)))
    >>> modal = dc.symmetric_modal_form(plant)
    >>> modal.n_states, modal.n_inputs, modal.n_outputs
    (49, 1, 49)
    """

    eigenvalues: np.ndarray
    input_modal: np.ndarray
    output_matrix: object
    dt: float
    eigenvectors: np.ndarray = None
    sine_grid: tuple = None
    image_shape: tuple = None

    def __post_init__(self):
        if (self.eigenvectors is None) == (self.sine_grid is None):
            raise ValueError("give exactly one of eigenvectors and sine_grid")
        n = self.eigenvalues.shape[0]
        if self.input_modal.shape[0] != n or self.output_matrix.shape[1] != n:
            raise ValueError(
                f"input_modal must have {n} rows and output_matrix {n} columns,"
                f" got {self.input_modal.shape} and {self.output_matrix.shape}")

    @classmethod
    def from_matrices(cls, A, B, C, dt, image_shape=None, symmetry_tol=SYMMETRY_TOL,
                      name="system"):
        """The modal form of ``(A, B, C)`` with a symmetric ``A`` (one dense ``eigh``).

        Parameters
        ----------
        A : array_like, shape (n, n)
            Symmetric state matrix (to relative `symmetry_tol`).
        B : array_like, shape (n, q)
            Input matrix.
        C : array_like, shape (p, n)
            Output matrix.
        dt : float
            Sampling time.
        image_shape : (int, int), optional
            Shape of an output image.
        symmetry_tol : float, optional
            Relative tolerance ``max|A - A'| <= tol max|A|``.
        name : str, optional
            Argument name used in the error message.

        Returns
        -------
        SymmetricModalSystem

        Raises
        ------
        ValueError
            If ``A`` is not symmetric.

        Examples
        --------
        >>> import dmdctrl as dc
        >>> modal = dc.SymmetricModalSystem.from_matrices(
        ...     [[0.5, 0.1], [0.1, 0.2]], [[1.0], [0.0]], [[1.0, 1.0]], 1.0)
        >>> [round(float(v), 4) for v in modal.eigenvalues]
        [0.1697, 0.5303]
        """
        a = np.asarray(A, dtype=float)
        check_symmetric(a, name, symmetry_tol)
        eigenvalues, vectors = np.linalg.eigh(0.5 * (a + a.T))
        return cls(eigenvalues, vectors.T @ np.asarray(B, dtype=float),
                   np.asarray(C, dtype=float), float(dt), eigenvectors=vectors,
                   image_shape=image_shape)

    def modal_form(self, output=None):
        """Itself: a modal system is its own modal form (`output` is ignored).

        Parameters
        ----------
        output : object, optional
            Ignored; the outputs are those of :attr:`output_matrix`.

        Returns
        -------
        SymmetricModalSystem
        """
        return self

    @property
    def n_states(self):
        """Number of states ``n``."""
        return self.eigenvalues.shape[0]

    @property
    def n_inputs(self):
        """Number of inputs ``q``."""
        return self.input_modal.shape[1]

    @property
    def n_outputs(self):
        """Number of outputs ``p``."""
        return self.output_matrix.shape[0]

    @property
    def spectral_radius(self):
        """``max |l_i|``."""
        return float(np.max(np.abs(self.eigenvalues)))

    def to_state(self, modal, axis=0, overwrite=False):
        """Apply ``V`` along `axis` (modal coordinates -> state coordinates).

        Parameters
        ----------
        modal : array_like
            Array whose `axis` has length ``n`` (modal coordinates).
        axis : int, optional
            Axis to transform (default 0).
        overwrite : bool, optional
            Allow the fast sine transform to overwrite `modal` (default
            False; ignored for dense `eigenvectors`).

        Returns
        -------
        numpy.ndarray
            Same shape as `modal`, in state coordinates.
        """
        if self.eigenvectors is not None:
            return np.moveaxis(np.tensordot(self.eigenvectors, modal,
                                            axes=(1, axis)), 0, axis)
        return sine_transform(modal, self.sine_grid, axis, overwrite)

    def to_modal(self, states, axis=0):
        """Apply ``V'`` along `axis` (state coordinates -> modal coordinates).

        Parameters
        ----------
        states : array_like
            Array whose `axis` has length ``n`` (state coordinates).
        axis : int, optional
            Axis to transform (default 0).

        Returns
        -------
        numpy.ndarray
            Same shape as `states`, in modal coordinates.
        """
        if self.eigenvectors is not None:
            return np.moveaxis(np.tensordot(self.eigenvectors, states,
                                            axes=(0, axis)), 0, axis)
        return sine_transform(states, self.sine_grid, axis)

    def apply_state_matrix(self, states, axis=0):
        """``A x = V diag(l) V' x`` along `axis`.

        Parameters
        ----------
        states : array_like
            Array whose `axis` has length ``n`` (state coordinates).
        axis : int, optional
            Axis to multiply (default 0).

        Returns
        -------
        numpy.ndarray
            Same shape as `states`.
        """
        modal = self.to_modal(states, axis=axis)
        shape = [1] * modal.ndim
        shape[axis] = self.n_states
        modal *= self.eigenvalues.reshape(shape)
        return self.to_state(modal, axis=axis, overwrite=True)

    def congruence(self, modal_matrix, output_matrix=None):
        """``V K V'`` (or ``C V K V' C'``) for a symmetric ``K`` in modal coordinates.

        Parameters
        ----------
        modal_matrix : numpy.ndarray, shape (n, n)
            Symmetric ``K`` in modal coordinates; may be overwritten.
        output_matrix : numpy.ndarray or scipy.sparse array, shape (p, n), optional
            ``C``; when given, only the output block ``C V K V' C'`` is
            formed.

        Returns
        -------
        numpy.ndarray
            ``V K V'``, shape (n, n), or ``C V K V' C'``, shape (p, p).
        """
        if output_matrix is None:
            rows = self.to_state(modal_matrix, axis=1, overwrite=True)  # K V'
            return self.to_state(rows, axis=0, overwrite=True)
        # Only the output rows are needed after the first transform.
        rows = self.to_state(modal_matrix, axis=0, overwrite=True)     # V K
        rows = np.asarray(output_matrix @ rows)                        # C V K
        rows = self.to_state(rows, axis=1, overwrite=True)             # C V K V'
        return _times_transpose(rows, output_matrix)                   # ... C'

    def modal_congruence(self, matrix):
        """``V' Q V`` for a symmetric ``Q`` in state coordinates.

        Parameters
        ----------
        matrix : array_like, shape (n, n)
            Symmetric ``Q`` in state coordinates.

        Returns
        -------
        numpy.ndarray, shape (n, n)
            ``V' Q V``.
        """
        return self.to_modal(self.to_modal(matrix, axis=1), axis=0)

    def output_modal(self):
        """``C V``, the output matrix in modal coordinates.

        Returns
        -------
        numpy.ndarray, shape (p, n)
            Dense ``C V``.
        """
        rows = self.output_matrix
        rows = rows.toarray() if sp.issparse(rows) else np.asarray(rows)
        return self.to_modal(rows, axis=1)


def _times_transpose(matrix, output_matrix):
    """``matrix @ C'``; a sparse pixel selection ``C`` becomes a column gather."""
    if not sp.issparse(output_matrix):
        return matrix @ np.asarray(output_matrix).T
    selection = sp.csr_array(output_matrix)
    counts = np.diff(selection.indptr)
    if counts.max(initial=0) > 1:
        return np.asarray(selection @ matrix.T).T
    result = np.zeros((matrix.shape[0], selection.shape[0]))
    rows = np.flatnonzero(counts)
    # np.take gathers columns about 10x faster than fancy indexing.
    result[:, rows] = np.take(matrix, selection.indices, axis=1) * selection.data
    return result
