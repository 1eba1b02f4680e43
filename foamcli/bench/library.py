"""The library end to end: every scene foamsim ships, rendered as a user renders it.

``foamsim render scenes/X.yaml -o X.mp4`` with the scene's own settings (size, frame
rate, steps, samples), timed by stage: simulate (the states and their walls' pairs),
draw (walls packed and drawn, pixels read back), encode (ffmpeg), and the whole. Each
scene is rendered REPEATS times; the figures are medians, with the spread (max - min)
of the total. ``--quick`` renders the first QUICK_FRAMES frames of each, once.
"""
from __future__ import annotations

import glob
import os
import tempfile
import time

import numpy as np

from ..resources import resource_dir

REPEATS = 3
QUICK_FRAMES = 10
STAGES = ("simulate", "draw", "encode")


def scene_paths() -> list[str]:
    return sorted(glob.glob(os.path.join(resource_dir("scenes"), "*.yaml")))


def render_once(path: str, out: str, ctx, frames) -> dict:
    """One render of ``path`` into ``out``: {simulate, draw, encode, total} seconds."""
    from ..pipeline import plan_render, run_render
    stages: dict = {}
    t = time.perf_counter()
    job = plan_render(path, out, frames=frames)
    run_render(job, ctx=ctx, stages=stages)
    stages["total"] = time.perf_counter() - t
    stages["frames"], stages["size"] = len(job.frames), f"{job.width}x{job.height}"
    return stages


def run_library(quick: bool, ctx, echo=None) -> list[dict]:
    from ..scene.loader import bubble_count, load_scene
    rows = []
    repeats = 1 if quick else REPEATS
    with tempfile.TemporaryDirectory(prefix="foamsim-bench-") as tmp:
        for path in scene_paths():
            name = os.path.splitext(os.path.basename(path))[0]
            if echo:
                echo(f"  library: {name}")
            frames = (0, QUICK_FRAMES - 1) if quick else None
            runs = [render_once(path, os.path.join(tmp, f"{name}.mp4"), ctx, frames)
                    for _ in range(repeats)]
            med = {k: float(np.median([r[k] for r in runs])) for k in (*STAGES, "total")}
            totals = [r["total"] for r in runs]
            rows.append({"scene": name, "bubbles": bubble_count(load_scene(path).data),
                         "frames": runs[0]["frames"], "size": runs[0]["size"],
                         "repeats": repeats, **{f"{k}_s": v for k, v in med.items()},
                         "total_spread_s": float(np.ptp(totals)) if repeats > 1 else None,
                         "output_fps": runs[0]["frames"] / med["total"],
                         "bytes": os.path.getsize(os.path.join(tmp, f"{name}.mp4"))})
    return rows
