"""foamsim: simulate and render soap-bubble clusters and liquid foam.

Python API::

    from foamcli import load_scene, simulate
    traj = simulate(load_scene("scenes/bubble-show-cube.yaml"), every=10)
    traj.positions.shape        # (records, bubbles, 3), metres
"""
from .scene.loader import load_scene, load_scene_text
from .sim.model import build_model
from .sim.run import simulate

__version__ = "0.1.0"
__all__ = ["load_scene", "load_scene_text", "build_model", "simulate", "__version__"]
