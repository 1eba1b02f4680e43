"""The off-screen OpenGL context, made in one place (EGL: Mesa llvmpipe or NVIDIA).

FOAMSIM_LIBEGL and FOAMSIM_LIBGL name the libraries to load when the defaults
(libEGL.so, libGL.so) are not the right ones.
"""
from __future__ import annotations

import os

from ..errors import NoGLError

GL_VERSION = 330

_HINTS = [
    ("libEGL", "libEGL.so could not be loaded: install Mesa's EGL (Debian/Ubuntu: "
               "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri)"),
    ("eglInitialize", "EGL found no display: on a headless machine install Mesa "
                      "(libegl-mesa0, libgl1-mesa-dri); on NVIDIA set "
                      "__EGL_VENDOR_LIBRARY_FILENAMES to the driver's 10_nvidia.json"),
    ("eglGetDisplay", "EGL has no display for this device; install libegl-mesa0"),
    ("eglChooseConfig", "EGL offers no suitable configuration; update Mesa or the GPU driver"),
    ("eglCreateContext", f"EGL could not make an OpenGL {GL_VERSION // 100}.{GL_VERSION % 100 // 10} "
                         "core context; update Mesa (llvmpipe gives 4.5) or the GPU driver"),
    ("libGL", "libGL.so could not be loaded: install libgl1 (libglvnd)"),
]


def hint_for(message: str) -> str:
    for needle, hint in _HINTS:
        if needle.lower() in message.lower():
            return hint
    return ("install Mesa's EGL and GL drivers (apt-get install libegl1 libegl-mesa0 "
            "libgl1-mesa-dri) and check `foamsim doctor`")


def make_context():
    """A standalone moderngl context through EGL; raises NoGLError (exit 3) with a hint."""
    try:
        import moderngl
    except ImportError as exc:
        raise NoGLError(f"foamsim: no OpenGL context: moderngl is missing ({exc})\n"
                        "hint: pip install moderngl") from None
    try:
        # FOAMSIM_LIBEGL / FOAMSIM_LIBGL pick the libraries to load (e.g. a vendor's libEGL)
        libs = {k: os.environ[v] for k, v in (("libegl", "FOAMSIM_LIBEGL"), ("libgl", "FOAMSIM_LIBGL"))
                if os.environ.get(v)}
        return moderngl.create_standalone_context(backend="egl", require=GL_VERSION, **libs)
    except Exception as exc:                       # glcontext raises plain Exceptions
        msg = str(exc).strip() or type(exc).__name__
        raise NoGLError(f"foamsim: no OpenGL context could be made: {msg}\n"
                        f"hint: {hint_for(msg)}") from None


def describe(ctx) -> dict:
    info = ctx.info
    renderer = info.get("GL_RENDERER", "?")
    return {"renderer": renderer, "version": info.get("GL_VERSION", "?"),
            "vendor": info.get("GL_VENDOR", "?"),
            "software": any(s in renderer.lower() for s in ("llvmpipe", "softpipe", "swrast")),
            "max_texture_size": int(info.get("GL_MAX_TEXTURE_SIZE", 0)),
            "max_renderbuffer_size": int(info.get("GL_MAX_RENDERBUFFER_SIZE", 0)),
            "max_samples": int(ctx.max_samples),
            # how the renderer hands walls to the shaders (walls.glsl)
            "wall_storage": "storage buffers" if storage_buffers_usable(ctx) else "textures (GL < 4.3)"}


def storage_buffers_usable(ctx) -> bool:
    """Whether the shaders can read walls from storage buffers (walls.glsl, WALL_BUFFER):
    GL 4.3 and storage blocks in the vertex stage too (the mesh path reads walls there)."""
    return ctx.version_code >= 430 and int(ctx.info.get("GL_MAX_VERTEX_SHADER_STORAGE_BLOCKS", 0)) >= 2
