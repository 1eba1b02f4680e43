"""Scene files: defaults from the schema, every error path as file:line:col: key: message."""
import json

import numpy as np
import pytest

from foamcli import build_model, load_scene
from foamcli.errors import SceneError
from foamcli.scene.schema import SCENE, defaults, json_schema
from conftest import foamsim, scene

MINIMAL = "bubbles: [{position: [0, 0, 0], radius: 0.05}]\n"


def error_of(text):
    with pytest.raises(SceneError) as info:
        scene(text)
    return str(info.value)


def test_defaults_come_from_the_schema():
    sc = scene(MINIMAL)
    d = defaults()
    assert sc["simulation"] == d["simulation"]
    assert sc["render"] == d["render"] and sc["camera"] == d["camera"]
    assert sc["simulation"]["dt"] == 0.01 and sc["simulation"]["gravity"] == [0.0, -9.78, 0.0]


def test_json_schema_is_closed_and_lists_every_key():
    js = json_schema()
    json.dumps(js)
    assert js["additionalProperties"] is False
    assert set(js["properties"]) == set(SCENE.fields)
    sim = js["properties"]["simulation"]["properties"]
    assert sim["integrator"]["enum"] == ["backward-euler", "thesis", "symplectic-euler"]
    assert js["properties"]["bubbles"]["items"]["required"] == ["position", "radius"]


@pytest.mark.parametrize("text, expected", [
    ("simulation:\n  dt: -0.01\n" + MINIMAL, "test.yaml:2:7: simulation.dt: must be > 0 and <= 1 (got -0.01)"),
    ("simulation:\n  stifness: 3\n" + MINIMAL, "test.yaml:2:3: simulation.stifness: unknown key; did you mean 'stiffness'?"),
    (MINIMAL + "camera: {fov: 0}\n", "test.yaml:2:15: camera.fov: must be >= 0.1 and < 180 (got 0)"),
    (MINIMAL + "camera: {fov: 180}\n", "camera.fov: must be >= 0.1 and < 180 (got 180)"),
    ("bubbles: [{position: [0, 0, 0], radius: -1}]\n", "test.yaml:1:41: bubbles[0].radius: must be >= 1e-05 and <= 10 (got -1)"),
    ("bubbles: [{position: [0, 0, 0], radius: 0}]\n", "bubbles[0].radius: must be >= 1e-05 and <= 10 (got 0)"),
    # physical ranges, with the range in the message
    ("bubbles: [{position: [0, 0, 1e300], radius: 0.05}]\n", "bubbles[0].position[2]: must be >= -1000 and <= 1000 (got 1e300)"),
    ("bubbles: [{position: [0, 0, 0], radius: 0.05, velocity: [1e5, 0, 0]}]\n", "bubbles[0].velocity[0]: must be >= -1000 and <= 1000"),
    ("foam: [{count: 3, radius: [0.03, 1e300]}]\n", "foam[0].radius[1]: must be >= 1e-05 and <= 10 (got 1e300)"),
    ("foam: [{count: 3, radius: 1e-9}]\n", "foam[0].radius: must be >= 1e-05 and <= 10"),
    ("simulation: {gravity: [0, -1e9, 0]}\n" + MINIMAL, "simulation.gravity[1]: must be >= -10000 and <= 10000"),
    ("simulation: {stiffness: 1e20}\n" + MINIMAL, "simulation.stiffness: must be > 0 and <= 1e+09"),
    (MINIMAL + "camera: {position: [1e30, 0, 0]}\n", "camera.position[0]: must be >= -10000 and <= 10000"),
    (MINIMAL + "camera: {fov: 5e-324}\n", "camera.fov: must be >= 0.1 and < 180"),
    (MINIMAL + "camera: {orbit: 1e300}\n", "camera.orbit: must be >= -100000 and <= 100000"),
    ("bubbles: [{position: [0, 0, 0], radius: 1, mass: 0}]\n", "bubbles[0].mass: must be > 0"),
    ("bubbles: [{position: [0, 0], radius: 1}]\n", "bubbles[0].position: expected a list of 3 numbers"),
    ("bubbles: [{radius: 1}]\n", "bubbles[0].position: is required"),
    ("bubbles: [{position: [0, 0, 0], radius: 1, smoky: yes}]\n", "bubbles[0].smoky: expected true or false, got 'yes' (YAML 1.1"),
    ("bubbles: [{position: [0, 0, 0], radius: .nan}]\n", "bubbles[0].radius: must be a finite number"),
    ("bubbles: [{position: [0, 0, 1e999], radius: 1}]\n", "bubbles[0].position[2]: must be a finite number"),
    ("bubbles: [{position: [0, 0, 0], radius: '1'}]\n", "bubbles[0].radius: expected a number, got '1'"),
    ("simulation: {steps: 1.5}\n" + MINIMAL, "simulation.steps: expected a whole number"),
    ("simulation: {integrator: euler}\n" + MINIMAL, "simulation.integrator: must be one of backward-euler, thesis, symplectic-euler"),
    ("simulation: {gravity: true}\n" + MINIMAL, "simulation.gravity: give a vector"),
    ("simulation:\n  dt: 0.1\n  dt: 0.2\n" + MINIMAL, "test.yaml:3:3: simulation.dt: duplicate key (first given on line 2)"),
    ("bubbles:\n  - position: [0, 0, 0]\n\tradius: 1\n", "test.yaml:3:1: invalid YAML"),
    ("bubbles: [{position: [0, 0, 0], radius: 1}\n", "invalid YAML"),
    (MINIMAL + "---\n" + MINIMAL, "holds one YAML document"),
    ("", "test.yaml:1:1: the scene is empty"),
    ("name: x\n", "the scene has no bubbles"),
    ("a: &x [1]\nb: *x\n", "unknown key"),
    ("bubbles: &b [{position: [0, 0, 0], radius: 1}]\nfoam: *b\n", "anchors and aliases"),
    ("!!python/object:os.system\n" + MINIMAL, "YAML tag !!python/object:os.system is not allowed"),
    ("bubbles: [{position: !!python/tuple [0, 0, 0], radius: 1}]\n", "YAML tag !!python/tuple is not allowed"),
    (MINIMAL + "camera: {position: [1, 1, 1], target: [1, 1, 1]}\n", "camera.target: the camera sits on its target"),
    (MINIMAL + "foam: [{count: 3, radius: [0.05, 0.01]}]\n", "foam[0].radius: the first value is the smaller one"),
    (MINIMAL + "render: {width: 8}\n", "render.width: must be >= 16"),
    ("[1, 2, 3]\n", "expected a mapping"),
    (MINIMAL + "formations: [{kind: cub}]\n", "did you mean 'cube'?"),
])
def test_bad_scene_messages(text, expected):
    assert expected in error_of(text)


def test_norway_problem_keeps_text_as_text():
    sc = scene("name: no\n" + MINIMAL)
    assert sc["name"] == "no"
    assert scene("name: 2014\n" + MINIMAL)["name"] == "2014"


def test_binary_and_non_utf8_files(tmp_path):
    garbage = tmp_path / "g.yaml"
    garbage.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(SceneError, match="not a text file"):
        load_scene(garbage)
    latin = tmp_path / "l.yaml"
    latin.write_bytes("name: caf\xe9\n".encode("latin-1") + MINIMAL.encode())
    with pytest.raises(SceneError, match="not UTF-8"):
        load_scene(latin)


def test_size_limits_say_the_limit_and_how_to_raise_it(tmp_path, monkeypatch):
    big = tmp_path / "big.yaml"
    big.write_text(MINIMAL + "#" * (9 * 1024 * 1024) + "\n")
    with pytest.raises(SceneError, match="FOAMSIM_MAX_SCENE_BYTES"):
        load_scene(big)
    with pytest.raises(SceneError, match=r"2,000,000 bubbles.*FOAMSIM_MAX_BUBBLES"):
        scene("foam: [{count: 2000000}]\n")
    monkeypatch.setenv("FOAMSIM_MAX_PIXELS", "1000")
    with pytest.raises(SceneError, match="render.width: 1280x720 is 921,600 pixels"):
        scene(MINIMAL)
    monkeypatch.setenv("FOAMSIM_MAX_PIXELS", "100000000")
    with pytest.raises(SceneError, match="FOAMSIM_MAX_FRAMES"):
        scene("simulation: {steps: 5000000, dt: 1}\n" + MINIMAL)


def test_cli_validate_and_schema(tmp_path):
    good = tmp_path / "good.yaml"
    good.write_text(MINIMAL)
    res = foamsim("validate", good)
    assert res.returncode == 0 and "ok" in res.stdout
    res = foamsim("validate", good, "--show")
    assert res.returncode == 0 and "stiffness: 40.0" in res.stdout
    bad = tmp_path / "bad.yaml"
    bad.write_text("simulation:\n  dt: -0.01\n" + MINIMAL)
    res = foamsim("validate", bad)
    assert res.returncode == 2
    assert res.stderr.strip() == f"{bad}:2:7: simulation.dt: must be > 0 and <= 1 (got -0.01)"
    assert "Traceback" not in res.stderr
    res = foamsim("validate", tmp_path / "missing.yaml")
    assert res.returncode == 2 and "cannot read scene" in res.stderr
    res = foamsim("schema")
    assert res.returncode == 0 and json.loads(res.stdout)["title"] == "foamsim scene"
    res = foamsim("simulate", good)           # missing -o: a usage error
    assert res.returncode == 2


def test_cli_simulate_writes_the_trajectory_file(tmp_path):
    sc = tmp_path / "s.yaml"
    sc.write_text("simulation: {steps: 25}\n"
                  "bubbles:\n  - {position: [0, 0, 0], radius: 0.05}\n"
                  "  - {position: [0.06, 0, 0], radius: 0.04, smoky: true, spawn: 0.1}\n")
    out = tmp_path / "t.npz"
    res = foamsim("simulate", sc, "-o", out, "--every", "10")
    assert res.returncode == 0, res.stderr
    z = np.load(out)
    np.testing.assert_array_equal(z["step"], [0, 10, 20, 25])
    np.testing.assert_allclose(z["t"], [0, 0.1, 0.2, 0.25])
    assert z["t"].dtype == np.float64 and z["step"].dtype == np.int64
    assert z["positions"].shape == (4, 2, 3) and z["velocities"].shape == (4, 2, 3)
    assert z["alive"].shape == (4, 2) and z["alive"].dtype == bool
    np.testing.assert_array_equal(z["alive"][:, 1], [False, True, True, True])
    np.testing.assert_array_equal(z["smoky"], [False, True])
    np.testing.assert_allclose(z["radii"], [0.05, 0.04])
    assert not list(tmp_path.glob(".*part*"))


def test_bubble_order_and_default_mass():
    from foamcli.sim.model import default_mass
    sc = scene("""
        bubbles: [{position: [5, 5, 5], radius: 0.05, mass: 0.002}]
        formations: [{kind: cube, center: [1, 0, 0], interval: 0.1, start: 1.0}]
        foam: [{count: 4, center: [-1, 0, 0]}]
    """)
    m = build_model(sc)
    assert m.n == 1 + 7 + 4
    assert m.masses[0] == 0.002
    np.testing.assert_allclose(m.masses[1], default_mass(0.05))
    np.testing.assert_allclose(m.spawn[1:8], 1.0 + 0.1 * np.arange(7))
    assert m.smoky[7] and not m.smoky[1:7].any()         # the smoky centre comes last
    np.testing.assert_allclose(m.p0[7], [1, 0, 0])
    assert np.all(np.abs(m.p0[8:, 0] + 1) < 0.3)
    # default rule: air + film, ~0.66 g for 5 cm
    assert 6e-4 < default_mass(0.05) < 7e-4


def test_committed_json_schema_is_current():
    """docs/scene.schema.json (used by the scenes' yaml-language-server line) matches the code."""
    import os
    from conftest import ROOT
    with open(os.path.join(ROOT, "docs", "scene.schema.json")) as fh:
        assert json.load(fh) == json_schema(), "regenerate: foamsim schema > docs/scene.schema.json"
