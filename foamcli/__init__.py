"""foamsim: simulate and render soap-bubble clusters and liquid foam.

Python API::

    from foamcli import load_scene, simulate
    traj = simulate(load_scene("scenes/bubble-show-cube.yaml"), every=10)
    traj.positions.shape        # (records, bubbles, 3), metres
"""
import hashlib as _hashlib
import os as _os
import sys as _sys

COMPILED = ("sim", "walls")     # the subpackages whose modules hold numba kernels


def sources_digest(package: str = _os.path.dirname(__file__)) -> str:
    """sha1 of the sources of every module of COMPILED (hex)."""
    digest = _hashlib.sha1()
    for sub in COMPILED:
        folder = _os.path.join(package, sub)
        for name in sorted(f for f in _os.listdir(folder) if f.endswith(".py")):
            with open(_os.path.join(folder, name), "rb") as fh:
                digest.update(f"{sub}/{name}\0".encode() + fh.read() + b"\0")
    return digest.hexdigest()


def numba_cache_dir(package: str = _os.path.dirname(__file__)) -> str:
    """Where the compiled kernels are cached: a folder named for the sources of every
    module of COMPILED. numba keys a cached kernel by its own file alone, so a kernel
    that calls into another file (walls/kernels.py into measure.py and region.py) would
    run its old machine code after that file changed (an upgrade, a pull); a new folder
    for any change of those sources compiles everything again instead."""
    name = "numba-" + sources_digest(package)[:16]
    if _os.access(package, _os.W_OK):
        return _os.path.join(package, "__pycache__", name)
    # an install this user may not write to: the user's own cache
    home = _os.environ.get("XDG_CACHE_HOME") or _os.path.join(_os.path.expanduser("~"), ".cache")
    return _os.path.join(home, "foamsim", name)


def _use_numba_cache() -> None:
    """numba_cache_dir for this process and its children, unless NUMBA_CACHE_DIR names
    one (set before numba reads it; numba's own config where it already has)."""
    if _os.environ.get("NUMBA_CACHE_DIR"):
        return
    folder = numba_cache_dir()
    if not _os.path.isdir(folder):          # the sources changed: the old kernels can go
        import glob
        import shutil
        for old in glob.glob(_os.path.join(_os.path.dirname(folder), "numba-*")):
            shutil.rmtree(old, ignore_errors=True)
    _os.environ["NUMBA_CACHE_DIR"] = folder
    if "numba" in _sys.modules:
        _sys.modules["numba"].config.CACHE_DIR = _os.environ["NUMBA_CACHE_DIR"]


def _prefer_openmp() -> None:
    """numba's threading layer: OpenMP first, unless the user named one. numba tries TBB
    first where libtbb is installed (Blender brings it); its parallel regions cost
    20-280 us each to start on a 2-core machine, OpenMP's 2 us, and a moving foam's step
    starts a few hundred (CG alone four an iteration)."""
    if _os.environ.get("NUMBA_THREADING_LAYER") or _os.environ.get("NUMBA_THREADING_LAYER_PRIORITY"):
        return
    _os.environ["NUMBA_THREADING_LAYER_PRIORITY"] = "omp tbb workqueue"
    if "numba" in _sys.modules:
        _sys.modules["numba"].config.THREADING_LAYER_PRIORITY = ["omp", "tbb", "workqueue"]


_use_numba_cache()
_prefer_openmp()

from .scene.loader import load_scene, load_scene_text  # noqa: E402  (after the cache is set)
from .sim.model import build_model  # noqa: E402
from .sim.run import simulate  # noqa: E402

__version__ = "0.1.0"
__all__ = ["load_scene", "load_scene_text", "build_model", "simulate", "__version__"]
