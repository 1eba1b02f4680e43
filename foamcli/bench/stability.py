"""Where the integrator breaks: stiff and extreme cases, each judged by its physics.

Each cell steps a crowded cluster for the number of steps its sweep's header says and
gets one verdict (VERDICTS, in the order they are tried; CRITERIA says each in words
and is printed under the tables):

- *NaN*: a position or velocity became NaN or infinite, or a numerical fault.
- *solver failed*: the linear solve of a step did not converge.
- *blew apart*: a bubble faster than anything the start can give it (the start's
  kinetic and spring energy, all of it in that one bubble, twice over; damping and
  gravity off, so nothing else can), a bubble that moved 100 radii in one step (the
  solver stops there), or the cluster torn into more pieces than it started as
  (pieces: the components of the graph of overlapping spheres).
- *over-damped*: it lost its motion far faster than the physics does. The reference is
  the same cluster under the same contact rule, stepped by backward Euler (clamped) at a
  tenth of the step (a quarter above 100 bubbles) to the same time; this run's kinetic
  and spring energy at the end is below a quarter of the reference's and fell by more
  than twice as many e-folds: the ringing the physics keeps, damped out by the scheme.
- *stable*: none of these.

The columns are the variants the model offers: clamped vs exact Jacobian, implicit vs
explicit, the thesis's right-hand side vs the correct one, and the two contact rules.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..errors import SimulationError
from ..sim.model import Model, default_mass, initial_state, params_from_scene
from ..sim.solver import FoamSolver
from ..scene.schema import defaults

VARIANTS = {
    "BE clamped": {},
    "BE exact": {"jacobian": "exact"},
    "thesis RHS": {"integrator": "thesis"},
    "symplectic": {"integrator": "symplectic-euler"},
    "BE overlap rule": {"contacts": "overlap"},
}
VERDICTS = ("stable", "over-damped", "blew apart", "solver failed", "NaN")
CRITERIA = {
    "NaN": "a position or velocity became NaN or infinite, or a numerical fault",
    "solver failed": "the linear solve of a step did not converge",
    "blew apart": "a bubble faster than the start's kinetic and spring energy can make it "
                  "(all of it in that bubble, x2; damping and gravity off), one that moved "
                  "100 radii in a step (the solver stops there), or the cluster torn into "
                  "more pieces (components of overlapping spheres) than it started as and "
                  "than the reference ends in",
    "over-damped": "kinetic + spring energy at the end below a quarter of the reference's, "
                   "fallen by more than twice its e-folds (reference: the same contact rule, "
                   "backward Euler clamped at a tenth of the step, a quarter above 100 "
                   "bubbles, to the same time)",
    "stable": "none of these",
}
R = 0.05            # m, the cluster's main radius
H = 0.01            # s, the step where a sweep does not vary it
K_S = 40.0          # N/m, the stiffness where a sweep does not vary it
SPEED_MARGIN = 2.0
OVERDAMPED_RATIO = 0.25     # energy left, against the reference's
OVERDAMPED_EFOLDS = 2.0     # e-folds lost, against the reference's


def refinement(count: int) -> int:
    """How much finer the reference steps: a tenth, a quarter above 100 bubbles."""
    return 10 if count <= 100 else 4


def cluster(count: int, crowd: float, ratio: float, seed: int = 0):
    """Positions (count, 3) and radii (count,) of a crowded test cluster.

    Up to 12 bubbles: a bubble of radius R with neighbours of radius R / ratio around it,
    each at ``crowd`` x its rest distance (0 = all centres coincide). More bubbles: a
    random ball of radii [0.8 R, 1.2 R] squeezed by ``crowd`` (0 = all at one point).
    """
    rng = np.random.default_rng(seed)
    if count > 12:
        radii = rng.uniform(0.8 * R, 1.2 * R, count)
        pos = rng.uniform(-1, 1, (count, 3)) * (0.45 * R * count ** (1 / 3)) * crowd
        return pos, radii
    radii = np.full(count, R / ratio)
    radii[0] = R
    dirs = rng.normal(size=(count, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    rest = np.sqrt(R ** 2 + radii ** 2 - R * radii)
    pos = dirs * (crowd * rest)[:, None]
    pos[0] = 0.0
    return pos, radii


def make_model(pos, radii, k_s, h, steps, **variant) -> Model:
    sim = defaults()["simulation"]
    sim.update(dt=h, steps=steps, stiffness=k_s, gravity=False, volume="free-radius")
    sim.update(variant)
    n = len(radii)
    return Model(radii=radii, masses=default_mass(radii), smoky=np.zeros(n, bool),
                 spawn=np.zeros(n), p0=pos, v0=np.zeros((n, 3)), params=params_from_scene(sim))


def pieces(p: np.ndarray, radii: np.ndarray) -> int:
    """How many pieces the cluster is in: components of the overlapping-spheres graph."""
    pairs = cKDTree(p).query_pairs(2.0 * radii.max(), output_type="ndarray")
    if len(pairs):
        i, j = pairs.T
        pairs = pairs[np.linalg.norm(p[i] - p[j], axis=1) < radii[i] + radii[j]]
    n = len(p)
    graph = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[0]


def energies(solver: FoamSolver, state) -> tuple[float, float]:
    """(kinetic, spring) energy, J (gravity is off in these cases)."""
    kinetic = 0.5 * float(np.sum(solver.model.masses * np.sum(state.v ** 2, axis=1)))
    return kinetic, solver.energy(state) - kinetic


def run_case(model: Model, steps: int) -> dict:
    """Step ``model`` ``steps`` times: {verdict, why, steps, energy0, energy, pieces0,
    pieces}. ``verdict`` is what stopped it (NaN, solver failed, blew apart), or None:
    ``judge`` decides the rest against the reference."""
    solver = FoamSolver(model)
    state = initial_state(model)
    energy0 = sum(energies(solver, state))
    with np.errstate(over="ignore", invalid="ignore"):
        limit = SPEED_MARGIN * np.sqrt(2.0 * energy0 / model.masses) + 1e-12
    out = {"steps": 0, "energy0": energy0, "pieces0": pieces(state.p, model.radii),
           "verdict": None, "why": ""}
    for k in range(steps):
        try:
            state = solver.step(state)
        except SimulationError as exc:
            text = str(exc).splitlines()[0]
            verdict = ("solver failed" if "CG" in text or "direct" in text
                       else "blew apart" if "diverged" in text else "NaN")
            return {**out, "steps": k, "verdict": verdict, "why": text.split(": ", 1)[-1]}
        speed = np.linalg.norm(state.v, axis=1)
        if np.any(speed > limit):
            worst = int(np.argmax(speed / limit))
            return {**out, "steps": k + 1, "verdict": "blew apart",
                    "why": f"bubble {worst} at {speed[worst] / limit[worst] * SPEED_MARGIN:.3g}x "
                           "the speed the start's energy allows"}
    return {**out, "steps": steps, "energy": sum(energies(solver, state)),
            "pieces": pieces(state.p, model.radii)}


def reference(pos, radii, k_s, h, steps, contacts, damping) -> dict | None:
    """The reference run: backward Euler (clamped) under ``contacts`` at h / refinement to
    the same time; None where it stopped itself."""
    fine = steps * refinement(len(radii))
    res = run_case(make_model(pos, radii, k_s, h * steps / fine, fine, contacts=contacts,
                              damping=damping), fine)
    return None if res["verdict"] else res


def judge(res: dict, ref: dict | None) -> tuple[str, str]:
    """(verdict, why) of a run against its reference (CRITERIA)."""
    if res["verdict"]:
        return res["verdict"], res["why"]
    torn_limit = max(res["pieces0"], ref["pieces"] if ref else 0)
    if res["pieces"] > torn_limit:
        return "blew apart", (f"{res['pieces0']} piece(s) became {res['pieces']}"
                              + (f" (the reference: {ref['pieces']})" if ref else ""))
    if ref is not None and res["energy"] < OVERDAMPED_RATIO * ref["energy"]:
        lost, lost_ref = (np.log(res["energy0"] / max(e, 1e-300)) for e in (res["energy"], ref["energy"]))
        if lost > OVERDAMPED_EFOLDS * max(lost_ref, 0.0):
            return "over-damped", (f"energy {res['energy'] / ref['energy']:.2g}x the reference's "
                                   f"({lost:.3g} e-folds lost, the reference {lost_ref:.3g})")
    return "stable", ""


def cell(pos, radii, k_s, h, steps, variant, references) -> dict:
    res = run_case(make_model(pos, radii, k_s, h, steps, **variant), steps)
    verdict, why = judge(res, references[variant.get("contacts", "walls")])
    return {"verdict": verdict, "why": why, "steps": res["steps"]}


def sweeps(quick: bool) -> dict:
    """{sweep name: [(value, case keywords)]}: the extremes, sparser with ``quick``."""
    m = float(default_mass(R))
    sigmas = [1e-2, 1, 1e2, 1e4] if quick else [1e-2, 1e-1, 1, 10, 1e2, 1e4, 1e6, 1e8]
    return {
        "stiffness k_s h²/m": [(s, dict(k_s=s * m / H ** 2)) for s in sigmas],
        "step size h (s)": [(h, dict(h=h)) for h in ((0.001, 0.01, 0.1, 1.0) if quick else
                                                     (0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0))],
        "radius ratio": [(q, dict(ratio=q)) for q in ((1, 10, 100) if quick else
                                                      (1, 2, 5, 10, 30, 100, 300, 1000))],
        "crowding (start / rest distance)": [(c, dict(crowd=c)) for c in
                                             ((1.0, 0.4, 0.0) if quick else (1.0, 0.7, 0.4, 0.1, 0.0))],
        "damping (x the default)": [(d, dict(damping=d)) for d in
                                    ((0, 1) if quick else (0, 0.01, 0.1, 1, 10, 100))],
        "bubbles in a crowded ball (0.6)": [(c, dict(count=c)) for c in
                                            ((10, 100) if quick else (10, 100, 1000))],
        "bubbles started at one point": [(c, dict(count=c, crowd=0.0)) for c in
                                         ((10, 100) if quick else (10, 100, 1000))],
    }


def run_stability(quick: bool, echo=None) -> dict:
    steps = 30 if quick else 100
    out = {"steps": steps, "variants": list(VARIANTS), "outcomes": list(VERDICTS),
           "criteria": CRITERIA, "sweeps": {}, "details": {}}
    damping0 = defaults()["simulation"]["damping"]
    for name, rows in sweeps(quick).items():
        if echo:
            echo(f"  stability: {name}")
        table, details = [], []
        for value, kw in rows:
            pos, radii = cluster(kw.get("count", 8), kw.get("crowd", 0.6), kw.get("ratio", 1.0))
            k_s, h = kw.get("k_s", K_S), kw.get("h", H)
            scale = kw.get("damping", 1.0)
            damping = {key: scale * c for key, c in damping0.items()}
            case = dict(pos=pos, radii=radii, k_s=k_s, h=h, steps=steps)
            refs = {rule: reference(**case, contacts=rule, damping=damping) for rule in ("walls", "overlap")}
            cells = {label: cell(**case, variant={**variant, "damping": damping}, references=refs)
                     for label, variant in VARIANTS.items()}
            table.append({"value": value, "steps": steps,
                          "cells": {label: c["verdict"] for label, c in cells.items()}})
            details.append({"value": value, "cells": cells})
        out["sweeps"][name] = table
        out["details"][name] = details
    return out
