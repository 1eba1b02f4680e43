"""The installed package (a wheel, not only an editable install) carries shaders, cube maps, scenes."""
import glob
import os
import subprocess
import sys
import zipfile

from conftest import ROOT


def test_wheel_contains_every_resource(tmp_path):
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", ROOT, "--no-deps",
                          "--no-build-isolation", "-w", str(tmp_path)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    (wheel,) = glob.glob(str(tmp_path / "*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    for folder, pattern in (("shaders", "*.*"), ("cubemaps/default", "*.png"), ("scenes", "*.yaml")):
        for path in glob.glob(os.path.join(ROOT, folder, pattern)):
            if path.endswith(".py"):
                continue
            assert f"foamcli/{folder}/{os.path.basename(path)}" in names, path
    for path in glob.glob(os.path.join(ROOT, "foamcli", "**", "*.py"), recursive=True):
        assert os.path.relpath(path, ROOT).replace(os.sep, "/") in names, path
