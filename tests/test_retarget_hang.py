"""Hang compensation (stages/retarget/hang.py) against an analytic case: a box held a known gap
above a flat plate on the wrist chain falls onto the plate when held, so the hand that holds it at
its reference pose is the reference's raised by that gap (less the plate's contact penetration,
plus the wrist servos' sag under the box's weight)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stages.common.models.scene import WRIST_SLIDE, _wrist, chain_pose
from stages.retarget import hang

GAP = 0.02          # [m] the box's reference above its resting place on the plate
BOX = 0.02          # [m] half size
PLATE = 0.005       # [m] half thickness
BOX_MASS = 0.1      # [kg]
WRIST_Z = 0.3       # [m]


def plate_scene() -> mujoco.MjModel:
    spec = mujoco.MjSpec()
    spec.option.timestep = 0.004
    last = _wrist(spec, np.eye(3))
    palm = last.add_body(name="palm")
    palm.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.06, 0.06, PLATE], mass=0.05, friction=[1.0, 0.005, 0.0001])
    box = spec.worldbody.add_body(name="box")
    box.add_joint(name="object_free", type=mujoco.mjtJoint.mjJNT_FREE)
    box.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[BOX] * 3, mass=BOX_MASS, friction=[1.0, 0.005, 0.0001])
    return spec.compile()


def reference(m: mujoco.MjModel, frames: int = 40, lift_from: int = 10) -> dict:
    """A still hand with the box a GAP above its plate; the box 'lifted' (its keypoints risen) from
    frame ``lift_from`` on, so key frames start there."""
    qpos = np.zeros((frames, m.nq))
    qpos[:, 2] = WRIST_Z
    qpos[:, 6:9] = [0.0, 0.0, WRIST_Z + PLATE + BOX + GAP]
    qpos[:, 9] = 1.0
    kp = np.zeros((frames, 4, 3))
    kp[:, :, 2] = np.where(np.arange(frames) >= lift_from, 0.1, 0.0)[:, None]
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    return {"qpos": qpos, "wrist_qpos": qpos[:, :6].copy(), "object_keypoints": kp,
            "wrist_pos": np.zeros((frames, 3)), "wrist_quat": np.zeros((frames, 4))}


@pytest.fixture(scope="module")
def compensated():
    m = plate_scene()
    arrays = reference(m)
    cfg = hang.HangConfig(every=12, iterations=3, settle_s=0.6, move_s=0.8)
    out, keys = hang.compensate(m, arrays, pickup=5, palm_body="palm", sites={}, cfg=cfg)
    return m, arrays, out, keys


def test_key_frames_hold_the_box_at_its_reference(compensated):
    _, _, _, keys = compensated
    assert [k.frame for k in keys] == [10, 22, 34, 39]
    for k in keys:
        assert k.error_before[0] == pytest.approx(GAP, abs=0.002)  # fell onto the plate
        assert k.error_after[0] < 0.0015 and k.kept


def test_correction_is_the_gap(compensated):
    m, _, _, keys = compensated
    g = float(-m.opt.gravity[2])
    sag = (0.05 + BOX_MASS) * g / WRIST_SLIDE["kp"]  # the wrist's z servo under plate and box
    for k in keys:
        dp, dR = k.correction
        assert dp[2] == pytest.approx(GAP + sag, abs=0.001)
        assert np.abs(dp[:2]).max() < 0.001
        assert np.degrees(Rotation.from_matrix(dR).magnitude()) < 0.5


def test_reference_moved_only_after_the_pickup(compensated):
    m, arrays, out, keys = compensated
    assert np.array_equal(out["qpos"][:6], arrays["qpos"][:6])  # up to and including the pickup
    assert np.array_equal(out["qpos"][:, 6:], arrays["qpos"][:, 6:])  # the object is the demo's
    z = out["qpos"][:, 2] - WRIST_Z
    assert np.all(np.diff(z[5:11]) > 0)  # faded in between the pickup and the first key frame
    assert z[10:] == pytest.approx(keys[0].correction[0][2], abs=0.0015)
    # the palm's recorded pose is the moved chain's (an independent forward kinematics)
    for t in (0, 8, 30):
        p, R = chain_pose(out["wrist_qpos"][t], np.eye(3))
        assert out["wrist_pos"][t] == pytest.approx(p, abs=1e-12)


def test_off_returns_the_reference():
    m = plate_scene()
    arrays = reference(m)
    out, keys = hang.compensate(m, arrays, pickup=5, palm_body="palm", sites={}, cfg=hang.HangConfig(every=0))
    assert out is arrays and keys == []


def test_nearest_angles_keeps_the_rotation_and_the_branch():
    near = np.r_[0.0, 0.0, 0.0, 2.9, 2.0, -3.0]  # middle angle past pi/2: scipy's other triple
    R = Rotation.from_euler("XYZ", near[3:]).as_matrix()
    q = np.r_[0.1, 0.2, 0.3, Rotation.from_matrix(R).as_euler("XYZ")]
    out = hang.nearest_angles(q, near)
    assert out[3:] == pytest.approx(near[3:], abs=1e-9)
    assert Rotation.from_euler("XYZ", out[3:]).as_matrix() == pytest.approx(R, abs=1e-12)
    shifted = hang.nearest_angles(q, near + np.r_[0, 0, 0, 4 * np.pi, 0, -2 * np.pi])
    assert shifted[3:] == pytest.approx(near[3:] + [4 * np.pi, 0, -2 * np.pi], abs=1e-9)


def test_off_by_default_and_on_by_option():
    from stages.common.models.hand_config import load_hand_config
    from stages.retarget.pipeline import retarget_config

    leap = load_hand_config("leap")
    assert retarget_config("scissors", leap).hang_every == 0 and retarget_config("scissors", None).hang_every == 0
    assert retarget_config("scissors", leap, hang_every=24).hang_every == 24  # --hang-every 24
