"""An object put down body z up comes to rest where `resting_pose` says: checked against MuJoCo
dropping the same object (its capsules and masses, `add_object`) on a plane, and the retargeter's
offset that moves a captured trajectory onto that rest."""

import mujoco
import numpy as np
import pytest

from stages.common.geometry import quat_angle, quat_conj, quat_mul, quat_to_mat
from stages.common.models.objects import add_object, load_object
from stages.common.models.rest_pose import resting_pose
from stages.retarget.rest import apply_offset, offset_angle_deg, rest_offset


def _angle_deg(a, b):
    return float(np.degrees(quat_angle(np.asarray(a, float), np.asarray(b, float))))


def _settled(obj, seconds=1.5):
    spec = mujoco.MjSpec()
    spec.option.timestep = 0.002
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1], friction=[0.8, 0.005, 0.0001])
    add_object(spec, obj, visual=False, keypoint_sites=False)
    m = spec.compile()
    d = mujoco.MjData(m)
    while d.time < seconds:
        mujoco.mj_step(m, d)
    assert np.abs(d.qvel[:6]).max() < 5e-3  # at rest (a creep of mm/s left by the soft contacts)
    return d.qpos[:3].copy(), d.qpos[3:7].copy()


@pytest.mark.parametrize("task,scale,density", [("scissors", 1.0, None), ("scissors", 2.0, 620.0),
                                                 ("screwdriver", 1.5, 434.0)])
def test_resting_pose_is_where_mujoco_drops_the_object(task, scale, density):
    obj = load_object(task, scale, density=density)
    p, q = resting_pose(obj)
    p_sim, q_sim = _settled(obj)
    # within a degree: at 1x the scissors' halves differ in height by ~1 mm, where the contacts'
    # soft penetration (~0.1 mm) tilts them by about half a degree (0.1 deg at 2x)
    assert _angle_deg(q, q_sim) < (1.0 if scale < 1.5 else 0.3)
    # the contacts' soft penetration (a fraction of a mm) is the simulator's, not the geometry's
    assert p[2] == pytest.approx(p_sim[2], abs=5e-4 * scale)


def test_the_stacked_scissors_tip_about_their_blade_axis_and_the_print_less_than_the_steel():
    tilt = {}
    for scale, density in ((1.0, None), (2.0, 620.0)):
        q = resting_pose(load_object("scissors", scale, density=density))[1]
        R = quat_to_mat(q)
        assert R[:, 0] @ np.array([1.0, 0.0, 0.0]) > np.cos(np.deg2rad(2.5))  # the blade axis stays level
        tilt[scale] = np.degrees(np.arccos(R[2, 2]))
    # the steel blades pull the CoM towards the pivot line: 15.7 deg; the uniform print: 10.3 deg
    assert 14.0 < tilt[1.0] < 17.5 and 9.0 < tilt[2.0] < 11.5
    assert np.degrees(np.arccos(quat_to_mat(resting_pose(load_object("screwdriver", 1.5))[1])[2, 2])) < 0.1


def test_rest_offset_puts_the_first_pose_at_rest_with_its_heading_and_keeps_it_in_the_hand():
    obj = load_object("scissors", 2.0, density=620.0)
    T, yaw = 40, 0.4
    q0 = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
    pos = np.tile([0.1, -0.05, obj.rest_height], (T, 1))
    quat = np.tile(q0, (T, 1))
    pos[30:, 2] += np.linspace(0.01, 0.1, 10)  # lifted from frame 30
    turn = np.array([np.cos(0.3), np.sin(0.3), 0.0, 0.0])  # and turned about world x
    quat[30:] = quat_mul(turn, q0)
    kp = obj.keypoints_world(pos, quat, np.zeros(T))
    d_pos, d_quat = rest_offset(obj, pos, quat, kp)
    p2, q2 = apply_offset(pos, quat, d_pos, d_quat)
    p_rest, q_rest = resting_pose(obj)
    assert offset_angle_deg(d_quat) == pytest.approx(_angle_deg([1, 0, 0, 0], q_rest), abs=0.05)
    # lying: the rest's tilt under the captured heading, on the table where the capture put it
    q_want = quat_mul(q0, q_rest)
    assert _angle_deg(q2[0], q_want) < 0.01
    np.testing.assert_allclose(p2[0, :2], [0.1, -0.05], atol=1e-9)
    assert p2[0, 2] == pytest.approx(p_rest[2], abs=1e-4)
    # lifted: the same body-frame offset (the pose in the hand), not a world-frame one
    np.testing.assert_allclose(quat_mul(quat_conj(quat[35]), q2[35]), d_quat, atol=1e-9)
    # an object that does not start lying still gets none
    held = pos + np.array([0.0, 0.0, 0.05])  # still, but 5 cm above the table: held, not lying
    assert rest_offset(obj, held, quat, kp) is None
    moving = kp + 0.006 * np.arange(T)[:, None, None]  # past the 5 mm rest tolerance from frame 1
    assert rest_offset(obj, pos, quat, moving) is None


def test_a_round_handle_keeps_the_roll_it_was_captured_with():
    """The screwdriver is a body of revolution: rolled about its long axis (body y) it rests all the
    same, so the offset must not turn it back (that would move every keypoint around the axis)."""
    obj = load_object("screwdriver", 1.5, density=434.0)
    roll = np.array([np.cos(0.35), 0.0, np.sin(0.35), 0.0])  # 40 deg about body y
    T = 20
    pos = np.tile([0.0, 0.03, obj.rest_height], (T, 1))
    quat = np.tile(roll, (T, 1))
    kp = obj.keypoints_world(pos, quat)
    d_pos, d_quat = rest_offset(obj, pos, quat, kp)
    assert offset_angle_deg(d_quat) < 0.05
    assert np.linalg.norm(d_pos) < 1e-4
