"""The installed package (a wheel, not only an editable install) carries its modules,
shaders, cube maps and scenes, and nothing stale."""
import glob
import os
import shutil
import subprocess
import sys
import zipfile

from conftest import ROOT

SOURCES = ("pyproject.toml", "README.md", "foamcli", "shaders", "cubemaps", "scenes")


def test_wheel_holds_every_module_and_resource(tmp_path):
    # built from a copy of the sources: a build/ folder left in the checkout by an
    # earlier build would slip its files (stale modules included) into the wheel
    src = tmp_path / "src"
    src.mkdir()
    for name in SOURCES:
        copy = shutil.copytree if os.path.isdir(os.path.join(ROOT, name)) else shutil.copy
        kwargs = {"ignore": shutil.ignore_patterns("__pycache__")} if copy is shutil.copytree else {}
        copy(os.path.join(ROOT, name), src / name, **kwargs)
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", str(src), "--no-deps",
                          "--no-build-isolation", "-w", str(tmp_path)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    (wheel,) = glob.glob(str(tmp_path / "*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    for folder, pattern in (("shaders", "*.*"), ("cubemaps/default", "*.png"), ("scenes", "*.yaml")):
        for path in glob.glob(os.path.join(ROOT, folder, pattern)):
            if path.endswith(".py"):
                continue
            assert f"foamcli/{folder}/{os.path.basename(path)}" in names, path
    modules = {os.path.relpath(p, ROOT).replace(os.sep, "/")
               for p in glob.glob(os.path.join(ROOT, "foamcli", "**", "*.py"), recursive=True)}
    assert modules <= names, sorted(modules - names)
    packaged = {n for n in names if n.endswith(".py") and not n.startswith(("foamcli/shaders/",
                "foamcli/cubemaps/", "foamcli/scenes/"))}
    assert packaged <= modules, sorted(packaged - modules)          # nothing stale
