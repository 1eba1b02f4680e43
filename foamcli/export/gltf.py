"""An animated glTF 2.0 binary (.glb) of a show, from plain arrays.

One node per bubble, all sharing one unit icosphere (two meshes over the same vertex
data, one per material: soap film and smoke), with translation and scale animated at the
frame times: translation the bubble's centre, scale its sphere radius (so that a bubble
kept at its air is as large as drawn), 0 before it spawns. Y is up and units are metres,
as in a scene and in glTF. The scene's camera is a perspective camera node, animated
when the scene orbits it.

Materials use Khronos's ratified extensions: a film is thin-walled transmission (no
volume) with ior 1.33 (water) and iridescence over the film thickness the renderer uses
(250-550 nm), thinnest at the top as a draining film is (a thickness ramp texture over
the sphere's height); smoke adds a volume whose attenuation distance is the smoke's
mean free path, 1 / its extinction (one smoke material: that of the first smoky
bubble). The layout of the binary chunk: the sphere's positions, normals, texture
coordinates and indices, the thickness ramp, then the frame times, then per bubble its
translations and its scales (float32).
"""
from __future__ import annotations

import json
import math
import struct

import numpy as np

from ..atomic import atomic_path

SPHERE_LEVEL = 3                    # 642 vertices, 1280 triangles: smooth at any size on screen
FILM_IOR = 1.33                     # water
FILM_THICKNESS_NM = (250.0, 550.0)  # shaders/common.glsl: the film's thickness drifts in this range

FLOAT, UINT16, UINT32 = 5126, 5123, 5125
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
EXTENSIONS = ["KHR_materials_transmission", "KHR_materials_ior", "KHR_materials_iridescence",
              "KHR_materials_volume"]


class _Binary:
    """The BIN chunk, built up view by view (each 4-byte aligned)."""

    def __init__(self):
        self.parts: list[bytes] = []
        self.length = 0
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def view(self, data: bytes, target: int | None = None) -> int:
        pad = (-self.length) % 4
        if pad:
            self.parts.append(b"\0" * pad)
            self.length += pad
        view = {"buffer": 0, "byteOffset": self.length, "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        self.parts.append(data)
        self.length += len(data)
        self.views.append(view)
        return len(self.views) - 1

    def accessor(self, array: np.ndarray, kind: str, target: int | None = None,
                 bounds: bool = False) -> int:
        """An accessor over ``array`` (float32 / uint16 / uint32) in a view of its own."""
        component = {np.float32: FLOAT, np.uint16: UINT16, np.uint32: UINT32}[array.dtype.type]
        width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3}[kind]
        acc = {"bufferView": self.view(np.ascontiguousarray(array).tobytes(), target),
               "componentType": component, "count": array.size // width, "type": kind}
        if bounds:                     # required for positions and animation inputs
            flat = array.reshape(-1, width)
            acc["min"] = [float(x) for x in flat.min(axis=0)]
            acc["max"] = [float(x) for x in flat.max(axis=0)]
            if component != FLOAT:
                acc["min"], acc["max"] = [int(x) for x in acc["min"]], [int(x) for x in acc["max"]]
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def bytes(self) -> bytes:
        data = b"".join(self.parts)
        return data + b"\0" * ((-len(data)) % 4)


def materials(smoke_density: float, smoke_colour) -> list[dict]:
    """[soap film, smoke-filled film]; the smoke's extinction in 1/m and albedo."""
    film = {"name": "soap film", "doubleSided": True,
            "pbrMetallicRoughness": {"baseColorFactor": [1.0, 1.0, 1.0, 1.0],
                                     "metallicFactor": 0.0, "roughnessFactor": 0.0},
            "extensions": {
                "KHR_materials_transmission": {"transmissionFactor": 1.0},
                "KHR_materials_ior": {"ior": FILM_IOR},
                "KHR_materials_iridescence": {
                    "iridescenceFactor": 1.0, "iridescenceIor": FILM_IOR,
                    "iridescenceThicknessMinimum": FILM_THICKNESS_NM[0],
                    "iridescenceThicknessMaximum": FILM_THICKNESS_NM[1],
                    "iridescenceThicknessTexture": {"index": 0}}}}
    smoke = json.loads(json.dumps(film))
    smoke["name"] = "smoke-filled soap film"
    smoke["doubleSided"] = False           # a volume needs a closed, outward-facing surface
    colour = [float(c) for c in smoke_colour]
    smoke["pbrMetallicRoughness"]["baseColorFactor"] = colour + [1.0]
    smoke["extensions"]["KHR_materials_volume"] = {
        "thicknessFactor": 2.0,            # the unit sphere's diameter, in its own units
        # the mean free path, world units: 1 / extinction (Beer-Lambert, as drawn)
        "attenuationDistance": 1.0 / max(float(smoke_density), 1e-6),
        "attenuationColor": colour}
    return [film, smoke]


def look_rotation(eye, target, up) -> list[float]:
    """The quaternion (x, y, z, w) turning glTF's camera (looking down -Z, +Y up) to look
    from ``eye`` at ``target``."""
    f = np.asarray(target, float) - np.asarray(eye, float)
    f /= np.linalg.norm(f)
    s = np.cross(f, np.asarray(up, float))
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.column_stack([s, u, -f])          # the camera's axes in the world
    w = math.sqrt(max(0.0, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1.0 + m[0, 0] - m[1, 1] - m[2, 2])) / 2, m[2, 1] - m[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - m[0, 0] + m[1, 1] - m[2, 2])) / 2, m[0, 2] - m[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - m[0, 0] - m[1, 1] + m[2, 2])) / 2, m[1, 0] - m[0, 1])
    q = np.array([x, y, z, w])
    return [float(c) for c in q / np.linalg.norm(q)]


def build_glb(times: np.ndarray, positions: np.ndarray, scales: np.ndarray, smoky: np.ndarray,
              camera: dict | None = None, eyes: np.ndarray | None = None, aspect: float = 16 / 9,
              smoke: tuple = (20.0, (0.92, 0.92, 0.94)), generator: str = "foamsim") -> bytes:
    """The .glb bytes of a show.

    times : (F,) s, increasing; positions : (F, n, 3) m; scales : (F, n) m (0: not yet
    there); smoky : (n,) bool; camera : the scene's camera block; eyes : (F, 3) the
    camera's position at each time (an orbit), or None for the scene's position; smoke:
    (extinction 1/m, albedo) of the smoky bubbles' material (the default smoke's by default)."""
    from ..render.mesh import icosphere
    frames, n = scales.shape
    unit, triangles = icosphere(SPHERE_LEVEL)
    bin_ = _Binary()
    # the thickness ramp runs down the sphere: u = 0.5, v = 0 at the top, 1 at the bottom
    uv = np.column_stack([np.full(len(unit), 0.5), (1.0 - unit[:, 1]) / 2]).astype(np.float32)
    attributes = {"POSITION": bin_.accessor(unit.astype(np.float32), "VEC3", ARRAY_BUFFER, bounds=True),
                  "NORMAL": bin_.accessor(unit.astype(np.float32), "VEC3", ARRAY_BUFFER),
                  "TEXCOORD_0": bin_.accessor(uv, "VEC2", ARRAY_BUFFER)}
    indices = bin_.accessor(triangles.astype(np.uint16).ravel(), "SCALAR", ELEMENT_ARRAY_BUFFER)
    meshes = [{"name": name, "primitives": [{"attributes": attributes, "indices": indices,
                                             "material": k}]}
              for k, name in enumerate(("bubble", "smoky bubble"))]
    t = bin_.accessor(np.asarray(times, np.float32), "SCALAR", bounds=True)
    nodes, samplers, channels = [], [], []
    for b in range(n):
        nodes.append({"name": f"bubble {b}", "mesh": int(bool(smoky[b])),
                      "translation": [float(x) for x in positions[0, b]],
                      "scale": [float(scales[0, b])] * 3})
        move = bin_.accessor(positions[:, b].astype(np.float32), "VEC3")
        grow = bin_.accessor(np.repeat(scales[:, b, None], 3, axis=1).astype(np.float32), "VEC3")
        for path, out in (("translation", move), ("scale", grow)):
            samplers.append({"input": t, "output": out, "interpolation": "LINEAR"})
            channels.append({"sampler": len(samplers) - 1, "target": {"node": b, "path": path}})
    ramp = bin_.view(thickness_ramp_png())
    doc = {"asset": {"version": "2.0", "generator": generator},
           "images": [{"name": "film thickness", "bufferView": ramp, "mimeType": "image/png"}],
           "samplers": [{"magFilter": 9729, "minFilter": 9729, "wrapS": 33071, "wrapT": 33071}],
           "textures": [{"sampler": 0, "source": 0}],
           "extensionsUsed": EXTENSIONS if smoky.any() else EXTENSIONS[:3],
           "scene": 0, "scenes": [{"name": "foamsim show", "nodes": list(range(n))}],
           "nodes": nodes, "meshes": meshes,
           "materials": materials(*smoke)[:2 if smoky.any() else 1]}
    if not smoky.any():
        for node in nodes:
            node["mesh"] = 0
        doc["meshes"] = meshes[:1]
    if camera is not None:
        eye0 = camera["position"] if eyes is None else eyes[0]
        doc["cameras"] = [{"name": "scene camera", "type": "perspective",
                           "perspective": {"yfov": math.radians(camera["fov"]),
                                           "aspectRatio": float(aspect), "znear": 0.001}}]
        nodes.append({"name": "camera", "camera": 0, "translation": [float(x) for x in eye0],
                      "rotation": look_rotation(eye0, camera["target"], camera["up"])})
        doc["scenes"][0]["nodes"].append(len(nodes) - 1)
        if eyes is not None and len(eyes) > 1 and np.ptp(eyes, axis=0).max() > 0:
            turns = np.array([look_rotation(e, camera["target"], camera["up"]) for e in eyes],
                             np.float32)
            move = bin_.accessor(np.asarray(eyes, np.float32), "VEC3")
            turn = _vec4(bin_, turns)
            for path, out in (("translation", move), ("rotation", turn)):
                samplers.append({"input": t, "output": out, "interpolation": "LINEAR"})
                channels.append({"sampler": len(samplers) - 1,
                                 "target": {"node": len(nodes) - 1, "path": path}})
    if frames > 1:
        doc["animations"] = [{"name": "foamsim", "samplers": samplers, "channels": channels}]
    data = bin_.bytes()
    doc["buffers"] = [{"byteLength": len(data)}]
    doc["bufferViews"], doc["accessors"] = bin_.views, bin_.accessors
    text = json.dumps(doc, separators=(",", ":")).encode()
    text += b" " * ((-len(text)) % 4)
    total = 12 + 8 + len(text) + 8 + len(data)
    return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(text), b"JSON") + text
            + struct.pack("<I4s", len(data), b"BIN\0") + data)


def thickness_ramp_png(rows: int = 64) -> bytes:
    """A 1 x rows PNG whose green channel (glTF's thickness channel) runs from 0 at the
    top (the thinnest film, FILM_THICKNESS_NM[0]) to 1 at the bottom."""
    import io

    from PIL import Image
    g = np.linspace(0, 255, rows).round().astype(np.uint8)
    pixels = np.zeros((rows, 1, 3), np.uint8)
    pixels[:, 0, 1] = g
    buf = io.BytesIO()
    Image.fromarray(pixels).save(buf, format="PNG")
    return buf.getvalue()


def _vec4(bin_: _Binary, quats: np.ndarray) -> int:
    acc = {"bufferView": bin_.view(np.ascontiguousarray(quats, np.float32).tobytes()),
           "componentType": FLOAT, "count": len(quats), "type": "VEC4"}
    bin_.accessors.append(acc)
    return len(bin_.accessors) - 1


def write_glb(path: str, data: bytes) -> None:
    """Write the .glb whole, under a temporary name first (atomic.py)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
