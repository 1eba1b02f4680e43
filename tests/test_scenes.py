"""Every scene in scenes/ validates, simulates, and renders a few frames at low size."""
import glob
import os

import numpy as np
import pytest
from PIL import Image

from foamcli import load_scene, simulate
from conftest import ROOT, foamsim

SCENES = sorted(glob.glob(os.path.join(ROOT, "scenes", "*.yaml")))
THESIS_FIGURES = ["bubble-show-cube", "bubble-show-hexagonal-prism", "foam-30", "foam-120",
                  "two-bubbles-wall", "sequence"]


def test_the_library_has_the_thesis_figures_and_a_multi_formation_scene():
    names = {os.path.splitext(os.path.basename(s))[0] for s in SCENES}
    assert set(THESIS_FIGURES) <= names
    assert any(len(load_scene(s)["formations"]) > 1 for s in SCENES)


@pytest.mark.parametrize("path", SCENES, ids=os.path.basename)
def test_scene_validates_simulates_and_renders(path, tmp_path):
    res = foamsim("validate", path)
    assert res.returncode == 0, res.stderr
    tr = simulate(load_scene(path), every=50)
    assert np.all(np.isfinite(tr.positions)) and tr.alive[-1].all()
    # settled or still: nothing flies off (every bubble stays within 1 m of the camera target)
    assert np.linalg.norm(tr.positions[-1], axis=1).max() < 1.0
    # and every bubble ends in the foam: one that touches nothing is no foam
    from foamcli.sim.contacts import ContactFinder
    i, j = ContactFinder(tr.radii, "walls").find(tr.positions[-1], tr.alive[-1])
    assert np.all(np.bincount(np.concatenate([i, j]), minlength=len(tr.radii)) > 0)
    res = foamsim("render", path, "--size", "64x36", "--frames", "0-2", "-o", tmp_path / "f_#.png")
    assert res.returncode == 0, res.stderr
    frames = sorted(os.listdir(tmp_path))
    assert frames == ["f_0.png", "f_1.png", "f_2.png"]
    assert Image.open(tmp_path / "f_0.png").size == (64, 36)
