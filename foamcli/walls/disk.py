"""A wall's disk cut by half-planes: is anything left, and how much (the disk kernels).

In the plane of a wall, the disk is ``{|y| <= rho}`` and each third bubble that can cut
it is a half-plane ``{G_l·y <= S_l}`` (faces.py builds them). Batches are arrays:
G (b, w, 2) unit normals, S (b, w) offsets, rho (b,), padded with S = inf.
"""
from __future__ import annotations

import numpy as np

CHUNK = 4096                 # disks per vectorised batch


def disk_meets_halfplanes(G: np.ndarray, S: np.ndarray, rho: np.ndarray, tol: np.ndarray):
    """Whether {|y| <= rho} ∩ {G_l·y <= S_l for all l} is non-empty, (b,) bool, and a
    lower bound on the radius of a disk inside that region, (b,) (0 where unknown).

    G : (b, w, 2) unit normals, S : (b, w) offsets, sorted deepest cut first and padded
    with S = inf. Active set: decide with the first K lines — if they already leave
    nothing, the pair is hidden; if the centroid of their feasible vertices meets every
    line, it is visible (and its distance to the nearest line or the circle bounds the
    region's inradius) — and double K for the pairs still open. At K = w it is exact.
    """
    b, w, _ = G.shape
    result = np.zeros(b, bool)
    depth = np.zeros(b)
    open_ = np.arange(b)
    k = 4
    while len(open_):
        k = min(k, w)
        for lo in range(0, len(open_), CHUNK):
            idx = open_[lo:lo + CHUNK]
            g, s = G[idx, :k], np.where(np.isfinite(S[idx, :k]), S[idx, :k], 4.0 * rho[idx, None])
            y = _vertices(g, s, rho[idx])                                    # (c, q, 2)
            slack = s[:, None, :] - _dots(y, g)
            ok = (np.minimum(slack.min(axis=2), rho[idx, None] - np.linalg.norm(y, axis=2))
                  >= -tol[idx, None])
            any_ok = ok.any(axis=1)
            centroid = (y * ok[..., None]).sum(axis=1) / np.maximum(ok.sum(axis=1), 1)[:, None]
            all_s = np.where(np.isfinite(S[idx]), S[idx], np.inf)
            room = np.minimum((all_s - np.einsum("cd,cld->cl", centroid, G[idx])).min(axis=1),
                              rho[idx] - np.linalg.norm(centroid, axis=1))
            meets_all = room >= -tol[idx]
            result[idx] = any_ok & (meets_all | (k >= w))
            depth[idx] = np.where(any_ok, np.maximum(room, 0.0), 0.0)
            # decided: hidden (no vertex), visible (centroid meets all), or exact (k = w)
            undecided = any_ok & ~meets_all & (k < w)
            open_[lo:lo + CHUNK] = np.where(undecided, idx, -1)
        open_ = open_[open_ >= 0]
        k *= 2
    return result, depth


def _covered_angle(start: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Total angle covered by arcs [start, start + width] on a circle, (b,), for (b, w)
    arcs of width in [0, 2π]: sorted by start, each arc adds what reaches past the
    furthest end so far (an arc through angle 0 is split in two)."""
    start = np.mod(start, 2.0 * np.pi)
    end = start + width
    lo = np.concatenate([start, np.zeros_like(start)], axis=1)
    hi = np.concatenate([np.minimum(end, 2.0 * np.pi), np.maximum(end - 2.0 * np.pi, 0.0)], axis=1)
    order = np.argsort(lo, axis=1)
    lo, hi = np.take_along_axis(lo, order, 1), np.take_along_axis(hi, order, 1)
    reach = np.maximum.accumulate(hi, axis=1)
    before = np.concatenate([np.zeros((len(lo), 1)), reach[:, :-1]], axis=1)
    return np.minimum(np.sum(np.maximum(hi - np.maximum(lo, before), 0.0), axis=1), 2.0 * np.pi)


def face_fraction(G: np.ndarray, S: np.ndarray, rho: np.ndarray, tol: np.ndarray) -> np.ndarray:
    """Area of {|y| <= rho} ∩ {G_l·y <= S_l for all l} over the disk's area, (b,).

    Green's theorem on the region's boundary, A = ½ ∮ y·n ds: a piece of line l (where
    y·n = S_l) adds ½ S_l × its length, an arc of the circle ½ rho² × its angle. Line l's
    piece is its chord clipped by the other lines (1-d intervals); the arcs are the
    circle less the union of the caps the lines cut off. G, S as in disk_meets_halfplanes.
    """
    b, w, _ = G.shape
    S = np.where(np.isfinite(S), S, 4.0 * rho[:, None])
    along = np.stack([-G[..., 1], G[..., 0]], -1)                   # direction of each line
    foot = G * S[..., None]
    half = np.sqrt(np.maximum(rho[:, None] ** 2 - S ** 2, 0.0))     # half its chord
    # line l's points foot_l + t along_l meet line m's half-plane where t·c <= e
    c = _dots(along, G)
    e = S[:, None, :] - _dots(foot, G)
    other = ~np.eye(w, dtype=bool)[None]
    up, down = (c > 1e-12) & other, (c < -1e-12) & other
    bound = e / np.where(up | down, c, 1.0)
    hi = np.minimum(half, np.where(up, bound, np.inf).min(axis=2))
    lo = np.maximum(-half, np.where(down, bound, -np.inf).max(axis=2))
    parallel_out = (other & ~up & ~down & (e < -tol[:, None, None])).any(axis=2)
    crosses = np.abs(S) < rho[:, None]
    length = np.where(crosses & ~parallel_out, np.maximum(hi - lo, 0.0), 0.0)
    area = 0.5 * np.sum(S * length, axis=1)
    # the arcs: what the caps leave of the circle, line l's cap spanning phi_l ± alpha_l
    # (measured as a union of intervals: no tolerance decides which crossings count)
    phi = np.arctan2(G[..., 1], G[..., 0])
    alpha = np.arccos(np.clip(S / rho[:, None], -1.0, 1.0))
    theta = 2.0 * np.pi - _covered_angle(phi - alpha, 2.0 * alpha)
    return np.clip((area + 0.5 * rho ** 2 * theta) / (np.pi * rho ** 2), 0.0, 1.0)


def _dots(a: np.ndarray, g: np.ndarray) -> np.ndarray:
    """out[b, q, l] = a[b, q]·g[b, l] for 2-vectors (einsum is slow for so short a sum)."""
    return a[:, :, None, 0] * g[:, None, :, 0] + a[:, :, None, 1] * g[:, None, :, 1]


def _vertices(g: np.ndarray, s: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Candidate vertices of a disk cut by half-planes, (b, q, 2).

    If the region is non-empty one of these lies in it: the disk centre (no line touches
    the region), a line-circle crossing, or a line-line crossing.
    """
    b, cnt, _ = g.shape
    cands = [np.zeros((b, 1, 2))]
    foot = g * s[..., None]
    t = np.sqrt(np.maximum(rho[:, None] ** 2 - s ** 2, 0.0))[..., None]
    perp = np.stack([-g[..., 1], g[..., 0]], -1)
    cands += [foot + t * perp, foot - t * perp]
    if cnt > 1:
        a, c = np.triu_indices(cnt, 1)
        ga, gc, sa, sc = g[:, a], g[:, c], s[:, a], s[:, c]
        det = ga[..., 0] * gc[..., 1] - ga[..., 1] * gc[..., 0]
        ok = np.abs(det) > 1e-12
        det = np.where(ok, det, 1.0)
        y = np.stack([(sa * gc[..., 1] - sc * ga[..., 1]) / det,
                      (ga[..., 0] * sc - gc[..., 0] * sa) / det], -1)
        cands.append(np.where(ok[..., None], y, 0.0))
    return np.concatenate(cands, axis=1)
