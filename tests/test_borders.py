"""Plateau borders (shaders/cell.frag, PLATEAU): liquid channels where films meet, their
width from render.liquid_fraction, drawn only where asked."""
import numpy as np

from foamcli.render.draw import Renderer
from foamcli.sim.contacts import ContactFinder
from foamcli.walls.frame import frame_walls

P = np.array([[0.0, 0.0, 0.0], [0.075, 0.0, 0.0]])
RADII = np.array([0.05, 0.05])
CAM = {"position": [0.0375, 0.06, 0.3], "target": [0.0375, 0, 0], "up": [0, 1, 0], "fov": 35, "orbit": 0}


def _frame(gl, liquid_fraction):
    alive = np.ones(2, bool)
    walls = frame_walls(P, RADII, np.zeros(2, bool), *ContactFinder(RADII).find(P, alive),
                        smoke_medium=True)
    r = Renderer(gl, 160, 120, samples=1, liquid_fraction=liquid_fraction)
    return r, r.draw(P, RADII, np.zeros(2, bool), alive, walls, CAM, 0.0, 0.2).astype(float)


def _changed(a, b):
    return np.abs(a - b).sum(axis=2) > 6


def test_borders_follow_the_edges_and_leave_the_films_alone(gl):
    dry, plain = _frame(gl, 0.0)
    wet, border = _frame(gl, 0.001)
    assert "PLATEAU" not in dry.features and "PLATEAU" in wet.features
    changed = _changed(border, plain)
    assert changed.mean() > 0.004                     # a thin network: ~1% of the frame
    # the changes lie near the shared wall's rim (a circle in the plane x = 0.0375) and
    # the silhouettes, not in the middle of a bubble's free film
    ys, xs = np.nonzero(changed)
    centre_x = 80                                     # the wall's plane, seen from the front
    near_wall = np.abs(xs - centre_x) < 20
    assert near_wall.mean() > 0.3
    middle = np.zeros_like(changed)
    middle[50:70, 25:40] = True                       # inside the left bubble's free film
    assert not (changed & middle).any()


def test_wetter_foams_have_wider_borders(gl):
    _, plain = _frame(gl, 0.0)
    widths = [_changed(_frame(gl, phi)[1], plain).sum() for phi in (0.0005, 0.002, 0.008)]
    assert widths[0] < widths[1] < widths[2]
    # the border's radius goes as sqrt(liquid fraction): x4 in fraction, ~x2 in pixels
    assert 1.4 < widths[2] / widths[1] < 2.8
