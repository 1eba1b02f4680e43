"""The linear system of one implicit step and its solvers.

    A = M - h ∂f/∂v - h² ∂f/∂p          (thesis 5.14, model.md §4)

stored as a 3x3-block sparse (BSR) matrix: one block per bubble and two per spring.
The block layout depends only on the spring pairs, so the sorting that builds it is
done once per contact set and reused while the contacts stay the same.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..parallel import in_parts, pool as _pool, threads as _threads


try:                               # scipy's private kernel (row_split); a later scipy may move it
    from scipy.sparse._sparsetools import bsr_matvec as _bsr_matvec
except ImportError:
    _bsr_matvec = None

THREADED_MIN_BUBBLES = 5_000      # from this size CG's products run in several threads (10k at rest: 37 -> 33 ms a step)
BANDED_CG_MIN_BUBBLES = 50_000    # ... and its vector updates too (banded_jacobi_cg; slower at 10k)


class BlockAssembler:
    """Builds the BSR matrix from diagonal blocks (n, 3, 3) and spring blocks (m, 3, 3)."""

    def __init__(self):
        self._pairs = None
        self._layout = None
        self._bands = {}
        self._seen = None
        self.layouts = 0          # how often the block layout had to be sorted anew

    def _ensure_layout(self, n: int, i: np.ndarray, j: np.ndarray):
        # spring_sums and assemble ask for the same pairs each step, and the contact finder
        # hands back the same arrays while its springs are unchanged: check identity first
        if self._seen is not None and self._seen[0] is i and self._seen[1] is j and self._pairs[0] == n:
            return self._layout
        if (self._pairs is not None and self._pairs[0] == n and np.array_equal(self._pairs[1], i)
                and np.array_equal(self._pairs[2], j)):
            self._seen = (i, j)
            return self._layout
        m = len(i)
        rows = np.concatenate([np.arange(n), i, j])
        cols = np.concatenate([np.arange(n), j, i])
        order = np.lexsort((cols, rows))
        where = np.empty_like(order)
        where[order] = np.arange(len(order))          # block k of [diag, off, off] goes there
        indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n))])
        data = np.zeros((n + 2 * m, 3, 3))
        A = sp.bsr_matrix((data, cols[order].astype(np.int32), indptr.astype(np.int32)),
                          shape=(3 * n, 3 * n))
        # incidence (n, m): row sums of spring blocks per bubble in one sparse product
        ends = sp.csr_matrix((np.ones(2 * m), (np.concatenate([i, j]), np.tile(np.arange(m), 2))),
                             shape=(n, m))
        self._layout = (where[:n], where[n:n + m], where[n + m:], A, ends)
        self._bands = {}
        self._pairs = (n, i.copy(), j.copy())
        self._seen = (i, j)
        self.layouts += 1
        return self._layout

    def spring_sums(self, n: int, i: np.ndarray, j: np.ndarray, blocks: np.ndarray) -> np.ndarray:
        """Σ over each bubble's springs of their blocks (m, 3, 3) -> (n, 3, 3)."""
        ends = self._ensure_layout(n, i, j)[4]
        flat, out = blocks.reshape(-1, 9), np.empty((n, 9))
        bands = self._bands

        def sums(sl):
            key = (sl.start, sl.stop)
            if key not in bands:                       # row bands of the incidence, kept
                bands[key] = ends[sl]                  # with the layout
            out[sl] = bands[key] @ flat
        in_parts(sums, n)
        return out.reshape(n, 3, 3)

    def assemble(self, n: int, i: np.ndarray, j: np.ndarray, diag: np.ndarray,
                 off: np.ndarray) -> sp.bsr_matrix:
        """The matrix, written into the cached layout (the returned matrix is reused:
        the next call overwrites it)."""
        at_diag, at_ij, at_ji, A, _ = self._ensure_layout(n, i, j)
        # spring blocks are symmetric (K_ij = K_ji, damping weight x I), so (j, i) uses them
        # too. Each 3x3 block is moved as one 72-byte item: half the time of numpy's
        # row-wise fancy assignment (~30 ms a step at 100k bubbles)
        blocks = _as_items(A.data)
        blocks[at_diag] = _as_items(np.ascontiguousarray(diag))
        items = _as_items(np.ascontiguousarray(off))

        def place(sl):
            blocks[at_ij[sl]] = blocks[at_ji[sl]] = items[sl]
        in_parts(place, len(items))
        return A


def _as_items(blocks: np.ndarray) -> np.ndarray:
    """A view of contiguous (k, 3, 3) float64 blocks as k opaque 72-byte items."""
    return blocks.reshape(len(blocks), 9).view(np.dtype((np.void, 72))).ravel()


def row_split(A: sp.bsr_matrix, parts: int):
    """A LinearOperator for A whose products run in ``parts`` threads, one band of block
    rows each (scipy's sparse kernels release the GIL; memory bound: 11 -> ~6 ms a product
    on 2 cores for the 100k bench foam's matrix, when no BLAS threads spin beside it)."""
    return _banded_operator(*_bands(A, parts), A.shape)


def _banded_operator(bands, slices, shape):
    pool = _pool(len(bands))
    out = np.empty(shape[0])

    def matvec(x):
        return _banded_product(bands, slices, np.ravel(x), pool, out).copy()
    return spla.LinearOperator(shape, matvec=matvec, dtype=float)


def _bands(A: sp.bsr_matrix, parts: int):
    """A's block rows in ``parts`` bands: (bands, their row slices)."""
    nb = A.shape[0] // 3
    cuts = [nb * k // parts for k in range(parts + 1)]
    bands = [sp.bsr_matrix((A.data[A.indptr[a]:A.indptr[b]], A.indices[A.indptr[a]:A.indptr[b]],
                            A.indptr[a:b + 1] - A.indptr[a]), shape=(3 * (b - a), A.shape[1]))
             for a, b in zip(cuts, cuts[1:])]
    return bands, [slice(3 * a, 3 * b) for a, b in zip(cuts, cuts[1:])]


def _banded_product(bands, slices, x, pool, out=None):
    """out = A x, one band per thread."""
    out = np.empty(slices[-1].stop) if out is None else out
    futures = [pool.submit(_band_product, band, x, out[sl]) for band, sl in zip(bands[1:], slices[1:])]
    _band_product(bands[0], x, out[slices[0]])
    for f in futures:
        f.result()
    return out


def _band_product(band: sp.bsr_matrix, x: np.ndarray, into: np.ndarray) -> None:
    """into = band @ x, written in place: scipy's kernel accumulates into a given array,
    and a fresh 2.4 MB result each product (100k bubbles) cost more in page faults than
    a tenth of the product itself. Falls back to the public product."""
    if _bsr_matvec is None:
        into[:] = band @ x
        return
    into[:] = 0.0
    rows, cols = band.shape
    _bsr_matvec(rows // 3, cols // 3, 3, 3, band.indptr, band.indices, band.data.ravel(), x, into)


@dataclass
class SolveInfo:
    iterations: int
    residual: float          # ||b - A x|| / ||b|| (for CG, its recurrence's residual)
    converged: bool


def preconditioner(kind: str, diag_blocks: np.ndarray):
    """Jacobi (1/diagonal) or block-Jacobi (inverse 3x3 blocks): a function r -> M⁻¹ r
    writing into a given array, or None."""
    if kind == "none":
        return None
    if kind == "jacobi":
        inv = _jacobi_inverse(diag_blocks)
        return lambda r, out: np.multiply(inv, r, out=out)
    if kind == "block-jacobi":
        inv_blocks = np.linalg.inv(diag_blocks)

        def apply(r, out):
            out[:] = np.einsum("bij,bj->bi", inv_blocks, r.reshape(-1, 3)).ravel()
            return out
        return apply
    raise ValueError(f"unknown preconditioner {kind!r}")


class PastSolutions:
    """Where CG starts: at ``base`` (the last velocities) moved within the span V of the
    last KEEP changes of the solution, by the Galerkin fit (Vᵀ A V) c = Vᵀ (b - A base):
    the start in base + span V nearest the answer in A's norm (projection onto previous
    solutions, Fischer 1998). It can never start further from the answer than base does,
    and where velocities change smoothly from step to step, as in a settling foam, it
    starts near it: 1000 bubbles at rest, 32 -> 5-12 iterations, for KEEP more products.
    Where it misses (MISS), it rests for REST steps. The stopping test is unchanged:
    ||r|| <= rtol ||b||.
    """

    KEEP = 2
    MISS = 0.9        # a start that leaves this share of base's residual or more is a miss,
    REST = 4          # ... after which this many steps start from base, saving KEEP products

    def __init__(self):
        self.changes: list[np.ndarray] = []
        self.resting = 0          # steps left that start from base (after a miss)

    def start(self, matvec, b: np.ndarray, base: np.ndarray):
        """(x0, b - A x0)."""
        r = b - matvec(base)
        if self.resting > 0:
            self.resting -= 1
            return base, r
        V = [c for c in self.changes if len(c) == len(b)]
        if not V:
            return base, r
        AV = [matvec(c) for c in V]
        G = np.array([[_dot_product(u, w) for w in AV] for u in V])
        g = np.array([_dot_product(u, r) for u in V])
        scale = np.sqrt(np.clip(np.diag(G), 0.0, None))
        use = scale > 0.0
        if not use.any() or not np.all(np.isfinite(G)) or not np.all(np.isfinite(g)):
            return base, r
        s = scale[use]
        Gs = G[np.ix_(use, use)] / np.outer(s, s)          # unit diagonal: dependence shows
        lam, Q = np.linalg.eigh(Gs)
        keep = lam > 1e-10 * lam.max()
        c = (Q[:, keep] @ ((Q[:, keep].T @ (g[use] / s)) / lam[keep])) / s
        x0, r0 = base.copy(), r.copy()
        for ck, k in zip(c, np.flatnonzero(use)):
            x0 += ck * V[k]
            r0 -= ck * AV[k]
        # where velocities jump (walls decided again in a large foam, a foam still moving
        # fast) the past does not help: stop paying its products for a while
        if _dot_product(r0, r0) >= self.MISS ** 2 * _dot_product(r, r):
            self.resting = self.REST
        return x0, r0

    def record(self, change: np.ndarray) -> None:
        self.changes.append(change)
        del self.changes[:max(len(self.changes) - self.KEEP, 0)]


def _jacobi_inverse(diag_blocks: np.ndarray) -> np.ndarray:
    """1 / the diagonal of A, (3n,), from its diagonal blocks (n, 3, 3)."""
    return 1.0 / np.einsum("bii->bi", diag_blocks).ravel()


def conjugate_gradients(matvec, b: np.ndarray, x0: np.ndarray, rtol: float, max_iter: int,
                        precondition=None, r0: np.ndarray | None = None):
    """Preconditioned conjugate gradients for a symmetric positive definite A, stopping at
    ||r|| <= rtol ||b|| as scipy's cg does. Returns (x, iterations, ||r|| / ||b||, converged).
    ``r0``: b - A x0 where the caller has it already.

    Written out rather than scipy.sparse.linalg.cg so that the residual it ends with is
    known: checking it with one more product cost 2% of a 100k-bubble step.
    """
    # dot products and updates by numpy's own loops, not BLAS: OpenBLAS's threads keep
    # spinning after each call and took the second core from the threaded products
    dot = _dot_product
    x = np.array(x0, dtype=float).ravel()
    r = b - matvec(x) if r0 is None else np.array(r0, dtype=float).ravel()
    bnorm = float(np.sqrt(dot(b, b)))
    if precondition is None:
        z = r
    else:
        z = np.empty_like(r)
        precondition(r, z)
    p = z.copy()
    scaled = np.empty_like(r)
    rz = dot(r, z)
    for it in range(max_iter + 1):
        rnorm = float(np.sqrt(dot(r, r)))
        if rnorm <= rtol * bnorm:
            return x, it, rnorm / bnorm if bnorm > 0 else 0.0, True
        if it == max_iter:
            break
        q = matvec(p)
        pq = dot(p, q)
        if not pq > 0.0:                      # not positive definite, or NaN
            break
        alpha = rz / pq
        x += np.multiply(p, alpha, out=scaled)      # x += alpha p
        r -= np.multiply(q, alpha, out=scaled)      # r -= alpha q
        if precondition is not None:
            precondition(r, z)
        rz_new = dot(r, z)
        p *= rz_new / rz                      # p = z + beta p
        p += z
        rz = rz_new
    return x, it, rnorm / bnorm if bnorm > 0 else 0.0, False


def banded_jacobi_cg(bands, slices, inv: np.ndarray, b: np.ndarray, x0: np.ndarray,
                     r0: np.ndarray | None, rtol: float, max_iter: int):
    """conjugate_gradients with the Jacobi preconditioner ``inv`` (1 / diagonal), each
    thread owning one band of rows: its part of the product, of every vector update and
    of every dot product (numpy's and scipy's loops release the GIL). Three rounds a
    step, as the step's scalars need every band's part; the same iterates as
    conjugate_gradients up to the order of the sums. 100k bench foam: a solve 305 -> 285
    ms; at 10k the hand-offs cost more than the halved updates save (26 -> 32 ms)."""
    pool = _pool(len(bands))
    x = np.array(x0, dtype=float).ravel()
    r = b - _banded_product(bands, slices, x, pool) if r0 is None else np.array(r0, dtype=float).ravel()
    z = inv * r
    p = z.copy()
    q = np.empty_like(r)
    scratch = [np.empty(s.stop - s.start) for s in slices]
    bnorm = float(np.sqrt(_dot_product(b, b)))
    rz, rr = _dot_product(r, z), _dot_product(r, r)

    def product(k):
        sl = slices[k]
        _band_product(bands[k], p, q[sl])
        return _dot_product(p[sl], q[sl])

    def update(k, alpha):
        sl, tmp = slices[k], scratch[k]
        x[sl] += np.multiply(p[sl], alpha, out=tmp)
        r[sl] -= np.multiply(q[sl], alpha, out=tmp)
        np.multiply(inv[sl], r[sl], out=z[sl])
        return _dot_product(r[sl], z[sl]), _dot_product(r[sl], r[sl])

    def direction(k, beta):
        sl = slices[k]
        p[sl] *= beta
        p[sl] += z[sl]

    def each(fn, *args):
        futures = [pool.submit(fn, k, *args) for k in range(1, len(bands))]
        return [fn(0, *args)] + [f.result() for f in futures]

    for it in range(max_iter + 1):
        rnorm = float(np.sqrt(rr))
        if rnorm <= rtol * bnorm:
            return x, it, rnorm / bnorm if bnorm > 0 else 0.0, True
        if it == max_iter:
            break
        if it > 0:
            each(direction, beta)
        pq = sum(each(product))
        if not pq > 0.0:                      # not positive definite, or NaN
            break
        parts = each(update, rz / pq)
        rz_new, rr = sum(s[0] for s in parts), sum(s[1] for s in parts)
        beta, rz = rz_new / rz, rz_new
    return x, it, rnorm / bnorm if bnorm > 0 else 0.0, False


def _dot_product(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.einsum("i,i->", a, b))


def solve(A: sp.spmatrix, b: np.ndarray, x0: np.ndarray, method: str, rtol: float,
          max_iter: int, precond: str, diag_blocks: np.ndarray,
          past: PastSolutions | None = None):
    """Solve A x = b; returns x and SolveInfo (never raises on non-convergence). CG's
    residual is its own recurrence's; a direct solve's is computed, and judged. With
    ``past``, CG starts from x0 and the past solutions' changes, and records this one's."""
    if method == "direct":
        x = spla.spsolve(A.tocsc(), b)
        bnorm = float(np.linalg.norm(b))
        residual = float(np.linalg.norm(b - A @ x)) / bnorm if bnorm > 0 else 0.0
        converged = bool(np.all(np.isfinite(x))) and residual < 1e-6
        return x, SolveInfo(0, residual, converged)
    op = A
    threads = _threads()
    threaded = threads > 1 and A.shape[0] >= 3 * THREADED_MIN_BUBBLES and sp.isspmatrix_bsr(A)
    if threaded:
        bands, slices = _bands(A, threads)
        op = _banded_operator(bands, slices, A.shape)
    start, r0 = (x0, None) if past is None else past.start(lambda v: op @ v, b, x0)
    if threaded and precond == "jacobi" and A.shape[0] >= 3 * BANDED_CG_MIN_BUBBLES:
        x, iterations, residual, converged = banded_jacobi_cg(
            bands, slices, _jacobi_inverse(diag_blocks), b, start, r0, rtol, max_iter)
    else:
        x, iterations, residual, converged = conjugate_gradients(
            lambda v: op @ v, b, start, rtol, max_iter, preconditioner(precond, diag_blocks), r0)
    converged = converged and bool(np.all(np.isfinite(x)))
    if past is not None and converged:
        past.record(x - x0)
    return x, SolveInfo(iterations, residual, converged)
