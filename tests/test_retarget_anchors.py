"""Fingertip depth and wall anchors (stages/retarget/anchors.py) and the depth term
(problem.DepthTask): closed forms, finite differences, and smoothing that leaves a moving object's
points unchanged."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from test_retarget import SKEL, check_task_jacobian, keypoint_linearization, skeleton_demo

from stages.common.keypoints import OPENPOSE_NAMES
from stages.common.models.hand_config import load_hand_config
from stages.common.models.scene import build_scene
from stages.retarget.anchors import ends_beyond, finger_ends, smooth_in_object_frame, surface_normals, wall_anchors
from stages.retarget.model import SceneModel
from stages.retarget.problem import DepthTask


@pytest.fixture(scope="module")
def skeleton():
    hand = load_hand_config(SKEL / "hand.yaml")
    return hand, SceneModel.from_xml(SKEL / "scene_box.xml", hand)


def test_finger_ends_move_tips_along_the_distal_bone():
    rng = np.random.default_rng(0)
    kp21 = rng.normal(size=(5, 21, 3))
    names = ["wrist", "index_dip", "index_tip", "thumb_tip"]
    kp = kp21[:, [OPENPOSE_NAMES.index(n) for n in names]]
    ends, dirs, tips = finger_ends(names, kp, kp21, 0.016)
    assert tips.tolist() == [False, False, True, True]
    for k, (tip, base) in ((2, ("index_tip", "index_dip")), (3, ("thumb_tip", "thumb_ip"))):
        u = kp21[:, OPENPOSE_NAMES.index(tip)] - kp21[:, OPENPOSE_NAMES.index(base)]
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        np.testing.assert_allclose(dirs[:, k], u, atol=1e-12)
        np.testing.assert_allclose(ends[:, k], kp[:, k] + 0.016 * u, atol=1e-12)
    np.testing.assert_array_equal(ends[:, :2], kp[:, :2])


def test_ends_beyond_follows_the_hands_tip_sites(skeleton):
    hand, _ = skeleton
    assert hand.tip_sites == "pad" and ends_beyond(hand, 0.016) == 0.0
    assert load_hand_config("leap").tip_sites == "end" and ends_beyond(load_hand_config("leap"), 0.016) == 0.016


def test_depth_task_jacobian_matches_finite_differences(skeleton):
    _, sm = skeleton
    q, kp, _ = skeleton_demo(sm, T=1)
    rng = np.random.default_rng(1)
    K = len(sm.keypoint_names)
    u = rng.normal(size=(K, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    task = DepthTask(kp[0] + rng.normal(0, 0.01, (K, 3)), u, rng.uniform(0.0, 300.0, K))

    q0 = q[0] + rng.normal(0, 0.05, sm.n)
    L = keypoint_linearization(sm, q0)
    # the residual is sqrt(w) times the signed depth along u (its closed form)
    np.testing.assert_allclose(task.residual(L), task.sqrt_w * np.einsum("ki,ki->k", u, L.keypoints - task.targets),
                               rtol=1e-12)
    check_task_jacobian(sm, task, q0)


def test_smoothing_in_the_object_frame_keeps_the_objects_motion_and_removes_noise():
    """Points fixed in the scissors' top half while the scissors turn and open come back unchanged
    (Gaussian smoothing of a constant); noise on them shrinks by about sqrt(2 sqrt(pi) sigma)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scene = build_scene("scissors", "leap")
    sm = SceneModel.from_scene(scene)
    T = 120
    t = np.arange(T) / 120.0
    ang = 1.5 * t
    quat = np.stack([np.cos(ang / 2), 0 * t, 0 * t, np.sin(ang / 2)], 1)
    objq = np.concatenate([np.stack([0.1 * t, 0.05 * t, 0.05 + 0.1 * t], 1), quat], 1)
    joint = 0.6 * np.sin(3 * t) ** 2
    import mujoco

    top = sm.m.body("scissors_top").id
    local = np.array([[-0.16, -0.045, 0.01], [-0.15, -0.04, 0.0]])  # in the top half's ring
    pts = np.zeros((T, 2, 3))
    for i in range(T):
        sm.set_object(objq[i, :3], objq[i, 3:], joint[i])
        mujoco.mj_kinematics(sm.m, sm.d)
        pts[i] = sm.d.xpos[top] + local @ sm.d.xmat[top].reshape(3, 3).T
    out = smooth_in_object_frame(sm, pts, objq, joint, 8.0)
    np.testing.assert_allclose(out, pts, atol=1e-9)
    noise = np.random.default_rng(0).normal(0, 0.002, pts.shape)
    err = smooth_in_object_frame(sm, pts + noise, objq, joint, 8.0) - pts
    ratio = noise[20:-20].std() / err[20:-20].std()
    assert 0.6 * np.sqrt(2 * np.sqrt(np.pi) * 8.0) < ratio < 1.6 * np.sqrt(2 * np.sqrt(np.pi) * 8.0)


def test_pair_settings_come_from_the_hand_yaml_and_bad_ones_are_one_line(tmp_path):
    import shutil

    from stages.common.errors import InputError
    from stages.retarget.pipeline import retarget_config

    leap = load_hand_config("leap")
    assert retarget_config("scissors", leap).depth_weight == 300.0
    assert retarget_config("scissors", leap).wall_weight == 300.0 and retarget_config("scissors", None).wall_weight == 0.0
    assert retarget_config("screwdriver", leap).depth_weight == 0.0
    assert retarget_config("scissors", leap, depth_weight=0.0, qp_solver=None).depth_weight == 0.0  # a command's option wins
    hand_dir = tmp_path / "skel"
    shutil.copytree(SKEL, hand_dir)
    yaml = hand_dir / "hand.yaml"
    text = yaml.read_text()
    yaml.write_text(text + "retarget: {scissors: {depth_wieght: 300}}\n")
    with pytest.raises(InputError, match=r"retarget\.scissors\.depth_wieght.*not a retargeting setting"):
        retarget_config("scissors", load_hand_config(yaml))
    yaml.write_text(text.replace("tip_sites: pad", "tip_sites: middle"))
    with pytest.raises(InputError, match=r"tip_sites.*expected one of end, pad"):
        load_hand_config(yaml)


def test_wall_anchors_put_the_tip_one_robot_radius_off_the_wall_it_meets_from_the_side(skeleton):
    """The skeleton scene's box (half sizes 0.04, 0.03, 0.02 at z = 0.02, turned 30 degrees about
    z): an end sphere beside its +x face, the bone pointing down, is anchored at the face point plus
    the radius along the face normal and along the bone; one above the top face (normal along the
    bone) is no side contact, nor is an inactive one."""
    _, sm = skeleton
    import mujoco

    a = np.radians(30.0)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    objq = np.array([[0.01, -0.02, 0.02, np.cos(a / 2), 0, 0, np.sin(a / 2)]])
    K = len(sm.keypoint_names)
    r = np.full(K, 0.007)
    down = np.tile([0.0, 0.0, -1.0], (1, K, 1))
    centre_local = np.array([0.04 + 0.011, 0.005, 0.01])   # 11 mm off the +x face, inside its span
    ends = np.zeros((1, K, 3))
    ends[0, :] = objq[0, :3] + R @ centre_local + r[0] * down[0, 0]   # the sphere centre is r behind the end
    ends[0, 1] = objq[0, :3] + R @ np.array([0.0, 0.0, 0.02 + 0.011]) + r[0] * down[0, 0]  # above the top face
    tips = np.zeros(K, bool)
    tips[[0, 1, 2]] = True
    active = np.ones((1, K), bool)
    active[0, 2] = False
    pts, nrm, side = wall_anchors(sm, ends, objq, None, down, tips, r, active, sigma=0.0)
    n = R @ np.array([1.0, 0.0, 0.0])
    wall = objq[0, :3] + R @ np.array([0.04, 0.005, 0.01])
    np.testing.assert_allclose(nrm[0, 0], n, atol=1e-6)
    np.testing.assert_allclose(pts[0, 0], wall + r[0] * n + r[0] * down[0, 0], atol=1e-6)
    assert side[0].tolist()[:3] == [True, False, False] and not side[0, 3:].any()
    # the normal is the distance's gradient: against the box's own face normal at another point
    sm.set_object(objq[0, :3], objq[0, 3:], None)
    mujoco.mj_kinematics(sm.m, sm.d)
    sd, n2 = surface_normals(sm, (objq[0, :3] + R @ np.array([0.0, -0.03 - 0.004, 0.0]))[None], 0.1)
    assert sd[0] == pytest.approx(0.004, abs=1e-6)
    np.testing.assert_allclose(n2[0], R @ np.array([0.0, -1.0, 0.0]), atol=1e-6)
