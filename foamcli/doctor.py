"""``foamsim doctor``: what GL, EGL, ffmpeg and versions this machine offers, with hints."""
from __future__ import annotations

import platform
import sys
from importlib import metadata

PACKAGES = ("numpy", "scipy", "numba", "moderngl", "glcontext", "pillow", "imageio",
            "imageio-ffmpeg", "click", "pyyaml")


def versions() -> dict:
    out = {"python": platform.python_version(), "foamsim": _version("foamsim")}
    out.update({p: _version(p) for p in PACKAGES})
    return out


def _version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "missing"


def kernels_report() -> dict:
    """How the compiled kernels run here: numba's threading layer (after one parallel
    loop: numba loads it on the first), its threads and the kernels' cache folder."""
    import numba
    import numpy as np

    @numba.njit(parallel=True)
    def probe(x):
        for k in numba.prange(len(x)):
            x[k] += 1.0
    probe(np.zeros(4))
    return {"layer": numba.threading_layer(), "threads": numba.get_num_threads(),
            "cache": numba.config.CACHE_DIR}


def gl_report() -> dict:
    """GL renderer facts, or {'error': ..., 'hint': ...}."""
    from .errors import NoGLError
    from .render.context import describe, make_context
    try:
        ctx = make_context()
    except NoGLError as exc:
        msg, _, hint = str(exc).partition("\nhint: ")
        return {"error": msg, "hint": hint}
    info = describe(ctx)
    ctx.release()
    return info


def ffmpeg_report() -> dict:
    from .encode import ffmpeg_exe
    from .errors import FoamError
    try:
        exe = ffmpeg_exe()
    except FoamError as exc:
        return {"error": str(exc), "hint": "pip install imageio-ffmpeg (ships an ffmpeg binary)"}
    import subprocess
    try:
        first = subprocess.run([exe, "-version"], capture_output=True, text=True,
                               timeout=20).stdout.splitlines()[0]
    except Exception as exc:     # a broken binary
        return {"error": f"{exe} does not run: {exc}", "hint": "reinstall imageio-ffmpeg"}
    return {"path": exe, "version": first}


def farm_report(echo, workers: int | None, scheduler: str | None) -> bool:
    """Can this machine be a farm worker (Dask installed, GL usable), and, given a cluster,
    can each of its workers draw? Prints a line each; returns whether all is well."""
    ver = _version("distributed")
    if ver == "missing":
        from .farm import INSTALL
        echo(f"  {'!! ' if workers or scheduler else '-- '}dask.distributed missing: "
             f"rendering on many machines needs {INSTALL}")
        return not (workers or scheduler)
    echo(f"  ok dask.distributed {ver}: this machine can be a worker "
         "(`dask worker tcp://SCHEDULER:8786 --nthreads 1`)")
    if not (workers or scheduler):
        return True
    from .farm import farm_client, worker_report
    with farm_client(workers, scheduler) as client:
        reports = client.run(worker_report)
    ok = True
    for addr, rep in sorted(reports.items()):
        if "error" in rep:
            ok = False
            echo(f"  !! worker {rep['name']}: {rep['error']}")
            echo(f"     hint: {rep['hint']}")
        else:
            echo(f"  ok worker {rep['name']}: foamsim {rep['foamsim']}, {rep['renderer']} | "
                 f"{rep['version']}")
    from . import __version__
    if len({rep["foamsim"] for rep in reports.values()} | {__version__}) > 1:
        ok = False
        echo(f"  !! the workers' foamsim differs from this one ({__version__}): install the same "
             "version everywhere, or their frames will not match")
    return ok


def run_doctor(echo, workers: int | None = None, scheduler: str | None = None) -> bool:
    ok = True
    echo(f"foamsim {_version('foamsim')} on Python {platform.python_version()} "
         f"({platform.system()} {platform.machine()})")
    for name, ver in versions().items():
        if name in ("python", "foamsim"):
            continue
        flag = "ok " if ver != "missing" else "!! "
        ok &= ver != "missing"
        echo(f"  {flag}{name:<15} {ver}")
    if versions()["numba"] != "missing":
        k = kernels_report()
        names = {"omp": "OpenMP", "tbb": "TBB", "workqueue": "numba's own workqueue"}
        echo(f"     kernels on {k['threads']} threads ({names.get(k['layer'], k['layer'])}), "
             f"cached in {k['cache']}")
        if k["layer"] != "omp":
            echo("     note: OpenMP starts a parallel loop far sooner (2 us against 20-280 us "
                 "on a 2-core machine): install libgomp (Debian: libgomp1) for faster steps")
    gl = gl_report()
    if "error" in gl:
        ok = False
        echo(f"  !! OpenGL (EGL)   {gl['error']}")
        echo(f"     hint: {gl['hint']}")
    else:
        echo(f"  ok OpenGL (EGL)   {gl['renderer']} | {gl['version']}")
        echo(f"     max texture {gl['max_texture_size']}, max samples {gl['max_samples']}, "
             f"walls in {gl['wall_storage']}")
        if gl["software"]:
            echo("     note: rendering is in software (Mesa llvmpipe): correct but slower than a GPU")
    ff = ffmpeg_report()
    if "error" in ff:
        ok = False
        echo(f"  !! ffmpeg         {ff['error']}")
        echo(f"     hint: {ff['hint']}")
    else:
        echo(f"  ok ffmpeg         {ff['version']}")
    ok &= farm_report(echo, workers, scheduler)
    echo("all good" if ok else "problems found (see hints above)")
    return ok


if __name__ == "__main__":
    sys.exit(0 if run_doctor(print) else 1)
