"""The Allegro hand (assets/hands/allegro/, a hand added as a folder only): its model holds the public
kinematic description's numbers, and its generator rebuilds the committed MJCF byte for byte. The
chain on it (scene, retargeting, evaluation) runs in tests/test_hand_by_folder.py; the registry
puts it in every pair test (tests/test_env_pairs.py, tests/test_retarget_pairs.py, tests/test_scene.py,
tests/test_hands.py)."""

from __future__ import annotations

import importlib.util

import mujoco
import numpy as np
import pytest

from stages.common import pairs
from stages.common.models.hand_config import load_hand_config
from stages.common.models.hands import hand_model

FOLDER = pairs.HANDS_DIR / "allegro"
# the public Allegro v4 description (Wonik Robotics), written here from its table, not from our generator
RANGES = {"j0": (-0.47, 0.47), "j1": (-0.196, 1.61), "j2": (-0.174, 1.709), "j3": (-0.227, 1.618)}
THUMB_RANGES = {"th_j0": (0.263, 1.396), "th_j1": (-0.105, 1.163), "th_j2": (-0.189, 1.644), "th_j3": (-0.162, 1.719)}
LINKS_MM = (16.4, 54.0, 38.4)            # a finger's abduction -> MCP -> PIP -> DIP joint origins
THUMB_LINKS_MM = (17.7, 51.4)            # the thumb's j1 -> j2 -> j3 origins
THUMB_BASE_QUAT = (0.477714, -0.521334, -0.521334, -0.477714)  # wxyz of rpy (0, -1.65806, -1.5708)
MASS_KG = 0.4154 + 3 * (0.0119 + 0.065 + 0.0355 + 0.0096 + 0.0168) + (0.0176 + 0.0119 + 0.038 + 0.0388 + 0.0168)


@pytest.fixture(scope="module")
def model():
    return hand_model(load_hand_config(FOLDER))


def test_it_is_registered_by_its_folder():
    assert "allegro" in pairs.hands() and pairs.check_pair("scissors", FOLDER) == ("scissors", "allegro")


def test_joints_links_and_masses_are_the_published_ones(model):
    m = model
    for fi in ("if", "mf", "rf"):
        for j, rng in RANGES.items():
            assert tuple(m.jnt_range[m.joint(f"{fi}_{j}").id]) == rng
    for j, rng in THUMB_RANGES.items():
        assert tuple(m.jnt_range[m.joint(j).id]) == rng
        assert tuple(m.actuator_ctrlrange[m.actuator(j).id]) == rng
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    for fi in ("if", "mf", "rf"):
        anchors = [d.xanchor[m.joint(f"{fi}_j{k}").id] for k in range(4)]
        np.testing.assert_allclose(np.linalg.norm(np.diff(anchors, axis=0), axis=1) * 1e3, LINKS_MM, atol=1e-9)
    anchors = [d.xanchor[m.joint(f"th_j{k}").id] for k in (1, 2, 3)]
    np.testing.assert_allclose(np.linalg.norm(np.diff(anchors, axis=0), axis=1) * 1e3, THUMB_LINKS_MM, atol=1e-9)
    np.testing.assert_allclose(m.body("th_base").quat, THUMB_BASE_QUAT, atol=1e-6)
    # index and ring bases 43.5 mm either side of the middle finger, tilted 5 deg outwards
    np.testing.assert_allclose(m.body("if_base").pos, [0.0, 0.0435, -0.001542])
    np.testing.assert_allclose(2 * np.degrees(np.arccos(m.body("rf_base").quat[0])), 5.0, atol=1e-4)
    assert m.body_mass.sum() == pytest.approx(MASS_KG, abs=1e-9)


def test_flexion_closes_the_fingers_towards_the_palmar_side(model):
    """Palm frame: fingers +z, index +y, palmar +x; flexing every finger joint moves each tip to +x."""
    m, d = model, mujoco.MjData(model)
    mujoco.mj_kinematics(m, d)
    open_tips = {s: d.site(s).xpos.copy() for s in ("if_tip", "mf_tip", "rf_tip")}
    assert open_tips["if_tip"][1] > 0.04 > -0.04 > open_tips["rf_tip"][1] and open_tips["mf_tip"][2] > 0.13
    for fi in ("if", "mf", "rf"):
        for k in (1, 2, 3):
            d.qpos[m.joint(f"{fi}_j{k}").qposadr[0]] = 0.8
    mujoco.mj_kinematics(m, d)
    for s, p in open_tips.items():
        assert d.site(s).xpos[0] > p[0] + 0.05


def test_the_generator_rebuilds_the_committed_model():
    spec = importlib.util.spec_from_file_location("make_allegro_right", FOLDER / "make_allegro_right.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    assert gen.xml_text() == (FOLDER / "allegro_right.xml").read_text()
