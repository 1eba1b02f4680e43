"""Make the default environment cube map (cubemaps/default/{px,nx,py,ny,pz,nz}.png).

A photographer's studio, procedurally: a dark floor, a soft blue-grey sky gradient,
a warm horizon band and four bright softboxes, so that clear bubbles have something
to reflect. Nothing is downloaded. Run: python tools/make_cubemap.py [SIZE]
"""
import os
import sys

import numpy as np
from PIL import Image

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FACES = {  # OpenGL cube-map face -> (direction of the face centre, image right, image down)
    "px": ((1, 0, 0), (0, 0, -1), (0, -1, 0)),
    "nx": ((-1, 0, 0), (0, 0, 1), (0, -1, 0)),
    "py": ((0, 1, 0), (1, 0, 0), (0, 0, 1)),
    "ny": ((0, -1, 0), (1, 0, 0), (0, 0, -1)),
    "pz": ((0, 0, 1), (1, 0, 0), (0, -1, 0)),
    "nz": ((0, 0, -1), (-1, 0, 0), (0, -1, 0)),
}


def studio(d):
    """Linear RGB radiance for unit directions d (..., 3)."""
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    sky = np.stack([0.035 + 0.05 * y, 0.045 + 0.07 * y, 0.07 + 0.13 * y], -1)
    floor = np.stack([0.018, 0.016, 0.015], -1) * np.ones_like(d)
    col = np.where((y >= 0)[..., None], sky, floor)
    # warm horizon band
    col += np.exp(-(y / 0.08) ** 2)[..., None] * np.array([0.55, 0.38, 0.22])
    # softboxes: rounded rectangles at azimuths around the set
    az, el = np.arctan2(z, x), np.arcsin(np.clip(y, -1, 1))
    for a0, e0, w, h, power, tint in ((0.6, 0.45, 0.35, 0.22, 6.0, (1.0, 0.97, 0.92)),
                                      (2.4, 0.30, 0.22, 0.35, 3.5, (0.85, 0.92, 1.0)),
                                      (-1.6, 0.55, 0.5, 0.12, 4.0, (1.0, 1.0, 1.0)),
                                      (-2.8, 0.15, 0.15, 0.15, 2.5, (1.0, 0.8, 0.6))):
        da = np.angle(np.exp(1j * (az - a0)))
        box = np.exp(-((np.abs(da) / w) ** 8 + (np.abs(el - e0) / h) ** 8))
        col += (power * box)[..., None] * np.array(tint)
    # a soft top light
    col += (1.5 * np.exp(-((1 - y) / 0.05)))[..., None]
    return col


def to_srgb(c):
    c = np.clip(c, 0, None)
    c = c / (1 + c / 8.0)             # gentle roll-off so softboxes stay bright but bounded
    s = np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)
    return (np.clip(s, 0, 1) * 255 + 0.5).astype(np.uint8)


def main(size=256, out=os.path.join(ROOT, "cubemaps", "default")):
    os.makedirs(out, exist_ok=True)
    u = (np.arange(size) + 0.5) / size * 2 - 1
    uu, vv = np.meshgrid(u, u)
    for name, (c, right, down) in FACES.items():
        d = np.array(c)[None, None] + uu[..., None] * np.array(right) + vv[..., None] * np.array(down)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        Image.fromarray(to_srgb(studio(d))).save(os.path.join(out, f"{name}.png"), optimize=True)
    print(f"wrote {out}/{{px,nx,py,ny,pz,nz}}.png at {size}x{size}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 256)
