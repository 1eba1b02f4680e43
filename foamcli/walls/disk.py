"""A wall's disk cut by half-planes: is anything left, and how much (the disk kernels).

In the plane of a wall, the disk is ``{|y| <= rho}`` and each third bubble that can cut
it is a half-plane ``{G_l·y <= S_l}`` (faces.py builds them). Batches are arrays:
G (b, w, 2) unit normals, S (b, w) offsets, rho (b,), padded with S = inf.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .measure import LENS_SERIES, lens_three_terms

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


def boundary(G: np.ndarray, S: np.ndarray, rho: np.ndarray, tol: np.ndarray) -> "Boundary":
    """The boundary of {|y| <= rho} ∩ {G_l·y <= S_l for all l}: each line's piece on it
    and what is left of the circle. G, S as in disk_meets_halfplanes.

    Line l's piece is its chord clipped by the other lines (1-d intervals), at parameters
    [lo, hi] along the line's direction (G_l turned a quarter left), the region on its
    left; the arcs are the circle less the union of the caps the lines cut off (measured
    as a union of intervals: no tolerance decides which crossings count)."""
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
    parallel = other & ~up & ~down
    parallel_out = (parallel & (e < -tol[:, None, None])).any(axis=2)
    # a line given twice (the same wall of two third bubbles, as in a symmetric formation
    # where four cells meet along one line) bounds the region once: the later copy goes
    same = parallel & (np.abs(e) <= tol[:, None, None]) & (_dots(G, G) > 0.0) \
        & (np.arange(w)[None, None, :] < np.arange(w)[None, :, None])
    crosses = np.abs(S) < rho[:, None]
    on = crosses & ~parallel_out & ~same.any(axis=2) & (hi > lo)
    # line l's cap spans phi_l ± alpha_l of the circle
    phi = np.arctan2(G[..., 1], G[..., 0])
    alpha = np.arccos(np.clip(S / rho[:, None], -1.0, 1.0))
    arc = 2.0 * np.pi - _covered_angle(phi - alpha, 2.0 * alpha)
    return Boundary(S, np.where(on, lo, 0.0), np.where(on, hi, 0.0), arc)


@dataclass
class Boundary:
    """A disk cut by lines, as its boundary: line pieces and arcs (see boundary)."""
    S: np.ndarray        # (b, w) each line's offset (padding: far outside the disk)
    lo: np.ndarray       # (b, w) its piece on the boundary, from lo to hi (both 0: none)
    hi: np.ndarray
    arc: np.ndarray      # (b,) angle of the circle left on the boundary, radians

    @property
    def inside(self) -> np.ndarray:
        """(b,) whether the disk's centre lies in the region."""
        return np.all(self.S >= 0.0, axis=1)


def face_fraction(G: np.ndarray, S: np.ndarray, rho: np.ndarray, tol: np.ndarray) -> np.ndarray:
    """Area of {|y| <= rho} ∩ {G_l·y <= S_l for all l} over the disk's area, (b,).

    Green's theorem on the region's boundary, A = ½ ∮ y·n ds: a piece of line l (where
    y·n = S_l) adds ½ S_l × its length, an arc of the circle ½ rho² × its angle.
    """
    edge = boundary(G, S, rho, tol)
    return _area_share(edge, rho)


def _area_share(edge: Boundary, rho: np.ndarray) -> np.ndarray:
    area = 0.5 * np.sum(edge.S * (edge.hi - edge.lo), axis=1)
    return np.clip((area + 0.5 * rho ** 2 * edge.arc) / (np.pi * rho ** 2), 0.0, 1.0)


def solid_angle(edge: Boundary, h: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """The signed solid angle of the region seen from height h over the disk's centre,
    Ω = ∫∫ h / (r² + h²)^(3/2) dA, (b,), where radius² = rho² + h² (the viewpoint is the
    centre of a sphere through the disk's circle).

    Green's theorem, Ω = ∮ F(r) dθ around the region with F(r) = sgn h - h / sqrt(r² + h²):
    an arc adds F(rho) × its angle; a line piece at distance S, from τ = lo to hi,
    sgn(h) Δθ - sgn(h) sgn(S) [atan(|h| τ / (|S| sqrt(τ² + S² + h²)))]; and the pieces' and
    arcs' angles Δθ add up to 2π where the centre is inside the region, to 0 where not.
    """
    sh = np.where(h >= 0.0, 1.0, -1.0)
    ss = np.where(edge.S >= 0.0, 1.0, -1.0)
    a = np.maximum(np.abs(edge.S), 1e-300)
    ah = np.abs(h)[:, None]

    def atan_at(t):
        return np.arctan(ah * t / (a * np.sqrt(t * t + a * a + ah * ah)))
    lines = np.sum(ss * (atan_at(edge.hi) - atan_at(edge.lo)), axis=1)
    return sh * 2.0 * np.pi * edge.inside - (h / radius) * edge.arc - sh * lines


def moments(edge: Boundary, rho: np.ndarray):
    """∫∫ r² dA, ∫∫ r⁴ dA and ∫∫ r⁶ dA over the region about the disk's centre, (b,) each:
    ∮ r⁴/4 dθ, ∮ r⁶/6 dθ and ∮ r⁸/8 dθ, an arc adding rho⁴/4 (rho⁶/6, rho⁸/8) x its angle,
    a line piece ∫ S (S² + τ²)/4 dτ (∫ S (S² + τ²)²/6 dτ, ∫ S (S² + τ²)³/8 dτ): r² dθ = S dτ
    on it."""
    S, a, b = edge.S, edge.lo, edge.hi
    d1, d3, d5, d7 = b - a, (b ** 3 - a ** 3) / 3.0, (b ** 5 - a ** 5) / 5.0, (b ** 7 - a ** 7) / 7.0
    polar = rho ** 4 * edge.arc / 4.0 + np.sum(S * (S ** 2 * d1 + d3), axis=1) / 4.0
    quartic = rho ** 6 * edge.arc / 6.0 + np.sum(S * (S ** 4 * d1 + 2.0 * S ** 2 * d3 + d5), axis=1) / 6.0
    sextic = rho ** 8 * edge.arc / 8.0 + np.sum(
        S * (S ** 6 * d1 + 3.0 * S ** 4 * d3 + 3.0 * S ** 2 * d5 + d7), axis=1) / 8.0
    return polar, quartic, sextic


_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(8)


def lens_volume(edge: Boundary, rho: np.ndarray, kappa: np.ndarray) -> np.ndarray:
    """Volume between the disk's plane and a sphere of curvature kappa through its circle
    (a curved wall, bulging by kappa rho²/2 at the centre), over the region, (b,).

    ∫∫ height dA = ∮ G(r) dθ with G(r) = ∫_0^r height(s) s ds: an arc adds G(rho) × its
    angle, a line piece ∫ S G(r) / r² dτ (r² = S² + τ²: smooth, by Gauss-Legendre); below
    κ rho = LENS_SERIES, the series from the region's moments (measure.lens_three_terms)."""
    q = (kappa * rho) ** 2
    series_lens = lens_three_terms(kappa, rho ** 2, _area_share(edge, rho) * np.pi * rho ** 2,
                                   *moments(edge, rho))

    def G(r2):
        x = kappa[:, None] ** 2 * r2
        small = q[:, None] < 1e-4                     # the exact form cancels there
        k = kappa[:, None]
        series = k * (rho[:, None] ** 2 * r2 / 4 - r2 * r2 / 8) \
            + k ** 3 * (rho[:, None] ** 4 * r2 / 16 - r2 ** 3 / 48)
        with np.errstate(divide="ignore", invalid="ignore"):
            exact = (-np.expm1(1.5 * np.log1p(-np.minimum(x, 1.0))) / 3
                     - np.sqrt(1.0 - q)[:, None] * x / 2) / k ** 3
        return np.where(small, series, exact)
    arcs = G((rho ** 2)[:, None])[:, 0] * edge.arc
    mid, half = 0.5 * (edge.hi + edge.lo), 0.5 * (edge.hi - edge.lo)
    total = np.zeros(len(rho))
    for t, w in zip(_NODES, _WEIGHTS):
        tau = mid + half * t
        r2 = edge.S ** 2 + tau ** 2
        total += np.sum(w * half * edge.S * G(r2) / np.maximum(r2, 1e-300), axis=1)
    return np.where(kappa * rho < LENS_SERIES, series_lens, arcs + total)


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
