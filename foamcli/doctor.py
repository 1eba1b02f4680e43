"""``foamsim doctor``: what GL, EGL, ffmpeg and versions this machine offers, with hints."""
from __future__ import annotations

import platform
import sys
from importlib import metadata

PACKAGES = ("numpy", "scipy", "moderngl", "glcontext", "pillow", "imageio", "imageio-ffmpeg",
            "click", "pyyaml")


def versions() -> dict:
    out = {"python": platform.python_version(), "foamsim": _version("foamsim")}
    out.update({p: _version(p) for p in PACKAGES})
    return out


def _version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "missing"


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


def run_doctor(echo) -> bool:
    ok = True
    echo(f"foamsim {_version('foamsim')} on Python {platform.python_version()} "
         f"({platform.system()} {platform.machine()})")
    for name, ver in versions().items():
        if name in ("python", "foamsim"):
            continue
        flag = "ok " if ver != "missing" else "!! "
        ok &= ver != "missing"
        echo(f"  {flag}{name:<15} {ver}")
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
    echo("all good" if ok else "problems found (see hints above)")
    return ok


if __name__ == "__main__":
    sys.exit(0 if run_doctor(print) else 1)
