"""Riccati recursion for the stage-structured LQ problems of the MPC.

Every linear system the tracking QP needs -- the condensed Hessian's solves
of the active-set prediction, an interior-point method's Newton step -- is
the optimality system of an equality-constrained LQ problem

    min  sum_{k=0}^{N-1} 1/2 u_k' R_k u_k + rho_k' u_k
         + sum_{k=1}^{N} 1/2 x_k' Q_k x_k + sigma_k' x_k
    s.t. x_{k+1} = A x_k + B u_k + c_k,   x_0 given,

possibly with some inputs fixed at 0 (those at a bound, moved into the data
by the caller).  The backward Riccati recursion factors it in ``O(N (r^3 +
r^2 q + q^3))`` -- linear in the horizon, where the condensed ``(N q) x (N
q)`` Hessian costs ``O(N^3 q^3)`` to factor and ``O(N^2 q^2)`` a solve --
and a solve for ``m`` right-hand sides is one backward and one forward sweep
of ``(r x r)(r x m)`` products.
"""

import numpy as np
import scipy.linalg


def _cholesky(M):
    """Lower Cholesky factor of `M` (LAPACK potrf without SciPy's argument
    handling: tens of microseconds per stage less)."""
    L, info = scipy.linalg.lapack.dpotrf(M, lower=1, clean=0)
    if info != 0:
        raise np.linalg.LinAlgError(
            f"a stage's input Hessian is not positive definite (potrf {info})")
    return L


def _cholesky_solve(L, b):
    x, info = scipy.linalg.lapack.dpotrs(L, b, lower=1)
    if info != 0:
        raise ValueError(f"illegal value in argument {-info} of LAPACK potrs")
    return x


class RiccatiFactor:
    """The Riccati factorisation of one LQ problem (see the module docstring).

    Parameters
    ----------
    A : (r, r) array
    B : (r, q) array
    Q_stages : (N, r, r) array
        ``Q_1 .. Q_N`` (symmetric positive semidefinite).
    R_stages : (N, q, q) array
        ``R_0 .. R_{N-1}`` (symmetric; positive definite on the free inputs).
    free : (N, q) bool array, optional
        The inputs that are variables (default all); the others are 0.
    explicit_inverse : bool, optional
        Apply ``M_k^-1`` (``M_k = R_k + B_k' P_{k+1} B_k``) as a product
        with its explicit inverse, batched over the stages, instead of a
        triangular solve pair per stage (default False).  About a fifth
        faster for the active-set prediction at ``N = 40``, and as accurate
        when the ``M_k`` are well conditioned (``R_k`` a fixed positive
        definite weight); an interior-point method's ``M_k`` carry barrier
        weights up to 1e10 and more, where a product with the inverse
        loses the small components of the direction that the solves keep
        (its Newton steps then diverge).

    Raises
    ------
    numpy.linalg.LinAlgError
        Some ``M_k`` is not positive definite (the LQ problem has no
        unique minimiser).

    Notes
    -----
    The stage factors are kept stacked, ``(N, r, r)`` and ``(N, q, r)``,
    with the rows of the fixed inputs zero in the gain: everything of a
    solve that does not recurse (the feedforward's right-hand sides, the
    inputs, the costates) is one batched product over the stages, the
    feedforward one triangular solve pair per stage (``M_k^-1`` is never
    formed), and each sweep's recursion is one ``(r x r)(r x m)`` product
    and one addition per stage.  A vector
    solve at ``N = 40``, ``r = 40``, ``q = 36`` takes about 0.3 ms.
    """

    def __init__(self, A, B, Q_stages, R_stages, free=None,
                 explicit_inverse=False):
        A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
        Q_stages = np.asarray(Q_stages, dtype=float)
        R_stages = np.asarray(R_stages, dtype=float)
        N, r, q = Q_stages.shape[0], A.shape[0], B.shape[1]
        if free is None:
            free = np.ones((N, q), dtype=bool)
        free = np.asarray(free, dtype=bool)
        if Q_stages.shape != (N, r, r) or R_stages.shape != (N, q, q):
            raise ValueError(f"Q_stages must be (N, {r}, {r}) and R_stages "
                             f"(N, {q}, {q}), got {Q_stages.shape} and "
                             f"{R_stages.shape}")
        if free.shape != (N, q):
            raise ValueError(f"free must be ({N}, {q}), got {free.shape}")
        self.A, self.B, self.N, self.r, self.q = A, B, N, r, q
        self.free = free
        self._R = R_stages
        # Per stage k: P_{k+1}; the gain K_k as (q, r) with zero rows at
        # the fixed inputs; the Cholesky factor of M_k (or, with
        # explicit_inverse, M_k^-1 as (q, q) with zero rows and columns at
        # the fixed inputs); the closed loop A - B K_k and its transpose.
        self._P_next = np.empty((N, r, r))
        self._gain = np.zeros((N, q, r))
        self._chol = [None] * N
        self._inverse = np.zeros((N, q, q)) if explicit_inverse else None
        P = Q_stages[N - 1]
        for k in range(N - 1, -1, -1):
            mask = free[k]
            B_k = B[:, mask]
            self._P_next[k] = P
            PA = P @ A
            if B_k.shape[1]:
                PB = P @ B_k
                M = R_stages[k][np.ix_(mask, mask)] + B_k.T @ PB
                chol = _cholesky(M)
                if explicit_inverse:
                    inverse = _cholesky_solve(chol, np.eye(B_k.shape[1]))
                    self._inverse[k][np.ix_(mask, mask)] = inverse
                    gain = inverse @ (PB.T @ A)
                else:
                    gain = _cholesky_solve(chol, PB.T @ A)
                self._gain[k, mask] = gain
                self._chol[k] = chol
            if k:
                # P_k = Q_k + A' P A - (B'PA)' K, symmetrised against drift.
                P = Q_stages[k - 1] + A.T @ PA
                if B_k.shape[1]:
                    P -= (PB.T @ A).T @ gain
                P = 0.5 * (P + P.T)
        self._closed = A - B @ self._gain                       # (N, r, r)
        self._closed_T = np.ascontiguousarray(self._closed.transpose(0, 2, 1))
        self._gain_T = np.ascontiguousarray(self._gain.transpose(0, 2, 1))
        # Per stage, Fortran order: a vector sweep is one BLAS gemv call a
        # stage (no copies; a third of numpy's matmul-and-add per stage).
        self._closed_fortran = [np.asfortranarray(M) for M in self._closed]

    def _sweep(self, terms, stages, backward):
        """In place, for k in `stages`: ``terms[k - 1] += closed_k' terms[k]``
        (backward) or ``terms[k] += closed_k terms[k - 1]`` (forward)."""
        m = terms.shape[2]
        if m == 1:
            vectors = terms[:, :, 0]
            gemv = scipy.linalg.blas.dgemv
            for k in stages:
                if backward:
                    gemv(1.0, self._closed_fortran[k], vectors[k], 1.0,
                         vectors[k - 1], trans=1, overwrite_y=1)
                else:
                    gemv(1.0, self._closed_fortran[k], vectors[k - 1], 1.0,
                         vectors[k], overwrite_y=1)
            return
        product = np.empty(terms.shape[1:])
        for k in stages:
            if backward:
                np.matmul(self._closed_T[k], terms[k], out=product)
                terms[k - 1] += product
            else:
                np.matmul(self._closed[k], terms[k - 1], out=product)
                terms[k] += product

    def solve(self, x0=None, state_terms=None, input_terms=None, drift=None,
              gradient=False):
        """The minimiser for ``m`` right-hand sides at once.

        Parameters
        ----------
        x0 : (r,) or (r, m) array, optional
            Initial state (default 0).
        state_terms : (N, r) or (N, r, m) array, optional
            ``sigma_1 .. sigma_N`` (default 0).
        input_terms : (N, q) or (N, q, m) array, optional
            ``rho_0 .. rho_{N-1}`` (default 0; entries of fixed inputs are
            ignored by the minimiser but enter `gradient`).
        drift : (N, r) or (N, r, m) array, optional
            ``c_0 .. c_{N-1}`` (default 0).
        gradient : bool, optional
            Also return the objective's gradient with respect to the inputs
            at the minimiser (through the dynamics: ``R_k u_k + rho_k + B'
            lambda_{k+1}`` with the costate ``lambda``), at the fixed inputs,
            where it is what their bounds' multipliers balance.

        Returns
        -------
        states : (N, r) or (N, r, m) array
            ``x_1 .. x_N``.
        inputs : (N, q) or (N, q, m) array
            ``u_0 .. u_{N-1}`` (0 at the fixed inputs).
        input_gradient : (N, q) or (N, q, m) array
            With `gradient` only: the gradient at the fixed inputs, 0 at the
            free ones (where the minimiser makes it vanish).
        """
        N, r, q = self.N, self.r, self.q
        given = [a for a in (x0, state_terms, input_terms, drift)
                 if a is not None]
        vector = all(np.ndim(a) == (1 if a is x0 else 2) for a in given)
        m = 1 if vector else next(np.shape(a)[-1] for a in given
                                  if np.ndim(a) == (2 if a is x0 else 3))

        def stacked(a, rows, n):
            if a is None:
                return None
            a = np.asarray(a, dtype=float)
            return a.reshape(rows, n, m) if rows else a.reshape(n, m)

        x = stacked(x0, 0, r)
        sigma, rho = stacked(state_terms, N, r), stacked(input_terms, N, q)
        c = stacked(drift, N, r)
        # Above the last stage with a term the value function's linear part
        # is 0: the backward sweep starts there (a column of the active-set
        # prediction has its one term at its row's stage).
        last = -1
        for terms in (sigma, rho, c):
            if terms is not None:
                nonzero = np.flatnonzero(terms.reshape(N, -1).any(axis=1))
                if nonzero.size:
                    last = max(last, int(nonzero[-1]))
        # Backward sweep for w_k = p_{k+1} + P_{k+1} c_k, with p_{k+1} the
        # value function's linear part at stage k + 1:
        #   p_k = (A - B K_k)' w_k - K_k' rho_k + sigma_k.
        w = np.zeros((N, r, m))
        Pc = None
        if c is not None:
            Pc = self._P_next @ c
        if last >= 0:
            # w_{k-1} = (A - B K_k)' w_k + [sigma_k - K_k' rho_k + P_k c_{k-1}]:
            # the bracket first, for every stage at once.
            if Pc is not None:
                w[:last + 1] = Pc[:last + 1]
            if sigma is not None:
                w[:last + 1] += sigma[:last + 1]
            if rho is not None:
                w[:last] -= self._gain_T[1:last + 1] @ rho[1:last + 1]
            self._sweep(w, range(last, 0, -1), backward=True)
        # Forward: u_k = -K_k x_k - M_k^-1 (B_k' w_k + rho_k), the
        # right-hand sides batched over the stages, then one solve a stage
        # (or one batched product with the inverses);
        # x_{k+1} = (A - B K_k) x_k + [c_k - B_k feedforward_k].
        feedforward = None
        if last >= 0:
            e = self.B.T @ w
            if rho is not None:
                e += rho
            if self._inverse is not None:
                feedforward = self._inverse @ e
            else:
                feedforward = np.zeros((N, q, m))
                for k in range(last + 1):
                    if self._chol[k] is not None:
                        mask = self.free[k]
                        feedforward[k, mask] = _cholesky_solve(
                            self._chol[k], e[k, mask])
        states = (np.zeros((N, r, m)) if feedforward is None
                  else -(self.B @ feedforward))
        if c is not None:
            states += c
        if x is not None:
            states[0] += self._closed[0] @ x
        self._sweep(states, range(1, N), backward=False)
        previous = np.concatenate([x[None] if x is not None
                                   else np.zeros((1, r, m)), states[:-1]])
        inputs = -(self._gain @ previous)
        if feedforward is not None:
            inputs -= feedforward
        input_gradient = None
        if gradient:
            # lambda_{k+1} = P_{k+1} x_{k+1} + p_{k+1}, p_{k+1} = w_k - P c_k.
            costate = self._P_next @ states + w
            if Pc is not None:
                costate -= Pc
            input_gradient = self.B.T @ costate + self._R @ inputs
            if rho is not None:
                input_gradient += rho
            input_gradient[self.free] = 0.0
        if vector:
            states, inputs = states[..., 0], inputs[..., 0]
            if gradient:
                input_gradient = input_gradient[..., 0]
        return (states, inputs, input_gradient) if gradient else (states, inputs)
