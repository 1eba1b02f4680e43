"""Bubble Show formations: the smoky centre's walls must match the polyhedron (checked as a shape)."""
import numpy as np
import pytest

from foamcli import build_model, simulate
from foamcli.scene.schema import FORMATION_KINDS
from foamcli.sim.formations import formation_normals
from shapes import cell_walls, shape_error
from conftest import scene

MAX_ANGLE_DEG = 1.5       # each wall normal within 1.5° of a face normal
MAX_SPREAD = 0.02         # wall distances equal within 2%


def settled_centre(kind, jitter=0.0, extra="", steps=300, rule="walls", volume="preserve"):
    tr = simulate(scene(f"""
        simulation: {{steps: {steps}, contacts: {rule}, volume: {volume}}}
        formations: [{{kind: {kind}, interval: 0.05, jitter: {jitter}, center: [0.3, 0.1, -0.2] {extra}}}]
    """), every=steps)
    p = tr.positions[-1]
    centre = len(p) - 1
    assert tr.smoky[centre] and tr.smoky.sum() == 1
    return cell_walls(p, tr.sphere_radii[-1], tr.alive[-1], centre)


@pytest.mark.parametrize("jitter", [0.0, 0.1])
@pytest.mark.parametrize("kind", FORMATION_KINDS)
def test_formation_centre_is_pressed_into_its_polyhedron(kind, jitter):
    normals, distances = settled_centre(kind, jitter)
    extra_walls, angle, spread = shape_error(kind, normals, distances)
    assert extra_walls == 0, f"{len(normals)} walls for {len(formation_normals(kind))} faces"
    assert angle <= MAX_ANGLE_DEG
    # faces alike by the polyhedron's symmetry lie alike: a prism's caps are held by one
    # bubble each, its sides by bubbles that also touch each other, so the bubbles keeping
    # their air press the two kinds to different distances
    for alike in symmetry_classes(kind, normals):
        assert distances[alike].max() / distances[alike].min() - 1.0 <= MAX_SPREAD


def symmetry_classes(kind, normals):
    """Index arrays of the walls whose faces are alike: a prism's sides and its caps."""
    if not kind.endswith("prism"):
        return [np.arange(len(normals))]
    cap = np.abs(normals[:, 1]) > 0.5
    return [np.flatnonzero(cap), np.flatnonzero(~cap)]


def test_free_radius_formations_hold_every_face_at_one_distance():
    """The thesis's spheres (volume: free-radius): all the walls at one distance."""
    for kind in ("cube", "hexagonal-prism"):
        normals, distances = settled_centre(kind, 0.0, "", volume="free-radius")
        assert shape_error(kind, normals, distances)[2] <= MAX_SPREAD


def test_centre_radius_can_differ_from_the_outer_bubbles():
    normals, distances = settled_centre("cube", 0.05, ", center_radius: 0.035")
    assert shape_error("cube", normals, distances)[0] == 0
    assert shape_error("cube", normals, distances)[1] <= MAX_ANGLE_DEG
    # c = (R_c² - R_o² + d²) / 2d with d the rest length: a smaller centre has nearer walls
    _, equal = settled_centre("cube", 0.05)
    assert distances.mean() < 0.8 * equal.mean()


@pytest.mark.parametrize("kind, rule", [("cube", "overlap"), ("hexagonal-prism", "walls")])
def test_without_the_frame_the_formation_buckles(kind, rule):
    """model.md §7: the plain model does not hold the symmetric arrangement."""
    normals, distances = settled_centre(kind, 0.05, ", frame: {stiffness: 0}", steps=1500, rule=rule)
    _, angle, spread = shape_error(kind, normals, distances)
    assert angle > 20 or spread > 0.2


def test_outer_bubbles_enter_one_by_one_and_the_centre_last():
    m = build_model(scene("formations: [{kind: hexagonal-prism, start: 0.5, interval: 0.25}]"))
    np.testing.assert_allclose(m.spawn, 0.5 + 0.25 * np.arange(9))
    assert m.smoky.tolist() == [False] * 8 + [True]
    assert len(m.anchor_index) == 8 and np.isinf(m.anchor_release).all()


def test_released_frame_lets_go():
    m = build_model(scene("formations: [{kind: cube, frame: {stiffness: 500, release: 1.5}}]"))
    assert np.all(m.anchor_k == 500) and np.all(m.anchor_release == 1.5)
    from foamcli.sim.solver import FoamSolver
    solver = FoamSolver(m)
    alive = np.ones(m.n, bool)
    assert len(solver.active_anchors(alive, 1.0)[0]) == 6
    assert len(solver.active_anchors(alive, 2.0)[0]) == 0
