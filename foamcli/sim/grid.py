"""The neighbour list's search (neighbours.py), compiled (numba): the pairs of bubbles
within r_i + r_j + skin of each other, from a grid of cells.

Bubbles are binned into cubes and sorted by cell (x, then y, then z). Each bubble looks
through the box its own reach r_i + r_max + skin can touch: in each column (x, y) of
cells the run of z cells it needs is found by binary search in the sorted cells, so the
grid costs nothing where there are no bubbles (one that flew off does not blow it up) and
a small bubble searches a small box. A bubble's row comes out sorted: the pairs are in
(i, j) order with no sort of them all (the cKDTree's query_pairs, which this replaces,
gave ~1,000,000 pairs of a moving 10,000-bubble foam in no order, for a filter and a sort
that cost 3x the query). The rows are searched in shares (a few a thread), each writing
its rows one after another into a stretch of one buffer; the stretches are sized by what
each share found last time (the neighbour list keeps it), so one pass both counts and
writes (a pass that counted first was 14 ms of a moving 10,000-bubble foam's 45 ms
rebuild); where a share finds more than its room, the search runs again with the counts.
And the pass over the candidates that finds which overlap (overlap_pass), one loop
instead of a dozen numpy passes over ~500,000 pairs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from ..parallel import threads

CELL_SHARE = 0.5     # a cell's side, x the median bubble's reach 2 r + skin
ROUNDING = 1e-9      # x the coordinates' size: a search box's pad against rounding
COLUMNS_PER_BUBBLE = 8   # the table of columns has at most this many per bubble
SHARE_ROOM = 0.15        # a share's room for pairs: this much over what it had last
SHARE_PAD = 256          # ... and this many more
RANK_SORT_MAX = 128      # a row of up to this many partners is sorted by rank (_sort_row)


def pairs_within(p: np.ndarray, r: np.ndarray, skin: float, alive: np.ndarray,
                 rows: np.ndarray | None = None, expect: np.ndarray | None = None):
    """Pairs (i, j) of alive bubbles with |p_j - p_i|² < (r_i + r_j + skin)², compared
    as neighbours._squared_distances would compute them; p (n, 3), r (n,). Without ``rows``: every
    such pair with i < j, sorted by (i, j). With ``rows`` (indices, sorted): the pairs
    (a, b) of each bubble a of them with every other b, by a, each row sorted (a pair of
    two such bubbles comes twice). int64 arrays.

    ``expect``: how many pairs each share of the rows had in a search like this one (the
    ``shares`` attribute of a SearchShares the caller kept from the last), so that one
    pass writes them (else a first pass counts them)."""
    return search_shares(p, r, skin, alive, rows, expect).pairs


@dataclass
class SearchShares:
    """pairs_within's result and how many pairs each share of its rows held (the next
    search's ``expect``)."""
    pairs: tuple                     # (a, b), int64
    shares: np.ndarray | None        # (shares,) int64; None: no search was made


def search_shares(p, r, skin, alive, rows=None, expect=None) -> SearchShares:
    """pairs_within, and how many pairs each share of the rows held."""
    live = np.flatnonzero(alive & np.all(np.isfinite(p), axis=1))   # NaN overlaps nothing
    if len(live) < 2:
        return SearchShares((np.zeros(0, np.int64), np.zeros(0, np.int64)), None)
    q = np.ascontiguousarray(p[live])
    lo = q.min(axis=0)
    reach = 2.0 * r[live] + skin
    side = max(CELL_SHARE * float(np.median(reach)), 1e-300)
    cell = np.floor((q - lo) / side).astype(np.int64)
    # columns (x, y) in a table, clamped to a few per bubble: clamping keeps the order, so
    # a search box's clamped columns still hold every bubble in it (far-off ones share the
    # outer columns, found as far as a search reaches them)
    width = int(np.sqrt(COLUMNS_PER_BUBBLE * len(live))) + 1
    cx, cy = (np.minimum(cell[:, c], width - 1) for c in (0, 1))
    shape = (int(cx.max()) + 1, int(cy.max()) + 1)
    column = cx * shape[1] + cy
    order = np.lexsort((cell[:, 2], column))
    first = np.searchsorted(column[order], np.arange(shape[0] * shape[1] + 1))
    upper = rows is None
    rows = live if upper else np.asarray(rows, np.int64)
    pad = ROUNDING * (float(np.abs(q).max()) + float(np.abs(lo).max()) + float(reach.max()))
    args = (np.ascontiguousarray(p, dtype=float), np.ascontiguousarray(r, dtype=float),
            float(skin), rows, lo, side, float(r[live].max()), pad, shape[0], shape[1], first,
            np.ascontiguousarray(cell[order, 2]), live[order], np.ascontiguousarray(q[order].T),
            np.ascontiguousarray(r[live[order]]), upper)
    counts = np.zeros(len(rows), np.int64)
    parts = max(1, min(len(rows), 4 * threads()))
    ends = np.zeros(parts, np.int64)
    if expect is None or len(expect) != parts:
        # no estimate: a pass that counts (an empty buffer: every share overflows it)
        _search(*args, counts, np.zeros(parts + 1, np.int64), np.zeros(0, np.int64), ends)
        room = ends.copy()
    else:
        room = (np.asarray(expect) * (1.0 + SHARE_ROOM)).astype(np.int64) + SHARE_PAD
    bounds = np.zeros(parts + 1, np.int64)
    np.cumsum(room, out=bounds[1:])
    j = np.empty(int(bounds[-1]), np.int64)
    _search(*args, counts, bounds, j, ends)
    if np.any(ends > bounds[1:]):                 # a share had more than expected: again, exact
        bounds[1:] = np.cumsum(ends - bounds[:-1])
        j = np.empty(int(bounds[-1]), np.int64)
        _search(*args, counts, bounds, j, ends)
    shares = ends - bounds[:-1]
    # the shares' pairs one after another, in the buffer itself (left, in order)
    at = int(shares[0])
    for share in range(1, parts):
        j[at:at + shares[share]] = j[bounds[share]:ends[share]]
        at += int(shares[share])
    j.resize(at, refcheck=False)                   # a realloc to size: no copy of it all
    return SearchShares((np.repeat(rows, counts), j), shares)


@nb.njit(cache=True, inline="always")
def _sort_row(out, at, w, tmp):
    """out[at:at + w] sorted (distinct values): by rank, a branch-free count the compiler
    vectorises, up to RANK_SORT_MAX values (tmp: scratch of that many); a heap sort above."""
    if w > RANK_SORT_MAX:
        _heap_sort(out, at, w)
        return
    for t in range(w):
        tmp[t] = out[at + t]
    for t in range(w):
        v = tmp[t]
        rank = 0
        for u in range(w):
            rank += tmp[u] < v
        out[at + rank] = v


@nb.njit(cache=True)
def _heap_sort(out, at, w):
    """out[at:at + w] sorted in place (the rare long rows: a big bubble among small ones).
    Written out, not numpy's sort: that compiles numba's quicksort, ~2.5 s of a machine's
    first run."""
    for start in range(w // 2 - 1, -1, -1):
        _sift_down(out, at, start, w)
    for end in range(w - 1, 0, -1):
        out[at], out[at + end] = out[at + end], out[at]
        _sift_down(out, at, 0, end)


@nb.njit(cache=True, inline="always")
def _sift_down(out, at, root, end):
    """The heap out[at:at + end] with its root's value moved down to its place."""
    while 2 * root + 1 < end:
        child = 2 * root + 1
        if child + 1 < end and out[at + child] < out[at + child + 1]:
            child += 1
        if out[at + root] >= out[at + child]:
            return
        out[at + root], out[at + child] = out[at + child], out[at + root]
        root = child


@nb.njit(cache=True, inline="always")
def _first_at_or_after(cz, lo, hi, z):
    """The first s in [lo, hi) with cz[s] >= z (cz sorted there)."""
    while lo < hi:
        mid = (lo + hi) >> 1
        if cz[mid] < z:
            lo = mid + 1
        else:
            hi = mid
    return lo


@nb.njit(cache=True, inline="always")
def _cell_range(x, box, lo, side, width):
    """The cells [c0, c1] of coordinate x +- box, clamped to [0, width)."""
    c0 = math.floor((x - box - lo) / side)
    c1 = math.floor((x + box - lo) / side)
    return min(max(c0, 0), width - 1), min(max(c1, 0), width - 1)


@nb.njit(cache=True, parallel=True)
def _search(p, r, skin, rows, lo, side, rmax, pad, nx, ny, first, cz, ids, at_p, at_r, upper,
            counts, bounds, out, ends):
    """For each bubble a = rows[t]: its partners b (b > a where ``upper``) within
    r_a + r_b + skin, counted into counts[t], and written where there is room: the rows
    are dealt out in len(bounds) - 1 shares, in order, and share q writes its rows'
    partners one row after another, each row sorted, from out[bounds[q]], up to
    bounds[q + 1]; ends[q]: where its rows end (past bounds[q + 1]: they did not fit, and
    from the row that did not fit on none is written). The bubbles ``ids`` by column (x,
    y) of an nx x ny table, column c's from first[c] to first[c + 1], by their z cells cz;
    at_p (3, m), at_r (m,): their positions and radii in that order (read in turn, not
    from all over p)."""
    parts = len(bounds) - 1
    for part in nb.prange(parts):
        tmp = np.empty(RANK_SORT_MAX, np.int64)
        at, stop = bounds[part], bounds[part + 1]
        for t in range(part * len(rows) // parts, (part + 1) * len(rows) // parts):
            a = rows[t]
            box = r[a] + rmax + skin + pad
            x0, x1 = _cell_range(p[a, 0], box, lo[0], side, nx)
            y0, y1 = _cell_range(p[a, 1], box, lo[1], side, ny)
            z0 = math.floor((p[a, 2] - box - lo[2]) / side)
            z1 = math.floor((p[a, 2] + box - lo[2]) / side)
            pax, pay, paz, ra = p[a, 0], p[a, 1], p[a, 2], r[a]
            found = np.int64(0)     # not the literal 0: _heap_sort would compile for that too
            for x in range(x0, x1 + 1):
                for y in range(y0, y1 + 1):
                    c = x * ny + y
                    end = first[c + 1]
                    s = _first_at_or_after(cz, first[c], end, z0)
                    while s < end and cz[s] <= z1:
                        b = ids[s]
                        if b == a or (upper and b < a):
                            s += 1
                            continue
                        # in the order of neighbours._squared_distances: x, y, then z
                        dx = at_p[0, s] - pax
                        dy = at_p[1, s] - pay
                        dz = at_p[2, s] - paz
                        d2 = dx * dx
                        d2 += dy * dy
                        d2 += dz * dz
                        reach = ra + at_r[s] + skin          # r_i + r_j: the same either way
                        if d2 < reach * reach:
                            if at + found < stop:
                                out[at + found] = b
                            found += 1
                        s += 1
            if at + found <= stop:
                _sort_row(out, at, found, tmp)
            counts[t] = found
            at += found
        ends[part] = at


@nb.njit(cache=True)
def overlap_pass(p, r, i, j, margin):
    """Of the candidate pairs (i, j): keep (m,) bool, which overlap (|p_j - p_i| < r_i +
    r_j, the distance as neighbours._squared_distances computes it); the pairs kept, (i,
    j) each; and the candidates within ``margin`` of touching, by index, with their |gap|
    (in the order of the candidates)."""
    m = len(i)
    keep = np.empty(m, np.bool_)
    gap = np.empty(m)
    kept = 0
    near = 0
    for t in range(m):
        a, b = i[t], j[t]
        dx = p[b, 0] - p[a, 0]
        dy = p[b, 1] - p[a, 1]
        dz = p[b, 2] - p[a, 2]
        d2 = dx * dx
        d2 += dy * dy
        d2 += dz * dz
        g = math.sqrt(d2) - (r[a] + r[b])
        gap[t] = g
        keep[t] = g < 0.0
        kept += keep[t]
        near += abs(g) < margin
    ki = np.empty(kept, i.dtype)
    kj = np.empty(kept, j.dtype)
    close = np.empty(near, np.int64)
    slack = np.empty(near)
    kept = 0
    near = 0
    for t in range(m):
        if keep[t]:
            ki[kept] = i[t]
            kj[kept] = j[t]
            kept += 1
        if abs(gap[t]) < margin:
            close[near] = t
            slack[near] = abs(gap[t])
            near += 1
    return keep, ki, kj, close, slack


@nb.njit(cache=True)
def relisted(n, i, j, is_fast, a, b):
    """The candidate pairs (i, j) (sorted, i < j) with the pairs of the fast bubbles
    replaced by (a, b) (pairs_within's rows of them: a fast, every partner b): sorted,
    each pair once, as (i, j) arrays. A pair of two fast bubbles comes in both their
    rows, and is kept from the lower one's. Counted into rows, then each row sorted."""
    count = np.zeros(n + 1, np.int64)
    for t in range(len(i)):
        if not (is_fast[i[t]] or is_fast[j[t]]):
            count[i[t] + 1] += 1
    for t in range(len(a)):
        lo, hi = min(a[t], b[t]), max(a[t], b[t])
        if a[t] < b[t] or not is_fast[b[t]]:      # else: (b, a) comes from b's own row
            count[lo + 1] += 1
    for row in range(n):
        count[row + 1] += count[row]
    fill = count[:n].copy()
    out_j = np.empty(count[n], j.dtype)
    for t in range(len(i)):
        if not (is_fast[i[t]] or is_fast[j[t]]):
            out_j[fill[i[t]]] = j[t]
            fill[i[t]] += 1
    for t in range(len(a)):
        lo, hi = min(a[t], b[t]), max(a[t], b[t])
        if a[t] < b[t] or not is_fast[b[t]]:
            out_j[fill[lo]] = hi
            fill[lo] += 1
    out_i = np.empty(count[n], i.dtype)
    for row in range(n):
        # two sorted runs (its old pairs, then the fast partners above it, in turn): an
        # insertion sort moves only the few of the second (np.sort per row cost 5x)
        for t in range(count[row], count[row + 1]):
            out_i[t] = row
            v = out_j[t]
            s = t
            while s > count[row] and out_j[s - 1] > v:
                out_j[s] = out_j[s - 1]
                s -= 1
            out_j[s] = v
    return out_i, out_j
