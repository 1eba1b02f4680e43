"""``foamsim render``: resolve settings, simulate (or read a trajectory), draw, encode.

Everything a render needs is checked before any work starts: the scene, the output
name and format, the size the codec can take, the frame range, the limits.
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass, field

import numpy as np

from .. import limits
from ..encode import check_size, format_of, open_writer
from ..errors import LimitError, SceneError
from ..progress import Progress
from ..resources import default_scene_path
from ..scene.loader import Scene, bubble_count, check_frame_limits, frame_count, load_scene

QUALITY = {"l": (854, 480, 15.0), "m": (1280, 720, 30.0), "h": (1920, 1080, 60.0)}   # manim's presets


@dataclass
class RenderJob:
    scene: Scene
    output: str
    fmt: str
    width: int
    height: int
    fps: float
    crf: int
    frames: list = field(default_factory=list)     # frame indices to draw
    trajectory: object = None                       # a Trajectory, or None to simulate
    skip_existing: bool = False

    @classmethod
    def from_cli(cls, scene_path, output, fmt=None, quality=None, trajectory=None,
                 frame_range=None, skip_existing=False, crf=None, size=None, fps=None,
                 wireframe=None) -> "RenderJob":
        scene = load_scene(scene_path or default_scene_path(), render_limits=False)
        ren = scene.data["render"]
        if wireframe is not None:
            ren["wireframe"] = wireframe
        fmt = format_of(output, fmt)
        width, height, fps_preset = ren["width"], ren["height"], ren["fps"]
        if quality:
            width, height, fps_preset = QUALITY[quality]
        if size:
            m = re.fullmatch(r"(\d+)x(\d+)", size)
            if not m or min(int(m.group(1)), int(m.group(2))) < 16:
                raise SceneError(f"--size must be WxH with both >= 16 (got {size!r})", "--size")
            width, height = int(m.group(1)), int(m.group(2))
        if fps:
            fps = float(fps)
        else:
            fps = fps_preset
        check_size(fmt, width, height, scene.error)
        check_frame_limits(scene, width, height, fps)
        traj = None
        if trajectory:
            from ..sim.trajectory import Trajectory
            traj = Trajectory.load(trajectory)
            n = bubble_count(scene.data)
            if traj.radii.shape[0] != n:
                raise SceneError(f"the trajectory has {traj.radii.shape[0]} bubbles, the scene "
                                 f"{n}", trajectory)
            total = int(np.floor(traj.t[-1] * fps + 1e-9)) + 1
        else:
            sim = scene.data["simulation"]
            total = frame_count(sim["steps"], sim["dt"], fps)
        frames = _parse_range(frame_range, total)
        if skip_existing and fmt != "png":
            raise SceneError("--skip-existing is for PNG sequences", "--skip-existing")
        if fmt == "gif":
            lim = limits.get("gif_bytes")
            if len(frames) * width * height > lim.value:
                raise LimitError(f"a GIF of {len(frames)} frames at {width}x{height} holds "
                                 f"{len(frames) * width * height:,} bytes in memory; {lim.hint()}"
                                 " (or render .mp4)", output)
        return cls(scene, output, fmt, width, height, fps,
                   ren["crf"] if crf is None else crf, frames, traj, skip_existing)

    # -- running --------------------------------------------------------------------------
    def run(self, progress: bool = False, ctx=None) -> list[int]:
        """Draw and write the frames; returns the frame indices drawn."""
        todo = list(self.frames)
        if self.fmt == "png":
            from ..encode import frame_path
            if self.skip_existing:
                todo = [f for f in todo if not os.path.exists(frame_path(self.output, f))]
            if not todo:
                return []
        from .context import describe, make_context
        from .draw import Renderer
        from ..walls.frame import frame_walls
        from .environment import resolve_environment
        from ..sim.contacts import ContactFinder
        ctx = ctx or make_context()
        info = describe(ctx)
        limit = min(info["max_renderbuffer_size"] or 16384, info["max_texture_size"] or 16384)
        if max(self.width, self.height) > limit:
            raise LimitError(f"{self.width}x{self.height} is larger than this GL's maximum "
                             f"framebuffer size {limit}", self.scene.path, key="render.width")
        ren, cam = self.scene.data["render"], self.scene.data["camera"]
        drawn: list[int] = []
        writer = None
        try:
            # the encoder starts only when there is a frame for it (no ffmpeg for PNGs at all)
            writer = open_writer(self.fmt, self.output, self.width, self.height, self.fps, self.crf)
            states = self._states(todo)
            first_state = None
            for frame, (p, alive, t, radii, smoky) in zip(todo, states):
                if first_state is None:
                    first_state = True
                    env = resolve_environment(ren["environment"], self.scene.path)
                    renderer = Renderer(ctx, self.width, self.height, samples=ren["samples"],
                                        environment=env, smoke=bool(smoky.any()),
                                        walls=len(radii) > 1, wireframe=ren["wireframe"],
                                        surfaces=ren["surfaces"])
                    finder = ContactFinder(radii, "walls")
                    extent = self._extent0            # set by _states: frame 0's, whatever is drawn
                    bar = Progress(f"rendering {os.path.basename(self.output)}", len(todo),
                                   enabled=progress)
                walls = frame_walls(p, radii, smoky, *finder.find(p, alive))
                image = renderer.draw(p, radii, smoky, alive, walls, cam, t, extent)
                if self.fmt == "png":
                    writer.write_frame(frame, image)
                else:
                    writer.write(image)
                drawn.append(frame)
                bar(len(drawn))
            if drawn:
                bar.close()
            writer.close()
        except BaseException:
            if writer is not None:
                writer.abort()
            raise
        return drawn

    def _states(self, frames: list[int]):
        """Yield (positions, alive, t, radii, smoky) at each frame's time, in order.

        Sets ``_extent0`` first, the size of the scene at its start: it fixes the camera's
        near and far planes for every frame, so that a frame comes out the same whichever
        range it is drawn in (``--frames``, ``--skip-existing``: a farm's split jobs)."""
        target = self.scene.data["camera"]["target"]
        if self.trajectory is not None:
            tr = self.trajectory
            self._extent0 = _extent(tr.positions[0], tr.radii, target)
            for f in frames:
                k = int(np.argmin(np.abs(tr.t - f / self.fps)))
                yield tr.positions[k], tr.alive[k], f / self.fps, tr.radii, tr.smoky
            return
        from ..sim.model import build_model
        from ..sim.run import iter_states
        model = build_model(self.scene)
        self._extent0 = _extent(model.p0, model.radii, target)
        dt = model.params.dt
        wanted = [(f, int(round(f / self.fps / dt))) for f in frames]
        k = 0
        for state in iter_states(model):
            while k < len(wanted) and wanted[k][1] == state.step:
                yield state.p, state.alive, wanted[k][0] / self.fps, model.radii, model.smoky
                k += 1
            if k == len(wanted):
                return


def _extent(p, radii, target) -> float:
    return float(np.max(np.linalg.norm(p - np.asarray(target), axis=1) + radii)) if len(p) else 1.0


def _parse_range(text: str | None, total: int) -> list[int]:
    if not text:
        return list(range(total))
    m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", text)
    if not m:
        raise SceneError(f"--frames takes A-B or A (got {text!r})", "--frames")
    a = int(m.group(1))
    b = int(m.group(2)) if m.group(2) is not None else a
    if a > b:
        raise SceneError(f"--frames {text}: the first frame comes after the last", "--frames")
    if b >= total:
        raise SceneError(f"--frames {text}: the render has frames 0-{total - 1}", "--frames")
    return list(range(a, b + 1))
