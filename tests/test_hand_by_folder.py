"""Hands that exist only as a folder, given by path, through the chain: regrind-scene --check and the
scene, regrind-retarget on a short synthetic demo, regrind-evaluate --zero-residual. The skeleton test
hand lives outside assets/hands (its path is the only way in); the Allegro hand is a folder under
assets/hands (so the registry lists it too) with no Python file of the pipeline changed for it.
The skeleton hand's training smoke run is tests/test_train.py's shared toy run (that module trains
it by the path of its hand.yaml), so the chain's one MJX training compile serves both."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from stages.common import pairs
from stages.common.artifacts import provenance, read_npz
from stages.common.demo import Demo, write_demo

# name: (what is passed as --hand, how the reference records it, the env's object scale)
HANDS = {
    "skeleton": (Path(__file__).parent / "assets" / "skeleton_hand" / "hand.yaml", "tests/assets/skeleton_hand/hand.yaml",
                 1.0),
    "allegro": (pairs.HANDS_DIR / "allegro", None, 2.0),  # registered: the reference records its name
}
TASK = "scissors"
DEMO_S = 0.5  # [s] of the synthetic demo, from just before the grasp closes


@pytest.fixture(scope="module", params=list(HANDS))
def run(request, tmp_path_factory):
    """(hand name, folder with scene.xml, demo.mcap and reference.npz of that hand)."""
    from stages.retarget.cli import main as retarget
    from stages.scene.cli import main as scene
    from stages.synth.tasks import make_motion

    name = request.param
    hand = HANDS[name][0]
    out = tmp_path_factory.mktemp(f"{name}-run")
    res = CliRunner().invoke(scene, ["--task", TASK, "--hand", str(hand), "--out", str(out / "scene.xml")])
    assert res.exit_code == 0, res.output
    m = make_motion(TASK)
    t0 = m.phases["approach"][1] - 0.2
    k = (m.t >= t0 - 1e-9) & (m.t <= t0 + DEMO_S + 1e-9)
    demo = Demo(t=m.t, object_pos=m.object_pos, object_quat=m.object_quat, rate_hz=m.rate_hz, source="synth",
                hand_keypoints=m.keypoints, object_joint=m.object_joint, task=m.task)
    demo = replace(demo, t=demo.t[k] - demo.t[k][0], object_pos=demo.object_pos[k], object_quat=demo.object_quat[k],
                   hand_keypoints=demo.hand_keypoints[k], object_joint=demo.object_joint[k])
    write_demo(out / "demo.mcap", demo, provenance("synth"))
    res = CliRunner().invoke(retarget, ["run", str(out / "demo.mcap"), "--task", TASK, "--hand", str(hand),
                                        "--scene", str(out / "scene.xml"), "--out", str(out / "reference.npz")])
    assert res.exit_code == 0, res.output
    return name, out


def test_check_passes_and_the_scene_and_reference_are_the_folders_hand(run):
    import mujoco

    from stages.scene.cli import main as scene

    name, out = run
    folder = pairs.hand_yaml(HANDS[name][0]).parent
    res = CliRunner().invoke(scene, ["--check", "--hand", str(folder)])
    assert res.exit_code == 0 and "no problems found" in res.output, res.output
    m = mujoco.MjModel.from_xml_path(str(out / "scene.xml"))
    ref = read_npz(out / "reference.npz", "reference")
    assert (ref.meta["task"], ref.meta["hand"]) == (TASK, name)
    assert ref.data["qpos"].shape == (int(DEMO_S * 120) + 1, m.nq)  # 16 frames at 30 Hz resampled to 120 Hz
    assert np.all(np.isfinite(ref.data["qpos"])) and not ref.meta["flagged_frames"]
    err = np.linalg.norm(ref.data["robot_keypoints"] - ref.data["human_keypoints"], axis=-1)
    if name == "skeleton":
        # built like the demo's human hand (bones within 2 mm): the robot keypoints follow the
        # human ones within a centimetre or two (median 15.7 mm, at most 40.1 mm, on the scissors'
        # pinch pickup: the demo's middle PIP bends 1.66 rad there, past the skeleton's 1.6 rad
        # range, so its whole hand sits lower and off; 7.3 and 24.8 mm before the pinch)
        assert np.median(err) < 0.02 and err.max() < 0.05
    else:
        # a real hand on a human demo scaled by its object scale (2x): its fingertips follow the
        # human's within a few centimetres (the wrist, 95 mm behind the MCPs instead of 2 x 90 mm, most)
        tips = [ref.meta["keypoint_names"].index(k) for k in ("thumb_tip", "index_tip", "middle_tip")]
        assert np.median(err[:, tips]) < 0.04 and np.median(err) < 0.04
    assert ref.data["max_penetration"].max() < 2e-3  # without entering the scissors


@pytest.mark.slow
@pytest.mark.mjx
def test_zero_residual_evaluation_runs_on_the_folders_hand(run):
    """evaluate finds the hand through the reference's meta.hand_yaml (the path relative to the
    checkout) and builds its env config from that hand.yaml; run again (one hand), it writes the
    same report and plot bytes."""
    from stages.evaluate.cli import main as evaluate

    name, folder = run
    _, recorded, scale = HANDS[name]
    assert read_npz(folder / "reference.npz", "reference").meta.get("hand_yaml") == recorded
    out = folder / "evaluation.json"
    args = [str(folder / "reference.npz"), "--zero-residual", "--num-episodes", "1", "--out", str(out)]
    res = CliRunner().invoke(evaluate, args)
    assert res.exit_code == 0, res.output
    if name == "skeleton":  # the README's determinism: run again, the same report and plot, byte for byte
        first = out.read_bytes(), out.with_suffix(".png").read_bytes()
        res = CliRunner().invoke(evaluate, args + ["--force"])
        assert res.exit_code == 0, res.output
        assert (out.read_bytes(), out.with_suffix(".png").read_bytes()) == first
    import json

    report = json.loads(out.read_text())
    assert report["data"]["num_episodes"] == 1 and report["meta"]["hand"] == name
    env = report["provenance"]["config"]["env"]
    assert env["hand"] == name and env["object_scale"] == scale and env["sim"]["solver_iterations"] == 6
