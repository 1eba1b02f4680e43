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
from ..sim.solver import FoamSolver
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
SETTLE_STEPS_LARGE = 40      # steps a larger foam settles before its first timing (~11 s each at 100k)
REST_MOVE = 1e-8             # x radius: at rest when no bubble moves this far in a step
CALM_MOVE = 1e-7             # x radius: settled when half the bubbles move less than this,
CREEP_MOVE = 1e-4            # ... none this far (the finder's reuse distance),
SETTLED_FOR = 20             # ... for this many steps in a row
SETTLE_AGAIN = 400           # steps a cached foam may take to settle again under a fresh finder
MAX_SETTLED_SIZE = 10_000    # larger foams settle for hours: in sittings (settle_more)
CHECKPOINT_EVERY = 10        # steps between a long settle's checkpoints
CACHE = os.path.join(os.path.expanduser("~"), ".cache", "foamsim", "bench")
CACHE_VERSION = 5            # bump when the model changes what a settled foam is (4: default damping,
                             # 5: foams numbered in spatial order)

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


def step_until_still(solver, state, max_steps: int, calm: int = 0, deadline: float | None = None,
                     checkpoint=None):
    """Step until at rest (one step) or settled (SETTLED_FOR steps in a row, ``calm`` of
    them already behind ``state``), at most ``max_steps`` and, with ``deadline``
    (time.monotonic()), no step begun after it; ``checkpoint(state, calm)`` every
    CHECKPOINT_EVERY steps and after the last. (state, steps taken, calm)."""
    taken = 0
    while taken < max_steps and calm < SETTLED_FOR and (deadline is None or time.monotonic() < deadline):
        before = state.p
        state = solver.step(state)
        taken += 1
        still = how_still(np.linalg.norm(state.p - before, axis=1)[None] / solver.model.radii)
        calm = SETTLED_FOR if still == "at rest" else (calm + 1 if still != "moving" else 0)
        if checkpoint is not None and taken % CHECKPOINT_EVERY == 0:
            checkpoint(state, calm)
    if checkpoint is not None and taken % CHECKPOINT_EVERY:
        checkpoint(state, calm)
    return state, taken, calm


def _cache_path(n: int, max_steps: int | None) -> str:
    """The cached foam of n bubbles settled for at most ``max_steps``, or (None) a large
    foam's long settle, taken on in sittings by ``foamsim bench --settle-more``."""
    name = (f"settling-v{CACHE_VERSION}-{n}" if max_steps is None
            else f"settled-v{CACHE_VERSION}-{n}-{max_steps}")
    return os.path.join(CACHE, name + ".npz")


def _load(path: str, model):
    """(state, calm) of a cached foam, or None where there is none of this model's size."""
    if not os.path.exists(path):
        return None
    with np.load(path) as z:                       # closes the file (a sitting may rewrite it)
        if z["p"].shape != model.p0.shape:
            return None
        state = State(z["p"], z["v"], np.ones(len(z["p"]), bool), float(z["t"]), int(z["step"]))
        return state, int(z["calm"]) if "calm" in z else 0


def _save(path: str, state, calm: int) -> None:
    """Written whole or not at all (atomic_path): an interrupted settle keeps its last
    checkpoint."""
    from ..atomic import atomic_path
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, p=state.p, v=state.v, t=state.t, step=state.step, calm=calm)


def settled_state(model, n: int, max_steps: int | None, use_cache: bool):
    """A foam of n bubbles stepped from its random start until it is at rest or settled
    (step_until_still), or for ``max_steps``: (state, steps taken, calm). Cached on disk:
    settling is not timed. ``max_steps`` None: a large foam's long settle, as far as
    ``foamsim bench --settle-more`` has taken it (SETTLE_STEPS_LARGE steps if never)."""
    path = _cache_path(n, max_steps)
    cached = _load(path, model) if use_cache else None
    if cached is not None:
        return cached[0], cached[0].step, cached[1]
    steps = SETTLE_STEPS_LARGE if max_steps is None else max_steps
    state, _, calm = step_until_still(FoamSolver(model), initial_state(model), steps)
    if use_cache:
        _save(path, state, calm)
    return state, state.step, calm


def settle_more(minutes: float, echo=None, sizes=None, max_steps: int | None = None) -> list[dict]:
    """Settle the large bench foams (more than MAX_SETTLED_SIZE bubbles) on from where the
    cache has them, for ``minutes`` (and at most ``max_steps`` steps each), with a
    checkpoint every CHECKPOINT_EVERY steps: a foam that takes hours to settle is settled
    in sittings, interrupted or not. A sitting starts a fresh finder (every wall decided
    on the present positions) and fresh past solutions; the steps go on counting."""
    sizes = [n for n in FULL_SIZES if n > MAX_SETTLED_SIZE] if sizes is None else sizes
    deadline = time.monotonic() + 60.0 * minutes
    out = []
    for n in sizes:
        _, model = bench_model(n)
        state, begun, calm = settled_state(model, n, None, use_cache=True)
        path = _cache_path(n, None)
        last = {"t": time.monotonic(), "step": state.step}

        def checkpoint(s, c):
            _save(path, s, c)
            if echo:
                now = time.monotonic()
                move = np.linalg.norm(s.v, axis=1) * model.params.dt / model.radii   # the last step's
                echo(f"  {n} bubbles: step {s.step}, {'settled' if c >= SETTLED_FOR else 'moving'}, "
                     f"last step's move median {np.median(move):.1e} r, max {move.max():.1e} r; "
                     f"{(now - last['t']) / max(s.step - last['step'], 1):.1f} s a step")
                last.update(t=now, step=s.step)
        state, _, calm = step_until_still(FoamSolver(model), state,
                                          10 ** 9 if max_steps is None else max_steps,
                                          calm, deadline, checkpoint)
        out.append({"bubbles": n, "from_step": begun, "to_step": state.step,
                    "settled": calm >= SETTLED_FOR})
    return out


def settle_steps(n: int, quick: bool) -> int | None:
    """The most steps a bench foam of n bubbles settles before it is timed (not timed
    themselves): 1,000 bubbles settle in some 400 steps, 10,000 within the 1,500 (~10
    minutes); a larger one takes hours and is timed as far as its long settle has come
    (None: SETTLE_STEPS_LARGE, then in sittings of ``foamsim bench --settle-more``)."""
    if n <= 1:
        return 0
    if quick:
        return 20
    return MAX_SETTLE_STEPS if n <= MAX_SETTLED_SIZE else None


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


def run_timing(quick: bool, ctx=None, echo=None, sizes=None) -> list[dict]:
    """The timing rows for ``sizes`` (default: QUICK_SIZES or FULL_SIZES)."""
    sizes = sizes or (QUICK_SIZES if quick else FULL_SIZES)
    min_time = 0.3 if quick else 2.0
    renderer = None
    rows = []
    for n in sizes:
        if echo:
            echo(f"  timing {n} bubbles ...")
        sc, model = bench_model(n)
        state, settled_for, calm = settled_state(model, n, settle_steps(n, quick), use_cache=not quick)
        solver = FoamSolver(model)
        # a fresh finder decides every wall on the present positions, where the settling
        # run's were up to the reuse distance old: the foam shifts a little and settles
        # again before it is timed (untimed, counted in the steps it settled); a large foam
        # still moving would take hours
        unsettled_large = n > MAX_SETTLED_SIZE and calm < SETTLED_FOR
        state, again, _ = step_until_still(solver, state, 0 if quick or unsettled_large else SETTLE_AGAIN)
        settled_for += again
        history = (list(solver.past.changes), solver.past.resting)   # CG's past at ``state``
        box = {"s": state}
        moves = []

        def sim():
            before = box["s"].p
            box["s"] = solver.step(box["s"])
            moves.append(np.linalg.norm(box["s"].p - before, axis=1) / model.radii)
        # at least 20 steps where a step may take seconds (a large foam, or one still moving:
        # a 100,000-bubble step costs ~0.5 s at rest, ~10 s while most bubbles move)
        steps_per_s = _throughput(sim, 2.5 * min_time, 20 if n > MAX_SETTLED_SIZE else 50)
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
            from ..render.draw import Renderer
            from ..walls.frame import frame_walls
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
                walls = frame_walls(s.p, model.radii, smoky, *finder.find(s.p, s.alive))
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
