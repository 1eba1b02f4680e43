"""The pair arrays' bookkeeping, compiled (numba): the overlap graph's rows, which the
face kernel (kernels.py) reads its third bubbles from, and the one-pass match of a
step's sorted pair keys against the last step's (sim/contacts.py). Compiled once per
machine (cache=True)."""
from __future__ import annotations

import numba as nb
import numpy as np


def overlap_graph(i: np.ndarray, j: np.ndarray, n: int):
    """The CSR rows (indptr (n+1,), indices) of the graph of pairs (i, j) (sorted by
    (i, j), as the finder keeps them), each row sorted."""
    return _overlap_graph(np.asarray(i, np.int64), np.asarray(j, np.int64), n)


@nb.njit(cache=True)
def _overlap_graph(i, j, n):
    # pairs sorted by (i, j): row b holds first the pairs (a, b) with a < b in order of a
    # (the pairs as j), then the pairs (b, c) in order of c (as i): a counting sort
    indptr = np.zeros(n + 1, np.int64)
    for q in range(len(i)):
        indptr[i[q] + 1] += 1
        indptr[j[q] + 1] += 1
    for b in range(n):
        indptr[b + 1] += indptr[b]
    fill = indptr[:-1].copy()
    indices = np.empty(2 * len(i), np.int64)
    for q in range(len(i)):              # as j: in order of i, so a row's smaller ones first
        indices[fill[j[q]]] = i[q]
        fill[j[q]] += 1
    for q in range(len(i)):              # as i: in order of j
        indices[fill[i[q]]] = j[q]
        fill[i[q]] += 1
    return indptr, indices


def match_sorted(old: np.ndarray, new: np.ndarray):
    """Two sorted int64 key arrays matched in one pass: (at (len(new),) int64, each new
    key's index among the old ones, -1 where it is new; gone (len(old),) bool, the old
    keys not among the new ones)."""
    at = np.empty(len(new), np.int64)
    gone = np.zeros(len(old), np.bool_)
    _match_sorted(np.asarray(old, np.int64), np.asarray(new, np.int64), at, gone)
    return at, gone


@nb.njit(cache=True)
def _match_sorted(old, new, at, gone):
    a = 0
    for b in range(len(new)):
        while a < len(old) and old[a] < new[b]:
            gone[a] = True
            a += 1
        if a < len(old) and old[a] == new[b]:
            at[b] = a
            a += 1
        else:
            at[b] = -1
    while a < len(old):
        gone[a] = True
        a += 1
