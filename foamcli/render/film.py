"""The colour a soap film reflects, from its thickness: thin-film interference.

A film of soapy water (n = 1.33) in air reflects, at wavelength λ and angle of incidence
θ, the Airy sum of all its internal reflections; for either polarisation, with r the
amplitude reflectance of the air-water face (Fresnel; the water-air face has -r),

    R = 2 r² (1 - cos δ) / (1 + r⁴ - 2 r² cos δ),   δ = 4π n d cos θ_t / λ     (Born & Wolf §7.6)

and unpolarised light reflects the mean of the s and p parts. The reflected colour is R
integrated over the visible spectrum (380-780 nm) against the CIE 1931 2° observer
under an equal-energy white illuminant, in linear sRGB, scaled so that a mirror (R = 1)
is white. Reflection falls as the square of the thickness below ~λ/8n: a 30 nm film
reflects under half of what a thick one does, a 10 nm film almost nothing (the black film
that comes just before a bubble bursts).

``reflectance_table`` precomputes it once as a (cos θ, thickness) table that the shaders
sample as a texture.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

FILM_N = 1.33
MAX_THICKNESS_NM = 1500.0        # the table's range; thicker films are grey-white anyway
WAVELENGTHS_NM = np.arange(380.0, 781.0, 5.0)

# CIE 1931 colour-matching functions as sums of piecewise Gaussians: the multi-lobe fit
# of Wyman, Sloan & Shirley, "Simple analytic approximations to the CIE XYZ colour
# matching functions", JCGT 2(2), 2013 (their eq. 3): (weight, mean, sigma left, sigma right)
_LOBES = {"x": [(1.056, 599.8, 37.9, 31.0), (0.362, 442.0, 16.0, 26.7), (-0.065, 501.1, 20.4, 26.2)],
          "y": [(0.821, 568.8, 46.9, 40.5), (0.286, 530.9, 16.3, 31.1)],
          "z": [(1.217, 437.0, 11.8, 36.0), (0.681, 459.0, 26.0, 13.8)]}

# XYZ -> linear sRGB (IEC 61966-2-1)
XYZ_TO_SRGB = np.array([[3.2406, -1.5372, -0.4986],
                        [-0.9689, 1.8758, 0.0415],
                        [0.0557, -0.2040, 1.0570]])


def cie_1931(lam_nm: np.ndarray) -> np.ndarray:
    """(len(λ), 3): x̄, ȳ, z̄ at wavelengths λ (nm)."""
    lam = np.asarray(lam_nm, float)
    out = np.zeros((len(lam), 3))
    for k, name in enumerate("xyz"):
        for w, mu, s1, s2 in _LOBES[name]:
            s = np.where(lam < mu, s1, s2)
            out[:, k] += w * np.exp(-0.5 * ((lam - mu) / s) ** 2)
    return out


def film_reflectance(thickness_nm, cos_i, lam_nm, n: float = FILM_N) -> np.ndarray:
    """Unpolarised reflectance of a free film, broadcast over thickness, cos θ_i and λ."""
    d, ci, lam = np.broadcast_arrays(np.asarray(thickness_nm, float), np.asarray(cos_i, float),
                                     np.asarray(lam_nm, float))
    ci = np.clip(ci, 1e-6, 1.0)
    sin_t2 = (1.0 - ci * ci) / (n * n)               # Snell
    ct = np.sqrt(1.0 - sin_t2)
    rs = (ci - n * ct) / (ci + n * ct)
    rp = (n * ci - ct) / (n * ci + ct)
    cos_delta = np.cos(4.0 * np.pi * n * d * ct / lam)
    total = 0.0
    for r in (rs, rp):
        r2 = r * r
        total = total + 2.0 * r2 * (1.0 - cos_delta) / (1.0 + r2 * r2 - 2.0 * r2 * cos_delta)
    # no film at grazing incidence is 0/0: a film that is not there reflects nothing
    return np.nan_to_num(total / 2.0, nan=0.0)


@lru_cache(maxsize=None)
def reflectance_table(angles: int = 32, thicknesses: int = 512) -> np.ndarray:
    """(angles, thicknesses, 3) float32 linear sRGB reflectance: row a at cos θ_i =
    a / (angles - 1), column t at thickness t / (thicknesses - 1) x MAX_THICKNESS_NM."""
    lam = WAVELENGTHS_NM
    cmf = cie_1931(lam)                                   # equal-energy illuminant: weight 1
    white = XYZ_TO_SRGB @ cmf.sum(axis=0)                 # a mirror's colour, to scale to 1
    ci = np.linspace(0.0, 1.0, angles)[:, None, None]
    d = np.linspace(0.0, MAX_THICKNESS_NM, thicknesses)[None, :, None]
    spectrum = film_reflectance(d, ci, lam[None, None, :])           # (angles, thick, λ)
    rgb = (spectrum @ cmf) @ XYZ_TO_SRGB.T / white
    return np.clip(rgb, 0.0, None).astype(np.float32)
