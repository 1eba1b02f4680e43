"""What the walls' kernel (kernels.py) measures of a face once its boundary is known,
compiled (numba): the solid angles it subtends, the lens of its Laplace cap, its moments
about its axis and the pull of its edges on its cells' pressures. The numpy functions of
disk.py and cells.py are the same computations in batches; the tests hold these to them.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

LENS_NODES, LENS_WEIGHTS = np.polynomial.legendre.leggauss(8)   # Gauss-Legendre, 8 points
# below this κ rho, a lens is its two-term series from the face's moments (lens_series):
# within 0.375 (κ rho)⁴ < 6e-4 of itself, and 80% of a foam's walls, at a tenth of the cost
LENS_SERIES = 0.2


@nb.njit(cache=True)
def _solid_angle(S, lo, hi, w, arc, h, radius):
    """disk.solid_angle for one disk seen from height h over its centre."""
    sh = 1.0 if h >= 0.0 else -1.0
    ah = abs(h)
    inside = True
    lines = 0.0
    for l in range(w):
        if S[l] < 0.0:
            inside = False
        a = max(abs(S[l]), 1e-300)
        ss = 1.0 if S[l] >= 0.0 else -1.0
        t1, t0 = hi[l], lo[l]
        lines += ss * (math.atan(ah * t1 / (a * math.sqrt(t1 * t1 + a * a + ah * ah)))
                       - math.atan(ah * t0 / (a * math.sqrt(t0 * t0 + a * a + ah * ah))))
    return sh * 2.0 * math.pi * (1.0 if inside else 0.0) - (h / radius) * arc - sh * lines


@nb.njit(cache=True, inline="always")
def _lens_G(r2, kappa, rho):
    """∫_0^r height(s) s ds of disk.lens_volume, at r² = r2 (powers multiplied out)."""
    kr = kappa * rho
    q = kr * kr
    k3 = kappa * kappa * kappa
    if q < 1e-4:
        rho2 = rho * rho
        return kappa * (rho2 * r2 / 4 - r2 * r2 / 8) + k3 * (rho2 * rho2 * r2 / 16 - r2 * r2 * r2 / 48)
    x = min(kappa * kappa * r2, 1.0)
    return (-math.expm1(1.5 * math.log1p(-x)) / 3 - math.sqrt(1.0 - q) * x / 2) / k3


def lens_series(kappa, rho2, area, polar, quartic):
    """The lens of a cap of curvature kappa through the circle rho² over a face of this
    area and moments (∫∫ r², ∫∫ r⁴): height = κ (rho² - r²)/2 + κ³ (rho⁴ - r⁴)/8 + O(κ⁵ rho⁶)
    integrated; numpy arrays or floats (the kernel's compiled copy: _lens_series)."""
    return kappa * ((rho2 * area - polar) / 2.0 + kappa * kappa * (rho2 * rho2 * area - quartic) / 8.0)


_lens_series = nb.njit(cache=True, inline="always")(lens_series)


@nb.njit(cache=True)
def _lens(S, lo, hi, w, arc, rho, kappa, nodes, weights, area, polar, quartic):
    """disk.lens_volume for one disk of this area and moments."""
    if kappa * rho < LENS_SERIES:
        return _lens_series(kappa, rho * rho, area, polar, quartic)
    total = _lens_G(rho * rho, kappa, rho) * arc
    for l in range(w):
        mid, half = 0.5 * (hi[l] + lo[l]), 0.5 * (hi[l] - lo[l])
        for q in range(len(nodes)):
            tau = mid + half * nodes[q]
            r2 = S[l] * S[l] + tau * tau
            total += weights[q] * half * S[l] * _lens_G(r2, kappa, rho) / max(r2, 1e-300)
    return total


@nb.njit(cache=True)
def _moments(S, lo, hi, w, arc, rho2):
    """disk.moments for one disk: ∫∫ r² dA and ∫∫ r⁴ dA (powers multiplied out: numba
    calls pow for ** of floats)."""
    rho4 = rho2 * rho2
    polar, quartic = rho4 * arc / 4.0, rho4 * rho2 * arc / 6.0
    for l in range(w):
        s2 = S[l] * S[l]
        a, b = lo[l], hi[l]
        a2, b2 = a * a, b * b
        d1 = b - a
        d3 = (b2 * b - a2 * a) / 3.0
        d5 = (b2 * b2 * b - a2 * a2 * a) / 5.0
        polar += S[l] * (s2 * d1 + d3) / 4.0
        quartic += S[l] * (s2 * s2 * d1 + 2.0 * s2 * d3 + d5) / 6.0
    return polar, quartic


@nb.njit(cache=True)
def _edges(p, i, j, nx, ny, nz, ids, lo, hi, w):
    """cells.plateau_edges of one face: Σ over its line pieces of length x (the angle of
    the triangle (i, j, k) at i, at j, less 60°), for the third bubbles k = ids[:w]."""
    at_i, at_j = 0.0, 0.0
    for l in range(w):
        length = hi[l] - lo[l]
        if length <= 0.0:
            continue
        k = ids[l]
        ex, ey, ez = p[k, 0] - p[i, 0], p[k, 1] - p[i, 1], p[k, 2] - p[i, 2]
        fx, fy, fz = p[k, 0] - p[j, 0], p[k, 1] - p[j, 1], p[k, 2] - p[j, 2]
        e = max(math.sqrt(ex * ex + ey * ey + ez * ez), 1e-300)
        f = max(math.sqrt(fx * fx + fy * fy + fz * fz), 1e-300)
        cos_i = min(max((nx * ex + ny * ey + nz * ez) / e, -1.0), 1.0)
        cos_j = min(max(-(nx * fx + ny * fy + nz * fz) / f, -1.0), 1.0)
        at_i += length * (math.acos(cos_i) - math.pi / 3.0)
        at_j += length * (math.acos(cos_j) - math.pi / 3.0)
    return at_i, at_j
