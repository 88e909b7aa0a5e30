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

import dataclasses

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


@dataclasses.dataclass(frozen=True)
class _Stage:
    """Stage ``k``'s factors: the free inputs, ``M_k = R_k + B_k' P_{k+1}
    B_k`` (Cholesky), the gain ``K_k = M_k^-1 B_k' P_{k+1} A``."""

    free: np.ndarray            # (q,) bool
    B: np.ndarray               # (r, q_f): the free columns of B
    chol: np.ndarray            # lower Cholesky factor of M_k (None: no free input)
    gain: np.ndarray            # (q_f, r)
    P_next: np.ndarray          # (r, r): P_{k+1}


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

    Raises
    ------
    numpy.linalg.LinAlgError
        Some ``M_k`` is not positive definite (the LQ problem has no
        unique minimiser).
    """

    def __init__(self, A, B, Q_stages, R_stages, free=None):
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
        self.A, self.N, self.r, self.q = A, N, r, q
        self.free = free
        stages = [None] * N
        P = Q_stages[N - 1]
        for k in range(N - 1, -1, -1):
            mask = free[k]
            B_k = B[:, mask]
            PA = P @ A
            if B_k.shape[1]:
                PB = P @ B_k
                M = R_stages[k][np.ix_(mask, mask)] + B_k.T @ PB
                chol = _cholesky(M)
                gain = _cholesky_solve(chol, PB.T @ A)
            else:
                chol, gain, PB = None, np.zeros((0, r)), np.zeros((r, 0))
            stages[k] = _Stage(free=mask, B=B_k, chol=chol, gain=gain,
                               P_next=P)
            if k:
                # P_k = Q_k + A' P A - (B'PA)' K, symmetrised against drift.
                P = Q_stages[k - 1] + A.T @ PA - (PB.T @ A).T @ gain
                P = 0.5 * (P + P.T)
        self._stages = stages

    def solve(self, x0=None, state_terms=None, input_terms=None, drift=None):
        """The minimiser for ``m`` right-hand sides at once.

        Parameters
        ----------
        x0 : (r,) or (r, m) array, optional
            Initial state (default 0).
        state_terms : (N, r) or (N, r, m) array, optional
            ``sigma_1 .. sigma_N`` (default 0).
        input_terms : (N, q) or (N, q, m) array, optional
            ``rho_0 .. rho_{N-1}`` (default 0; entries of fixed inputs are
            ignored).
        drift : (N, r) or (N, r, m) array, optional
            ``c_0 .. c_{N-1}`` (default 0).

        Returns
        -------
        states : (N, r) or (N, r, m) array
            ``x_1 .. x_N``.
        inputs : (N, q) or (N, q, m) array
            ``u_0 .. u_{N-1}`` (0 at the fixed inputs).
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
        A = self.A
        # Backward sweep: the value function's linear part p_{k+1} and the
        # feedforward k_k = M_k^-1 (B_k' (P_{k+1} c_k + p_{k+1}) + rho_k).
        feedforward = [None] * N
        p = sigma[N - 1] if sigma is not None else np.zeros((r, m))
        for k in range(N - 1, -1, -1):
            stage = self._stages[k]
            w = p if c is None else p + stage.P_next @ c[k]
            if stage.chol is not None:
                e = stage.B.T @ w
                if rho is not None:
                    e = e + rho[k][stage.free]
                feedforward[k] = _cholesky_solve(stage.chol, e)
            if k:
                p = A.T @ w
                if stage.chol is not None:
                    p = p - stage.gain.T @ e
                if sigma is not None:
                    p = p + sigma[k - 1]
        states = np.empty((N, r, m))
        inputs = np.zeros((N, q, m))
        x = np.zeros((r, m)) if x is None else x
        for k, stage in enumerate(self._stages):
            nxt = A @ x
            if stage.chol is not None:
                u = -(stage.gain @ x) - feedforward[k]
                inputs[k][stage.free] = u
                nxt += stage.B @ u
            if c is not None:
                nxt += c[k]
            states[k] = x = nxt
        if vector:
            return states[..., 0], inputs[..., 0]
        return states, inputs
