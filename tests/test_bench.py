"""foamsim bench --quick --json: structure and sanity (speed figures are reported, not asserted)."""
import json
import os

import numpy as np
import pytest

from conftest import foamsim


@pytest.fixture(scope="module")
def report():
    res = foamsim("bench", "--quick", "--json", timeout=1200)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


def test_report_has_the_four_sections(report):
    assert {"machine", "timing", "accuracy", "stability"} <= set(report)
    m = report["machine"]
    assert m["cores"] >= 1 and m["cpu"]
    assert m["gl"]["renderer"] and m["gl"]["version"]
    assert m["packages"]["numpy"] != "missing"
    # one pass over 32 MB takes between a microsecond and a second on any real machine
    assert 1e-3 < m["memory_pass_ms"]["start"] < 1e3 and 1e-3 < m["memory_pass_ms"]["end"] < 1e3


def test_timing_rows_are_complete(report):
    rows = report["timing"]["rows"]
    assert [r["bubbles"] for r in rows] == [1, 5, 10, 30, 120]
    for r in rows:
        assert r["sim_steps_per_s"] > 0 and r["draw_fps"] > 0 and r["sim_and_draw_fps"] > 0
        assert r["sim_resting_steps_per_s"] > 0
        assert r["thesis_method_steps_per_s"] > 0
        assert 0 <= r["settle_steps"] <= 20                    # --quick settles 20 steps at most
        assert r["foam"] in (("–",) if r["bubbles"] == 1 else ("at rest", "settled", "moving"))
    assert rows[-1]["thesis_gpu_cg_on"] == 6          # the thesis's own figure for 120 bubbles


def test_backward_euler_converges_with_order_one(report):
    sc = report["accuracy"]["scenes"]["stiff-two"]
    assert sc["reference_contacts_fixed"]
    be = sorted((r for r in sc["runs"] if r["config"] == "backward-euler"), key=lambda r: -r["dt"])
    errors = [r["error"] for r in be]
    assert len(errors) >= 3 and all(a > b for a, b in zip(errors, errors[1:]))   # falls as dt shrinks
    assert 0.8 < sc["backward_euler_order"] < 1.2


def test_thesis_right_hand_side_does_not_converge_to_the_model(report):
    """Damping counted twice: its error stops falling; the corrected form keeps converging."""
    runs = report["accuracy"]["scenes"]["stiff-two"]["runs"]
    h = min(r["dt"] for r in runs)
    err = {r["config"]: r["error"] for r in runs if r["dt"] == h and r["config"] in ("thesis", "backward-euler")}
    assert err["thesis"] > 3 * err["backward-euler"]


def test_explicit_method_fails_where_the_grid_says(report):
    rows = report["stability"]["sweeps"]["stiffness k_s h²/m"]
    by = {r["value"]: r["cells"] for r in rows}
    # symplectic Euler is stable for h·omega < 2, i.e. small k_s h²/m, and not far beyond
    assert by[0.01]["symplectic"] == "stable"
    assert all(by[s]["symplectic"] == "blew apart" for s in by if s >= 1)
    assert all(cells["BE clamped"] == "stable" for cells in by.values())
    assert set(report["stability"]["criteria"]) == set(report["stability"]["outcomes"])
    outcomes = set(report["stability"]["outcomes"])
    for sweep in report["stability"]["sweeps"].values():
        for row in sweep:
            assert set(row["cells"].values()) <= outcomes


# -- the long settle of a large bench foam, in sittings --------------------------------

@pytest.fixture
def small_cache(tmp_path, monkeypatch):
    """The bench cache in a temporary folder, and a 'large' foam of 60 bubbles that
    starts its long settle after 3 steps."""
    from foamcli.bench import timing
    monkeypatch.setattr(timing, "CACHE", str(tmp_path))
    monkeypatch.setattr(timing, "SETTLE_STEPS_LARGE", 3)
    return timing, tmp_path


def settling_file(timing) -> str:
    """The name of the 60-bubble foam's long-settle checkpoint."""
    return os.path.basename(timing._cache_path(60, None))


def test_settle_more_goes_on_from_its_checkpoint(small_cache):
    timing, folder = small_cache
    first = timing.settle_more(10.0, sizes=[60], max_steps=12)
    assert first == [{"bubbles": 60, "from_step": 3, "to_step": 15, "settled": False}]
    saved = np.load(folder / settling_file(timing))
    assert int(saved["step"]) == 15
    # a second sitting starts from the checkpoint: the same as stepping it on by hand
    _, model = timing.bench_model(60)
    state, step, calm = timing.settled_state(model, 60, None, use_cache=True)
    assert step == 15 and np.array_equal(state.p, saved["p"])
    by_hand, taken, _ = timing.step_until_still(timing.FoamSolver(model), state, 5, calm)
    second = timing.settle_more(10.0, sizes=[60], max_steps=5)
    assert second[0]["from_step"] == 15 and second[0]["to_step"] == 20 and taken == 5
    assert np.array_equal(np.load(folder / settling_file(timing))["p"], by_hand.p)
    assert sorted(os.listdir(folder)) == [settling_file(timing)]        # no part files left


def test_an_interrupted_settle_keeps_its_last_whole_checkpoint(small_cache, monkeypatch):
    timing, folder = small_cache
    calls = {"n": 0}

    class Interrupted(timing.FoamSolver):
        def step(self, state):
            calls["n"] += 1
            if calls["n"] == 3 + 14:          # 3 steps to start, then 10, a checkpoint, 4 more
                raise KeyboardInterrupt
            return super().step(state)
    monkeypatch.setattr(timing, "FoamSolver", Interrupted)
    with pytest.raises(KeyboardInterrupt):
        timing.settle_more(10.0, sizes=[60], max_steps=100)
    assert int(np.load(folder / settling_file(timing))["step"]) == 13
    assert sorted(os.listdir(folder)) == [settling_file(timing)]


def test_a_settle_stops_at_its_deadline(small_cache):
    timing, folder = small_cache
    out = timing.settle_more(1e-9, sizes=[60])          # the deadline has passed at once
    assert out[0]["from_step"] == out[0]["to_step"] == 3
    assert int(np.load(folder / settling_file(timing))["step"]) == 3


def test_a_settle_reports_its_progress(small_cache):
    timing, _ = small_cache
    lines = []
    timing.settle_more(10.0, echo=lines.append, sizes=[60], max_steps=10)
    assert len(lines) == 1 and lines[0].startswith("  60 bubbles: step 13, ")
    assert "median" in lines[0] and "s a step" in lines[0]


@pytest.mark.parametrize("args", [["--settle-more", "1", "--quick"], ["--settle-more", "0"],
                                  ["--settle-more", "1", "--size", "5"],
                                  ["--settle-more", "1", "--markdown", "x.md"]])
def test_settle_more_refuses_what_it_does_not_do(args):
    res = foamsim("bench", *args)
    assert res.returncode == 2 and "--settle-more" in res.stderr


def test_timing_can_be_asked_for_some_sizes_only():
    res = foamsim("bench", "--quick", "--section", "timing", "--size", "10", "--size", "5", "--json",
                  timeout=600)
    assert res.returncode == 0, res.stderr
    rows = json.loads(res.stdout)["timing"]["rows"]
    assert [r["bubbles"] for r in rows] == [10, 5] and all(r["sim_steps_per_s"] > 0 for r in rows)
