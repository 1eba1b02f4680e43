"""Error against run time (a work-precision diagram) of the integrators, on scenes where
things happen: in each horizon but the stiff pair's, bubbles move a radius or more (the
report says how far).

Each configuration runs a scene from the same start to exactly T (every step size
divides T); its error is the mean distance of the bubbles from a reference at T, in mean
bubble radii, and a run whose error passes one radius has *diverged*. The reference is
independent where it can be: where the contact set stays fixed to T, scipy's Radau
(implicit, order 5) at rtol 1e-10 with the exact sparse Jacobian integrates the ODE; where
contacts change (a switching right-hand side stalls any high-order method), the reference
is the same scheme at a step far below the smallest timed one (self-convergence, said as
such in the report). The scenes keep their free radii (volume: free-radius), so that the
reference integrates the ODE the step discretises and the volume solve's own one-step
lag is not counted. Timings are the median of repeated runs, with their spread.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
from scipy.integrate import solve_ivp

from ..errors import SimulationError
from ..scene.loader import load_scene_text
from ..sim.contacts import ContactFinder
from ..sim.forces import Springs, anchor_forces, damping_forces, degrees, laplacian_weights
from ..sim.solver import FoamSolver
from ..sim.model import build_model, initial_state


@dataclass(frozen=True)
class AccuracyScene:
    text: str              # the scene (volume: free-radius)
    T: float               # s, the horizon: a multiple of every step size timed
    start: str = "scene"   # how the start is made: "scene" or "calmed" (_start)
    reference: str = "self"     # "radau" (contacts fixed to T) or "self" (self-convergence)


SCENES = {
    "stiff-two": AccuracyScene("""
        name: stiff two-bubble case (k_s h²/m ~ 700 at h = 0.01)
        simulation: {stiffness: 5000, gravity: false, volume: free-radius}
        bubbles:
          - {position: [0, 0, 0], radius: 0.05}
          - {position: [0.032, 0.004, 0], radius: 0.04}
    """, 0.04, reference="radau"),
    "drifting-pair": AccuracyScene("""
        name: two bubbles in contact drifting a radius and ringing against each other, lightly
          damped and soft (h·omega from 0.02 to 0.3 over the timed steps; the contact stays)
        simulation: {stiffness: 0.05, gravity: false, volume: free-radius,
                     damping: {viscous: 0.0001, laplacian: 0.0005}}
        bubbles:
          - {position: [0, 0, 0], radius: 0.05, velocity: [0.25, 0, 0]}
          - {position: [0.035, 0.004, 0], radius: 0.04, velocity: [0.25, 0.02, 0]}
    """, 0.4, reference="radau"),
    "sequence": AccuracyScene("""
        name: the sequence scene's first arrivals (scenes/sequence.yaml, to t = 1.6 s, free radii)
        simulation: {gravity: false, volume: free-radius, damping: {viscous: 0.0001, laplacian: 1.0}}
        bubbles:
          - {position: [0.0, 0.0, 0.0], radius: 0.05}
          - {position: [0.299, 0.030, 0.000], radius: 0.04, velocity: [-0.2488, -0.0249, -0.0000], spawn: 0.3}
          - {position: [-0.299, -0.030, -0.000], radius: 0.04, velocity: [0.2488, 0.0249, 0.0000], spawn: 0.3}
          - {position: [0.030, 0.298, 0.015], radius: 0.035, velocity: [-0.0248, -0.2485, -0.0124], spawn: 1.1}
          - {position: [-0.030, -0.298, -0.015], radius: 0.035, velocity: [0.0248, 0.2485, 0.0124], spawn: 1.1}
    """, 1.6),
    "foam-120": AccuracyScene("""
        name: a 120-bubble foam falling and settling as it falls (scenes/foam-120.yaml's foam,
          calmed for 1 s without gravity and stopped, then let fall; free radii)
        simulation: {stiffness: 40, volume: free-radius}
        foam: [{count: 120, radius: [0.03, 0.05], seed: 5}]
    """, 0.4, start="calmed"),
}
SCENE_STARTS = {scene.text: scene.start for scene in SCENES.values()}
FULL_STEPS = [0.02, 0.01, 0.005, 0.0025, 0.00125]
QUICK_STEPS = [0.01, 0.005, 0.0025]
QUICK_SCENES = ("drifting-pair", "sequence")
SELF_REFERENCE_REFINE = 8     # the self-convergence reference steps 8x below the smallest step
DIVERGED = 1.0                # radii: an error past this is no solution
ASYMPTOTIC = 0.2              # successive local orders within this of each other
TARGETS = (1e-2, 1e-3)        # radii: the cheapest configuration below each


def steps_to(T: float, h: float) -> int:
    """The number of steps of h that end exactly at T; raises where h does not divide T."""
    steps = int(round(T / h))
    if abs(steps * h - T) > 1e-9 * T:
        raise ValueError(f"dt = {h:g} does not divide T = {T:g}")
    return steps


def _model(text: str, **sim):
    data = load_scene_text(text).data
    data["simulation"].update({k: v for k, v in sim.items() if k != "solver"})
    data["simulation"]["solver"].update(sim.get("solver", {}))
    model = build_model(data)
    p0, v0 = _start(text)
    model.p0[:], model.v0[:] = p0, v0
    return model


_STARTS: dict = {}


def _start(text: str):
    """Initial state of a test scene: the scene's own, or for a foam (``calmed``) the grown foam after 1 s at dt = 0.01 without gravity, at rest (a grown
    foam's first milliseconds are an explosion of overlaps at metres a second, which
    only steps of ~1e-5 s resolve)."""
    if text not in _STARTS:
        model = build_model(load_scene_text(text).data)
        p, v = model.p0.copy(), model.v0.copy()
        if SCENE_STARTS.get(text) == "calmed":
            model.params = replace(model.params, gravity=np.zeros(3), dt=0.01)
            solver, state = FoamSolver(model), initial_state(model)
            for _ in range(100):
                state = solver.step(state)
            p, v = state.p.copy(), np.zeros_like(state.v)
        _STARTS[text] = (p, v)
    return _STARTS[text]


def _contacts(model, p):
    """The springs at p as the solver finds them: (i, j, weights)."""
    return ContactFinder(model.radii, model.params.contacts).springs(p, np.ones(model.n, bool))


def radau_reference(model, T: float):
    """(positions (n, 3) at T, whether the contact set stayed fixed) from Radau at rtol 1e-10."""
    n, prm = model.n, model.params
    minv = 1.0 / np.repeat(model.masses, 3)
    alive = np.ones(n, bool)
    a_idx, a_pt, a_k = model.anchor_index, model.anchor_point, model.anchor_k
    i0, j0, w0 = _contacts(model, model.p0)      # held fixed: an ODE with one contact set

    def rhs(t, y):
        p, v = y[:3 * n].reshape(n, 3), y[3 * n:].reshape(n, 3)
        i, j = i0, j0
        f = Springs(p, model.radii, i, j, w0).forces(prm.stiffness, n)
        f += damping_forces(v, i, j, degrees(i, j, n), prm.c_vis, prm.c_lap, alive)
        f += anchor_forces(p, a_idx, a_pt, a_k, n) + model.masses[:, None] * prm.gravity
        return np.concatenate([v.ravel(), minv * f.ravel()])

    def jac(t, y):
        p = y[:3 * n].reshape(n, 3)
        i, j = i0, j0
        deg = degrees(i, j, n)
        K = Springs(p, model.radii, i, j, w0).stiffness_blocks(prm.stiffness, clamped=False)
        rows, cols, vals = [], [], []

        def block(r_, c_, b):
            rr, cc = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")
            rows.append((3 * r_[:, None, None] + rr).ravel())
            cols.append((3 * c_[:, None, None] + cc).ravel())
            vals.append(b.reshape(-1))
        block(i, j, K), block(j, i, K), block(i, i, -K), block(j, j, -K)
        if len(a_idx):
            block(a_idx, a_idx, -a_k[:, None, None] * np.eye(3)[None])
        dfdp = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(3 * n, 3 * n))
        w = prm.c_lap * laplacian_weights(i, j, deg) if len(i) else np.zeros(0)
        d = -(prm.c_vis + prm.c_lap * (deg > 0))
        dfdv = sp.coo_matrix((np.concatenate([np.repeat(d, 3), np.repeat(w, 3), np.repeat(w, 3)]),
                              (np.concatenate([np.arange(3 * n), (3 * i[:, None] + np.arange(3)).ravel(),
                                               (3 * j[:, None] + np.arange(3)).ravel()]),
                               np.concatenate([np.arange(3 * n), (3 * j[:, None] + np.arange(3)).ravel(),
                                               (3 * i[:, None] + np.arange(3)).ravel()]))),
                             shape=(3 * n, 3 * n))
        mi = sp.diags(minv)
        return sp.bmat([[None, sp.identity(3 * n)], [mi @ dfdp, mi @ dfdv]], format="csc")

    y0 = np.concatenate([model.p0.ravel(), model.v0.ravel()])
    scale = float(model.radii.mean())
    sol = solve_ivp(rhs, (0.0, T), y0, method="Radau", rtol=1e-10, atol=1e-12 * scale, jac=jac,
                    dense_output=True)
    if not sol.success:
        raise RuntimeError(f"reference solve failed: {sol.message}")
    key0 = dict(zip(zip(i0.tolist(), j0.tolist()), w0.tolist()))

    def same_springs(t):
        i, j, w = _contacts(model, sol.sol(t)[:3 * n].reshape(n, 3))
        now = dict(zip(zip(i.tolist(), j.tolist()), w.tolist()))
        return now.keys() == key0.keys() and all(abs(now[k] - key0[k]) < 1e-9 for k in now)
    fixed = all(same_springs(t) for t in np.linspace(0.0, T, 21))
    return sol.y[:3 * n, -1].reshape(n, 3), fixed


def run_config(text: str, T: float, h: float, repeats: int, **sim):
    """One configuration to exactly T: {outcome, state, t_end, steps, seconds (median of
    ``repeats``), spread (max - min), cg_iterations}."""
    model = _model(text, dt=h, steps=steps_to(T, h), **sim)
    times, iters, state = [], 0, None
    for _ in range(repeats):
        solver = FoamSolver(model)
        state = initial_state(model)
        t0 = time.perf_counter()
        try:
            for _ in range(model.params.steps):
                state = solver.step(state)
        except (SimulationError, ArithmeticError, ValueError) as exc:
            # a configuration that fails is a result, not a crash
            return {"outcome": "NaN" if "NaN" in str(exc) else "failed",
                    "why": str(exc).splitlines()[0], "seconds": None}
        times.append(time.perf_counter() - t0)
        iters = solver.cg_iterations
    return {"outcome": "ok", "state": state, "t_end": state.t, "steps": state.step,
            "seconds": float(np.median(times)),
            "spread": float(np.max(times) - np.min(times)) if len(times) > 1 else None,
            "cg_iterations": iters}


def fitted_order(runs: list[dict]):
    """(order, dts used) of backward Euler's errors, fitted only over the asymptotic
    end: from the three smallest steps on, as long as each local order (from one step
    size to the next) agrees with the others within ASYMPTOTIC; (None, []) where even
    the three smallest do not (not asymptotic yet, or at the reference's floor)."""
    be = sorted((r for r in runs if r["config"] == "backward-euler" and r.get("error")
                 and r["outcome"] == "ok"), key=lambda r: r["dt"])
    if len(be) < 3:
        return None, []
    h = np.log([r["dt"] for r in be])
    e = np.log([r["error"] for r in be])
    local = np.diff(e) / np.diff(h)
    k = 2                                     # local orders of the points used: local[:k]
    if np.ptp(local[:k]) > ASYMPTOTIC:
        return None, []
    while k < len(local) and np.ptp(local[:k + 1]) <= ASYMPTOTIC:
        k += 1
    order = float(np.polyfit(h[:k + 1], e[:k + 1], 1)[0])
    return order, [r["dt"] for r in be[:k + 1]]


def local_orders(runs: list[dict]) -> list[dict]:
    """Backward Euler's order from each step size to the next smaller: [{dt, order}]."""
    be = sorted((r for r in runs if r["config"] == "backward-euler" and r.get("error")
                 and r["outcome"] == "ok"), key=lambda r: -r["dt"])
    return [{"dt": b["dt"], "order": float(np.log(a["error"] / b["error"]) / np.log(a["dt"] / b["dt"]))}
            for a, b in zip(be, be[1:])]


def cheapest(runs: list[dict]) -> dict:
    """{target: the fastest run whose error is below it, or None}, per TARGETS."""
    out = {}
    for target in TARGETS:
        ok = [r for r in runs if r["outcome"] == "ok" and r.get("error") is not None
              and r["error"] < target and r.get("seconds")]
        best = min(ok, key=lambda r: r["seconds"]) if ok else None
        out[f"{target:g}"] = None if best is None else {
            "config": best["config"], "dt": best["dt"], "seconds": best["seconds"],
            "error": best["error"]}
    return out


def _reference(scene: AccuracyScene, base, steps) -> tuple[np.ndarray, str, bool]:
    """(positions at T, what the reference is, whether contacts stayed fixed)."""
    if scene.reference == "radau":
        ref, fixed = radau_reference(base, scene.T)
        if not fixed:
            raise RuntimeError("a Radau reference's scene changed its contacts before T")
        return ref, "scipy Radau rtol 1e-10, exact Jacobian (contacts fixed to T)", True
    h = min(steps) / SELF_REFERENCE_REFINE
    res = run_config(scene.text, scene.T, h, 1)
    if res["outcome"] != "ok":
        raise RuntimeError(f"the self-convergence reference failed: {res['why']}")
    return res["state"].p, (f"self-convergence: backward Euler (default solver) at dt = {h:g}, "
                            "contacts change"), False


def run_accuracy(quick: bool, echo=None) -> dict:
    steps = QUICK_STEPS if quick else FULL_STEPS
    repeats = 1 if quick else 3
    names = QUICK_SCENES if quick else tuple(SCENES)
    out = {"steps": steps, "repeats": repeats, "diverged_above": DIVERGED, "scenes": {}}
    for name in names:
        scene = SCENES[name]
        if echo:
            echo(f"  accuracy {name}: reference ...")
        base = _model(scene.text)
        if scene.reference == "radau":
            base.spawn[:] = 0.0         # everyone present: the reference sees the same system
        ref, what, fixed = _reference(scene, base, steps)
        scale = float(base.radii.mean())
        moved = np.linalg.norm(ref - base.p0, axis=1) / base.radii
        runs = []

        def add(label, h, **sim):
            res = run_config(scene.text, scene.T, h, repeats, **sim)
            row = {"config": label, "dt": h, "outcome": res["outcome"], "seconds": res["seconds"],
                   "spread": res.get("spread"), "t_end": res.get("t_end"), "steps": res.get("steps")}
            if res["outcome"] == "ok":
                err = float(np.mean(np.linalg.norm(res["state"].p - ref, axis=1))) / scale
                row.update(error=err if np.isfinite(err) else None, cg_iterations=res["cg_iterations"])
                if not np.isfinite(err):
                    row["outcome"] = "NaN"
                elif err > DIVERGED:
                    row["outcome"] = "diverged"
            else:
                row["why"] = res["why"]
            runs.append(row)

        for integ in ("backward-euler", "thesis", "symplectic-euler"):
            for h in steps:
                add(integ, h, integrator=integ)
        for h in steps:
            add("backward-euler exact-jacobian", h, jacobian="exact")
        mid = steps[len(steps) // 2]
        for rtol in ((1e-2, 1e-6) if quick else (1e-2, 1e-4, 1e-6, 1e-9)):
            add(f"backward-euler rtol={rtol:g}", mid, solver={"rtol": rtol})
        for pc in ("none", "jacobi", "block-jacobi"):
            add(f"backward-euler preconditioner={pc}", mid, solver={"preconditioner": pc})
        add("backward-euler direct", mid, solver={"method": "direct"})
        order, used = fitted_order(runs)
        out["scenes"][name] = {"T": scene.T, "bubbles": base.n, "runs": runs, "reference": what,
                               "reference_contacts_fixed": fixed,
                               "moved_radii": {"median": float(np.median(moved)),
                                               "max": float(moved.max())},
                               "backward_euler_order": order, "order_from_dts": used,
                               "local_orders": local_orders(runs),
                               "cheapest": cheapest(runs)}
    return out
