"""A machine's first run compiles the kernels on both cores (foamcli/sim/precompile.py):
kernel_types.py lists every kernel a step compiles, with the argument types a run gives
it, and a fresh cache ends up holding them all, with nothing compiled twice or late."""
import json
import os
import signal
import subprocess
import sys
import time

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# In a fresh interpreter: the first model built compiles every kernel (part here, part in
# a helper process); the bench's warm-up after it must compile nothing more, and the
# kernels' types in this process are then those of kernel_types.py.
FIRST_RUN = """
import json, time
from numba.core.event import install_recorder
from foamcli.sim import precompile
t = time.perf_counter()
precompile.ensure()
ensure_s = time.perf_counter() - t
with install_recorder("numba:compile") as rec:
    from foamcli.bench.timing import warm_kernels
    warm_kernels()
late = sorted({ev.data["dispatcher"].py_func.__name__ for _, ev in rec.buffer if ev.is_start})
used = {name: [precompile.type_text(a) for a in sig]
        for name, d in precompile.dispatchers().items() for sig in d.signatures}
print(json.dumps({"late": late, "used": used, "ensure_s": ensure_s,
                  "marker": os.path.exists(precompile.marker_path())}))
""".replace("import json, time", "import json, os, time")


def _run(code, cache, **env):
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=ROOT, timeout=600,
                          env={**os.environ, "NUMBA_CACHE_DIR": str(cache),
                               "FOAMSIM_PRECOMPILE": "2", **env})


def test_a_first_run_compiles_every_kernel_before_it_needs_one(tmp_path):
    out = _run(FIRST_RUN, tmp_path / "cache")
    assert out.returncode == 0, out.stderr
    first = json.loads(out.stdout.splitlines()[-1])
    assert first["late"] == [], "compiled after the precompile (missing from kernel_types.py?)"
    from foamcli.sim.kernel_types import KERNELS
    listed = {name: text for _, _, name, text in KERNELS}
    # every kernel a run calls is listed; a callee compiled into a caller that was loaded
    # from the cache has no types of its own in this process
    from foamcli.sim import precompile
    found = precompile.dispatchers()
    called = set().union(*(precompile.callees(found[n], found) for n in first["used"]))
    assert set(first["used"]) <= set(listed), "kernel_types.py is stale: tools/kernel_types.py"
    assert set(listed) - set(first["used"]) <= called, "listed, but no run calls it"
    for name, types in first["used"].items():
        assert "(" + ", ".join(types) + ",)" == listed[name], name      # signature_text
    assert first["marker"]
    # the same cache again: the marker says it is complete, and the kernels load from it
    again = json.loads(_run(FIRST_RUN, tmp_path / "cache").stdout.splitlines()[-1])
    assert again["late"] == [] and again["ensure_s"] < 0.1


def test_the_listed_types_read_back_as_a_run_gives_them():
    """type_text is numba's own signature syntax: parsed back, the same types."""
    import numpy as np
    from numba import typeof
    from numba.core import sigutils
    from foamcli.sim.precompile import type_text
    values = (np.zeros((2, 3)), np.zeros(4, np.int32), np.zeros(2, bool), np.zeros((1, 2, 3)),
              np.zeros(3, np.uint32), 3, 2.5, True)
    types = tuple(typeof(v) for v in values)
    text = "(" + ", ".join(type_text(t) for t in types) + ",)"
    assert sigutils.normalize_signature(text)[0] == types
    with pytest.raises(ValueError):
        type_text(typeof(np.zeros((3, 3))[:, 0]))          # not C-contiguous


def test_kernels_that_call_one_another_share_a_group_and_a_process():
    """A kernel's callees (through its inlined helpers) are compiled in its own process:
    elsewhere they would be compiled twice. Each kernel is in exactly one part."""
    from foamcli.sim import precompile
    from foamcli.sim.kernel_types import KERNELS
    found = precompile.dispatchers()
    group = {name: g for g, _, name, _ in KERNELS}
    calls = {name: precompile.callees(found[name], found) for name in group}
    assert calls["foamcli.walls.kernels.decide_faces"] >= {"foamcli.walls.region._prune",
                                                          "foamcli.walls.measure._lens"}
    for name, called in calls.items():
        for other in called:
            assert group[other] == group[name], (name, other)
    parts = precompile.partition(2)
    assert sorted(sum(parts, [])) == sorted(group)
    for part in parts:
        assert {group[n] for n in part}.isdisjoint({group[n] for p in parts if p is not part for n in p})
    assert precompile.partition(2) == parts                # every process deals the same


def test_a_stale_list_leaves_the_work_to_numba(monkeypatch, tmp_path):
    """A kernel kernel_types names that the code no longer has: the part reports it (no
    marker is then written), and nothing is raised."""
    from foamcli.sim import kernel_types, precompile
    monkeypatch.setattr(kernel_types, "KERNELS", ((0, 1.0, "foamcli.sim.grid._gone", "(int64,)"),))
    assert precompile.compile_part(0, 1) is False


def test_a_failed_first_run_is_not_tried_again_by_the_same_process(monkeypatch, tmp_path):
    """A first run whose part cannot compile (a stale list) writes no marker, and the next
    models built in that process leave the kernels to numba instead of starting helpers
    again (a stale list once made every solver of the test suite start one)."""
    import numba
    from foamcli.sim import kernel_types, precompile
    monkeypatch.setattr(kernel_types, "KERNELS", ((0, 1.0, "foamcli.sim.grid._gone", "(int64,)"),))
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(precompile, "HELPER", "import sys; sys.exit(1)")    # a helper that fails
    monkeypatch.setenv("FOAMSIM_PRECOMPILE", "2")
    monkeypatch.setattr(precompile, "_GIVEN_UP", set())
    tries = []
    real = precompile._compile_all
    monkeypatch.setattr(precompile, "_compile_all", lambda *a: tries.append(a) or real(*a))
    for _ in range(3):
        precompile.ensure()
    assert len(tries) == 1 and not os.path.exists(precompile.marker_path())


def test_an_interrupted_first_run_leaves_no_helper_behind(tmp_path):
    cache = str(tmp_path / "cache")
    # SIGINT's own handler, set here: a suite started in the background inherits SIGINT
    # ignored, and Python then leaves it so
    code = ("import signal; signal.signal(signal.SIGINT, signal.default_int_handler)\n"
            "from foamcli.sim.precompile import ensure; ensure()")
    proc = subprocess.Popen([sys.executable, "-c", code],
                            cwd=ROOT, env={**os.environ, "NUMBA_CACHE_DIR": cache, "FOAMSIM_PRECOMPILE": "2"},
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not _helpers(cache) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _helpers(cache), "no helper started"
    time.sleep(2.0)
    # an interrupt that lands in a ctypes callback (llvmlite's object-cache notice) is
    # printed as "Exception ignored" and the compile goes on, as in any Python program:
    # send it again until one stops the run (the fresh-clone CI once hit this)
    deadline = time.monotonic() + 60
    while proc.poll() is None and time.monotonic() < deadline:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=1.0)
        except subprocess.TimeoutExpired:
            pass
    assert proc.returncode not in (None, 0), "the first run was not interrupted"
    assert "KeyboardInterrupt" in proc.stderr.read()
    time.sleep(0.5)
    assert _helpers(cache) == []
    from foamcli.sim.precompile import marker_path
    assert not os.path.exists(marker_path().replace(os.path.dirname(marker_path()), cache))


# a first run that says how many kernels it compiled itself
COUNTED_RUN = """
from numba.core.event import install_recorder
from foamcli.sim import precompile
with install_recorder("numba:compile") as rec:
    precompile.ensure()
print(sum(1 for _, ev in rec.buffer if ev.is_start))
"""


def test_first_runs_started_together_take_turns(tmp_path):
    """Two first runs on one fresh cache folder (a farm's local workers): one compiles,
    with its helper, while the other waits for its marker and then compiles nothing."""
    cache = str(tmp_path / "cache")
    env = {**os.environ, "NUMBA_CACHE_DIR": cache, "FOAMSIM_PRECOMPILE": "2"}
    runs = [subprocess.Popen([sys.executable, "-c", COUNTED_RUN], cwd=ROOT, env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for _ in range(2)]
    most = 0
    deadline = time.monotonic() + 600
    while any(run.poll() is None for run in runs) and time.monotonic() < deadline:
        most = max(most, len(_helpers(cache)))
        time.sleep(0.1)
    outs = [run.communicate(timeout=60) for run in runs]
    for run, (_, err) in zip(runs, outs):
        assert run.returncode == 0, err
    compiled = sorted(int(out.split()[-1]) for out, _ in outs)
    assert compiled[0] == 0 and compiled[1] > 0, compiled
    assert most == 1, f"{most} helpers at once"
    from foamcli.sim.precompile import marker_path
    assert os.path.exists(marker_path().replace(os.path.dirname(marker_path()), cache))


def _helpers(cache: str) -> list[int]:
    """Live helper processes (precompile.HELPER) started for this cache folder."""
    out = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as fh:
                cmd = fh.read()
            with open(f"/proc/{pid}/environ", "rb") as fh:
                env = fh.read()
            with open(f"/proc/{pid}/stat") as fh:
                zombie = fh.read().rsplit(")", 1)[1].split()[0] == "Z"
        except OSError:
            continue
        if b"import compile_part" in cmd and f"NUMBA_CACHE_DIR={cache}\0".encode() in env and not zombie:
            out.append(int(pid))
    return out
