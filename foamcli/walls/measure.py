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
# below this κ rho, a face's lens is its three-term series from the face's moments
# (lens_three_terms): within 0.25 (κ rho)⁶ < 5e-4 of itself, and 97% of a moving foam's
# walls, at a tenth of the cost (two terms, within 0.375 (κ rho)⁴, served up to 0.2: 80%)
LENS_SERIES = 0.35


# Cephes' atan (S. L. Moshier's atan.c, as scipy.special has it): a rational function on
# |u| <= tan π/8 after the reduction atan x = π/4 + atan((x - 1)/(x + 1)), = π/2 - atan(1/x)
_T3P8 = 2.41421356237309504880          # tan 3π/8
_MOREBITS = 6.123233995736765886130e-17  # π/2 less its double


@nb.njit(cache=True, inline="always")
def _atan2(y, x):
    """math.atan2(y, x) for y >= 0, within an ulp or two: Cephes' atan with its reduction
    done on (y, |x|), so that y / x is never divided out (one division and the rational
    function's, where glibc's atan of the quotient took 2.2x as long)."""
    ax = abs(x)
    if y > _T3P8 * ax:
        u, base, more = -ax / y, 0.5 * math.pi, _MOREBITS
    elif y > 0.66 * ax:
        u, base, more = (y - ax) / (y + ax), 0.25 * math.pi, 0.5 * _MOREBITS
    elif y == 0.0:
        u, base, more = 0.0, 0.0, 0.0
    else:
        u, base, more = y / ax, 0.0, 0.0
    z = u * u
    p = ((((-8.750608600031904122785e-1 * z - 1.615753718733365076637e1) * z
           - 7.500855792314704667340e1) * z - 1.228866684490136173410e2) * z
         - 6.485021904942025371773e1)
    q = (((((z + 2.485846490142306297962e1) * z + 1.650270098316988542046e2) * z
           + 4.328810604912902668951e2) * z + 4.853903996359136964868e2) * z
         + 1.945506571482613964425e2)
    t = base + (u * z * p / q + u + more)
    return math.pi - t if x < 0.0 else t


@nb.njit(cache=True, inline="always")
def _turn(zx, zy, x, y, ss, wraps):
    """z (zx, zy) turned by the angle of (x, ss y), y >= 0: of [0, π) the way ss says, and
    the count of z's wraps past π (angles of y >= 0 in [0, π], of y < 0 in (-π, 0)): turned
    anticlockwise by less than π, z wraps where it leaves y >= 0 for y < 0, clockwise
    where it leaves y < 0 for y >= 0. A y that rounding left below 0 (a piece an ulp
    long) counts as 0: turned the other way from z = 1, z would count a wrap, 2π.
    Rescaled where it grows small (its factors are lengths to the fourth: a few dozen
    would leave the floats)."""
    y = ss * max(y, 0.0)
    nx, ny = zx * x - zy * y, zx * y + zy * x
    if ss > 0.0:
        wraps += (zy >= 0.0) & (ny < 0.0)
    else:
        wraps -= (zy < 0.0) & (ny >= 0.0)
    size = abs(nx) + abs(ny)
    if size < 1e-150:
        nx, ny = nx * 1e150, ny * 1e150
    elif size > 1e150:
        nx, ny = nx * 1e-150, ny * 1e-150
    return nx, ny, wraps


@nb.njit(cache=True, inline="always")
def _angle(zx, zy, wraps):
    """The angle that _turn's z and wraps stand for, radians."""
    a = _atan2(zy, zx) if zy >= 0.0 else -_atan2(-zy, zx)
    return a + 2.0 * math.pi * wraps


@nb.njit(cache=True)
def _solid_angles(S, lo, hi, w, arc, h_i, h_j, r_i, r_j):
    """disk.solid_angle for one disk seen from heights h_i and h_j over its centre (the
    two cells' centres), both at once. A line piece adds atan x1 - atan x0 =
    atan2(x1 - x0, 1 + x1 x0), both scaled by a² D1 D0 > 0 so that nothing is divided
    (x = |h| τ / (a D), D = sqrt(τ² + a² + h²)); the pieces' angles add as the complex
    numbers (1 + x1 x0, x1 - x0) multiply, so one atan serves the face (_turn), not one
    a piece. τ² + a² serves both heights."""
    a_i, a_j = abs(h_i), abs(h_j)
    inside = True
    zx_i, zy_i, zx_j, zy_j = 1.0, 0.0, 1.0, 0.0
    wraps_i, wraps_j = 0, 0
    for l in range(w):
        if S[l] < 0.0:
            inside = False
        t1, t0 = hi[l], lo[l]
        if t1 <= t0:
            continue                               # no piece on the boundary: adds 0
        a = max(abs(S[l]), 1e-300)
        ss = 1.0 if S[l] >= 0.0 else -1.0
        b1, b0 = t1 * t1 + a * a, t0 * t0 + a * a
        d1, d0 = math.sqrt(b1 + a_i * a_i), math.sqrt(b0 + a_i * a_i)
        zx_i, zy_i, wraps_i = _turn(zx_i, zy_i, a * a * d1 * d0 + a_i * a_i * t1 * t0,
                                    a_i * a * (t1 * d0 - t0 * d1), ss, wraps_i)
        d1, d0 = math.sqrt(b1 + a_j * a_j), math.sqrt(b0 + a_j * a_j)
        zx_j, zy_j, wraps_j = _turn(zx_j, zy_j, a * a * d1 * d0 + a_j * a_j * t1 * t0,
                                    a_j * a * (t1 * d0 - t0 * d1), ss, wraps_j)
    lines_i, lines_j = _angle(zx_i, zy_i, wraps_i), _angle(zx_j, zy_j, wraps_j)
    whole = 2.0 * math.pi * (1.0 if inside else 0.0)
    s_i = 1.0 if h_i >= 0.0 else -1.0
    s_j = 1.0 if h_j >= 0.0 else -1.0
    return (s_i * (whole - lines_i) - (h_i / r_i) * arc,
            s_j * (whole - lines_j) - (h_j / r_j) * arc)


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


def lens_three_terms(kappa, rho2, area, polar, quartic, sextic):
    """lens_series with the next term of the height, κ⁵ (rho⁶ - r⁶)/16, integrated over
    the face (sextic: ∫∫ r⁶ dA): within 0.25 (κ rho)⁶ of the lens (the next term's
    share of the first is (κ rho)⁶ / 8 over a whole disk); numpy arrays or floats."""
    k2 = kappa * kappa
    r4 = rho2 * rho2
    return kappa * ((rho2 * area - polar) / 2.0
                    + k2 * ((r4 * area - quartic) / 8.0 + k2 * (r4 * rho2 * area - sextic) / 16.0))


_lens_series = nb.njit(cache=True, inline="always")(lens_series)
_lens_three_terms = nb.njit(cache=True, inline="always")(lens_three_terms)


@nb.njit(cache=True)
def _lens(S, lo, hi, w, arc, rho, kappa, nodes, weights, area, polar, quartic, sextic):
    """disk.lens_volume for one disk of this area and moments."""
    if kappa * rho < LENS_SERIES:
        return _lens_three_terms(kappa, rho * rho, area, polar, quartic, sextic)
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
    """disk.moments for one disk: ∫∫ r² dA, ∫∫ r⁴ dA and ∫∫ r⁶ dA (powers multiplied
    out: numba calls pow for ** of floats)."""
    rho4 = rho2 * rho2
    polar, quartic, sextic = rho4 * arc / 4.0, rho4 * rho2 * arc / 6.0, rho4 * rho4 * arc / 8.0
    for l in range(w):
        s2 = S[l] * S[l]
        a, b = lo[l], hi[l]
        a2, b2 = a * a, b * b
        d1 = b - a
        d3 = (b2 * b - a2 * a) / 3.0
        d5 = (b2 * b2 * b - a2 * a2 * a) / 5.0
        d7 = (b2 * b2 * b2 * b - a2 * a2 * a2 * a) / 7.0
        polar += S[l] * (s2 * d1 + d3) / 4.0
        quartic += S[l] * (s2 * s2 * d1 + 2.0 * s2 * d3 + d5) / 6.0
        sextic += S[l] * (s2 * s2 * s2 * d1 + 3.0 * s2 * s2 * d3 + 3.0 * s2 * d5 + d7) / 8.0
    return polar, quartic, sextic


@nb.njit(cache=True)
def _edges(lines, line_of, ids, lo, hi, w, d):
    """cells.plateau_edges of one face: Σ over its line pieces of length x (the angle of
    the triangle (i, j, k) at i, at j, less 60°), for the third bubbles k = ids[:w], of
    the pair's distance d. Each angle is atan2(|n x e|, n·e) for e from its corner to k,
    from the kernel's lines (kernels._third_lines: column line_of[k] holds 2 |n x e| and
    n·e from i): the cross product is the same at i and at j (n is along j - i), and
    exact where the triangle is flat, where an arccos of the cosine loses half its
    digits; from j, n·e is less d."""
    at_i, at_j = 0.0, 0.0
    for l in range(w):
        length = hi[l] - lo[l]
        if length <= 0.0:
            continue
        col = line_of[ids[l]]
        cross, along = 0.5 * lines[3, col], lines[4, col]
        at_i += length * (_atan2(cross, along) - math.pi / 3.0)
        at_j += length * (_atan2(cross, d - along) - math.pi / 3.0)
    return at_i, at_j
