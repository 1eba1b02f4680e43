"""Size limits, checked before anything is allocated. Each can be raised by an environment variable."""
from __future__ import annotations

import os
from dataclasses import dataclass

# name -> (environment variable, default, what it bounds)
_LIMITS = {
    "scene_bytes": ("FOAMSIM_MAX_SCENE_BYTES", 8 * 1024 * 1024, "scene file size in bytes"),
    "gif_bytes": ("FOAMSIM_MAX_GIF_BYTES", 2 * 1024 ** 3, "bytes of GIF frames held in memory"),
    "bubbles": ("FOAMSIM_MAX_BUBBLES", 1_000_000, "bubbles in a scene"),
    "pixels": ("FOAMSIM_MAX_PIXELS", 7680 * 4320, "pixels in one frame (width x height)"),
    "frames": ("FOAMSIM_MAX_FRAMES", 100_000, "frames in one render"),
    "steps": ("FOAMSIM_MAX_STEPS", 10_000_000, "simulation steps"),
}


@dataclass(frozen=True)
class Limit:
    name: str
    env: str
    value: int
    what: str

    def hint(self) -> str:
        return f"the limit is {self.value:,} {self.what}; set {self.env} to raise it"


def get(name: str) -> Limit:
    env, default, what = _LIMITS[name]
    raw = os.environ.get(env)
    try:
        value = int(raw) if raw else default
    except ValueError:
        value = default
    return Limit(name, env, value, what)
