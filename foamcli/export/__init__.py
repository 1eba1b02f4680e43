"""``foamsim export``: a show out into other tools.

``SCENE -o show.glb``: an animated glTF 2.0 binary (gltf.py) with every bubble's centre
and sphere radius at the frame times, taken by the same time-to-frame rule as a render
(timeline.py), simulated or read from ``--trajectory``. ``--cells DIR``: besides, the
cells as drawn, one PLY mesh per frame (cells.py). No GL is loaded: an export needs none.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..errors import SceneError
from ..pipeline import RenderJob, frame_states, frames_to_take
from ..resources import default_scene_path
from ..scene.loader import load_scene
from ..timeline import frame_time


@dataclass
class ExportJob:
    job: RenderJob               # the frames, their rate and the scene, as a render takes them
    output: str                  # the .glb
    cells: str | None = None     # a folder for cells_####.ply, or None


def plan_export(scene_path, output: str, *, trajectory: str | None = None,
                frames: tuple | None = None, fps: float | None = None,
                cells: str | None = None) -> ExportJob:
    """An ExportJob, or a SceneError saying what is wrong (exit 2)."""
    if os.path.splitext(output)[1].lower() != ".glb":
        raise SceneError("the export is a glTF binary: name it .glb", output)
    scene = load_scene(scene_path or default_scene_path(), render_limits=False)
    ren = scene.data["render"]
    rate = float(fps) if fps else ren["fps"]
    traj, todo = frames_to_take(scene, trajectory, frames, rate)
    job = RenderJob(scene, output, "glb", ren["width"], ren["height"], rate, 0, todo, traj)
    return ExportJob(job, output, cells)


def run_export(ex: ExportJob, progress: bool = False) -> dict:
    """Write the .glb (and the cells); returns {frames, bubbles, bytes}."""
    from .. import __version__
    from ..progress import Progress
    from ..render.camera import orbit_eye
    from .gltf import build_glb, write_glb
    job = ex.job
    if ex.cells:
        from .cells import CellWriter
        cell_writer = CellWriter(ex.cells)
    else:
        cell_writer = None
    bar = Progress(f"exporting {os.path.basename(ex.output)}", len(job.frames), enabled=progress)
    times, positions, scales = [], [], []
    smoky = smoke = None
    for k, frame in enumerate(frame_states(job, job.frames, walls=cell_writer is not None)):
        times.append(frame_time(frame.index, job.fps))
        positions.append(np.asarray(frame.p, np.float64))
        scales.append(np.where(frame.alive, frame.radii, 0.0))
        smoky, smoke = frame.smoky, frame.smoke
        if cell_writer is not None:
            cell_writer.write(frame)
        bar(k + 1)
    bar.close()
    camera = job.scene.data["camera"]
    eyes = np.array([orbit_eye(camera, t) for t in times])
    look = {}
    if smoke is not None and np.any(smoky):
        first = int(np.flatnonzero(smoky)[0])        # glTF gets one smoke material
        look["smoke"] = (smoke[0][first], smoke[1][first])
    data = build_glb(np.array(times), np.array(positions), np.array(scales), np.asarray(smoky, bool),
                     camera=camera, eyes=eyes, aspect=job.width / job.height,
                     generator=f"foamsim {__version__}", **look)
    write_glb(ex.output, data)
    return {"frames": len(times), "bubbles": len(smoky), "bytes": len(data)}
