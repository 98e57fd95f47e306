"""The wrist's frame-to-frame terms in the object's frame (stages/retarget/carry.py): the chain's
kinematics against MuJoCo's, the carried and extrapolated poses against their definitions, the
pose task's Jacobian against finite differences, and a turning object that the skeleton hand holds
rigidly, retargeted with the terms in the object's frame and in the world's."""

from __future__ import annotations

import warnings
from dataclasses import replace

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_retarget import BOX_POS, box_keypoints, skeleton, skeleton_demo  # noqa: F401 (fixture)

from stages.common.geometry import mat_to_quat
from stages.common.models.scene import build_scene
from stages.retarget.carry import WristPoseTask, carried, compose, extrapolated, relative, toward, wrist_link_pose
from stages.retarget.problem import Linearization
from stages.retarget.solver import RetargetConfig, retarget_interaction_mesh


def chain_inverse(pose, mount):
    """The wrist variables of a link pose (an Euler decomposition: fine away from the lock)."""
    R, p = pose
    return np.r_[mount.T @ p, Rotation.from_matrix(mount.T @ R).as_euler("XYZ")]


def random_pose(rng):
    return Rotation.random(random_state=rng).as_matrix(), rng.normal(0.0, 0.2, 3)


@pytest.mark.parametrize("hand", ["leap", "wuji"])
def test_wrist_link_pose_is_the_scenes_last_wrist_link(hand):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = build_scene("screwdriver", hand)
    m = s.model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    last = m.jnt_bodyid[m.joint("wrist_rz").id]
    for _ in range(5):
        q = s.default_qpos()
        q[:6] = rng.uniform(-2.0, 2.0, 6)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        R, p = wrist_link_pose(q[:6], s.wrist_mount)
        np.testing.assert_allclose(R, d.xmat[last].reshape(3, 3), atol=1e-9)
        np.testing.assert_allclose(p, d.xpos[last], atol=1e-9)


def test_carried_keeps_the_pose_in_the_objects_frame_and_extrapolation_repeats_the_step():
    rng = np.random.default_rng(1)
    mount = Rotation.random(random_state=rng).as_matrix()
    qw = rng.uniform(-1.0, 1.0, 6)
    a, b = random_pose(rng), random_pose(rng)
    R, p = carried(qw, a, b, mount)
    rel_before = relative(a, wrist_link_pose(qw, mount))
    rel_after = relative(b, (R, p))
    np.testing.assert_allclose(rel_after[0], rel_before[0], atol=1e-12)
    np.testing.assert_allclose(rel_after[1], rel_before[1], atol=1e-12)
    # a wrist stepping by the same body-frame increment D in the frame of a moving object: the
    # extrapolation from two frames is the third
    D = (Rotation.from_rotvec(rng.normal(0, 0.05, 3)).as_matrix(), rng.normal(0, 0.01, 3))
    rel0 = (Rotation.random(random_state=rng).as_matrix(), rng.normal(0, 0.1, 3))
    rel1 = compose(rel0, D)
    rel2 = compose(rel1, D)
    objs = [random_pose(rng) for _ in range(3)]
    q2 = chain_inverse(compose(objs[0], rel0), mount)
    q1 = chain_inverse(compose(objs[1], rel1), mount)
    R, p = extrapolated(q1, q2, objs[1], objs[0], objs[2], mount)
    want = compose(objs[2], rel2)
    np.testing.assert_allclose(R, want[0], atol=1e-8)
    np.testing.assert_allclose(p, want[1], atol=1e-8)


def test_toward_reaches_a_nearby_pose_and_stays_continuous_at_the_gimbal_lock():
    mount = np.eye(3)
    q = np.array([0.1, 0.2, 0.3, 0.4, -0.3, 0.2])
    target = wrist_link_pose(q + np.r_[0, 0, 0, 0.01, -0.02, 0.015], mount)
    got = toward(q, target, mount)
    err = Rotation.from_matrix(target[0] @ wrist_link_pose(got, mount)[0].T).magnitude()
    assert err < 0.03 ** 2  # what is left is second order in the 0.03 rad step (measured 2.5e-4 rad)
    # at the lock (middle hinge at 90 degrees) a pose 0.01 rad away moves the hinges by about that
    q_lock = np.array([0.0, 0.0, 0.0, 0.3, np.pi / 2, -0.2])
    target = (Rotation.from_rotvec([0.0, 0.0, 0.01]).as_matrix() @ wrist_link_pose(q_lock, mount)[0], np.zeros(3))
    got = toward(q_lock, target, mount)
    assert np.abs(got[3:] - q_lock[3:]).max() < 0.05


def test_wrist_pose_task_jacobian_matches_finite_differences():
    rng = np.random.default_rng(2)
    mount = Rotation.random(random_state=rng).as_matrix()
    n = 9
    q = np.r_[rng.uniform(-1, 1, 6), np.zeros(3)]
    target = wrist_link_pose(q[:6] + rng.normal(0, 0.01, 6), mount)
    task = WristPoseTask(target, np.r_[np.full(3, 4.0), np.full(3, 2.0)], n, mount)
    lin = lambda x: Linearization(x, np.zeros((1, 3)), np.zeros((1, 3, n)))  # noqa: E731
    J = task.jacobian(lin(q))
    eps = 1e-6
    fd = np.stack([(task.residual(lin(q + eps * e)) - task.residual(lin(q - eps * e))) / (2 * eps)
                   for e in np.eye(n)], axis=1)
    # the log map's Jacobian is the identity to first order in the error: off by ~|err|/2 = 0.8 % here
    np.testing.assert_allclose(J, fd, atol=1e-2)


def test_a_held_object_that_turns_carries_the_wrist(skeleton):  # noqa: F811
    """The skeleton hand (robot = human) above the box, both held up and turning 90 degrees about
    world x through the box's centre in 0.4 s, rigidly: the hand's pose in the box's frame is constant in
    the demo. With the acceleration term in the object's frame the retargeted palm keeps it; with
    the term in the world's it lags the turn."""
    hand, sm = skeleton
    T = 48
    q0, _, _ = skeleton_demo(sm, T=T)
    q0 = np.tile(q0[0], (T, 1))
    s = np.clip(np.arange(T) / (T - 1), 0, 1)
    theta = (np.pi / 2) * s * s * (3 - 2 * s)
    q = q0.copy()
    objq = np.zeros((T, 7))
    okp = np.zeros((T, 50, 3))
    lift = np.array([0.0, 0.0, 0.2])  # held up, so that the turning hand stays clear of the table
    c = BOX_POS + lift
    kp0 = box_keypoints() + lift
    q0[:, :3] += lift
    for i, th in enumerate(theta):
        Rt = Rotation.from_rotvec([th, 0.0, 0.0]).as_matrix()
        q[i, :3] = c + Rt @ (q0[i, :3] - c)
        q[i, 3] = q0[i, 3] + th   # the first hinge is world x (the skeleton's mount is the identity)
        objq[i] = np.r_[c, mat_to_quat(Rt)]
        okp[i] = c + (kp0 - c) @ Rt.T
    sm.set_object(BOX_POS, np.array([1.0, 0, 0, 0]))
    from stages.common.keypoints import OPENPOSE_NAMES

    kp, kp21 = [], np.zeros((T, 21, 3))
    order = [OPENPOSE_NAMES.index(n) for n in sm.keypoint_names]
    for i in range(T):
        sm.set_object(objq[i, :3], objq[i, 3:])
        sm.forward(q[i])
        kp.append(sm.keypoints())
    kp = np.array(kp)
    kp21[:, order] = kp

    def drift(cfg) -> float:
        res = retarget_interaction_mesh(sm, hand, objq, None, okp, kp, kp21, cfg)
        out = []
        for i in range(T):
            want = relative((Rotation.from_quat(objq[i, [4, 5, 6, 3]]).as_matrix(), objq[i, :3]),
                            wrist_link_pose(q[i, :6], sm.wrist_mount))
            got = relative((Rotation.from_quat(objq[i, [4, 5, 6, 3]]).as_matrix(), objq[i, :3]),
                           wrist_link_pose(res.q[i, :6], sm.wrist_mount))
            out.append(np.linalg.norm(got[1] - want[1]))
        return float(np.max(out))

    carried_mm = 1e3 * drift(RetargetConfig())
    world_mm = 1e3 * drift(replace(RetargetConfig(), carry_wrist=False))
    print(f"palm drift in the box's frame: carried {carried_mm:.2f} mm, world {world_mm:.2f} mm")
    assert carried_mm < 1.0
    assert world_mm > 3.0 * carried_mm
