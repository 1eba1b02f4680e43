"""Timing in the thesis's form (model.md §6): bubbles x drawing on / off -> frames per second.

For each size: steps/s of the simulation alone (a random foam settled until it is at
rest or settled, or for a fixed number of steps where that would take hours; the default
contact rule, solver and damping; stepped on from there, the steps that decide walls
again counted), the same stepping one state again and again (every contact decision
reused: what any foam at rest costs), frames/s of the drawing alone (1280x720,
everything on), and frames/s of both, as the thesis's on/off columns; beside them the thesis's own figures
and, up to the size that fits, a faithful re-implementation of the thesis's method
(dense matrices, dense Cholesky, all-pairs contacts) run on this machine.
"""
from __future__ import annotations

import os
import time

import numpy as np

from ..scene.loader import load_scene_text
from ..sim.integrators import FoamSolver
from ..sim.model import State, build_model, initial_state
from .thesis_method import thesis_step

# model.md §6: Intel i7-3537U + AMD Radeon HD 8670M; frames/s with drawing on / off
THESIS_HARDWARE = "Intel Core i7-3537U 2.0 GHz, AMD Radeon HD 8670M (2014)"
THESIS_FPS = {  # bubbles: (dense Cholesky on, off, CG on GPU on, off)
    1: (238, None, 227, None), 5: (115, None, 70, None), 10: (70, None, 70, None),
    15: (65, 150, 68, 145), 30: (42, 48, 56, 70), 50: (12, 13, 23, 28), 60: (8, 8, 18, 22),
    100: (2, 2, 8, 9), 120: (2, 2, 6, 7), 150: (1, 1, 4, 4), 180: (None, None, 1, 1),
}
FULL_SIZES = [1, 5, 10, 15, 30, 50, 60, 100, 120, 150, 180, 1000, 10_000, 100_000]
QUICK_SIZES = [1, 5, 10, 30, 120]
DRAW_LIMIT = 1000            # drawing is timed up to this many bubbles (default: exact surfaces)
THESIS_METHOD_LIMIT = 600    # dense 3n x 3n Cholesky up to this size (n = 600: 1800² doubles)
MAX_SETTLE_STEPS = 1500      # a foam up to 10,000 bubbles settles until it is, at most this long
SETTLE_STEPS_LARGE = 40      # steps a 100,000-bubble foam settles (~15 s each while it moves)
REST_MOVE = 1e-8             # x radius: at rest when no bubble moves this far in a step
CALM_MOVE = 1e-7             # x radius: settled when half the bubbles move less than this,
CREEP_MOVE = 1e-4            # ... none this far (the finder's reuse distance),
SETTLED_FOR = 20             # ... for this many steps in a row
SETTLE_AGAIN = 400           # steps a cached foam may take to settle again under a fresh finder
CACHE = os.path.join(os.path.expanduser("~"), ".cache", "foamsim", "bench")
CACHE_VERSION = 4            # bump when the model changes what a settled foam is (4: default damping)

FOAM_SCENE = """
name: bench foam {n}
simulation: {{gravity: false, stiffness: 50}}
foam: [{{count: {n}, radius: [0.04, 0.06], seed: 11}}]
camera: {{position: [{cam}, {camy}, {cam}], target: [0, 0, 0], fov: 40}}
"""


def bench_model(n: int):
    extent = 0.05 * max(n, 1) ** (1 / 3)
    sc = load_scene_text(FOAM_SCENE.format(n=n, cam=2.2 * extent + 0.1, camy=1.2 * extent + 0.05))
    return sc, build_model(sc)


def how_still(moves: np.ndarray) -> str:
    """"at rest", "settled" or "moving": what steps with these moves (steps, n) in radii
    show. At rest: no bubble moved REST_MOVE radii in a step. Settled: in every step half
    the bubbles moved less than CALM_MOVE and none CREEP_MOVE. A few bubbles of a large
    foam creep on at up to ~3e-5 radii a step: a wall in its ramp is decided again only
    once a bubble has moved the reuse distance, and such a bubble hops for good between
    two decisions of its walls' weights (README, Known gaps)."""
    if len(moves) and np.all(moves.max(axis=1) < REST_MOVE):
        return "at rest"
    if len(moves) and np.all((np.median(moves, axis=1) < CALM_MOVE) & (moves.max(axis=1) < CREEP_MOVE)):
        return "settled"
    return "moving"


def step_until_still(solver, state, max_steps: int):
    """Step until at rest (one step) or settled (SETTLED_FOR steps in a row), at most
    ``max_steps``: (state, steps taken)."""
    calm = taken = 0
    while taken < max_steps:
        before = state.p
        state = solver.step(state)
        taken += 1
        still = how_still(np.linalg.norm(state.p - before, axis=1)[None] / solver.model.radii)
        calm = calm + 1 if still != "moving" else 0
        if still == "at rest" or calm >= SETTLED_FOR:
            break
    return state, taken


def settled_state(model, n: int, max_steps: int, use_cache: bool):
    """A foam of n bubbles stepped until it is at rest or settled (step_until_still), or
    for ``max_steps``: (state, steps taken). Cached on disk: settling is not timed."""
    path = os.path.join(CACHE, f"settled-v{CACHE_VERSION}-{n}-{max_steps}.npz")
    if use_cache and os.path.exists(path):
        z = np.load(path)
        if z["p"].shape == model.p0.shape:
            state = State(z["p"], z["v"], np.ones(n, bool), float(z["t"]), int(z["step"]))
            return state, int(z["step"])
    state, _ = step_until_still(FoamSolver(model), initial_state(model), max_steps)
    if use_cache:
        os.makedirs(CACHE, exist_ok=True)
        np.savez(path, p=state.p, v=state.v, t=state.t, step=state.step)
    return state, state.step


def settle_steps(n: int, quick: bool) -> int:
    """The most steps a bench foam of n bubbles settles before it is timed (not timed
    themselves): 1,000 bubbles settle in some 400 steps, 10,000 within the 1,500 (~10
    minutes), and 100,000 would take hours, so it is timed after SETTLE_STEPS_LARGE, still
    moving."""
    if n <= 1:
        return 0
    return 20 if quick else (MAX_SETTLE_STEPS if n <= 10_000 else SETTLE_STEPS_LARGE)


def _throughput(fn, min_time: float, min_reps: int) -> float:
    """Calls per second over a run of calls (at least ``min_reps``, ``min_time``): what
    stepping a foam on costs, the steps that decide walls again included."""
    fn()                                   # warm-up
    total, reps = 0.0, 0
    while reps < min_reps or total < min_time:
        t = time.perf_counter()
        fn()
        total, reps = total + time.perf_counter() - t, reps + 1
    return reps / total


def _rate(fn, min_time: float, max_reps: int) -> float:
    """Calls per second: best of repeated calls until ``min_time`` has passed."""
    fn()                                   # warm-up (caches, shader compile)
    best, total, reps = np.inf, 0.0, 0
    while reps < max_reps and (total < min_time or reps < 2):
        t = time.perf_counter()
        fn()
        dt = time.perf_counter() - t
        best, total, reps = min(best, dt), total + dt, reps + 1
    return 1.0 / best


def run_timing(quick: bool, ctx=None, echo=None) -> list[dict]:
    sizes = QUICK_SIZES if quick else FULL_SIZES
    min_time = 0.3 if quick else 2.0
    renderer = None
    rows = []
    for n in sizes:
        if echo:
            echo(f"  timing {n} bubbles ...")
        sc, model = bench_model(n)
        state, settled_for = settled_state(model, n, settle_steps(n, quick), use_cache=not quick)
        solver = FoamSolver(model)
        # a fresh finder decides every wall on the present positions, where the settling
        # run's were up to the reuse distance old: the foam shifts a little and settles
        # again before it is timed (untimed, counted in the steps it settled)
        state, again = step_until_still(solver, state, 0 if quick or n > 10_000 else SETTLE_AGAIN)
        settled_for += again
        history = (list(solver.past.changes), solver.past.resting)   # CG's past at ``state``
        box = {"s": state}
        moves = []

        def sim():
            before = box["s"].p
            box["s"] = solver.step(box["s"])
            moves.append(np.linalg.norm(box["s"].p - before, axis=1) / model.radii)
        steps_per_s = _throughput(sim, 2.5 * min_time, 3 if n > 10_000 else 50)
        timed = np.array(moves)
        row = {"bubbles": n, "sim_steps_per_s": steps_per_s, "settle_steps": settled_for,
               # how the foam moved while it was timed
               "foam": how_still(timed) if n > 1 else "–", "max_move": float(timed.max()),
               "median_move": float(np.median(timed)), "cg_iterations": solver.last.cg_iterations,
               "contacts": solver.last.contacts}
        # the floor a foam at rest reaches: steps from one state, so every contact decision
        # and the matrix layout are reused (what the settling foam still re-decides is the
        # rest); each from the state's own past solutions, or CG would start at the answer
        resting = FoamSolver(model)

        def rest_step():
            resting.past.changes[:], resting.past.resting = history
            resting.step(state)
        row["sim_resting_steps_per_s"] = _rate(rest_step, min_time, 50 if n < 10_000 else 10)
        if n <= THESIS_METHOD_LIMIT:
            tbox = {"s": state}

            def dense():
                tbox["s"] = thesis_step(model, tbox["s"])
            row["thesis_method_steps_per_s"] = _rate(dense, min_time, 20)
            row["speedup_vs_thesis_method"] = steps_per_s / row["thesis_method_steps_per_s"]
        if ctx is not None and n <= DRAW_LIMIT:
            from ..render.draw import Renderer, frame_walls
            from ..render.environment import resolve_environment
            from ..sim.contacts import ContactFinder
            if renderer is None:
                renderer = Renderer(ctx, 1280, 720, samples=4, smoke=True,
                                    environment=resolve_environment("default"))
            cam = sc.data["camera"]
            finder = ContactFinder(model.radii, "walls")
            smoky = np.zeros(n, bool)
            smoky[::10] = True                       # everything on: some smoky bubbles too
            extent = float(np.max(np.linalg.norm(box["s"].p, axis=1) + model.radii))

            def draw_only():
                s = box["s"]
                walls = frame_walls(s.p, model.radii, smoky, s.alive, finder)
                renderer.draw(s.p, model.radii, smoky, s.alive, walls, cam, 0.0, extent)

            def both():
                sim()
                draw_only()
            row["draw_fps"] = _rate(draw_only, min_time, 30)
            row["sim_and_draw_fps"] = _rate(both, min_time, 30)
        if n in THESIS_FPS:
            ref = THESIS_FPS[n]
            row.update(thesis_cholesky_on=ref[0], thesis_cholesky_off=ref[1],
                       thesis_gpu_cg_on=ref[2], thesis_gpu_cg_off=ref[3])
        rows.append(row)
    return rows
