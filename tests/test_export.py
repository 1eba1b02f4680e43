"""foamsim's output in other tools: the glTF export checked by the Khronos validator,
read back by a reader of our own and imported by Blender; the MP4 played by Chromium;
the contact sheet; the cells as PLY meshes.

Blender, Chromium and node are outside programs: .ci/run installs them and sets
FOAMSIM_REQUIRE_TOOLS=1, so in CI a missing one fails the test instead of skipping it.
"""
from __future__ import annotations

import base64
import http.server
import json
import os
import shutil
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from PIL import Image

from conftest import ROOT, foamsim

SCENES = os.path.join(ROOT, "scenes")
TOOLS = os.path.join(ROOT, "tools")
VALIDATOR = os.path.join(TOOLS, "node_modules", "gltf-validator")


def need(program: str, present: bool):
    """Skip where a program is not installed, unless the run requires it (CI)."""
    if not present:
        if os.environ.get("FOAMSIM_REQUIRE_TOOLS"):
            pytest.fail(f"{program} is required here (FOAMSIM_REQUIRE_TOOLS) but not installed")
        pytest.skip(f"{program} is not installed (.ci/run installs it)")


# -- a reader of our own, independent of the writer ------------------------------------

def read_glb(path):
    data = open(path, "rb").read()
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    assert magic == b"glTF" and version == 2 and length == len(data)
    jlen, jtype = struct.unpack_from("<I4s", data, 12)
    assert jtype == b"JSON"
    doc = json.loads(data[20:20 + jlen])
    blen, btype = struct.unpack_from("<I4s", data, 20 + jlen)
    assert btype == b"BIN\0"
    return doc, data[28 + jlen:28 + jlen + blen]


def accessor(doc, binary, k):
    acc = doc["accessors"][k]
    view = doc["bufferViews"][acc["bufferView"]]
    dtype = {5126: "<f4", 5123: "<u2", 5125: "<u4"}[acc["componentType"]]
    width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[acc["type"]]
    start = view["byteOffset"] + acc.get("byteOffset", 0)
    out = np.frombuffer(binary, dtype, acc["count"] * width, start)
    return out.reshape(acc["count"], width) if width > 1 else out


def animated(doc, binary):
    """{(node, path): (times, values)} of the first animation."""
    anim = doc["animations"][0]
    out = {}
    for ch in anim["channels"]:
        s = anim["samplers"][ch["sampler"]]
        out[ch["target"]["node"], ch["target"]["path"]] = (accessor(doc, binary, s["input"]),
                                                           accessor(doc, binary, s["output"]))
    return out


# -- the exports ---------------------------------------------------------------------------

NAMES = ("bubble-show-cube", "foam-120", "sequence")


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    d = tmp_path_factory.mktemp("export")
    for name in NAMES:
        res = foamsim("export", os.path.join(SCENES, f"{name}.yaml"), "-o", d / f"{name}.glb")
        assert res.returncode == 0, res.stderr
    return d


@pytest.mark.parametrize("name", NAMES)
def test_the_khronos_validator_finds_no_error(exported, name):
    need("node with gltf-validator (npm install --prefix tools)",
         shutil.which("node") is not None and os.path.isdir(VALIDATOR))
    res = subprocess.run(["node", os.path.join(TOOLS, "gltf_validate.js"), str(exported / f"{name}.glb")],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout.strip().splitlines()[-1])
    assert report["errors"] == 0 and report["warnings"] == 0, report["messages"]


@pytest.mark.parametrize("name", NAMES)
def test_read_back_every_bubble_at_every_frame_equals_the_simulation(exported, name, tmp_path):
    """The .glb against `foamsim simulate`'s trajectory of every step, frames taken by
    the timeline's rule (the state nearest f / fps)."""
    from foamcli import load_scene
    from foamcli.sim.trajectory import Trajectory
    from foamcli.timeline import nearest_records
    scene = os.path.join(SCENES, f"{name}.yaml")
    res = foamsim("simulate", scene, "-o", tmp_path / "t.npz")
    assert res.returncode == 0, res.stderr
    tr = Trajectory.load(tmp_path / "t.npz")
    fps = load_scene(scene).data["render"]["fps"]
    doc, binary = read_glb(exported / f"{name}.glb")
    n = tr.radii.shape[0]
    bubbles = [k for k, node in enumerate(doc["nodes"]) if "mesh" in node]
    assert len(bubbles) == n
    tracks = animated(doc, binary)
    times = tracks[bubbles[0], "translation"][0]
    frames = np.arange(len(times))
    np.testing.assert_allclose(times, frames / fps, rtol=0, atol=1e-6)
    rec = nearest_records(tr.t, frames, fps)
    for b, node in enumerate(bubbles):
        t_move, moves = tracks[node, "translation"]
        t_grow, grows = tracks[node, "scale"]
        assert np.array_equal(t_move, times) and np.array_equal(t_grow, times)
        np.testing.assert_allclose(moves, tr.positions[rec, b], rtol=0, atol=1e-6)
        radius = np.where(tr.alive[rec, b], tr.sphere_radii[rec, b], 0.0)
        np.testing.assert_allclose(grows, np.repeat(radius[:, None], 3, axis=1), rtol=0, atol=1e-6)
        # the node's own transform is the first frame's
        np.testing.assert_allclose(doc["nodes"][node]["translation"], moves[0], atol=1e-6)


def test_a_bubble_is_scale_0_before_its_spawn_and_its_size_after(exported):
    from foamcli import build_model, load_scene
    model = build_model(load_scene(os.path.join(SCENES, "sequence.yaml")))
    doc, binary = read_glb(exported / "sequence.glb")
    tracks = animated(doc, binary)
    spawns = np.asarray(model.spawn)
    assert (spawns > 0).sum() >= 8                       # the scene does spawn bubbles late
    for b, spawn in enumerate(spawns):
        times, scale = tracks[b, "scale"]
        before, after = times < spawn - 1e-6, times > spawn + 0.05
        assert before.any() == (spawn > 0)
        assert np.all(scale[before] == 0.0)
        assert np.all(scale[after] > 0.5 * model.radii[b])


def test_materials_say_film_and_smoke_with_ratified_extensions(exported):
    doc, _ = read_glb(exported / "bubble-show-cube.glb")
    film, smoke = doc["materials"]
    assert film["extensions"]["KHR_materials_transmission"]["transmissionFactor"] == 1.0
    assert film["extensions"]["KHR_materials_ior"]["ior"] == pytest.approx(1.33)
    irid = film["extensions"]["KHR_materials_iridescence"]
    assert irid["iridescenceThicknessMinimum"] < irid["iridescenceThicknessMaximum"]
    assert "KHR_materials_volume" not in film["extensions"]          # a thin film
    assert smoke["extensions"]["KHR_materials_volume"]["attenuationDistance"] > 0
    smoky_nodes = [nd for nd in doc["nodes"]
                   if "mesh" in nd and doc["meshes"][nd["mesh"]]["primitives"][0]["material"] == 1]
    assert len(smoky_nodes) == 1                          # the cube show's one smoky centre
    assert set(doc["extensionsUsed"]) >= {"KHR_materials_transmission", "KHR_materials_volume"}
    cams = [nd for nd in doc["nodes"] if "camera" in nd]
    assert len(cams) == 1 and len(cams[0]["rotation"]) == 4


def test_export_loads_no_gl_and_refuses_other_names(tmp_path):
    code = ("import sys; from foamcli.cli import main; sys.argv = ['foamsim', 'export', '-o', "
            f"{str(tmp_path / 'x.glb')!r}, '--frames', '0-3']\ntry:\n    main()\nexcept SystemExit as e:\n"
            "    assert e.code in (0, None), e.code\nassert 'moderngl' not in sys.modules")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "x.glb").exists()
    res = foamsim("export", "-o", tmp_path / "x.gltf")
    assert res.returncode == 2 and ".glb" in res.stderr


# -- Blender ------------------------------------------------------------------------------------

def test_blender_imports_the_cube_show_with_its_nodes_and_animation_length(exported, tmp_path):
    need("blender", shutil.which("blender") is not None)
    still = tmp_path / "blender.png"
    res = subprocess.run(["blender", "-b", "--factory-startup", "--python",
                          os.path.join(TOOLS, "blender_import.py"), "--",
                          str(exported / "bubble-show-cube.glb"), str(still), "100"],
                         capture_output=True, text=True, timeout=300)
    line = next((ln for ln in res.stdout.splitlines() if ln.startswith("FOAMSIM ")), None)
    assert line, res.stdout[-3000:] + res.stderr[-3000:]
    report = json.loads(line[len("FOAMSIM "):])
    doc, binary = read_glb(exported / "bubble-show-cube.glb")
    bubbles = sum("mesh" in nd for nd in doc["nodes"])
    assert report["meshes"] == bubbles == 7 and report["cameras"] == 1
    times = accessor(doc, binary, doc["animations"][0]["samplers"][0]["input"])
    seconds = (report["frame_end"] - report["frame_start"]) / report["fps"]
    assert seconds == pytest.approx(times[-1], abs=1.0 / report["fps"])
    # the still shows the show: bubbles over the background, not an empty frame
    img = np.asarray(Image.open(still).convert("L"), float)
    assert img.shape == (360, 640) and (img > 60).mean() > 0.1 and img.std() > 20


# -- Chromium -------------------------------------------------------------------------------

def _chromium():
    return next((shutil.which(p) for p in ("chromium", "chromium-browser", "google-chrome")
                 if shutil.which(p)), None)


def _ffmpeg_frames(path):
    import imageio_ffmpeg
    reader = imageio_ffmpeg.read_frames(str(path))
    w, h = next(reader)["size"]
    return [np.frombuffer(raw, np.uint8).reshape(h, w, 3).astype(int) for raw in reader]


def test_the_mp4_plays_to_its_end_in_chromium_and_shows_the_frames_drawn(tmp_path):
    browser = _chromium()
    need("chromium", browser is not None)
    frames, fps = 45, 15.0
    res = foamsim("render", "-q", "l", "--frames", f"0-{frames - 1}", "-o", tmp_path / "show.mp4")
    assert res.returncode == 0, res.stderr
    res = foamsim("render", "-q", "l", "--frames", f"0-{frames - 1}", "-o", tmp_path / "f_###.png")
    assert res.returncode == 0, res.stderr
    data = (tmp_path / "show.mp4").read_bytes()
    assert data.index(b"moov") < data.index(b"mdat")          # playable while it downloads
    shutil.copy(os.path.join(TOOLS, "playback.html"), tmp_path / "page.html")
    result: dict = {}

    class Handler(http.server.SimpleHTTPRequestHandler):
        def __init__(self, *a, **kw):
            super().__init__(*a, directory=str(tmp_path), **kw)

        def do_POST(self):
            result.update(json.loads(self.rfile.read(int(self.headers["Content-Length"]))))
            self.send_response(200)
            self.end_headers()

        def log_message(self, *a):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    target = 2.0                                      # read back the frame shown at 2 s
    url = f"http://127.0.0.1:{server.server_port}/page.html?t={target}"
    proc = subprocess.Popen([browser, "--headless=new", "--no-sandbox", "--disable-gpu",
                             "--autoplay-policy=no-user-gesture-required", "--mute-audio",
                             f"--user-data-dir={tmp_path / 'profile'}", url],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        end = time.monotonic() + 120
        while not result and time.monotonic() < end:
            time.sleep(0.1)
    finally:
        proc.kill()
        proc.wait()
        server.shutdown()
    assert result, "the page never reported"
    assert "error" not in result, result.get("error")
    assert result["ended"] and result["width"] == 854 and result["height"] == 480
    assert result["duration"] == pytest.approx(frames / fps, abs=0.5 / fps)
    assert result["played"] == pytest.approx(frames / fps, abs=0.5 / fps)
    shot = result["shot"]
    k = int(round(shot["media_time"] * fps))
    assert abs(shot["media_time"] - target) < 2 / fps
    seen = np.frombuffer(base64.b64decode(shot["rgb"]), np.uint8).reshape(480, 854, 3).astype(int)

    def png(f):
        return np.asarray(Image.open(tmp_path / f"f_{f:03d}.png").convert("RGB")).astype(int)
    # the codec's error: ffmpeg's own decoding of that frame against the PNG
    codec = np.abs(_ffmpeg_frames(tmp_path / "show.mp4")[k] - png(k)).mean()
    error = np.abs(seen - png(k)).mean()
    assert error <= 2.0 * codec + 1.0, (error, codec)
    # and it is that frame, not a neighbour
    assert error < min(np.abs(seen - png(f)).mean() for f in (k - 3, k + 3))


# -- the contact sheet and the cells ----------------------------------------------------------

def test_preview_writes_a_contact_sheet_of_evenly_spread_frames(tmp_path):
    res = foamsim("render", "--size", "160x96", "--frames", "0-29", "-o", tmp_path / "f_###.png",
                  "--preview", tmp_path / "sheet.png", "--preview-frames", "6")
    assert res.returncode == 0, res.stderr
    sheet = np.asarray(Image.open(tmp_path / "sheet.png").convert("RGB")).astype(int)
    # 6 thumbnails of 160x96 in a grid of 4 columns: 2 rows
    assert sheet.shape[1] == 4 * (160 + 4) + 4 and sheet.shape[0] == 2 * (96 + 22 + 4) + 4
    from foamcli.encode import ContactSheet
    picks = ContactSheet.pick(list(range(30)), 6)
    assert picks[0] == 0 and picks[-1] == 29 and len(picks) == 6
    for k, f in enumerate(picks[:4]):                 # the first row, thumbnail by thumbnail
        x = 4 + k * (160 + 4)
        frame = np.asarray(Image.open(tmp_path / f"f_{f:03d}.png").convert("RGB")).astype(int)
        assert np.abs(sheet[4:100, x:x + 160] - frame).mean() < 1.0
    res = foamsim("render", "--frames", "0", "-o", tmp_path / "a.mp4", "--preview", tmp_path / "s.jpg")
    assert res.returncode == 2 and "--preview" in res.stderr


def test_cells_are_ply_meshes_flattened_onto_their_walls(tmp_path):
    res = foamsim("export", os.path.join(SCENES, "bubble-show-cube.yaml"), "-o", tmp_path / "c.glb",
                  "--frames", "130-131", "--cells", tmp_path / "cells")
    assert res.returncode == 0, res.stderr
    assert sorted(os.listdir(tmp_path / "cells")) == ["cells_0130.ply", "cells_0131.ply"]
    data = (tmp_path / "cells" / "cells_0131.ply").read_bytes()
    head, _, body = data.partition(b"end_header\n")
    nv = int(head.split(b"element vertex ")[1].split()[0])
    nf = int(head.split(b"element face ")[1].split()[0])
    v = np.frombuffer(body, np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "u1", 3),
                                      ("bubble", "<i4")]), nv)
    f = np.frombuffer(body, np.dtype([("n", "u1"), ("idx", "<i4", 3)]), nf, v.nbytes)
    assert np.all(f["n"] == 3) and f["idx"].max() < nv
    assert len(np.unique(v["bubble"])) == 7
    doc, binary = read_glb(tmp_path / "c.glb")
    tracks = animated(doc, binary)
    xyz = np.column_stack([v["x"], v["y"], v["z"]]).astype(float)
    for b in range(7):
        centre, radius = tracks[b, "translation"][1][-1], tracks[b, "scale"][1][-1][0]
        dist = np.linalg.norm(xyz[v["bubble"] == b] - centre, axis=1)
        assert dist.max() <= radius * (1 + 1e-5)           # nothing outside its sphere
        assert (dist < radius * 0.99).mean() > 0.05        # and some of it flattened in
