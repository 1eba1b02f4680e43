"""Solving one implicit step's system A x = b (model.md §4): conjugate gradients, as the
thesis did with ViennaCL, or a direct sparse LU solve for comparison.

The solver is chosen once (linear_solver), as scipy's solve_ivp picks its method: a CG
solver knows its tolerance, iteration limit and preconditioner. The implicit system
(a BSR matrix of 3 x 3 blocks, with its symmetric form) with the scene default Jacobi
preconditioner is solved by one compiled loop over the symmetric form (blockcg.py), at
every size; every other case by _conjugate_gradients over _Vectors (the symmetric form's
compiled products where there is one, else scipy's).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .blockcg import SymmetricBlocks, jacobi_cg, product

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

    @property
    def needs_matrix(self) -> bool:
        """Whether solve reads the BSR matrix: the compiled Jacobi loop reads the symmetric
        form alone."""
        return self.preconditioner != "jacobi"

    def failure(self) -> str:
        return f"CG did not converge in {self.max_iter} iterations"

    def solve(self, A: sp.spmatrix, b: np.ndarray, x0: np.ndarray, diag_blocks: np.ndarray,
              past: PastSolutions | None = None, symmetric: SymmetricBlocks | None = None):
        """x and SolveInfo (never raises on non-convergence); the residual is CG's own
        recurrence's. With ``past``, CG starts from x0 moved by the past solutions'
        changes, and records this one's. ``symmetric``: A's symmetric form (system.py),
        where there is one (A may be that form itself): its products are compiled
        (blockcg.py), and with the scene default preconditioner the whole loop."""
        if isinstance(A, SymmetricBlocks):
            symmetric = A
        matvec = (lambda v: product(symmetric, v)) if symmetric is not None else (lambda v: A @ v)
        start, r0 = (x0, None) if past is None else past.start(matvec, b, x0)
        if symmetric is not None and self.preconditioner == "jacobi":
            x, iterations, residual, converged = jacobi_cg(symmetric, b, start, r0,
                                                           _jacobi_inverse(diag_blocks),
                                                           self.rtol, self.max_iter)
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
    needs_matrix = True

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
