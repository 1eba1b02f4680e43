"""What machine a benchmark ran on: CPU, cores, GL renderer and version, package versions."""
from __future__ import annotations

import os
import platform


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
