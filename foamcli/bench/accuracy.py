"""Error against run time (a work-precision diagram) of the integrators.

Fixed test scenes are run to time T with each configuration; the error is the mean
distance of the bubbles from a reference solution of the same model, in mean bubble
radii. The scenes keep their free radii (volume: free-radius): the reference integrates
the ODE of fixed radii. The reference is computed independently: scipy's Radau (implicit, order 5) at
rtol 1e-10 on the first-order system dp/dt = v, M dv/dt = f(p, v) with the exact sparse
Jacobian. The scenes and end times are chosen so that the contact set does not change
before T (a switching right-hand side would stall any high-order method); the reference
checks that on its dense output and says so in the report.
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
from scipy.integrate import solve_ivp

from ..scene.loader import load_scene_text
from ..sim.contacts import ContactFinder
from ..sim.forces import Springs, anchor_forces, damping_forces, degrees, laplacian_weights
from ..sim.solver import FoamSolver
from ..sim.model import build_model, initial_state

SCENES = {
    "cube-show": ("""
        name: settled cube Bubble Show, set ringing (the start is the settled formation
          with random velocities; see _start)
        simulation: {stiffness: 40, gravity: [0, -9.78, 0], volume: free-radius}
        formations: [{kind: cube, interval: 0, frame: {stiffness: 40}}]
    """, 0.1),
    "foam-120": ("""
        name: 120-bubble foam
        simulation: {stiffness: 40, gravity: false, volume: free-radius}
        foam: [{count: 120, radius: [0.03, 0.05], seed: 5}]
    """, 0.03),
    "stiff-two": ("""
        name: stiff two-bubble case (k_s h²/m ~ 700 at h = 0.01)
        simulation: {stiffness: 5000, gravity: false, volume: free-radius}
        bubbles:
          - {position: [0, 0, 0], radius: 0.05}
          - {position: [0.032, 0.004, 0], radius: 0.04}
    """, 0.05),
}
FULL_STEPS = [0.02, 0.01, 0.005, 0.0025, 0.00125]
QUICK_STEPS = [0.01, 0.005, 0.0025]
# smaller steps for backward Euler where it is still pre-asymptotic at FULL_STEPS: in the
# cube show the frame's stiff modes (h·omega > 0.1) are damped away by the scheme itself,
# so the error sits at the size of that ringing (~2e-5 radii) until h ~ 1e-4
DEEP_STEPS = {"cube-show": [2.5e-4, 1e-4, 4e-5]}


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
    """Initial state of a test scene. A formation starts settled (300 steps of the default
    integrator from its slots) and is set ringing with random velocities of 2 cm/s: the
    violent first pull of the outer bubbles on each other is not what the diagram is about."""
    if text not in _STARTS:
        model = build_model(load_scene_text(text).data)
        p, v = model.p0.copy(), model.v0.copy()
        if len(model.anchor_index):
            model.params = type(model.params)(**{**model.params.__dict__, "steps": 300})
            solver, state = FoamSolver(model), initial_state(model)
            for _ in range(300):
                state = solver.step(state)
            p = state.p
            v = np.random.default_rng(0).normal(0.0, 0.02, p.shape)
        _STARTS[text] = (p, v)
    return _STARTS[text]


def _contacts(model, p):
    """The springs at p as the solver finds them: (i, j, weights)."""
    return ContactFinder(model.radii, model.params.contacts).springs(p, np.ones(model.n, bool))


def reference(model, T: float):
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
    """One configuration to time T: {outcome, state, seconds (best of repeats), cg_iterations}."""
    model = _model(text, dt=h, steps=int(round(T / h)), **sim)
    best, iters, state = np.inf, 0, None
    for _ in range(repeats):
        solver = FoamSolver(model)
        state = initial_state(model)
        t0 = time.perf_counter()
        try:
            for _ in range(model.params.steps):
                state = solver.step(state)
        except Exception as exc:     # a diverged configuration is a result, not a crash
            return {"outcome": type(exc).__name__, "seconds": None}
        best = min(best, time.perf_counter() - t0)
        iters = solver.cg_iterations
    return {"outcome": "ok", "state": state, "seconds": best, "cg_iterations": iters}


def run_accuracy(quick: bool, echo=None) -> dict:
    steps = QUICK_STEPS if quick else FULL_STEPS
    repeats = 1 if quick else 3
    scenes = {"stiff-two": SCENES["stiff-two"], "cube-show": SCENES["cube-show"]} if quick else SCENES
    out = {"steps": steps, "scenes": {}}
    for name, (text, T) in scenes.items():
        if echo:
            echo(f"  accuracy {name}: reference ...")
        base = _model(text)
        # all bubbles enter at t = 0 here, so the reference sees the same system
        base.spawn[:] = 0.0
        ref, fixed = reference(base, T)
        scale = float(base.radii.mean())
        runs = []

        def add(label, h, **sim):
            res = run_config(text, T, h, repeats, **sim)
            row = {"config": label, "dt": h, "outcome": res["outcome"], "seconds": res["seconds"]}
            if res["outcome"] == "ok":
                err = float(np.mean(np.linalg.norm(res["state"].p - ref, axis=1))) / scale
                row.update(error=err if np.isfinite(err) else None, cg_iterations=res["cg_iterations"])
                if not np.isfinite(err):
                    row["outcome"] = "NaN"
            runs.append(row)

        for integ in ("backward-euler", "thesis", "symplectic-euler"):
            for h in steps + (DEEP_STEPS.get(name, []) if integ == "backward-euler" and not quick else []):
                add(integ, h, integrator=integ)
        for h in steps:
            add("backward-euler exact-jacobian", h, jacobian="exact")
        mid = steps[len(steps) // 2]
        for rtol in ((1e-2, 1e-6) if quick else (1e-2, 1e-4, 1e-6, 1e-9)):
            add(f"backward-euler rtol={rtol:g}", mid, solver={"rtol": rtol})
        for pc in ("none", "jacobi", "block-jacobi"):
            add(f"backward-euler preconditioner={pc}", mid, solver={"preconditioner": pc})
        add("backward-euler direct", mid, solver={"method": "direct"})
        # the order from the three smallest steps (the asymptotic end)
        be = sorted((r for r in runs if r["config"] == "backward-euler" and r.get("error")),
                    key=lambda r: r["dt"])[:3]
        order = None
        if len(be) >= 2:
            order = float(np.polyfit(np.log([r["dt"] for r in be]), np.log([r["error"] for r in be]), 1)[0])
        out["scenes"][name] = {"T": T, "bubbles": base.n, "runs": runs,
                               "reference": "scipy Radau rtol 1e-10, exact Jacobian",
                               "reference_contacts_fixed": fixed,
                               "backward_euler_order": order}
    return out
