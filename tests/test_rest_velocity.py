"""A captured object that lies still starts still: the reference's object velocities are zero while
it rests (`stages.common.geometry.reference_object_velocities`), because a body of revolution on a
table keeps whatever rolling speed a reset gives it."""

import mujoco
import numpy as np
import pytest

from stages.common.geometry import REST_TOLERANCE_M, object_velocities, reference_object_velocities, resting_frames


def _capture(seed=0, rest=100, T=160):
    """A tool resting with 1.5 mm (per axis, sd 0.5 mm) of capture noise, then lifted at 0.3 m/s."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / 120.0
    pos = np.zeros((T, 3)) + rng.normal(0.0, 5e-4, (T, 3))
    pos[rest:, 2] += 0.3 * (t[rest:] - t[rest])
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (T, 1))
    local = rng.normal(0.0, 0.05, (8, 3))
    return t, pos, quat, pos[:, None, :] + local[None]


def test_resting_frames_end_where_the_object_first_moves_past_the_tolerance():
    t, pos, quat, kp = _capture()
    n = resting_frames(kp)
    # 0.3 m/s at 120 Hz: 2.5 mm per frame from frame 100, past 5 mm (plus noise) two to three frames on
    assert 101 <= n <= 103
    disp = np.linalg.norm(kp - kp[0], axis=-1).mean(-1)
    assert disp[:n].max() <= REST_TOLERANCE_M < disp[n]
    assert resting_frames(kp[:90]) == 90  # never moves: all frames rest


def test_reference_velocities_are_zero_at_rest_and_central_differences_after():
    t, pos, quat, kp = _capture()
    v, w = reference_object_velocities(t, pos, quat, kp)
    v_fd, w_fd = object_velocities(t, pos, quat)
    n = resting_frames(kp)
    assert np.abs(v_fd[:n]).max() > 0.02  # the noise alone "moves" a resting tool at cm/s
    assert np.all(v[:n] == 0.0) and np.all(w[:n] == 0.0)
    np.testing.assert_array_equal(v[n:], v_fd[n:])
    assert v[n + 5, 2] == pytest.approx(0.3, abs=0.02)


def test_a_cylinder_on_a_table_keeps_the_rolling_speed_it_is_given():
    """Why zero matters: MuJoCo's condim-3 contact has no rolling resistance, so a solid cylinder
    given v0 across its axis slides briefly, then rolls on at v0 / (1 + I / (m r^2)) = 2 v0 / 3."""
    xml = """<mujoco><option timestep="0.002"/><worldbody><geom type="plane" size="1 1 .1" friction="0.8 0.005 0"/>
      <body pos="0 0 0.02"><freejoint/><geom type="cylinder" size="0.02 0.05" euler="0 90 0" density="434"
      friction="0.8 0.005 0"/></body></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    moved = {}
    for v0 in (0.0, 0.02):
        d = mujoco.MjData(m)
        d.qvel[1] = v0  # across the cylinder's axis (x)
        mujoco.mj_forward(m, d)
        while d.time < 1.0:
            mujoco.mj_step(m, d)
        moved[v0] = float(d.qpos[1])
    assert abs(moved[0.0]) < 1e-4
    assert moved[0.02] == pytest.approx(2.0 / 3.0 * 0.02 * 1.0, rel=0.1)  # 13 mm in one second, and on
