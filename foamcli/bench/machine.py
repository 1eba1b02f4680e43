"""What machine a benchmark ran on: CPU, cores, GL renderer and version, package versions,
and how fast its memory was while it ran (memory_pass_ms)."""
from __future__ import annotations

import os
import platform
import time

MEMORY_PASS_DOUBLES = 4_000_000      # 32 MB: well past the caches, like the 100k foam's matrix


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info(with_gl: bool = True) -> dict:
    from ..doctor import versions
    info = {"cpu": cpu_model(), "cores": os.cpu_count(), "platform": platform.platform(),
            "python": platform.python_version(), "packages": versions()}
    if with_gl:
        from ..doctor import gl_report
        gl = gl_report()
        info["gl"] = {"renderer": gl.get("renderer"), "version": gl.get("version"),
                      "software": gl.get("software"), "error": gl.get("error")}
    return info


def memory_pass_ms(repeats: int = 20) -> float:
    """Milliseconds for one pass over 32 MB (a sum), best of ``repeats``. CG's products
    are memory bound, so the simulation's steps/s follow this figure: on a shared machine
    it moved by half within an hour, and two runs compare only beside it."""
    import numpy as np
    a = np.ones(MEMORY_PASS_DOUBLES)
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        a.sum()
        best = min(best, time.perf_counter() - t)
    return best * 1e3
