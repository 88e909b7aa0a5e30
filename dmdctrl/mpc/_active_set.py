"""Certified active-set prediction for the tracking QP.

Near a steady operating point the binding constraints repeat from step to
step, shifted by one stage; :class:`_ActiveSetPredictor` solves the QP with
them as equalities and keeps the answer only when the KKT conditions
certify it (theory page, :ref:`mpc-active-set`).
"""

import dataclasses

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from ._results import CertifiedSolution

#: Largest N q for the active-set prediction, whose condensed Hessian is a
#: dense (N q) x (N q) matrix factorised per active input set.
_CONDENSED_LIMIT = 2000

#: Most violated rows joining the predicted active set per stage and round.
_ACTIVE_ROWS_PER_ROUND = 3


@dataclasses.dataclass(frozen=True)
class _ActiveFactor:
    """Factorisations for one active set (inputs `fixed`, rows `E`)."""

    fixed: np.ndarray
    free: np.ndarray
    chol: tuple
    E: np.ndarray
    W: np.ndarray
    chol_S: object
    stage: np.ndarray
    pixel: np.ndarray
    sign: np.ndarray


class _ActiveSetPredictor:
    """Solve the tracking QP on a predicted active set and certify it.

    The idea and why a passed check is the QP optimum: :ref:`mpc-active-set`.
    Here the QP is condensed to the stacked input deviations ``v = [du_0 ..
    du_{N-1}]`` (``X = Phi dx_0 + Gamma v + D``); the predicted active set
    is ``(side, rows)``: per input -1/0/+1 (at the lower bound, free, at the
    upper bound), per stage a mask of the 2 p output rows.

    Factorizations depend only on the target and the active set, so they
    are cached: a step whose active set repeats costs triangular solves and
    one all-rows product.
    """

    def __init__(self, A, B, C, Q, QN, R, horizon, du_min, du_max, y_min, y_max,
                 residual, tolerance):
        r, q, N = A.shape[0], B.shape[1], horizon
        self.r, self.q, self.N, self.C = r, q, N, C
        self.du_min, self.du_max = np.tile(du_min, N), np.tile(du_max, N)
        self.y_min, self.y_max = y_min, y_max
        self.tolerance = tolerance
        powers = [np.eye(r)]
        for _ in range(N):
            powers.append(A @ powers[-1])
        self.Phi = np.vstack(powers[1:])                           # (N r, r)
        self.Gamma = np.zeros((N * r, N * q))
        drift = np.zeros(N * r)
        for k in range(N):
            for j in range(k + 1):
                self.Gamma[k * r:(k + 1) * r, j * q:(j + 1) * q] = powers[k - j] @ B
            drift[k * r:(k + 1) * r] = sum(powers[i] for i in range(k + 1)) @ residual
        self.D = drift
        self.Qbar = sp.block_diag([Q] * (N - 1) + [QN]).toarray()
        self.Rbar = np.kron(np.eye(N), R)
        self.H = 2 * (self.Gamma.T @ self.Qbar @ self.Gamma + self.Rbar)
        self.G = 2 * self.Gamma.T @ self.Qbar
        self.Q = Q
        self.prediction = None
        self.rejection = None
        self._factors = {}
        self._hessians = {}

    def predict_from(self, inputs, outputs, shift=True):
        """Set the active-set prediction from a solution.

        Inputs within ``1e3 * tolerance`` of a bound and output rows within
        that of theirs count as active.  `inputs` (N, q) are the deviations
        ``u_0..u_{N-1}``, `outputs` (p, N) the deviations of ``C x_1..C x_N``.
        With `shift`, stage ``k`` gets the set of stage ``k + 1`` (the last
        stage keeps its own): the guess for the next step.
        """
        tol = 1e3 * self.tolerance
        side = np.zeros((self.N, self.q), dtype=np.int8)
        side[inputs <= self.du_min.reshape(self.N, self.q) + tol] = -1
        side[inputs >= self.du_max.reshape(self.N, self.q) - tol] = 1
        rows = np.concatenate([outputs >= self.y_max[:, None] - tol,
                               outputs <= self.y_min[:, None] + tol]).T
        if shift:
            side = np.concatenate([side[1:], side[-1:]])
            rows = np.concatenate([rows[1:], rows[-1:]])
        self.prediction = (side, rows)

    def forget(self):
        """Drop the prediction (the factorisations stay cached)."""
        self.prediction = None

    def _hessian_factor(self, side):
        """Cholesky factor of the free-input block of the condensed Hessian."""
        key = side.tobytes()
        if key not in self._hessians:
            if len(self._hessians) > 32:
                self._hessians.clear()
            free = side.ravel() == 0
            try:
                self._hessians[key] = scipy.linalg.cho_factor(
                    self.H[np.ix_(free, free)], check_finite=False)
            except np.linalg.LinAlgError:
                self._hessians[key] = None
        return self._hessians[key]

    def _factor(self, side, rows):
        """Everything the solve needs for one active set (cached)."""
        key = (side.tobytes(), rows.tobytes())
        if key in self._factors:
            return self._factors[key]
        if len(self._factors) > 64:
            self._factors.clear()
        chol = self._hessian_factor(side)
        p, r, q = self.C.shape[0], self.r, self.q
        fixed = side.ravel() != 0
        free = ~fixed
        stage, index = np.nonzero(rows)
        sign = np.where(index < p, 1.0, -1.0)
        pixel = index % p
        E = np.empty((stage.size, self.N * q))
        for k in np.unique(stage):
            at = stage == k
            E[at] = self.C[pixel[at]] @ self.Gamma[k * r:(k + 1) * r]
        E *= sign[:, None]
        factor = None
        if chol is not None:
            E_f = E[:, free]
            W = scipy.linalg.cho_solve(chol, E_f.T,            # H_ff^-1 E_f'
                                       check_finite=False)
            S = E_f @ W
            try:
                chol_S = (scipy.linalg.cho_factor(S, check_finite=False)
                          if S.size else None)
            except np.linalg.LinAlgError:
                chol_S = False
            diagonal = np.abs(np.diag(chol_S[0])) if chol_S else None
            # Nearly dependent active rows: the multipliers are not defined
            # well enough to certify anything.
            if chol_S is not False and (diagonal is None or diagonal.min()
                                        > 1e-7 * diagonal.max()):
                factor = _ActiveFactor(fixed=fixed, free=free, chol=chol, E=E,
                                       W=W, chol_S=chol_S, stage=stage,
                                       pixel=pixel, sign=sign)
        self._factors[key] = factor
        return factor

    def _equality_solution(self, factor, side, g, base):
        """Minimiser with the active set as equalities, and its multipliers."""
        r = self.r
        free, fixed = factor.free, factor.fixed
        flat_side = side.ravel()
        v = np.zeros(self.N * self.q)
        v[fixed] = np.where(flat_side[fixed] > 0, self.du_max[fixed],
                            self.du_min[fixed])
        E = factor.E
        stage, pixel, sign = factor.stage, factor.pixel, factor.sign
        bound = np.where(sign > 0, self.y_max[pixel], -self.y_min[pixel])
        base_rows = sign * np.einsum("ar,ar->a", self.C[pixel],
                                     base.reshape(self.N, r)[stage])
        e = bound - base_rows - E[:, fixed] @ v[fixed]
        u_free = -scipy.linalg.cho_solve(
            factor.chol, g[free] + self.H[np.ix_(free, fixed)] @ v[fixed],
            check_finite=False)
        lam = np.zeros(0)
        if E.shape[0]:
            # E_f (u_free - W lam) = e  ->  S lam = E_f u_free - e
            lam = scipy.linalg.cho_solve(factor.chol_S, E[:, free] @ u_free - e,
                                         check_finite=False)
            u_free -= factor.W @ lam
        v[free] = u_free
        gradient = self.H[fixed] @ v + g[fixed] + E[:, fixed].T @ lam
        mu = -flat_side[fixed] * gradient
        return v, lam, mu

    def solve(self, dx0, rounds=6):
        """Certified optimum near the predicted active set, or None.

        A few primal-dual active-set corrections are tried: the most violated
        output row of each stage (and any violated input bound) joins the
        set, constraints with negative multipliers leave it.
        """
        self.rejection = "no prediction"
        if self.prediction is None:
            return None
        side, rows = self.prediction
        side, rows = side.copy(), rows.copy()
        base = self.Phi @ dx0 + self.D                        # X with v = 0
        g = self.G @ base
        tol = self.tolerance
        p = self.C.shape[0]
        for _ in range(rounds):
            factor = self._factor(side, rows)
            if factor is None:
                self.rejection = "singular active set"
                return None
            v, lam, mu = self._equality_solution(factor, side, g, base)
            X = base + self.Gamma @ v
            states = X.reshape(self.N, self.r)
            outputs = self.C @ states.T
            over = outputs - self.y_max[:, None]
            under = self.y_min[:, None] - outputs
            worst = np.stack([over.max(axis=0), under.max(axis=0)])   # (2, N)
            low = v < self.du_min - tol
            high = v > self.du_max + tol
            scale = max(1.0, np.abs(lam).max(initial=0.0), np.abs(mu).max(initial=0.0))
            negative_rows = lam < -tol * scale
            negative_inputs = mu < -tol * scale
            violated = worst > tol
            if not (low.any() or high.any() or violated.any()
                    or negative_rows.any() or negative_inputs.any()):
                cost = dx0 @ self.Q @ dx0 + X @ self.Qbar @ X + v @ self.Rbar @ v
                inputs = v.reshape(self.N, self.q)
                self.predict_from(inputs, outputs)
                self.rejection = None
                return CertifiedSolution(
                    states=states, inputs=inputs, objective=float(cost),
                    rows=int(rows.sum()), outputs=outputs,
                    max_violation=float(max(worst.max(), 0.0)))
            flat = side.ravel()
            flat[low] = -1
            flat[high] = 1
            flat[np.flatnonzero(factor.fixed)[negative_inputs]] = 0
            stage, index = np.nonzero(rows)      # the order of factor.E
            rows[stage[negative_rows], index[negative_rows]] = False
            # The most violated rows of each stage and side join the set.
            for part, excess in ((0, over), (1, under)):
                for k in np.flatnonzero(violated[part]):
                    column = excess[:, k]
                    count = min(_ACTIVE_ROWS_PER_ROUND, int((column > tol).sum()))
                    top = np.argpartition(-column, count - 1)[:count]
                    rows[k, part * p + top] = True
            side = flat.reshape(side.shape)
        self.rejection = "active set not found"
        return None
