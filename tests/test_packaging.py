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


def test_compiled_kernels_are_cached_by_every_compiled_module_s_source(tmp_path):
    """numba keys a cached kernel by its own file alone: walls/kernels.py's decide_faces
    would keep the machine code of an old measure.py. The cache folder is named for every
    source of sim/ and walls/ (foamcli.numba_cache_dir): it changes with measure.py, not
    with a module outside them; and a fresh interpreter's kernels are cached there."""
    import foamcli
    package = tmp_path / "foamcli"
    for sub in ("sim", "walls", "render"):
        shutil.copytree(os.path.join(ROOT, "foamcli", sub), package / sub,
                        ignore=shutil.ignore_patterns("__pycache__"))
    before = foamcli.numba_cache_dir(str(package))
    with open(package / "render" / "draw.py", "a") as fh:
        fh.write("\n# a change outside the compiled modules\n")
    assert foamcli.numba_cache_dir(str(package)) == before
    with open(package / "walls" / "measure.py", "a") as fh:
        fh.write("\n# a change the kernels inline\n")
    assert foamcli.numba_cache_dir(str(package)) != before
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    probe = ("import foamcli, foamcli.walls.kernels as k; "
             "print(foamcli.numba_cache_dir()); print(k.decide_faces._cache._cache_path)")
    out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True,
                         check=True, cwd=ROOT).stdout.split()
    assert os.path.basename(out[0]).startswith("numba-")
    assert out[1].startswith(out[0] + os.sep)


def test_parallel_kernels_run_on_openmp_unless_the_user_names_a_layer(tmp_path):
    """foamsim puts numba's OpenMP threading layer first (foamcli._prefer_openmp): TBB,
    numba's own first choice where libtbb is installed, takes 10-100x longer to start a
    parallel region here. A user's NUMBA_THREADING_LAYER still wins. And the parallel
    variant of CG runs in parallel though its serial twin, of the same source, was
    compiled into an empty cache first (numba's cache does not key by ``parallel``:
    sharing an entry, both ran the first one's code)."""
    probe = ("import foamcli, numba, numpy as np\n"
             "from foamcli.sim import blockcg\n"
             "a = blockcg.SymmetricBlocks(np.zeros(0, np.uint32), np.zeros(0, np.uint32), "
             "np.zeros((0, 6)), np.stack([np.eye(3)] * 4))\n"
             "b = np.arange(1.0, 13.0)\n"
             "for threshold in (10 ** 9, 0):                # serial first, then parallel\n"
             "    blockcg.PARALLEL_MIN_BUBBLES = threshold\n"
             "    x = blockcg.jacobi_cg(a, b, np.zeros(12), None, np.ones(12), 1e-12, 10)[0]\n"
             "    assert np.allclose(x, b)\n"
             "print(numba.threading_layer())")
    base = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_THREADING")}
    for k, (env, want) in enumerate(((base, "omp"),
                                     (dict(base, NUMBA_THREADING_LAYER="workqueue"), "workqueue"))):
        env = dict(env, NUMBA_CACHE_DIR=str(tmp_path / f"cache{k}"))
        out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True,
                             text=True, cwd=ROOT)
        assert out.returncode == 0, out.stderr
        assert out.stdout.split()[-1] == want


def test_doctor_says_how_the_kernels_run():
    """`foamsim doctor` names numba's version, the threading layer its kernels run on
    (OpenMP here: foamcli._prefer_openmp) and their cache folder."""
    import foamcli
    res = subprocess.run([sys.executable, "-m", "foamcli", "doctor"], capture_output=True,
                         text=True, cwd=ROOT, timeout=300)
    lines = res.stdout.splitlines()
    assert any(ln.strip().startswith("ok numba") for ln in lines), res.stdout
    kernels = [ln for ln in lines if "kernels on" in ln]
    assert len(kernels) == 1 and "(OpenMP)" in kernels[0], res.stdout
    # foamcli's own folder (numba_cache_dir, set on import), or the one the suite was
    # started with: the doctor's process inherits either
    want = os.environ["NUMBA_CACHE_DIR"]
    assert want in kernels[0], res.stdout
    if want != foamcli.numba_cache_dir():
        assert os.path.basename(foamcli.numba_cache_dir()) not in kernels[0]
