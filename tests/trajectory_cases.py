"""Scenes whose trajectories are kept as references (tests/references/trajectories.npz,
made by tools/make_references.py): a Bubble Show, a foam relaxing, bubbles arriving, and
a foam falling under the default gravity, all with the thesis's spheres (volume:
free-radius), whose trajectories stayed the same through volume preservation.

Made again when the implicit step took in the squeeze weight's change with length
(sim/springs.py, ``stiffening``): the two random foams start deeply overlapped, so their
first relaxation runs on squeezed springs, and it took another path (bubbles up to 6 cm
from the old records at the first record, steps 10 and 40; the foams' extents agree to
1%). The Bubble Show and the arrivals moved by < 3e-9 m."""
import os

from foamcli import load_scene, load_scene_text, simulate

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# name -> (scene file or None, scene text or None, record every K steps[, steps])
CASES = {
    "bubble-show-cube": ("scenes/bubble-show-cube.yaml", None, 50),
    "foam-120": ("scenes/foam-120.yaml", None, 40),
    # its first three arrivals (steps 30, 110, 190). Later, with the thesis's spheres,
    # it is chaotic: a change of a sum's order (1e-16) grew to 3e-9 m by step 200 and
    # to 2e-3 m by step 300, and decided whether a bubble was thrown out by step 600
    "sequence": ("scenes/sequence.yaml", None, 20, 200),
    "falling-foam-300": (None, "simulation: {steps: 60}\nfoam: [{count: 300, seed: 4}]\n", 10),
}


def run_case(name: str):
    path, text, every, *steps = CASES[name]
    scene = load_scene(os.path.join(ROOT, path)) if path else load_scene_text(text, name)
    scene.data["simulation"]["volume"] = "free-radius"
    if steps:
        scene.data["simulation"]["steps"] = steps[0]
    return simulate(scene, every=every)
