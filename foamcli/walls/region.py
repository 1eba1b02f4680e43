"""One wall's disk cut by its third bubbles' half-planes, compiled (numba): what the
face kernel (kernels.py) asks of each disk once it has its lines, sorted deepest cut
first. Whether any of the disk is left (_meets, disk.disk_meets_halfplanes), which lines
bound what is left (_prune) and that boundary: each line's piece and the circle left
(_boundary, disk.boundary). disk.py is the same in numpy batches; the tests hold the
kernel to it.
"""
from __future__ import annotations

import math

import numba as nb

REACH = 1e-9                 # x rho: a chord's end this near being left counts as left (_boundary)


@nb.njit(cache=True)
def _meets(gx, gy, S, w, rho, tol, yx, yy):
    """disk.disk_meets_halfplanes for one disk: lines (gx, gy, S)[:w], sorted deepest
    first; yx, yy: scratch of at least 1 + 2w + w(w-1)/2. Returns 0 where the region is
    left, else k >= 1: the first k lines already leave nothing of the disk."""
    if w == 0 or S[0] >= -tol:
        # the disk's centre meets every line (the deepest first): the region is left,
        # as the candidates below (the centre among them) would find; most visible walls
        return 0
    k = 4
    while True:
        k = min(k, w)
        count = 1 + 2 * k + k * (k - 1) // 2
        yx[0] = 0.0
        yy[0] = 0.0
        for l in range(k):
            fx, fy = gx[l] * S[l], gy[l] * S[l]
            t = math.sqrt(max(rho * rho - S[l] * S[l], 0.0))
            yx[1 + l], yy[1 + l] = fx + t * (-gy[l]), fy + t * gx[l]
            yx[1 + k + l], yy[1 + k + l] = fx - t * (-gy[l]), fy - t * gx[l]
        at = 1 + 2 * k
        for a in range(k):
            for c in range(a + 1, k):
                det = gx[a] * gy[c] - gy[a] * gx[c]
                if abs(det) > 1e-12:
                    yx[at] = (S[a] * gy[c] - S[c] * gy[a]) / det
                    yy[at] = (gx[a] * S[c] - gx[c] * S[a]) / det
                else:
                    yx[at] = 0.0
                    yy[at] = 0.0
                at += 1
        cx, cy, ok_count = 0.0, 0.0, 0
        for q in range(count):
            worst = rho - math.sqrt(yx[q] * yx[q] + yy[q] * yy[q])
            for l in range(k):
                worst = min(worst, S[l] - (yx[q] * gx[l] + yy[q] * gy[l]))
            if worst >= -tol:
                cx += yx[q]
                cy += yy[q]
                ok_count += 1
        if ok_count == 0:
            return k
        cx /= ok_count
        cy /= ok_count
        room = rho - math.sqrt(cx * cx + cy * cy)
        for l in range(w):
            room = min(room, S[l] - (cx * gx[l] + cy * gy[l]))
        if room >= -tol or k >= w:
            return 0
        k *= 2


@nb.njit(cache=True)
def _prune(gx, gy, S, ids, w, rho, keep, px, py, qx, qy):
    """The lines of (gx, gy, S, ids)[:w] that bound the region, moved to the front in
    their order; returns how many, and the squared distance of the clipped polygon's
    farthest vertex from the disk's centre (-1 where it was clipped away). The region
    within the octagon circumscribing the disk is clipped by each line in turn (a convex
    polygon, Sutherland-Hodgman; the lines are sorted deepest first, so that a line as
    far as the polygon's farthest vertex, and every line after it, misses it); a line whose
    slack exceeds ``keep`` at every vertex left does not touch it, and a convex region is
    the intersection of the half-planes that touch it, so within the disk nothing it
    decides or measures changes without that line (its cap on the circle lies in the
    others'). Where the polygon is clipped away (a region left within the tolerance
    only), all lines stay, as they do where there are 3 or fewer. px, py, qx, qy: scratch
    of at least 8 + w."""
    reach = rho / math.cos(math.pi / 8.0)
    count = 8
    for v in range(8):
        angle = math.pi / 8.0 + v * math.pi / 4.0
        px[v], py[v] = reach * math.cos(angle), reach * math.sin(angle)
    reach2 = reach * reach                          # the polygon's farthest vertex, squared
    for l in range(w):
        if S[l] > 0.0 and S[l] * S[l] >= reach2:
            break                                  # this line and the later (shallower) ones miss it
        out = 0
        for v in range(count):
            u = v + 1 if v + 1 < count else 0
            sa = S[l] - (gx[l] * px[v] + gy[l] * py[v])
            sb = S[l] - (gx[l] * px[u] + gy[l] * py[u])
            if sa >= 0.0:
                qx[out], qy[out] = px[v], py[v]
                out += 1
            if (sa >= 0.0) != (sb >= 0.0):
                f = sa / (sa - sb)
                qx[out], qy[out] = px[v] + f * (px[u] - px[v]), py[v] + f * (py[u] - py[v])
                out += 1
        if out == 0:
            return w, -1.0
        reach2 = 0.0
        for v in range(out):
            px[v], py[v] = qx[v], qy[v]
            reach2 = max(reach2, qx[v] * qx[v] + qy[v] * qy[v])
        count = out
    if w <= 3:
        return w, reach2
    kept = 0
    far = math.sqrt(reach2) + keep
    for l in range(w):
        if S[l] > far:
            break                                  # slack above keep at every vertex
        touches = False
        for v in range(count):
            if S[l] - (gx[l] * px[v] + gy[l] * py[v]) <= keep:
                touches = True
                break
        if touches:
            gx[kept], gy[kept], S[kept], ids[kept] = gx[l], gy[l], S[l], ids[l]
            kept += 1
    return kept, reach2


@nb.njit(cache=True)
def _boundary(gx, gy, S, w, rho, tol, lo, hi, starts, ends):
    """disk.boundary for one disk: each line's piece [lo, hi] (0, 0: none); returns the
    angle of the circle left. starts, ends: scratch of at least 2w (the free ends' angles,
    then sorted).

    The circle left (disk.boundary: the circle less the caps the lines cut off) is
    bounded by the ends of chords that no other line cuts off. So only those ends need
    angles (one atan2 each), and between two in turn round the circle the arc is left
    or not as a whole: its middle decides. A wall that its edges alone bound (most of a
    foam's) has no such end and no circle left, with no angle computed, where the caps
    cost an atan2 and an acos a line. An end within REACH x rho of being left counts
    (rounding must not lose a vertex on the circle; an end too many splits an arc)."""
    events = 0
    for l in range(w):
        alx, aly = -gy[l], gx[l]
        fx, fy = gx[l] * S[l], gy[l] * S[l]
        half = math.sqrt(max(rho * rho - S[l] * S[l], 0.0))
        top, bottom = half, -half
        dropped = not abs(S[l]) < rho
        for m in range(w):
            if m == l:
                continue
            c = alx * gx[m] + aly * gy[m]
            e = S[m] - (fx * gx[m] + fy * gy[m])
            if c > 1e-12:
                top = min(top, e / c)
            elif c < -1e-12:
                bottom = max(bottom, e / c)
            else:
                if e < -tol:
                    dropped = True
                if abs(e) <= tol and gx[l] * gx[m] + gy[l] * gy[m] > 0.0 and m < l:
                    dropped = True                 # the same line given twice
        if dropped or not top > bottom:
            lo[l], hi[l] = 0.0, 0.0
            continue
        lo[l], hi[l] = bottom, top
        if top >= half - REACH * rho:
            starts[events] = math.atan2(fy + half * aly, fx + half * alx)
            events += 1
        if bottom <= -half + REACH * rho:
            starts[events] = math.atan2(fy - half * aly, fx - half * alx)
            events += 1
    two_pi = 2.0 * math.pi
    if w == 0:
        return two_pi
    # by angle (insertion: a handful of ends), then each arc between two in turn
    for q in range(events):
        at = q
        angle = starts[q]
        while at > 0 and ends[at - 1] > angle:
            ends[at] = ends[at - 1]
            at -= 1
        ends[at] = angle
    arc = 0.0
    for t in range(events):
        a = ends[t]
        gap = ends[t + 1] - a if t + 1 < events else ends[0] + two_pi - a
        mid = a + 0.5 * gap
        yx, yy = rho * math.cos(mid), rho * math.sin(mid)
        left = True
        for l in range(w):
            if yx * gx[l] + yy * gy[l] > S[l]:
                left = False
                break
        if left:
            arc += gap
    return min(arc, two_pi)
