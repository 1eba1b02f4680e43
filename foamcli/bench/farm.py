"""The farm row: the default Bubble Show drawn in this process, and by 1 and 2 local
Dask workers (``foamsim render --workers N``), in frames per second of the whole render.

Each figure is a whole render as a user starts it: simulate here, send the states, draw
on the workers, write the MP4 here. The cluster's start (worker processes, their imports)
is timed apart, once per cluster, since a farm pays it once for many renders. Runs are
repeated REPEATS times (--quick: QUICK_FRAMES frames, once); the figures are medians,
with the spread (max - min). On one 2-core machine llvmpipe already draws on both cores,
so a second local worker gains little: the farm is for many machines.
"""
from __future__ import annotations

import os
import tempfile
import time

import numpy as np

REPEATS = 3
FRAMES = 120          # the first 4 s of the show at 30 fps
QUICK_FRAMES = 20
WORKERS = (1, 2)


def run_farm(quick: bool, ctx, echo=None) -> dict:
    """{scene, frames, size, rows: [{how, workers, start_s, seconds, spread_s, fps}]}, or
    {skipped: why} where dask.distributed is not installed."""
    from ..errors import SceneError
    from ..farm import farm_client, import_distributed, run_farm_render
    from ..pipeline import plan_render, run_render
    from ..resources import default_scene_path
    try:
        import_distributed()
    except SceneError as exc:
        return {"skipped": str(exc)}
    frames = QUICK_FRAMES if quick else FRAMES
    repeats = 1 if quick else REPEATS
    scene = default_scene_path()
    rows = []
    with tempfile.TemporaryDirectory(prefix="foamsim-farm-") as tmp:
        out = os.path.join(tmp, "show.mp4")

        def job():
            return plan_render(scene, out, frames=(0, frames - 1))

        def timed(render) -> list[float]:
            runs = []
            for _ in range(repeats):
                t = time.perf_counter()
                render(job())
                runs.append(time.perf_counter() - t)
            return runs

        if echo:
            echo("  farm: one process")
        rows.append(_row("one process, no Dask", 0, None, timed(lambda j: run_render(j, ctx=ctx)),
                         frames))
        for n in WORKERS:
            if echo:
                echo(f"  farm: {n} local worker{'s' if n > 1 else ''}")
            t = time.perf_counter()
            with farm_client(workers=n) as client:
                client.wait_for_workers(n)
                start = time.perf_counter() - t
                runs = timed(lambda j: run_farm_render(j, client))
            rows.append(_row(f"--workers {n}", n, start, runs, frames))
        size = job()
    return {"scene": os.path.basename(scene), "frames": frames, "size": f"{size.width}x{size.height}",
            "repeats": repeats, "rows": rows}


def _row(how: str, workers: int, start: float | None, runs: list[float], frames: int) -> dict:
    med = float(np.median(runs))
    return {"how": how, "workers": workers, "cluster_start_s": start, "seconds": med,
            "spread_s": float(np.ptp(runs)) if len(runs) > 1 else None, "fps": frames / med}
