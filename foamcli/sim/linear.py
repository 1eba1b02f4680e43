"""Solving one implicit step's system A x = b (model.md §4): conjugate gradients, as the
thesis did with ViennaCL, or a direct sparse LU solve for comparison.

The solver is chosen once (linear_solver), as scipy's solve_ivp picks its method: a CG
solver knows its tolerance, iteration limit and preconditioner. The implicit system
(a BSR matrix of 3 x 3 blocks, with its symmetric form) with the scene default Jacobi
preconditioner is solved by one compiled loop over the symmetric form (blockcg.py) up to
BANDED_CG_MIN_BUBBLES; every other case by _conjugate_gradients over a set of vectors
that knows how to form its products and updates: all rows at once (_Vectors, the
symmetric form's compiled products where there is one), or each thread one band of rows
with scipy's products (_BandedVectors, for the largest foams).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..parallel import pool as _pool, threads as _threads
from .blockcg import SymmetricBlocks, jacobi_cg, product

try:                               # scipy's private kernel (_band_product); a later scipy may move it
    from scipy.sparse._sparsetools import bsr_matvec as _bsr_matvec
except ImportError:
    _bsr_matvec = None

# from this size CG runs in numpy with scipy's products, each thread one band of rows
# (_BandedVectors): the compiled product gains nothing from a second thread there (at
# 100,000 bubbles 14-15 ms on one or two, scipy's banded 10.8 ms)
BANDED_CG_MIN_BUBBLES = 50_000

DIRECT_RESIDUAL = 1e-6            # a direct solve leaving a larger relative residual failed


@dataclass
class SolveInfo:
    iterations: int
    residual: float          # ||b - A x|| / ||b|| (for CG, its recurrence's residual)
    converged: bool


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


def _dot_product(a: np.ndarray, b: np.ndarray) -> float:
    # numpy's own loop, not BLAS: OpenBLAS's threads keep spinning after each call and
    # took the second core from the threaded products
    return float(np.einsum("i,i->", a, b))


# -- preconditioners: r -> M⁻¹ r, written into a given array ------------------------------

def _jacobi_inverse(diag_blocks: np.ndarray) -> np.ndarray:
    """1 / the diagonal of A, (3n,), from its diagonal blocks (n, 3, 3)."""
    return 1.0 / np.einsum("bii->bi", diag_blocks).ravel()


def _jacobi(diag_blocks: np.ndarray):
    inv = _jacobi_inverse(diag_blocks)
    return lambda r, out: np.multiply(inv, r, out=out)


def _block_jacobi(diag_blocks: np.ndarray):
    inv_blocks = np.linalg.inv(diag_blocks)

    def apply(r, out):
        out[:] = np.einsum("bij,bj->bi", inv_blocks, r.reshape(-1, 3)).ravel()
        return out
    return apply


PRECONDITIONERS = {"none": None, "jacobi": _jacobi, "block-jacobi": _block_jacobi}


# -- products in bands of rows, one per thread ----------------------------------------------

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
    and a fresh result every product costs its page faults again. Falls back to the
    public product."""
    if _bsr_matvec is None:
        into[:] = band @ x
        return
    into[:] = 0.0
    rows, cols = band.shape
    _bsr_matvec(rows // 3, cols // 3, 3, 3, band.indptr, band.indices, band.data.ravel(), x, into)


# -- conjugate gradients --------------------------------------------------------------------

class _Vectors:
    """CG's vectors x, r, z = M⁻¹ r, p, q = A p over all rows at once."""

    def __init__(self, matvec, precondition, b, x0, r0):
        self.matvec, self.precondition = matvec, precondition
        self.x = np.array(x0, dtype=float).ravel()
        self.r = b - matvec(self.x) if r0 is None else np.array(r0, dtype=float).ravel()
        if precondition is None:
            self.z = self.r
        else:
            self.z = np.empty_like(self.r)
            precondition(self.r, self.z)
        self.p = self.z.copy()
        self.q = None
        self._scaled = np.empty_like(self.r)

    def start(self):
        """(r·z, r·r) of the start."""
        return _dot_product(self.r, self.z), _dot_product(self.r, self.r)

    def product(self) -> float:
        """q = A p; returns p·q."""
        self.q = self.matvec(self.p)
        return _dot_product(self.p, self.q)

    def update(self, alpha: float):
        """x += alpha p, r -= alpha q, z = M⁻¹ r; returns (r·z, r·r)."""
        self.x += np.multiply(self.p, alpha, out=self._scaled)
        self.r -= np.multiply(self.q, alpha, out=self._scaled)
        if self.precondition is not None:
            self.precondition(self.r, self.z)
        return _dot_product(self.r, self.z), _dot_product(self.r, self.r)

    def direction(self, beta: float) -> None:
        """p = z + beta p."""
        self.p *= beta
        self.p += self.z


class _BandedVectors:
    """The same vectors with the Jacobi preconditioner ``inv`` (1 / diagonal), each thread
    owning one band of rows: its part of the product, of every update and of every dot
    product (numpy's and scipy's loops release the GIL). The same iterates as _Vectors up
    to the order of the sums; worth it only where the vectors are large."""

    def __init__(self, bands, slices, inv, b, x0, r0):
        self.bands, self.slices, self.inv = bands, slices, inv
        self.pool = _pool(len(bands))
        self.x = np.array(x0, dtype=float).ravel()
        self.r = (b - _banded_product(bands, slices, self.x, self.pool) if r0 is None
                  else np.array(r0, dtype=float).ravel())
        self.z = inv * self.r
        self.p = self.z.copy()
        self.q = np.empty_like(self.r)
        self._scratch = [np.empty(s.stop - s.start) for s in slices]

    def _each(self, fn, *args):
        futures = [self.pool.submit(fn, k, *args) for k in range(1, len(self.bands))]
        return [fn(0, *args)] + [f.result() for f in futures]

    def start(self):
        return _dot_product(self.r, self.z), _dot_product(self.r, self.r)

    def _product(self, k):
        sl = self.slices[k]
        _band_product(self.bands[k], self.p, self.q[sl])
        return _dot_product(self.p[sl], self.q[sl])

    def product(self) -> float:
        return sum(self._each(self._product))

    def _update(self, k, alpha):
        sl, tmp = self.slices[k], self._scratch[k]
        self.x[sl] += np.multiply(self.p[sl], alpha, out=tmp)
        self.r[sl] -= np.multiply(self.q[sl], alpha, out=tmp)
        np.multiply(self.inv[sl], self.r[sl], out=self.z[sl])
        return _dot_product(self.r[sl], self.z[sl]), _dot_product(self.r[sl], self.r[sl])

    def update(self, alpha: float):
        parts = self._each(self._update, alpha)
        return sum(s[0] for s in parts), sum(s[1] for s in parts)

    def _direction(self, k, beta):
        sl = self.slices[k]
        self.p[sl] *= beta
        self.p[sl] += self.z[sl]

    def direction(self, beta: float) -> None:
        self._each(self._direction, beta)


def _conjugate_gradients(vectors, bnorm: float, rtol: float, max_iter: int):
    """Preconditioned CG for a symmetric positive definite A on ``vectors``, stopping at
    ||r|| <= rtol ||b|| as scipy's cg does: (iterations, ||r|| / ||b||, converged).

    Written out rather than scipy.sparse.linalg.cg so that the residual it ends with is
    known without one more product."""
    rz, rr = vectors.start()
    for it in range(max_iter + 1):
        rnorm = float(np.sqrt(rr))
        if rnorm <= rtol * bnorm:
            return it, rnorm / bnorm if bnorm > 0 else 0.0, True
        if it == max_iter:
            break
        if it > 0:
            vectors.direction(beta)
        pq = vectors.product()
        if not pq > 0.0:                      # not positive definite, or NaN
            break
        rz_new, rr = vectors.update(rz / pq)
        beta, rz = rz_new / rz, rz_new
    return it, rnorm / bnorm if bnorm > 0 else 0.0, False


class ConjugateGradients:
    """CG with a tolerance, an iteration limit and a preconditioner, chosen once."""

    def __init__(self, rtol: float, max_iter: int, preconditioner: str = "jacobi"):
        if preconditioner not in PRECONDITIONERS:
            raise ValueError(f"unknown preconditioner {preconditioner!r}")
        self.rtol, self.max_iter, self.preconditioner = rtol, max_iter, preconditioner
        self._precondition = PRECONDITIONERS[preconditioner]

    def failure(self) -> str:
        return f"CG did not converge in {self.max_iter} iterations"

    def solve(self, A: sp.spmatrix, b: np.ndarray, x0: np.ndarray, diag_blocks: np.ndarray,
              past: PastSolutions | None = None, symmetric: SymmetricBlocks | None = None):
        """x and SolveInfo (never raises on non-convergence); the residual is CG's own
        recurrence's. With ``past``, CG starts from x0 moved by the past solutions'
        changes, and records this one's. ``symmetric``: A's symmetric form (system.py),
        where there is one: its products are compiled (blockcg.py), and with the scene
        default preconditioner the whole loop."""
        blocks = sp.isspmatrix_bsr(A) and A.blocksize == (3, 3)
        threads = _threads()
        banded = blocks and threads > 1 and A.shape[0] >= 3 * BANDED_CG_MIN_BUBBLES
        if banded:                              # the largest foams: in bands of rows
            bands, slices = _bands(A, threads)
            op = _banded_operator(bands, slices, A.shape)
            matvec = lambda v: op @ v           # noqa: E731
        else:
            matvec = (lambda v: product(symmetric, v)) if symmetric is not None else (lambda v: A @ v)
        start, r0 = (x0, None) if past is None else past.start(matvec, b, x0)
        if symmetric is not None and self.preconditioner == "jacobi" and not banded:
            x, iterations, residual, converged = jacobi_cg(symmetric, b, start, r0,
                                                           _jacobi_inverse(diag_blocks),
                                                           self.rtol, self.max_iter)
        else:
            if banded and self.preconditioner == "jacobi":
                vectors = _BandedVectors(bands, slices, _jacobi_inverse(diag_blocks), b, start, r0)
            else:
                precondition = self._precondition and self._precondition(diag_blocks)
                vectors = _Vectors(matvec, precondition, b, start, r0)
            bnorm = float(np.sqrt(_dot_product(b, b)))
            iterations, residual, converged = _conjugate_gradients(vectors, bnorm, self.rtol,
                                                                   self.max_iter)
            x = vectors.x
        converged = converged and bool(np.all(np.isfinite(x)))
        if past is not None and converged:
            past.record(x - x0)
        return x, SolveInfo(iterations, residual, converged)


class DirectSolve:
    """A sparse LU solve (scipy's spsolve); its residual is computed, and judged."""

    def failure(self) -> str:
        return "the direct solve failed"

    def solve(self, A, b, x0, diag_blocks, past=None, symmetric=None):
        x = spla.spsolve(A.tocsc(), b)
        bnorm = float(np.linalg.norm(b))
        residual = float(np.linalg.norm(b - A @ x)) / bnorm if bnorm > 0 else 0.0
        converged = bool(np.all(np.isfinite(x))) and residual < DIRECT_RESIDUAL
        return x, SolveInfo(0, residual, converged)


def linear_solver(params):
    """The solver the scene's ``simulation.solver`` names (model.Params)."""
    if params.solver == "direct":
        return DirectSolve()
    if params.solver != "cg":
        raise ValueError(f"unknown solver {params.solver!r}")
    return ConjugateGradients(params.rtol, params.max_iter, params.preconditioner)
