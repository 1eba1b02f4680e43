"""Regenerate the golden images of tests/references/ (run: make references).

Each reference is the first frame of tests/references/NAME.yaml, rendered by the real
command line into tests/references/NAME.png. Look at the new images before committing.
"""
import glob
import os
import shutil
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main():
    for scene in sorted(glob.glob(os.path.join(ROOT, "tests", "references", "*.yaml"))):
        name = os.path.splitext(scene)[0]
        with tempfile.TemporaryDirectory() as tmp:
            subprocess.run([sys.executable, "-m", "foamcli", "render", scene, "--frames", "0",
                            "-o", os.path.join(tmp, "f_#.png")], check=True)
            shutil.copy(os.path.join(tmp, "f_0.png"), name + ".png")
        print(f"wrote {name}.png")


if __name__ == "__main__":
    main()
