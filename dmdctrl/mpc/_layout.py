"""The MPC's variables and checks: stage layout, sparse blocks, weights, model.

Both QPs order their variables stage by stage (``[u_0 | x_1 u_1 | ... |
x_N]`` for the tracking QP, ``[x_s u_s]`` for the target), which PIQP's
multistage KKT backend exploits; :func:`_stage_layout` gives the columns.
"""

import dataclasses
import os

import numpy as np
import scipy.sparse as sp

from .._threads import limited_blas

#: Entries of the operands (``C`` or ``C'``, p r) from which a product
#: with every pixel row runs on the caller's BLAS threads
#: (:class:`RowThreads`): ``2^19`` (4 MB) is 6,554 pixels at r = 80 (the
#: 10,000-pixel products, 6.4 MB, on two threads: medians of alternate runs
#: from the zero field 5.8-7.4 -> 4.8-5.0 ms, from a hot start 17.0-19.3 ->
#: 16.1-18.1 ms; the reference plate's 0.8 MB stays on one).
_THREADED_PRODUCT = 2 ** 19

#: Bytes of one block of gathered table rows (:func:`_row_blocks`).
_GATHER_BYTES = 2 ** 20

#: Entries of ``C`` (p r) from which the products with every pixel row
#: but the projection (the dual method's checks and box centres, the
#: controller's initial and free outputs) are in single precision
#: (:class:`SingleRows`): ``2^21`` (16 MB) is 26,000 pixels at r = 80, 16,000
#: at r = 128 (at 10,000 pixels single precision was no faster: its rows
#: near a bound are recomputed).
_SINGLE_PRODUCT = 2 ** 21

#: Unit round-off of single precision.
_SINGLE_UNIT = 2.0 ** -24

#: Added to both norms of :class:`SingleRows`' bound: it then covers the
#: absolute errors of underflow too (each below ``2^-149``, r of them).
_UNDERFLOW = 2.0 ** -60

#: Largest bound on a product's entries that single precision may meet
#: (beyond: the double product).
_SINGLE_RANGE = 2.0 ** 100

#: Share of a check's rows near their bounds from which it is done in
#: double precision instead of recomputing them (a gathered row costs
#: several times its share of the product: the 65,536-pixel zero field,
#: every pixel on its lower bound, took 22 ms of gathers against 7 ms).
_NEAR_SHARE = 1 / 8


@dataclasses.dataclass(frozen=True)
class _Layout:
    """Column indices of a stage-ordered QP: states and inputs per stage."""

    x: np.ndarray        # (stages, r)
    u: np.ndarray        # (stages, q)
    n: int


def _stage_layout(r, q, stages, leading_input):
    """``[u_0 | x_1 u_1 | ... | x_N]`` (tracking, `leading_input`) or
    ``[x u]`` (target, one stage)."""
    width = r + q
    lead = q if leading_input else 0
    base = lead + width * np.arange(stages)
    x = base[:, None] + np.arange(r)
    if leading_input:
        u = np.vstack([np.arange(q)[None, :], base[:-1, None] + r + np.arange(q)])
        n = lead + width * (stages - 1) + r
    else:
        u = base[:, None] + r + np.arange(q)
        n = width * stages
    return _Layout(x=x, u=u, n=int(n))



def _stage_cost(states, inputs, Q, QN, R):
    """``sum_{k<N} x_k' Q x_k + x_N' QN x_N + sum_k u_k' R u_k`` for the
    states ``x_1..x_N`` (N, r) and inputs (N, q), stage by stage (the
    block-diagonal weights, without the dense (N r)^2 and (N q)^2 products);
    the tracking cost without its constant ``x_0' Q x_0``."""
    return (np.sum((states[:-1] @ Q) * states[:-1])
            + states[-1] @ QN @ states[-1] + np.sum((inputs @ R) * inputs))


@dataclasses.dataclass
class RowThreads:
    """The BLAS threads of a step's products with every pixel row.

    A step runs on ``blas_threads`` threads (one by default: its products
    are small, and BLAS threads only add hand-off cost).  A product with
    every pixel row whose operands hold at least :data:`_THREADED_PRODUCT`
    entries is not small: it reads all of ``C`` (107 MB at 65,536 pixels
    and r = 205: ``X C'`` for the N = 10 stages 12.0 ms on one thread, 6.8 ms
    on two; ``C x`` 3.2 and 2.0 ms), so it runs on the threads the caller had
    (`threads`, set by the controller on entering its limit; None: as the
    step's).  Measured on two cores (``bench_mpc_stress.py``, medians,
    with the rest of that session's changes): from a hot start 65,536
    pixels 66 -> 44-47 ms, 25,600 pixels 26-28 -> 18-22 ms, from the zero
    field 26 -> 17.5-19 and 7.7 -> 4.7-5.3 ms; the N-stage products alone on
    two threads took the 65,536-pixel hot start from 66 to 56 ms, and beside
    a busy process from 102 to 79 ms.  The whole step
    on two threads was no faster at 65,536 pixels (69 ms) and twice as
    slow at 10,000 (46 against 21 ms).  One instance is shared by a
    controller's QPs.
    """

    threads: int | None = None


def _all_rows_product(left, right, threads=None):
    """``left @ right`` for a product that reads every pixel row (``X C'``,
    ``W C``, ``C x``): on `threads` BLAS threads when its operands hold at
    least :data:`_THREADED_PRODUCT` entries (:class:`RowThreads`)."""
    if threads is not None and left.size + right.size >= _THREADED_PRODUCT:
        with limited_blas(threads):
            return left @ right
    return left @ right


def _row_blocks(count, row_bytes):
    """Slices of ``range(count)`` for gathering `count` table rows of
    `row_bytes` each in blocks of at most :data:`_GATHER_BYTES`.

    A gather copies every row it reads; in blocks the copy stays in the
    core's cache for the product that follows, and the allocator reuses
    one small buffer.  At 65,536 pixels the 40,000 rows of a hot step's
    changed saturated set took 10 ms gathered at once (132 ms once, a
    fresh 6.6 MB per stage faulted in) and 5.5 ms in blocks.
    """
    step = max(1, _GATHER_BYTES // max(1, row_bytes))
    return [slice(start, min(start + step, count))
            for start in range(0, count, step)]


class SingleRows:
    """``C'`` (r, p) in single precision, for the products with every
    pixel row of a large image (of `C`, p x r), with a bound on each
    product's error.

    Rounding ``C`` and the states ``x_k`` to single precision and summing
    the ``r`` products in it in any order (BLAS' blocking and FMA
    included) leaves ``C_i x_k`` within ``gamma_{r+4} |C_i| . |x_k|`` of
    its exact value (``gamma_n = n u / (1 - n u)``, ``u = 2^-24``; the
    four extra terms: the two roundings of the operands, that of the
    bound's own evaluation, slack), and by Cauchy-Schwarz within
    ``gamma_{r+4} ||C_i|| ||x_k||`` (:class:`SingleError`).  At 65,536
    pixels and r = 205 the product for N = 10 stages takes 3.5 ms on two
    threads against 7.4 ms in double precision; its bound is 1.5e-4 for
    the median row of a hot start, the error itself about 4e-6, and about
    200 of its 1.3 million rows lie within the bound of a decision
    (:func:`_checked_stage_excess` recomputes those).
    """

    def __init__(self, C):
        r = C.shape[1]
        self.rows = np.ascontiguousarray(C.T, dtype=np.float32)
        self.norms = np.sqrt(np.einsum("ij,ij->i", C, C)) + _UNDERFLOW
        terms = r + 4
        self.gamma = terms * _SINGLE_UNIT / (1.0 - terms * _SINGLE_UNIT)
        self.largest = float(self.norms.max(initial=0.0))
        # The last prefetch: (states, outputs, error), or None.
        self._prefetched = None

    @classmethod
    def of(cls, C):
        """The single rows of a large `C`, or None (small: the double
        product is fast; or beyond single precision's range)."""
        if C.size < _SINGLE_PRODUCT:
            return None
        rows = cls(C)
        return rows if rows.largest < _SINGLE_RANGE else None

    def outputs(self, states, threads=None):
        """``(outputs, error)`` of the states (N, r): ``x_k' C'`` in single
        precision (N, p, float32) and its :class:`SingleError`; None when a
        bound would leave single precision's range (then: the double
        product).

        States equal to consecutive rows of the last :meth:`prefetch`'s
        are not multiplied again: their rows of its product are returned
        (read-only), with their own bounds."""
        if self._prefetched is not None:
            remembered, outputs, error = self._prefetched
            count = states.shape[0]
            for start in range(remembered.shape[0] - count + 1):
                if np.array_equal(remembered[start:start + count], states):
                    rows = slice(start, start + count)
                    return outputs[rows], SingleError(error.stage[rows],
                                                      error.pixel)
        return self._product(states, threads)

    def prefetch(self, states, threads=None):
        """Multiply the `states` (M, r) now, for the :meth:`outputs` of
        some of their rows that follow (until the next prefetch).

        A step's products of a few states each (the controller's initial
        outputs and free first-stage outputs, the pinning test's box
        centres) are then one: a product with more states costs about the
        same as with fewer at these sizes (single-precision ``X C'`` at
        65,536 x 205 with 12 states as long as with 10; a separate
        one-state product 1.2-1.75 ms).  A bound beyond single precision's
        range prefetches nothing."""
        pair = self._product(states, threads)
        if pair is None:
            self._prefetched = None
            return
        outputs, error = pair
        outputs.flags.writeable = False
        self._prefetched = (np.array(states, dtype=float), outputs, error)

    def _product(self, states, threads):
        """:meth:`outputs` formed (None: out of single range)."""
        scale = np.sqrt(np.einsum("ij,ij->i", states, states))
        if not (np.isfinite(scale).all()
                and scale.max(initial=0.0) * self.largest < _SINGLE_RANGE):
            return None
        single = _all_rows_product(states.astype(np.float32), self.rows,
                                   threads)
        return single, SingleError(self.gamma * (scale + _UNDERFLOW),
                                   self.norms)


@dataclasses.dataclass(frozen=True)
class SingleError:
    """The bound ``stage[k] * pixel[i]`` on the error of output ``(k, i)``
    of a :class:`SingleRows` product, kept as its two factors (an (N, p)
    table costs a pass over the rows; most uses need a few entries or a
    stage's largest)."""

    stage: np.ndarray        # (N,) gamma (||x_k|| + eta)
    pixel: np.ndarray        # (p,) ||C_i|| + eta

    def table(self):
        """Every entry's bound, (N, p)."""
        return np.multiply.outer(self.stage, self.pixel)

    def at(self, stage, pixel):
        """The bounds of the entries (stage, pixel)."""
        return self.stage[stage] * self.pixel[pixel]

    def stage_largest(self):
        """The largest bound of each stage, (N,)."""
        return self.stage * self.pixel.max(initial=0.0)


def _gathered_outputs(C, stage, pixel, states):
    """``C_i x_k`` of the rows at (stage, pixel), stage-major (a mask's
    order: each stage's are a slice), by gathers of `C`'s rows in blocks
    (:func:`_row_blocks`)."""
    values = np.empty(stage.size)
    bounds = np.searchsorted(stage, np.arange(states.shape[0] + 1))
    for k in np.flatnonzero(np.diff(bounds)):
        for part in _row_blocks(bounds[k + 1] - bounds[k],
                                C.shape[1] * C.itemsize):
            at = slice(bounds[k] + part.start, bounds[k] + part.stop)
            values[at] = C[pixel[at]] @ states[k]
    return values


def _row_excess(C, stage, column, states, y_low, y_high):
    """The exact excess ``s C_i x_k - b_i`` of the rows (stage, column) of
    an (N, 2 p) table (:func:`_stage_excess`'s layout), stage-major, by
    gathered rows of `C` (:func:`_gathered_outputs`)."""
    p = C.shape[0]
    pixel = column % p
    outputs = _gathered_outputs(C, stage, pixel, states)
    return np.where(column < p, outputs - y_high[pixel],
                    y_low[pixel] - outputs)


def _checked_stage_excess(states, C, single, y_low, y_high, band,
                          threads=None, C_rows=None):
    """:func:`_stage_excess` by the `single` rows' product (C's rows in
    single precision, :class:`SingleRows`), every output within its error
    bound and `band` of a bound recomputed exactly from `C` (gathered):
    returns ``(outputs, excess, error)``, `error` the
    :class:`SingleError` of the rest (None: every row exact, by the
    double product with `C_rows` (``C'`` contiguous, default ``C.T``),
    when a bound leaves single precision's range or more than
    :data:`_NEAR_SHARE` of the outputs lie near their bounds).

    Any comparison of an excess with a threshold in ``[-band, band]`` is
    then that of the exact excess: a row left in single precision is
    farther than its error from every such threshold.  The rows near
    their bounds are found by each stage's largest bound, then by their
    own (two passes over the rows, not an (N, p) table of bounds).
    """
    pair = single.outputs(states, threads)
    C_rows = C.T if C_rows is None else C_rows
    if pair is None:
        return (*_stage_excess(states, C_rows, y_low, y_high, threads), None)
    outputs, error = pair
    N, p = outputs.shape
    excess = np.empty((N, 2 * p))
    outputs = outputs.astype(np.float64)
    np.subtract(outputs, y_high, out=excess[:, :p])
    np.subtract(y_low, outputs, out=excess[:, p:])
    # Stage by stage through one reused row (a fresh (N, 2 p) temporary
    # faults in its pages every time: 6.0 against 1.1 ms at 65,536 pixels).
    # (inf - inf is nan for an infinite bound on both sides: never near.)
    coarse = error.stage_largest() + band
    magnitude = np.empty(2 * p)
    near = [np.flatnonzero(np.abs(excess[k], out=magnitude) <= coarse[k])
            for k in range(N)]
    counts = [part.size for part in near]
    if sum(counts) > _NEAR_SHARE * excess.size:
        return (*_stage_excess(states, C_rows, y_low, y_high, threads), None)
    stage = np.repeat(np.arange(N), counts)
    column = np.concatenate(near)
    pixel = column % p
    near = np.abs(excess[stage, column]) <= error.at(stage, pixel) + band
    # (Each output once, whichever side is near: sorted, stage-major.)
    flat = np.unique(stage[near] * p + pixel[near])
    stage, pixel = np.divmod(flat, p)
    exact = _gathered_outputs(C, stage, pixel, states)
    outputs[stage, pixel] = exact
    excess[stage, pixel] = exact - y_high[pixel]
    excess[stage, p + pixel] = y_low[pixel] - exact
    return outputs, excess, error


def _largest_excess(excess, error, states, C, y_low, y_high, rows=None):
    """The exact ``max(0, excess)`` over every row (or the mask `rows`) of
    a check by :func:`_checked_stage_excess` (`error` its
    :class:`SingleError`; None: exact already) of the `states`.

    Only the rows that may be the largest are recomputed from `C`: those
    within their stages' largest bound and the largest row's of the
    largest value, then within their own bounds of it.  A row at or below
    0 is so exactly (near its bound, it was recomputed; else it is farther
    from it than its error)."""
    largest = float(np.max(excess, where=True if rows is None else rows,
                           initial=0.0))
    if error is None or largest <= 0.0:
        return max(largest, 0.0)
    widest = error.stage_largest()
    candidate = excess >= (largest - widest.max() - widest)[:, None]
    if rows is not None:
        candidate &= rows
    stage, column = _mask_rows(candidate)
    return max(_exact_largest(stage, column, excess[stage, column], error,
                              states, C, y_low, y_high), 0.0)


def _exact_largest(stage, column, values, error, states, C, y_low, y_high):
    """The exact largest excess of the rows (stage, column) of an (N, 2 p)
    table whose single-precision `values` are within `error` (a
    :class:`SingleError`) of it, every row that may be the largest among
    them (within its bound of the largest lower bound) recomputed from
    `C`; -inf for no rows."""
    if not stage.size:
        return -np.inf
    bound = error.at(stage, column % C.shape[0])
    keep = values + bound >= float(np.max(values - bound))
    return float(_row_excess(C, stage[keep], column[keep], states, y_low,
                             y_high).max())


def _largest_masked_excess(outputs, error, mask, states, C, y_low, y_high):
    """The exact largest excess over the rows of `mask` (N, 2 p) of the
    outputs (N, p) of the `states` (single precision within `error`, a
    :class:`SingleError`; None: exact), -inf for none.

    Stage by stage through one reused row, with no (N, 2 p) table of the
    excess (:func:`_largest_excess` reads a check's): the largest over the
    mask, then the rows within the stages' bounds of it, then
    :func:`_exact_largest`.  At 65,536 pixels the table and its pass took
    about 2.7 ms a step beyond the product."""
    N, p = outputs.shape
    value = np.empty(p)

    def excess(k, side):
        if side == 0:
            np.subtract(outputs[k], y_high, out=value)
            return value, mask[k, :p]
        np.subtract(y_low, outputs[k], out=value)
        return value, mask[k, p:]

    maxima = np.full((N, 2), -np.inf)
    with np.errstate(invalid="ignore"):      # inf - inf: no bound
        for k in range(N):
            for side in range(2):
                values, rows = excess(k, side)
                maxima[k, side] = np.max(values, where=rows, initial=-np.inf)
    largest = float(maxima.max(initial=-np.inf))
    if error is None or largest == -np.inf:
        return largest
    widest = error.stage_largest()
    threshold = largest - widest.max() - widest
    stage, column, values = [], [], []
    with np.errstate(invalid="ignore"):
        for k, side in zip(*np.nonzero(maxima >= threshold[:, None])):
            row, rows = excess(k, side)
            index = np.flatnonzero(rows & (row >= threshold[k]))
            stage.append(np.full(index.size, k))
            column.append(index + side * p)
            values.append(row[index])
    return _exact_largest(np.concatenate(stage), np.concatenate(column),
                          np.concatenate(values), error, states, C, y_low,
                          y_high)


def _any_above(values, bound, limit, exact):
    """Whether any of `values` exceeds `limit`, exactly: each value is
    within `bound` of its exact one (None: exact already), and
    ``exact(index)`` gives the exact values of the entries `index` -- asked
    only for the entries the bounds leave undecided."""
    if bound is None:
        return bool((values > limit).any())
    if (values - bound > limit).any():
        return True
    near = np.flatnonzero(values + bound > limit)
    return bool(near.size) and bool((exact(near) > limit).any())


def _stage_excess(states, C_rows, y_low, y_high, threads=None):
    """Outputs ``C x_k`` as rows (N, p) and the excess of every bound row,
    (N, 2 p): ``[C x_k - y_high | y_low - C x_k]`` per stage.

    One ``N x r`` by ``r x p`` product (`C_rows` is ``C'``, contiguous;
    on `threads` when large, :func:`_all_rows_product`); stage-major, so the
    per-stage maxima and a carried working set read contiguous rows.
    """
    outputs = _all_rows_product(states, C_rows, threads)
    p = outputs.shape[1]
    excess = np.empty((states.shape[0], 2 * p))
    np.subtract(outputs, y_high, out=excess[:, :p])
    np.subtract(y_low, outputs, out=excess[:, p:])
    return outputs, excess


def _mask_rows(mask):
    """``(stage, column)`` of the set entries of an (N, 2 p) row mask, as
    ``np.nonzero`` gives them: by a flat nonzero (on these 2-D masks a
    tenth of ``np.nonzero``'s time: 0.07 against 0.68 ms at 25,600
    pixels)."""
    return np.divmod(np.flatnonzero(mask), mask.shape[1])


def _signed_row_sums(mask, C, threads=None, C_rows=None):
    """``sum s_i C_i`` over the set rows of each stage of an (N, 2 p) row
    mask (``s = +1`` on the upper side, ``-1`` on the lower), (N, r): one
    product with every pixel row (on `threads` when large,
    :func:`_all_rows_product`).

    With `C_rows` (``C'`` contiguous) it is ``C' W'``: OpenBLAS's product
    with the N stages' rows on the left ran slower (at 65,536 pixels and
    r = 205 on two threads 10.3 against 8.4 ms; at 10,000 pixels 0.59
    against 0.33 ms)."""
    p = C.shape[0]
    signs = mask[:, :p].astype(float) - mask[:, p:]
    if C_rows is None:
        return _all_rows_product(signs, C, threads)
    return np.ascontiguousarray(_all_rows_product(C_rows, signs.T, threads).T)


def _wrong_side(excess, saturated, finite, tol):
    """The rows of the dual method on the wrong side of their bound: a
    saturated one back inside it (excess below ``-tol``), another beyond
    it (above ``tol``); rows with an infinite bound never.  Elementwise
    on masks of any shape (not ``np.where`` on them: twice as long at
    65,536 pixels)."""
    wrong = saturated & (excess < -tol)
    wrong |= ~saturated & (excess > tol)
    wrong &= finite
    return wrong


def _masked_total(mask, values):
    """``sum values[i]`` over the set entries of an (N, 2 p) row mask, for
    `values` of a row each (2 p,), finite (0 where the mask is never set,
    an infinite bound): a dot per stage (gathering the entries took 14
    times as long at 65,536 pixels, 6.2 against 0.43 ms)."""
    return sum(float(np.dot(row, values)) for row in mask)


def _stage_counts(mask):
    """The set entries of each stage (row) of an (N, 2 p) row mask, (N,):
    a count per row (``np.count_nonzero(mask, axis=1)`` takes ten times as
    long: 0.37 against 0.034 ms at 65,536 pixels)."""
    return np.array([np.count_nonzero(row) for row in mask], dtype=np.intp)


def _most_violated_rows(violation, p, count, tol, per_side=True):
    """The (up to) `count` rows of largest `violation` above `tol` in each
    stage and side (or, not `per_side`, each stage) of an (N, 2 p) table
    (:func:`_stage_excess`'s layout), as ``(stage, column)``, stage by
    stage, the most violated first.

    Only the violated rows are sorted (a few hundred of the 2 N p in a
    cold step at 10,000 pixels): partitioning every row's value cost more
    than computing the values.
    """
    flat = np.flatnonzero(violation > tol)
    return _most_of(flat, violation.ravel()[flat], p, count, per_side)


def _most_of(flat, values, p, count, per_side=True):
    """:func:`_most_violated_rows` of the rows at the flat indices `flat`
    (ascending) of an (N, 2 p) table, whose violations are `values`."""
    group = flat // (p if per_side else 2 * p)     # stage * 2 + side, stage
    order = np.lexsort((-values, group))
    flat, group = flat[order], group[order]
    rank = np.arange(flat.size) - np.searchsorted(group, group)
    return np.divmod(flat[rank < count], 2 * p)


def _block_matrix(blocks, shape):
    """Sparse matrix from ``(row_indices, col_indices, dense_block)`` triples."""
    rows, cols, values = [], [], []
    for row_index, col_index, block in blocks:
        block = np.asarray(block, dtype=float)
        rr, cc = np.meshgrid(row_index, col_index, indexing="ij")
        keep = block != 0
        rows.append(rr[keep])
        cols.append(cc[keep])
        values.append(block[keep])
    return sp.csc_array((np.concatenate(values),
                         (np.concatenate(rows), np.concatenate(cols))),
                        shape=shape)


def _weight(value, size, name, positive):
    """A scalar, vector (diagonal) or matrix weight as a dense (size, size)."""
    array = np.asarray(value, dtype=float) if not isinstance(value, bool) else None
    if array is None or not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be a finite scalar, vector or matrix, "
                         f"got {value!r}")
    if array.ndim == 0:
        array = float(array) * np.eye(size)
    elif array.ndim == 1 and array.shape == (size,):
        array = np.diag(array)
    elif array.shape != (size, size):
        raise ValueError(f"{name} must be a scalar, a ({size},) vector or a "
                         f"({size}, {size}) matrix, got shape {array.shape}")
    if not np.allclose(array, array.T, rtol=0, atol=1e-12 * max(1.0, np.abs(array).max())):
        raise ValueError(f"{name} must be symmetric")
    smallest = np.linalg.eigvalsh(array).min()
    if positive and smallest <= 0:
        raise ValueError(f"{name} must be positive definite, smallest "
                         f"eigenvalue {smallest:.3g}")
    if not positive and smallest < -1e-12 * max(1.0, np.abs(array).max()):
        raise ValueError(f"{name} must be positive semidefinite, smallest "
                         f"eigenvalue {smallest:.3g}")
    return 0.5 * (array + array.T)


def _step_bytes(r, q, p, horizon, prediction):
    """Rough peak bytes of one tracking step (QP data and factors, the
    all-rows products, the condensed matrices of the prediction).

    PIQP's multistage factor holds about four (r + q)^2 blocks per stage,
    the working set at most 3 r rows of r per stage (2 r carried, 50 %
    headroom); a step evaluates every row a few times ((N, 2 p) arrays);
    the prediction (`prediction`: N q within its limit) keeps the dense
    condensed Hessian, Gamma, Phi and the stage weights.
    """
    N, width = horizon, r + q
    total = 4 * N * width ** 2 + 3 * N * r * r + 8 * N * 2 * p
    if prediction:
        total += 3 * (N * q) ** 2 + 3 * (N * r) * (N * q) + (N * r) ** 2
    return 8 * total


def _check_horizon(r, q, p, horizon, prediction):
    """Refuse a horizon whose step would not fit in half the machine's memory."""
    try:
        memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):     # not POSIX: no check
        return
    needed = _step_bytes(r, q, p, horizon, prediction)
    if needed > memory / 2:
        raise ValueError(
            f"horizon={horizon} needs about {needed / 2**30:.1f} GiB per MPC "
            f"step ({r} states, {q} inputs, {p} outputs), more than half of "
            f"this machine's {memory / 2**30:.1f} GiB; use a shorter horizon")
