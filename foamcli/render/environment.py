"""Cube maps: a shipped one by name (cubemaps/NAME/), a folder of six faces, or none."""
from __future__ import annotations

import os

import numpy as np

from ..errors import SceneError
from ..resources import resource_dir

FACES = ("px", "nx", "py", "ny", "pz", "nz")   # the order GL's cube-map faces come in


def resolve_environment(value: str, scene_path: str = "") -> str | None:
    """The folder holding px.png ... nz.png for ``render.environment``, or None for none."""
    if value in ("none", "", None):
        return None
    shipped = os.path.join(resource_dir("cubemaps"), value)
    candidates = [shipped]
    if scene_path and not os.path.isabs(value):
        candidates.append(os.path.join(os.path.dirname(os.path.abspath(scene_path)), value))
    candidates.append(value)
    for folder in candidates:
        if os.path.isdir(folder):
            missing = [f for f in FACES if _face_file(folder, f) is None]
            if missing:
                raise SceneError(f"cube map folder {folder} lacks {', '.join(missing)} "
                                 "(.png or .jpg)", key="render.environment")
            return folder
    names = sorted(d for d in os.listdir(resource_dir("cubemaps"))
                   if os.path.isdir(os.path.join(resource_dir("cubemaps"), d)) and not d.startswith("_"))
    raise SceneError(f"no cube map {value!r}: give one of {', '.join(names)}, a folder of six "
                     "faces (px nx py ny pz nz), or none", key="render.environment")


def _face_file(folder: str, face: str) -> str | None:
    for ext in (".png", ".jpg", ".jpeg"):
        path = os.path.join(folder, face + ext)
        if os.path.exists(path):
            return path
    return None


def load_faces(folder: str) -> tuple[int, list[bytes]]:
    """(size, [six RGB byte strings]) of a cube-map folder; faces must be equal squares."""
    from PIL import Image
    size, data = None, []
    for face in FACES:
        path = _face_file(folder, face)
        with Image.open(path) as im:
            im = im.convert("RGB")
            if im.width != im.height or (size is not None and im.width != size):
                raise SceneError(f"cube map face {path} is {im.width}x{im.height}; the six faces "
                                 "must be equal squares", key="render.environment")
            size = im.width
            data.append(np.asarray(im, np.uint8).tobytes())
    return size, data
