"""benchmarks/error_by_frame.py: a rollouts file's per-step keypoint error grouped by the reference
frame each step tracked, checked on arrays written by hand with known groups."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ebf():
    sys.path.insert(0, str(ROOT / "benchmarks"))  # (its sibling results_files, as a script sees it)
    spec = importlib.util.spec_from_file_location("error_by_frame", ROOT / "benchmarks" / "error_by_frame.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_steps_group_by_the_frame_they_tracked(ebf):
    # two episodes; the second ends after 3 steps (NaN error, ref_index -1 after it)
    ref_index = np.array([[0, 1, 2, 3, 4, 5], [2, 3, 4, -1, -1, -1]])
    err = np.array([[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], [10.0, 20.0, 30.0, np.nan, np.nan, np.nan]]) * 1e-3
    bins = ebf.error_by_frame(err, ref_index, np.array([0, 2, 4, 6]))
    assert [b["frames"] for b in bins] == [[0, 2], [2, 4], [4, 6]]
    assert [b["steps"] for b in bins] == [2, 4, 3]
    np.testing.assert_allclose([b["mean_mm"] for b in bins], [1.5, np.mean([3, 4, 10, 20]), np.mean([5, 6, 30])],
                               atol=0.01)
    assert bins[1]["median_mm"] == pytest.approx(7.0) and bins[2]["p95_mm"] == pytest.approx(np.percentile([5, 6, 30], 95),
                                                                                             abs=0.01)


def test_a_bin_no_step_reached_has_no_numbers(ebf):
    bins = ebf.error_by_frame(np.array([[1e-3]]), np.array([[0]]), np.array([0, 1, 2]))
    assert bins[1] == {"frames": [1, 2], "steps": 0, "mean_mm": None, "median_mm": None, "p95_mm": None}


def test_phases_split_at_the_pickup_and_the_use():
    from stages.evaluate.phases import keypoint_error_by_phase, phase_frames

    assert phase_frames(961, 271, 556) == {"before_pickup": (0, 271), "pickup_to_use": (271, 556), "use": (556, 961)}
    assert phase_frames(300, 100, None)["use"] == (300, 300)
    assert phase_frames(300, 100, 50)["pickup_to_use"] == (100, 100)  # (a use before the pickup: none)
    ref_index = np.array([[0, 1, 2, 3, 4, 5, -1]])
    err = np.array([[1.0, 1.0, 2.0, 4.0, 8.0, 8.0, np.nan]]) * 1e-3
    got = keypoint_error_by_phase(err, ref_index, phase_frames(6, 2, 4))
    assert {k: (v["frames"], v["steps"]) for k, v in got.items()} == {
        "before_pickup": ([0, 2], 2), "pickup_to_use": ([2, 4], 2), "use": ([4, 6], 2)}
    np.testing.assert_allclose([got[k]["mean_m"] for k in got], [1e-3, 3e-3, 8e-3], rtol=1e-12)
    assert keypoint_error_by_phase(err, ref_index, {"none": (6, 9)})["none"]["mean_m"] is None


def test_pose_error_of_a_known_offset_and_turn(ebf):
    """The object 6 mm beside and 8 mm below its reference, turned 90 degrees about z: origin
    distance 10 mm, vertical offset -8 mm, rotation pi/2 (wxyz quaternions)."""
    ref_q = np.array([[1.0, 0.0, 0.0, 0.0], [np.cos(0.2), np.sin(0.2), 0.0, 0.0]])  # (the second tilted about x)
    turn = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
    from stages.common.geometry import quat_mul

    obj_q = quat_mul(np.tile(turn, (2, 1)), ref_q)
    ref_p = np.array([[0.1, 0.2, 0.3], [0.0, 0.0, 0.1]])
    p = ebf.pose_error(ref_p + [0.006, 0.0, -0.008], obj_q, ref_p, ref_q)
    np.testing.assert_allclose(p["pos"], 0.010, atol=1e-12)
    np.testing.assert_allclose(p["dz"], -0.008, atol=1e-12)
    np.testing.assert_allclose(p["rot"], np.pi / 2, atol=1e-9)
    rows = ebf.pose_by_frame({k: np.stack([v, v]) for k, v in p.items()}, np.array([[0, 1], [1, -1]]), np.array([0, 1, 2, 3]))
    assert rows[0] == {"object_pos_error_mm": 10.0, "object_dz_mm": -8.0, "object_rot_error_deg": 90.0}
    assert rows[2] == {"object_pos_error_mm": None, "object_dz_mm": None, "object_rot_error_deg": None}
