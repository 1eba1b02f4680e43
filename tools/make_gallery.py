"""Render the README gallery (run: make gallery): a still of every scene in scenes/ and the
cube Bubble Show as a short GIF, all into docs/gallery/, through foamsim's own commands."""
import glob
import math
import os
import subprocess
import sys

import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT = os.path.join(ROOT, "docs", "gallery")
STILL = "640x360"


def foamsim(*args):
    print("foamsim", *args, flush=True)
    subprocess.run([sys.executable, "-m", "foamcli", *args], check=True, cwd=ROOT)


def last_frame(path, fps=30.0):
    with open(path) as fh:
        sim = (yaml.safe_load(fh) or {}).get("simulation", {})
    return int(math.floor(sim.get("steps", 600) * sim.get("dt", 0.01) * fps + 1e-9))


def main():
    os.makedirs(OUT, exist_ok=True)
    for scene in sorted(glob.glob(os.path.join(ROOT, "scenes", "*.yaml"))):
        name = os.path.splitext(os.path.basename(scene))[0]
        frame = last_frame(scene)
        foamsim("render", scene, "--size", STILL, "--fps", "30", "--frames", str(frame),
                "-o", os.path.join(OUT, f"{name}_#.png"))
        os.replace(os.path.join(OUT, f"{name}_{frame}.png"), os.path.join(OUT, f"{name}.png"))
    foamsim("render", os.path.join(ROOT, "scenes", "bubble-show-cube.yaml"), "--size", "400x224",
            "--fps", "12", "-o", os.path.join(OUT, "bubble-show-cube.gif"))


if __name__ == "__main__":
    main()
