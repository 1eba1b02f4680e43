"""Timing of the foams users render, in the thesis's form (model.md §6) and beyond.

Every row is a freshly grown foam of n bubbles with the scene defaults (FOAM_SCENE:
gravity on, radius [0.02, 0.05], the default damping, contacts, solver and volume rule),
measured from scratch in every run, nothing cached:

- *moving*: the first MOVING_STEPS steps after growing it (the foam relaxes, falls and
  takes its shape): the mean step time and its spread (10th to 90th percentile);
- *settle*: stepping on until it is settled (SETTLED below), at most the row's settle
  time: the steps and the seconds that took;
- *settled*: SETTLED_STEPS further steps of the settled foam, still falling under gravity
  (mean and spread); absent where it did not settle in the time allowed;
- the thesis's method (dense matrices, all-pairs overlap contacts, dense Cholesky:
  thesis_method.py) from the same grown foam over the same number of moving steps, timed
  the same way, and the speed-up against it (n <= THESIS_METHOD_LIMIT);
- drawing alone, 1280x720 with everything on, and simulation + drawing (n <= DRAW_LIMIT);
- peak memory per bubble above the interpreter's own (n >= MEMORY_FROM);
- what keeping the air costs (VOLUME_COST_SIZES): the same phases of the default and of
  ``volume: free-radius``, the two foams grown again and stepped side by side, and the
  default's mean step against that one's.

"Settled" is judged inside the foam: each step's moves less the foam's best rigid motion
(it falls and may turn as a whole), in radii: the median below CALM_MOVE and the largest
below CREEP_MOVE, for SETTLED_FOR steps in a row. A bubble with no spring (touching none:
it fell away from the foam and falls on its own, at its own speed) is no part of the
foam and is left out of the judgement; the row says how many were (``alone``).
"""
from __future__ import annotations

import gc
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

from ..scene.loader import load_scene_text
from ..sim.model import build_model, initial_state
from ..sim.rigid import internal_moves
from ..sim.solver import FoamSolver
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
MOVING_STEPS = 200           # the moving phase: the first steps after growing
QUICK_MOVING_STEPS = 20
SETTLED_STEPS = 50           # the settled phase
QUICK_SETTLED_STEPS = 10
SETTLE_MINUTES = {1_000: 5.0, 10_000: 15.0, 100_000: 45.0}   # the most a row settles for
QUICK_SETTLE_STEPS = 100     # --quick: the most steps a row settles for
CALM_MOVE = 1e-6             # radii a step, inside the foam: the median bubble's
CREEP_MOVE = 1e-4            # ... and the largest's
SETTLED_FOR = 20             # ... steps in a row
THESIS_METHOD_LIMIT = 600    # dense 3n x 3n Cholesky up to this size (n = 600: 1800² doubles)
DRAW_LIMIT = 1000
MEMORY_FROM = 10_000
DRAW_FRAMES = 20
VOLUME_COST_SIZES = (1_000, 10_000)     # rows timed again under volume: free-radius
FREE_RADIUS = "simulation: {volume: free-radius}\n"
QUICK_VOLUME_COST_SIZES = (120,)
COMPILE_TARGET_S = 30.0      # issue 15: a machine's first run compiles every kernel in this

FOAM_SCENE = """
name: bench foam {n}
foam: [{{count: {n}, radius: [0.02, 0.05], seed: 11}}]
camera: {{position: [{cam}, {camy}, {cam}], target: [0, 0, 0], fov: 40}}
"""


def bench_scene(n: int, extra: str = ""):
    """(scene, model) of the bench foam of n bubbles, the camera framing it; ``extra``:
    YAML lines added to the scene."""
    extent = 0.04 * max(n, 1) ** (1 / 3)
    scene = load_scene_text(FOAM_SCENE.format(n=n, cam=2.2 * extent + 0.1, camy=1.2 * extent + 0.05)
                            + extra)
    return scene, build_model(scene)


def bench_model(n: int):
    return bench_scene(n)[1]


def step_stats(seconds) -> dict:
    """{steps, mean_s, median_s, p10_s, p90_s, steps_per_s (1 / mean)} of step times."""
    s = np.asarray(seconds, float)
    if not len(s):
        return {"steps": 0}
    return {"steps": len(s), "mean_s": float(s.mean()), "median_s": float(np.median(s)),
            "p10_s": float(np.percentile(s, 10)), "p90_s": float(np.percentile(s, 90)),
            "steps_per_s": float(1.0 / s.mean())}


def is_calm(before: np.ndarray, now: np.ndarray, radii: np.ndarray) -> bool:
    """One step's moves, less the foam's rigid motion, within CALM_MOVE / CREEP_MOVE radii
    (the rows: the bubbles judged)."""
    moves = internal_moves(before, now) / radii
    return bool(np.median(moves) < CALM_MOVE and moves.max() < CREEP_MOVE)


class Stepper:
    """A foam stepped on, each step timed, each step judged calm or not."""

    def __init__(self, model):
        self.model, self.solver = model, FoamSolver(model)
        self.state = initial_state(model)
        self.calm = 0                        # calm steps in a row
        self.alone = 0                       # bubbles left out of the last judgement

    def step(self) -> float:
        before = self.state.p
        t = time.perf_counter()
        self.state = self.solver.step(self.state)
        took = time.perf_counter() - t
        judged = self.state.alive.copy()
        i, j = self.solver.pairs
        in_foam = judged & (np.bincount(i, minlength=len(judged)) + np.bincount(j, minlength=len(judged)) > 0)
        if np.count_nonzero(in_foam) >= 3:   # a foam (not one bubble, or a few apart)
            self.alone = int(np.count_nonzero(judged) - np.count_nonzero(in_foam))
            judged = in_foam
        self.calm = self.calm + 1 if is_calm(before[judged], self.state.p[judged],
                                             self.model.radii[judged]) else 0
        return took


def time_thesis_method(model, steps: int) -> dict:
    """The thesis's method from the same grown foam, ``steps`` steps, each timed."""
    state, times = initial_state(model), []
    for _ in range(steps):
        t = time.perf_counter()
        state = thesis_step(model, state)
        times.append(time.perf_counter() - t)
    return step_stats(times)


def _rss_bytes() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _peak_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024     # Linux: kB


def time_drawing(ctx, scene, model, state, solver) -> dict:
    """Frames/s of drawing the state alone and of a step + drawing, 1280x720, smoke and the
    scene's film on."""
    from ..pipeline import scene_extent
    from ..render.draw import Renderer
    from ..render.environment import resolve_environment
    from ..walls.frame import frame_walls
    film = scene.data["render"]["film"]
    renderer = Renderer(ctx, 1280, 720, samples=4, smoke=True, environment=resolve_environment("default"),
                        curved=solver.volumes is not None,
                        film=film if film["interference"] else None)
    smoky = np.zeros(model.n, bool)
    smoky[::10] = True
    cam = scene.data["camera"]
    box = {"s": state}
    extent = scene_extent(state.p, solver.radii(state), cam["target"])

    def draw():
        s = box["s"]
        radii = solver.radii(s)
        i, j, _ = solver.finder.springs(s.p, s.alive, radii)
        caps = (solver.finder.wall_caps(radii, s.alive, i, j)
                     if solver.volumes is not None else None)
        walls = frame_walls(s.p, radii, smoky, i, j, caps, smoke_medium=True)
        renderer.draw(s.p, radii, smoky, s.alive, walls, cam, 0.0, extent)

    def both():
        box["s"] = solver.step(box["s"])
        draw()
    out = {}
    for name, fn in (("draw", draw), ("sim_and_draw", both)):
        fn()                                           # warm-up: shader compile, buffers
        times = []
        for _ in range(DRAW_FRAMES):
            t = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t)
        out[name] = step_stats(times)
    return out


def time_phases(model, quick: bool, n: int) -> tuple[dict, Stepper]:
    """{moving, settle, settled} of a freshly grown foam (the module's docstring), and
    the stepper that ran them."""
    phases, steppers = time_side_by_side({"foam": model}, quick, n)
    return phases["foam"], steppers["foam"]


def time_side_by_side(models: dict, quick: bool, n: int) -> tuple[dict, dict]:
    """time_phases of several foams at once, {name: phases} and {name: stepper}: one
    step of each in turn, each step timed, so that a change in the machine's speed (this
    one's swings by up to ~1.9x from hour to hour) falls on all of them alike. The settle
    allowance is the row's for each foam."""
    moving_steps = QUICK_MOVING_STEPS if quick else MOVING_STEPS
    steppers = {name: Stepper(model) for name, model in models.items()}
    moving = {name: [] for name in models}
    for _ in range(moving_steps):
        for name, stepper in steppers.items():
            moving[name].append(stepper.step())
    out = {name: {"moving": step_stats(moving[name]), "contacts": s.solver.last.contacts}
           for name, s in steppers.items()}
    # settle: on until settled, at most the row's time (quick: steps) for each
    taken = dict.fromkeys(models, 0)
    seconds = {name: float(sum(moving[name])) for name in models}
    deadline = time.perf_counter() + 60.0 * SETTLE_MINUTES.get(n, 2.0) * len(models)
    while True:
        left = [name for name, s in steppers.items() if s.calm < SETTLED_FOR
                and not (quick and taken[name] >= QUICK_SETTLE_STEPS)]
        if not left or (not quick and time.perf_counter() > deadline):
            break
        for name in left:
            t = time.perf_counter()
            steppers[name].step()
            seconds[name] += time.perf_counter() - t
            taken[name] += 1
    settled_steps = QUICK_SETTLED_STEPS if quick else SETTLED_STEPS
    calm = [name for name, s in steppers.items() if s.calm >= SETTLED_FOR]
    settled = {name: [] for name in calm}
    for _ in range(settled_steps):
        for name in calm:
            settled[name].append(steppers[name].step())
    for name, s in steppers.items():
        out[name]["settle"] = {"steps": moving_steps + taken[name], "seconds": seconds[name],
                               "settled": name in settled, "alone": s.alone}
        if name in settled:
            out[name]["settled"] = step_stats(settled[name])
    return out, steppers


def volume_cost(n: int, quick: bool) -> dict:
    """What keeping the air costs (issue 17): the same foam under the default (volume:
    preserve) and under ``volume: free-radius`` (the thesis: grown, not spread, no volume
    solve), both grown again and timed side by side (time_side_by_side), and the
    default's mean step against free-radius's, moving and settled (1.3: the default's
    steps take 30% longer). Timed apart, minutes from each other, the ratio moved by
    more than the 30% it judges (1.22x to 1.61x at 10,000 bubbles, four runs of nearly
    the same code on this machine)."""
    phases, _ = time_side_by_side({"preserve": bench_model(n),
                                   "free_radius": bench_scene(n, FREE_RADIUS)[1]}, quick, n)
    out = dict(phases)
    for phase in ("moving", "settled"):
        mine, free = phases["preserve"].get(phase, {}), phases["free_radius"].get(phase, {})
        if mine.get("steps") and free.get("steps"):
            out[f"{phase}_ratio"] = mine["mean_s"] / free["mean_s"]
    return out


def time_row(n: int, quick: bool, ctx=None, echo=None) -> dict:
    """One row of the table (the module's docstring says what each figure is)."""
    gc.collect()
    rss0, peak0 = _rss_bytes(), _peak_bytes()
    scene, model = bench_scene(n)
    moving_steps = QUICK_MOVING_STEPS if quick else MOVING_STEPS
    phases, stepper = time_phases(model, quick, n)
    row = {"bubbles": n, **phases}
    settled = row["settle"]["settled"]
    if echo:
        echo(f"    {n} bubbles: moving {row['moving'].get('steps_per_s', 0):.3g} steps/s, "
             f"{'settled' if settled else 'not settled'} after {row['settle']['steps']} steps "
             f"({row['settle']['seconds']:.0f} s)")
    if n >= MEMORY_FROM:
        peak = _peak_bytes()
        row["memory_bytes_per_bubble"] = (peak - rss0) / n if peak > peak0 else None
    if n <= THESIS_METHOD_LIMIT:
        row["thesis_method"] = time_thesis_method(model, moving_steps)
        row["speedup_vs_thesis_method"] = (row["moving"]["steps_per_s"]
                                           / row["thesis_method"]["steps_per_s"])
    if ctx is not None and n <= DRAW_LIMIT:
        row.update(time_drawing(ctx, scene, model, stepper.state, stepper.solver))
    if n in (QUICK_VOLUME_COST_SIZES if quick else VOLUME_COST_SIZES):
        del stepper
        gc.collect()
        row["volume_cost"] = volume_cost(n, quick)
    if n in THESIS_FPS:
        ref = THESIS_FPS[n]
        row.update(thesis_cholesky_on=ref[0], thesis_cholesky_off=ref[1],
                   thesis_gpu_cg_on=ref[2], thesis_gpu_cg_off=ref[3])
    return row


COMPILE_PROBE = """
import time
t = time.perf_counter()
from foamcli.bench.timing import warm_kernels
warm_kernels()
print(time.perf_counter() - t)
"""


def compile_seconds() -> dict:
    """Seconds to import foamsim and take a first step (and one on the parallel CG of
    large foams, so that every kernel is compiled) in a fresh interpreter: with an
    empty numba cache (the first run on a machine: every kernel compiled), then with the
    cache that run left; and issue 15's target for the first (``target_s``, ``met``): a
    figure of the machine, reported, not asserted (a slower machine compiles slower)."""
    out = {"target_s": COMPILE_TARGET_S}
    with tempfile.TemporaryDirectory(prefix="foamsim-numba-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for name in ("first_run_s", "cached_s"):
            res = subprocess.run([sys.executable, "-c", COMPILE_PROBE], env=env, capture_output=True,
                                 text=True, timeout=600)
            out[name] = float(res.stdout.split()[-1]) if res.returncode == 0 else None
    out["met"] = out["first_run_s"] is not None and out["first_run_s"] < COMPILE_TARGET_S
    return out


def warm_kernels() -> None:
    """Every kernel compiled, or loaded from numba's cache, in this process before a row is
    timed: two steps, one on the large foams' parallel CG (what the compile probe times).
    Without it the first large row compiled the parallel CG inside its moving phase (~4 s
    of its 200 steps) and counted LLVM's memory in its peak (~2.6 kB a bubble at 10,000)."""
    from ..sim import blockcg
    model = bench_model(30)
    solver = FoamSolver(model)
    state = solver.step(initial_state(model))
    saved = blockcg.PARALLEL_MIN_BUBBLES
    blockcg.PARALLEL_MIN_BUBBLES = 0
    try:
        solver.step(state)
    finally:
        blockcg.PARALLEL_MIN_BUBBLES = saved


def run_timing(quick: bool, ctx=None, echo=None, sizes=None) -> dict:
    """{rows, compile, criteria}: a row per size (default: QUICK_SIZES or FULL_SIZES);
    compile (compile_seconds) with ``warm_s``: what this run took to compile its kernels,
    or to load them from numba's cache, before its first row (warm_kernels)."""
    sizes = sizes or (QUICK_SIZES if quick else FULL_SIZES)
    t = time.perf_counter()
    warm_kernels()
    warm_s = time.perf_counter() - t
    rows = []
    for n in sizes:
        if echo:
            echo(f"  timing {n} bubbles ...")
        rows.append(time_row(n, quick, ctx, echo))
    return {"rows": rows, "compile": {**compile_seconds(), "warm_s": warm_s},
            "foam": "foam: [{count: n, radius: [0.02, 0.05], seed: 11}], every other key the "
                    "scene default (gravity on, volume: preserve, contacts: walls, dt 0.01)",
            "moving_steps": QUICK_MOVING_STEPS if quick else MOVING_STEPS,
            "settled_steps": QUICK_SETTLED_STEPS if quick else SETTLED_STEPS,
            "settle_limit": (f"{QUICK_SETTLE_STEPS} steps" if quick else
                             ", ".join(f"{n:,} bubbles {m:g} min" for n, m in SETTLE_MINUTES.items())
                             + ", smaller foams 2 min"),
            "settled_when": (f"for {SETTLED_FOR} steps in a row, each step's moves less the "
                             f"foam's rigid motion: median < {CALM_MOVE:g} radii, largest < "
                             f"{CREEP_MOVE:g} radii; bubbles touching none, fallen away, left out")}
