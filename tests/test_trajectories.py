"""The simulator's trajectories against stored references: a change of layout or speed
that keeps the physics must keep them (tools/make_references.py regenerates them after
an intended change of the physics)."""
import os

import numpy as np
import pytest

from conftest import ROOT
from trajectory_cases import CASES, run_case

REFERENCE = os.path.join(ROOT, "tests", "references", "trajectories.npz")
# m: far below anything drawn (2e-5 radii). The walls are decided in the foam's own frame
# (sim/contacts.py, _body), whose positions differ from the world's by rounding where the
# frame moved (a falling foam: 1e-13 m; bubbles arriving one by one: 3e-7 m)
TOLERANCE = 1e-6


@pytest.mark.parametrize("name", sorted(CASES))
def test_trajectory_matches_its_reference(name):
    with np.load(REFERENCE) as ref:
        want_p, want_step = ref[f"{name}/positions"], ref[f"{name}/step"]
    tr = run_case(name)
    np.testing.assert_array_equal(tr.step, want_step)
    assert tr.positions.shape == want_p.shape
    # the bubbles moved (the comparison is not of a scene at rest) ...
    assert np.abs(want_p[-1] - want_p[0]).max() > 1e-4
    # ... and every record is where it was
    assert np.abs(tr.positions - want_p).max() <= TOLERANCE
