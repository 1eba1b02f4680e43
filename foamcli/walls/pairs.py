"""The pair arrays' bookkeeping, compiled (numba): the overlap graph's rows, which the
face kernel (kernels.py) reads its third bubbles from, and the one-pass match of a
step's sorted pair keys against the last step's (sim/contacts.py). Compiled once per
machine (cache=True)."""
from __future__ import annotations

import numba as nb
import numpy as np


def overlap_graph(i: np.ndarray, j: np.ndarray, n: int, with_pairs: bool = False):
    """The CSR rows (indptr (n+1,), indices) of the graph of pairs (i, j) (sorted by
    (i, j), as the finder keeps them), each row sorted; ``with_pairs``: also each
    entry's pair (2m,), its index in (i, j)."""
    indptr, indices, pair = _overlap_graph(np.asarray(i, np.int64), np.asarray(j, np.int64), n)
    return (indptr, indices, pair) if with_pairs else (indptr, indices)


def pairs_around(indptr, indices, pair, moved: np.ndarray, m: int) -> np.ndarray:
    """The pairs (indices, sorted) of the graph (overlap_graph with_pairs, m pairs) that
    a bubble ``moved`` (n,) bool touches: those of a moved bubble, and those whose two
    bubbles both overlap a moved one (a third bubble of their wall, sim/contacts.py).
    Its cost goes with the moved bubbles' neighbourhoods, not with the foam."""
    if moved.all():                 # a foam on the move
        return np.arange(m)
    return _pairs_around(indptr, indices, pair, np.flatnonzero(moved), m)


@nb.njit(cache=True)
def _pairs_around(indptr, indices, pair, moved, m):
    n = len(indptr) - 1
    near = np.zeros(n, np.bool_)
    hit = np.zeros(m, np.bool_)
    count = 0
    for d in moved:
        for e in range(indptr[d], indptr[d + 1]):
            near[indices[e]] = True
            if not hit[pair[e]]:
                hit[pair[e]] = True
                count += 1
    for a in range(n):              # in order: the near ones' rows (few where few moved)
        if not near[a]:
            continue
        for e in range(indptr[a], indptr[a + 1]):
            b = indices[e]
            if b > a and near[b] and not hit[pair[e]]:
                hit[pair[e]] = True
                count += 1
    out = np.empty(count, np.int64)
    at = 0
    for q in range(m):
        if hit[q]:
            out[at] = q
            at += 1
    return out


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
    pair = np.empty(2 * len(i), np.int32)     # half the memory: pair counts fit
    for q in range(len(i)):              # as j: in order of i, so a row's smaller ones first
        indices[fill[j[q]]], pair[fill[j[q]]] = i[q], q
        fill[j[q]] += 1
    for q in range(len(i)):              # as i: in order of j
        indices[fill[i[q]]], pair[fill[i[q]]] = j[q], q
        fill[i[q]] += 1
    return indptr, indices, pair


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
