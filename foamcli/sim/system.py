"""The matrix of one implicit step:

    A = M - h ∂f/∂v - h² ∂f/∂p          (thesis 5.14, model.md §4)

stored as a 3x3-block sparse (BSR) matrix: one block per bubble and two per spring.
The block layout depends only on the spring pairs, so the sorting that builds it is
done once per contact set and reused while the contacts stay the same. linear.py
solves it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..parallel import in_parts


@dataclass
class _Layout:
    """Where each block of one contact set goes in the BSR matrix."""
    n: int                       # bubbles
    i: np.ndarray                # the spring pairs it was made for (copies)
    j: np.ndarray
    at_diag: np.ndarray          # (n,) block index of each diagonal block
    at_ij: np.ndarray            # (m,) of each spring's (i, j) block
    at_ji: np.ndarray            # (m,) of its (j, i) block
    matrix: sp.bsr_matrix        # the matrix, written in place by assemble
    ends: sp.csr_matrix          # (n, m) incidence: sums of spring blocks per bubble
    bands: dict = field(default_factory=dict)   # row bands of ``ends``, one per thread


class BlockAssembler:
    """Builds the BSR matrix from diagonal blocks (n, 3, 3) and spring blocks (m, 3, 3)."""

    def __init__(self):
        self._layout: _Layout | None = None
        self._seen = None            # the pair arrays last seen (identity check)
        self.layouts = 0             # how often the block layout had to be sorted anew

    def _ensure_layout(self, n: int, i: np.ndarray, j: np.ndarray) -> _Layout:
        # spring_sums and assemble ask for the same pairs each step, and the contact finder
        # hands back the same arrays while its springs are unchanged: check identity first
        lay = self._layout
        if lay is not None and lay.n == n and self._seen is not None \
                and self._seen[0] is i and self._seen[1] is j:
            return lay
        if lay is not None and lay.n == n and np.array_equal(lay.i, i) and np.array_equal(lay.j, j):
            self._seen = (i, j)
            return lay
        m = len(i)
        rows = np.concatenate([np.arange(n), i, j])
        cols = np.concatenate([np.arange(n), j, i])
        order = np.argsort(rows.astype(np.int64) * n + cols, kind="stable")   # by (row, col)
        where = np.empty_like(order)
        where[order] = np.arange(len(order))          # block k of [diag, off, off] goes there
        indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n))])
        data = np.zeros((n + 2 * m, 3, 3))
        A = sp.bsr_matrix((data, cols[order].astype(np.int32), indptr.astype(np.int32)),
                          shape=(3 * n, 3 * n))
        ends = sp.csr_matrix((np.ones(2 * m), (np.concatenate([i, j]), np.tile(np.arange(m), 2))),
                             shape=(n, m))
        self._layout = _Layout(n, i.copy(), j.copy(), where[:n], where[n:n + m], where[n + m:],
                               A, ends)
        self._seen = (i, j)
        self.layouts += 1
        return self._layout

    def spring_sums(self, n: int, i: np.ndarray, j: np.ndarray, blocks: np.ndarray) -> np.ndarray:
        """Σ over each bubble's springs of their blocks (m, 3, 3) -> (n, 3, 3)."""
        lay = self._ensure_layout(n, i, j)
        flat, out = blocks.reshape(-1, 9), np.empty((n, 9))

        def sums(sl):
            key = (sl.start, sl.stop)
            if key not in lay.bands:
                lay.bands[key] = lay.ends[sl]
            out[sl] = lay.bands[key] @ flat
        in_parts(sums, n)
        return out.reshape(n, 3, 3)

    def assemble(self, n: int, i: np.ndarray, j: np.ndarray, diag: np.ndarray,
                 off: np.ndarray) -> sp.bsr_matrix:
        """The matrix, written into the cached layout (the returned matrix is reused:
        the next call overwrites it)."""
        lay = self._ensure_layout(n, i, j)
        # spring blocks are symmetric (K_ij = K_ji, damping weight x I), so (j, i) uses them
        # too. Each 3x3 block is moved as one 72-byte item: half the time of numpy's
        # row-wise fancy assignment
        blocks = _as_items(lay.matrix.data)
        blocks[lay.at_diag] = _as_items(np.ascontiguousarray(diag))
        items = _as_items(np.ascontiguousarray(off))

        def place(sl):
            blocks[lay.at_ij[sl]] = blocks[lay.at_ji[sl]] = items[sl]
        in_parts(place, len(items))
        return lay.matrix


def _as_items(blocks: np.ndarray) -> np.ndarray:
    """A view of contiguous (k, 3, 3) float64 blocks as k opaque 72-byte items."""
    return blocks.reshape(len(blocks), 9).view(np.dtype((np.void, 72))).ravel()
