"""Regenerate the references of tests/references/ (run: make references).

- golden images: the first frame of each tests/references/NAME.yaml, rendered by the
  real command line into tests/references/NAME.png;
- trajectories.npz: the records of the scenes in tests/trajectory_cases.py, which
  tests/test_trajectories.py compares every run against.

Look at the new images, and know why the trajectories changed, before committing.
"""
import glob
import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tests"))


def images():
    for scene in sorted(glob.glob(os.path.join(ROOT, "tests", "references", "*.yaml"))):
        name = os.path.splitext(scene)[0]
        with tempfile.TemporaryDirectory() as tmp:
            subprocess.run([sys.executable, "-m", "foamcli", "render", scene, "--frames", "0",
                            "-o", os.path.join(tmp, "f_#.png")], check=True)
            shutil.copy(os.path.join(tmp, "f_0.png"), name + ".png")
        print(f"wrote {name}.png")


def trajectories():
    from trajectory_cases import CASES, run_case
    out = {}
    for name in CASES:
        tr = run_case(name)
        out[f"{name}/positions"], out[f"{name}/step"] = tr.positions, tr.step
    path = os.path.join(ROOT, "tests", "references", "trajectories.npz")
    np.savez_compressed(path, **out)
    print(f"wrote {path}")


if __name__ == "__main__":
    images()
    trajectories()
