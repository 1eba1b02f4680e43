"""One render, from here: scene → simulation → walls → drawing → encoding.

``plan_render`` checks everything a render needs before any work starts (the scene, the
output name and format, the size the codec can take, the frame range, the limits) and
returns a RenderJob; ``run_render`` simulates the scene (or reads a trajectory), takes
each frame's state by the one time-to-frame rule (timeline.py), decides its walls,
draws it and hands the image to the frame sink.

In a render that simulates, a frame's walls are the simulator's own springs at that
state, decided once: the step that follows reuses them. Drawn from a trajectory file,
each frame's walls are decided for its positions by a contact finder of their own.
"""
from __future__ import annotations

import os
import time
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from . import limits
from .encode import ContactSheet, Sinks, check_size, format_of, frame_path, open_writer
from .errors import LimitError, SceneError
from .progress import Progress
from .resources import default_scene_path
from .scene.loader import Scene, bubble_count, check_frame_limits, load_scene
from .timeline import frame_count, frame_time, nearest_records, step_times

QUALITY = {"l": (854, 480, 15.0), "m": (1280, 720, 30.0), "h": (1920, 1080, 60.0)}   # manim's presets


@dataclass
class RenderJob:
    """A checked render: what to draw, how large, into what."""
    scene: Scene
    output: str
    fmt: str                     # mp4 | gif | png
    width: int
    height: int
    fps: float
    crf: int
    frames: list                 # frame indices to draw, in order
    trajectory: object = None    # a Trajectory, or None to simulate
    skip_existing: bool = False
    preview: str | None = None   # a contact sheet's PNG besides the output, or None
    preview_frames: int = 12     # how many frames the sheet shows


@dataclass
class FrameState:
    """What one frame shows: plain arrays, SI units."""
    index: int
    t: float                     # the frame's time, s
    p: np.ndarray                # (n, 3) centres, m
    radii: np.ndarray            # (n,) sphere radii, m
    smoky: np.ndarray            # (n,) bool
    alive: np.ndarray            # (n,) bool
    pairs: tuple | None          # (i, j): the bubbles that share a wall (None: not asked for)
    extent: float                # scene_extent at the start: fixes near and far planes
    caps: np.ndarray | None = None        # (m, 2) each wall's cap (Cells.caps; None: flat)
    smoke: tuple | None = None   # (density (n,) 1/m, colour (n, 3)) of the smoke; None: default
    films: np.ndarray | None = None   # (n,) film thickness, nm (NaN or None: the default)


def plan_render(scene_path, output: str, *, fmt: str | None = None, quality: str | None = None,
                trajectory: str | None = None, frames: tuple | None = None,
                skip_existing: bool = False, crf: int | None = None, size: tuple | None = None,
                fps: float | None = None, wireframe: bool | None = None,
                preview: str | None = None, preview_frames: int = 12) -> RenderJob:
    """A RenderJob for these settings (``frames``: (first, last) inclusive, ``size``:
    (width, height)), or a SceneError / LimitError saying what is wrong (exit 2)."""
    scene = load_scene(scene_path or default_scene_path(), render_limits=False)
    ren = scene.data["render"]
    if wireframe is not None:
        ren["wireframe"] = wireframe
    fmt = format_of(output, fmt)
    width, height, rate = ren["width"], ren["height"], ren["fps"]
    if quality:
        width, height, rate = QUALITY[quality]
    if size:
        width, height = size
    rate = float(fps) if fps else rate
    check_size(fmt, width, height, scene.error)
    check_frame_limits(scene, width, height, rate)
    traj, todo = frames_to_take(scene, trajectory, frames, rate)
    if skip_existing and fmt != "png":
        raise SceneError("--skip-existing is for PNG sequences", "--skip-existing")
    if fmt == "gif":
        lim = limits.get("gif_bytes")
        if len(todo) * width * height > lim.value:
            raise LimitError(f"a GIF of {len(todo)} frames at {width}x{height} holds "
                             f"{len(todo) * width * height:,} bytes in memory; {lim.hint()}"
                             " (or render .mp4)", output)
    if preview is not None:
        if os.path.splitext(preview)[1].lower() != ".png":
            raise SceneError("the contact sheet is a PNG: name it .png", "--preview")
        if os.path.abspath(preview) == os.path.abspath(output):
            raise SceneError("the contact sheet needs a name of its own, not the output's",
                             "--preview")
    return RenderJob(scene, output, fmt, width, height, rate, ren["crf"] if crf is None else crf,
                     todo, traj, skip_existing, preview, preview_frames)


def open_sink(job: RenderJob, frames: list[int]):
    """The job's frame sink for ``frames`` (the ones to be drawn): its writer, and with
    ``--preview`` a contact sheet fed the same frames."""
    writer = open_writer(job.fmt, job.output, job.width, job.height, job.fps, job.crf)
    if job.preview is None:
        return writer
    try:
        sheet = ContactSheet(job.preview, ContactSheet.pick(frames, job.preview_frames), job.fps,
                             job.width, job.height)
    except BaseException:
        writer.abort()
        raise
    return Sinks(writer, sheet)


def frames_to_take(scene: Scene, trajectory: str | None, frames: tuple | None, rate: float):
    """(the Trajectory or None to simulate, the frame indices asked for): the run's frames
    at ``rate`` per second, or those of ``frames`` (first, last), checked."""
    traj = None
    if trajectory:
        from .sim.trajectory import Trajectory
        traj = Trajectory.load(trajectory)
        n = bubble_count(scene.data)
        if traj.radii.shape[0] != n:
            raise SceneError(f"the trajectory has {traj.radii.shape[0]} bubbles, the scene {n}",
                             trajectory)
        total = frame_count(traj.t[-1], rate)
    else:
        sim = scene.data["simulation"]
        total = frame_count(sim["steps"] * sim["dt"], rate)
    return traj, _frame_range(frames, total)


def _frame_range(frames: tuple | None, total: int) -> list[int]:
    if frames is None:
        return list(range(total))
    a, b = frames
    text = f"{a}-{b}" if a != b else f"{a}"
    if a > b:
        raise SceneError(f"--frames {text}: the first frame comes after the last", "--frames")
    if b >= total:
        raise SceneError(f"--frames {text}: the render has frames 0-{total - 1}", "--frames")
    return list(range(a, b + 1))


def scene_extent(p: np.ndarray, radii: np.ndarray, target) -> float:
    """How far the bubbles reach from the camera's target, m. Taken at the scene's start,
    it fixes the camera's near and far planes for every frame, so that a frame comes out
    the same whichever range draws it (``--frames``, ``--skip-existing``: a farm's jobs)."""
    if not len(p):
        return 1.0
    return float(np.max(np.linalg.norm(p - np.asarray(target), axis=1) + radii))


# -- scene → simulation → walls ---------------------------------------------------------------

def frame_states(job: RenderJob, frames: list[int], walls: bool = True) -> Iterator[FrameState]:
    """Each frame's FrameState, in order: simulated, or read from the job's trajectory.
    ``walls=False``: positions and radii only (``pairs`` and ``caps`` None)."""
    if job.trajectory is not None:
        yield from _trajectory_frames(job.trajectory, frames, job.fps,
                                      job.scene.data["camera"]["target"], walls)
    else:
        yield from _simulated_frames(job.scene, frames, job.fps, walls)


def _simulated_frames(scene: Scene, frames: list[int], fps: float, walls: bool = True):
    from .sim.model import build_model
    from .sim.run import iter_states
    from .sim.solver import FoamSolver
    model = build_model(scene)
    solver = FoamSolver(model)
    extent = None
    smoke = None if model.smoke_density is None else (model.smoke_density, model.smoke_colour)
    films = model.film_thickness
    steps = nearest_records(step_times(model.params.steps, model.params.dt), frames, fps)
    k = 0
    for state in iter_states(model, solver):
        if extent is None:              # the start's sphere radii, whatever is drawn
            extent = scene_extent(state.p, solver.radii(state), scene.data["camera"]["target"])
        while k < len(frames) and steps[k] == state.step:
            # the springs at this state: the step from it reuses the decision
            radii = solver.radii(state)
            pairs = caps = None
            if walls:
                i, j, _ = solver.finder.springs(state.p, state.alive, radii)
                pairs = (i, j)
                caps = (solver.finder.wall_caps(radii, state.alive, i, j)
                             if solver.volumes is not None else None)
            yield FrameState(frames[k], frame_time(frames[k], fps), state.p, radii,
                             model.smoky, state.alive, pairs, extent, caps, smoke, films)
            k += 1
        if k == len(frames):
            return


def _trajectory_frames(tr, frames: list[int], fps: float, target, walls: bool = True):
    from .sim.contacts import ContactFinder
    # sphere radii that are not the free ones: a run that kept the air, with curved walls
    curved = not np.array_equal(tr.sphere_radii, np.broadcast_to(tr.radii, tr.sphere_radii.shape))
    finder = ContactFinder(tr.radii, with_geometry=curved) if walls else None
    extent = scene_extent(tr.positions[0], tr.sphere_radii[0], target)
    smoke = None if tr.smoke_density is None else (tr.smoke_density, tr.smoke_colour)
    films = tr.film_thickness
    for f, k in zip(frames, nearest_records(tr.t, frames, fps)):
        radii, alive = tr.sphere_radii[k], tr.alive[k]
        if not walls:
            yield FrameState(f, frame_time(f, fps), tr.positions[k], radii, tr.smoky, alive,
                             None, extent, smoke=smoke, films=films)
            continue
        i, j, _ = finder.springs(tr.positions[k], alive, radii)
        yield FrameState(f, frame_time(f, fps), tr.positions[k], radii, tr.smoky, alive, (i, j),
                         extent, finder.wall_caps(radii, alive, i, j) if curved else None,
                         smoke, films)


# -- walls → drawing → encoding ----------------------------------------------------------------

def run_render(job: RenderJob, progress: bool = False, ctx=None,
               stages: dict | None = None) -> list[int]:
    """Draw and write the job's frames; returns the frame indices drawn. ``stages``, if
    given, gets the seconds spent in each stage added to it: "simulate" (the states and
    their walls' pairs), "draw" (walls packed and drawn, pixels read back) and "encode"
    (frames handed to the writer, and its closing)."""
    clock = _StageClock(stages)
    todo = list(job.frames)
    if job.fmt == "png" and job.skip_existing:
        todo = [f for f in todo if not os.path.exists(frame_path(job.output, f))]
    if not todo:
        return []
    from .render.context import make_context
    ctx = ctx or make_context()
    check_gl_size(job, ctx)
    drawn: list[int] = []
    writer = None
    try:
        # the encoder starts only when there is a frame for it (no ffmpeg for PNGs at all)
        with clock("encode"):
            writer = open_sink(job, todo)
        draw = None
        bar = Progress(f"rendering {os.path.basename(job.output)}", len(todo), enabled=progress)
        for frame in clock.timed("simulate", frame_states(job, todo)):
            with clock("draw"):
                if draw is None:
                    draw = _Drawing(job, ctx, frame)
                image = draw(frame)
            with clock("encode"):
                writer.write(frame.index, image)
            drawn.append(frame.index)
            bar(len(drawn))
        bar.close()
        with clock("encode"):
            writer.close()
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    return drawn


def check_gl_size(job: RenderJob, ctx) -> None:
    """Refuse a frame larger than this GL can draw (LimitError, exit 2)."""
    from .render.context import describe
    info = describe(ctx)
    limit = min(info["max_renderbuffer_size"] or 16384, info["max_texture_size"] or 16384)
    if max(job.width, job.height) > limit:
        raise LimitError(f"{job.width}x{job.height} is larger than this GL's maximum "
                         f"framebuffer size {limit}", job.scene.path, key="render.width")


class _StageClock:
    """Seconds per stage, added into a dict (or nothing, without one)."""

    def __init__(self, stages: dict | None):
        self.stages = stages

    @contextmanager
    def __call__(self, name: str):
        t = time.perf_counter()
        try:
            yield
        finally:
            if self.stages is not None:
                self.stages[name] = self.stages.get(name, 0.0) + time.perf_counter() - t

    def timed(self, name: str, items):
        """``items``, the time spent producing each added to ``name``."""
        it = iter(items)
        while True:
            with self(name):
                try:
                    item = next(it)
                except StopIteration:
                    return
            yield item


def scene_environment(job: RenderJob):
    """The cube-map folder of the job's scene (render.environment), or None."""
    from .render.environment import resolve_environment
    return resolve_environment(job.scene.data["render"]["environment"], job.scene.path)


class _Drawing:
    """The renderer of one job, made at its first frame (so that a scene pays only for the
    shader features it uses), and each frame's walls packed for it. ``environment``: the
    cube map as a folder or as faces already read (default: the scene's)."""

    def __init__(self, job: RenderJob, ctx, first: FrameState, environment="scene"):
        from .render.draw import Renderer
        ren = job.scene.data["render"]
        self.camera = job.scene.data["camera"]
        if environment == "scene":
            environment = scene_environment(job)
        self.renderer = Renderer(ctx, job.width, job.height, samples=ren["samples"],
                                 environment=environment,
                                 smoke=bool(first.smoky.any()), walls=len(first.radii) > 1,
                                 wireframe=ren["wireframe"], surfaces=ren["surfaces"],
                                 curved=first.caps is not None,
                                 film=ren["film"] if ren["film"]["interference"] else None,
                                 liquid_fraction=ren["liquid_fraction"])

    def __call__(self, frame: FrameState) -> np.ndarray:
        from .walls.frame import frame_walls
        walls = frame_walls(frame.p, frame.radii, frame.smoky, *frame.pairs, frame.caps,
                            smoke_medium=self.renderer.surfaces == "exact")
        return self.renderer.draw(frame.p, frame.radii, frame.smoky, frame.alive, walls,
                                  self.camera, frame.t, frame.extent, smoke=frame.smoke,
                                  film_thickness=frame.films)
