"""``benchmarks/refinement_error.py``'s figures by true speed, on hand-made errors: the velocity
error, the share pointing backwards and the BEV centre error before and after refinement."""
import importlib.util
import math
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def refinement_error():
    sys.path.insert(0, str(ROOT / "benchmarks"))   # it imports probe_frustum_signal as a sibling
    try:
        path = ROOT / "benchmarks" / "refinement_error.py"
        spec = importlib.util.spec_from_file_location("refinement_error", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    return module


def test_by_speed_bins_the_centre_and_velocity_errors(refinement_error):
    # Three proposals: a parked one (truth 0.1 m/s), a slow one (2 m/s, proposal pointing backwards)
    # and a fast one (10 m/s, proposal at half speed).
    pairs = torch.tensor([[[0.0, 0.0], [0.1, 0.0]],
                          [[-1.0, 0.0], [2.0, 0.0]],
                          [[5.0, 0.0], [10.0, 0.0]]])
    velocity = torch.tensor([[0.1, 0.05], [3.0, 1.0], [5.0, 2.0]])   # before, after (1 iteration)
    centre = torch.tensor([[0.2, 0.1], [0.8, 0.6], [1.5, 0.9]])
    rows = refinement_error.by_speed(velocity, pairs, centre)
    assert [r["bin"] for r in rows] == [[0.0, 0.2], [0.2, 3.0], [7.0, math.inf]]   # no object at 3-7 m/s
    parked, slow, fast = rows
    assert [r["proposals"] for r in rows] == [1, 1, 1]
    assert slow["backwards"] == 1.0 and fast["backwards"] == 0.0 and math.isnan(parked["backwards"])
    assert fast["speed"] == pytest.approx(10.0) and fast["proposal_speed"] == pytest.approx(5.0)
    assert (fast["error_before"], fast["error_after"]) == pytest.approx((5.0, 2.0))
    assert (slow["centre_before"], slow["centre_after"]) == pytest.approx((0.8, 0.6))
    assert (fast["centre_before"], fast["centre_after"]) == pytest.approx((1.5, 0.9))
    # Without the centre errors the rows carry no centre columns.
    assert "centre_after" not in refinement_error.by_speed(velocity, pairs)[0]


def test_summarise_passes_the_moving_centre_errors_to_the_speed_rows(refinement_error):
    centre = torch.tensor([[0.4, 0.3], [1.2, 0.7]])
    velocity = torch.tensor([[4.0, 1.0]])
    pairs = torch.tensor([[[4.0, 0.0], [8.0, 0.0]]])
    out = refinement_error.summarise(centre, velocity, pairs, centre[1:])
    assert out["centre_error"] == pytest.approx([0.8, 0.5])
    (fast,) = out["by_speed"]
    assert (fast["centre_before"], fast["centre_after"]) == pytest.approx((1.2, 0.7))
