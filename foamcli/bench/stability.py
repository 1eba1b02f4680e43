"""Numerical stability on stiff and extreme cases, as a grid of outcomes.

Each cell runs a small crowded cluster for a fixed number of steps and records one of:
survived, NaN (or diverged), CG failed, energy grew (damping on and gravity off, so the
energy must not grow). Columns compare the variants the model offers: clamped vs exact
Jacobian, implicit vs explicit, the thesis's right-hand side vs the correct one, and
the two contact rules.
"""
from __future__ import annotations

import numpy as np

from ..errors import SimulationError
from ..sim.solver import FoamSolver
from ..sim.model import Model, default_mass, initial_state, params_from_scene
from ..scene.schema import defaults

VARIANTS = {
    "BE clamped": {},
    "BE exact": {"jacobian": "exact"},
    "thesis RHS": {"integrator": "thesis"},
    "symplectic": {"integrator": "symplectic-euler"},
    "BE overlap rule": {"contacts": "overlap"},
}
OUTCOMES = ("survived", "energy grew", "CG failed", "NaN")
R = 0.05
H = 0.01


def cluster(count: int, crowd: float, ratio: float, seed: int = 0):
    """Positions (count, 3) and radii (count,) of a crowded test cluster.

    Up to 12 bubbles: a bubble of radius R with neighbours of radius R / ratio around it,
    each at ``crowd`` x its rest distance (0 = all centres coincide). More bubbles: a
    random ball, squeezed by ``crowd``.
    """
    rng = np.random.default_rng(seed)
    radii = np.full(count, R / ratio)
    radii[0] = R
    dirs = rng.normal(size=(count, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    rest = np.sqrt(R ** 2 + radii ** 2 - R * radii)
    pos = dirs * (crowd * rest)[:, None]
    pos[0] = 0.0
    if count > 12:      # larger counts: a crowded random ball instead of a star
        pos = rng.uniform(-1, 1, (count, 3)) * (0.45 * R * count ** (1 / 3)) * max(crowd, 0.05)
        radii = rng.uniform(0.8 * R, 1.2 * R, count)
    return pos, radii


def make_model(pos, radii, k_s, h, **variant) -> Model:
    sim = defaults()["simulation"]
    sim.update(dt=h, stiffness=k_s, gravity=False, volume="free-radius")
    for key, value in variant.items():
        sim[key] = value
    n = len(radii)
    return Model(radii=radii, masses=default_mass(radii), smoky=np.zeros(n, bool),
                 spawn=np.zeros(n), p0=pos, v0=np.zeros((n, 3)), params=params_from_scene(sim))


def outcome(model: Model, steps: int) -> str:
    solver = FoamSolver(model)
    state = initial_state(model)
    e0 = solver.energy(state)
    try:
        for _ in range(steps):
            state = solver.step(state)
    except SimulationError as exc:
        return "CG failed" if "CG" in str(exc) or "direct" in str(exc) else "NaN"
    e1 = solver.energy(state)
    return "energy grew" if e1 > e0 * (1 + 1e-3) + 1e-15 else "survived"


def run_stability(quick: bool, echo=None) -> dict:
    steps = 30 if quick else 100
    m = float(default_mass(R))
    sigmas = [1e-2, 1e-1, 1, 10, 1e2, 1e4, 1e6] if not quick else [1e-2, 1, 1e2, 1e4]
    sweeps = {
        "stiffness k_s h²/m": [(s, dict(k_s=s * m / H ** 2)) for s in sigmas],
        "step size h (s)": [(h, dict(h=h)) for h in ((0.001, 0.01, 0.05) if quick else
                                                     (0.001, 0.003, 0.01, 0.03, 0.1))],
        "radius ratio": [(q, dict(ratio=q)) for q in ((1, 10, 100) if quick else (1, 2, 5, 10, 30, 100))],
        "crowding (start / rest distance)": [(c, dict(crowd=c)) for c in
                                             ((1.0, 0.4, 0.0) if quick else (1.0, 0.7, 0.4, 0.1, 0.0))],
        "bubble count": [(c, dict(count=c)) for c in ((10, 100) if quick else
                                                      (10, 100, 1000, 10_000, 100_000))],
    }
    out = {"steps": steps, "variants": list(VARIANTS), "outcomes": list(OUTCOMES), "sweeps": {}}
    for name, rows in sweeps.items():
        if echo:
            echo(f"  stability: {name}")
        table = []
        for value, kw in rows:
            count = kw.get("count", 8)
            pos, radii = cluster(count, kw.get("crowd", 0.6), kw.get("ratio", 1.0))
            k_s, h = kw.get("k_s", 40.0), kw.get("h", H)
            cells = {}
            for label, variant in VARIANTS.items():
                if count > 1000 and label not in ("BE clamped", "symplectic"):
                    continue          # the big counts: the default and the explicit baseline
                cells[label] = outcome(make_model(pos, radii, k_s, h, **variant),
                                       steps if count <= 1000 else (5 if count <= 10_000 else 2))
            table.append({"value": value, "cells": cells})
        out["sweeps"][name] = table
    return out
