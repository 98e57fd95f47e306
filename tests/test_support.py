"""Object support (stages/env/support.py) against analytic answers in plain MuJoCo (float64):
a free body with a hinged second half under gravity, blended towards a reference after each step
(the blend runs in JAX's float32, as in the env: tolerances are float32's).

- level 1: the state is the reference's after every step (pose, velocities, hinge);
- level 0: nothing changes, the body falls freely (the integrator's discrete free fall);
- level beta: the body settles (1 - beta) g dt^2 / beta^2 below the reference;
- the success-gated level update on constructed episode ends.
"""

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from stages.env import support
from stages.env.config import default_config, load_config

XML = """
<mujoco>
  <compiler angle="radian"/>
  <option timestep="0.002" gravity="0 0 -9.81"/>
  <worldbody>
    <body name="obj" pos="0 0 0.5">
      <freejoint name="object_free"/>
      <geom type="box" size="0.05 0.02 0.01" mass="0.1" contype="0" conaffinity="0"/>
      <body name="obj_top" pos="0 0 0.02">
        <joint name="object_hinge" type="hinge" axis="0 0 1" range="0 1"/>
        <geom type="box" size="0.05 0.02 0.005" pos="0.03 0 0" mass="0.05" contype="0" conaffinity="0"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _rotz(a):
    return np.array([np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)])


def _simulate(level, ref, seconds):
    m = mujoco.MjModel.from_xml_string(XML)
    d = mujoco.MjData(m)
    for _ in range(int(round(seconds / m.opt.timestep))):
        mujoco.mj_step(m, d)
        qpos, qvel = support.blend(jnp.asarray(d.qpos), jnp.asarray(d.qvel), level, ref, 0, 0, 7, 6)
        d.qpos[:], d.qvel[:] = np.asarray(qpos), np.asarray(qvel)
    return m, d


def _ref(pos, quat, joint, lin=(0, 0, 0), ang=(0, 0, 0), joint_vel=0.0):
    return {"object_pos": np.asarray(pos, float), "object_quat": np.asarray(quat, float),
            "object_lin_vel": np.asarray(lin, float), "object_ang_vel": np.asarray(ang, float),
            "object_joint": float(joint), "object_joint_vel": float(joint_vel)}


def test_full_support_puts_the_object_on_the_reference():
    ref = _ref([0.05, -0.03, 0.6], _rotz(0.5), 0.4, lin=[0.1, 0, 0], ang=[0, 0, 0.3], joint_vel=0.2)
    _, d = _simulate(1.0, ref, 0.1)
    np.testing.assert_allclose(d.qpos[0:3], ref["object_pos"], atol=1e-6)
    np.testing.assert_allclose(d.qpos[3:7], ref["object_quat"], atol=1e-6)
    np.testing.assert_allclose(d.qvel[0:3], ref["object_lin_vel"], atol=1e-6)
    np.testing.assert_allclose(d.qvel[3:6], [0, 0, 0.3], atol=1e-6)  # body z = world z here
    assert d.qpos[7] == pytest.approx(0.4, abs=1e-6) and d.qvel[6] == pytest.approx(0.2, abs=1e-6)


def test_no_support_is_free_fall():
    ref = _ref([0.0, 0.0, 0.5], [1, 0, 0, 0], 0.0)
    t = 0.3
    m, d = _simulate(0.0, ref, t)
    n, dt = round(t / m.opt.timestep), m.opt.timestep
    # semi-implicit Euler (velocity first): z_n = z_0 - g dt^2 n (n + 1) / 2, the discrete free fall
    assert d.qpos[2] == pytest.approx(0.5 - 9.81 * dt * dt * n * (n + 1) / 2, abs=1e-5)


@pytest.mark.parametrize("level", [0.05, 0.2, 0.6])
def test_partial_support_sags_by_the_analytic_amount(level):
    ref = _ref([0.0, 0.0, 0.5], _rotz(0.2), 0.3)
    m, d = _simulate(level, ref, 3.0)
    sag = support.steady_sag(level, 9.81, m.opt.timestep)
    assert 0.5 - d.qpos[2] == pytest.approx(sag, rel=1e-3)
    np.testing.assert_allclose(d.qpos[[0, 1]], 0.0, atol=1e-6)
    assert d.qpos[7] == pytest.approx(0.3, abs=1e-6)  # no gravity torque on a level hinge: it converges


def test_level_update_is_success_gated():
    c = default_config("scissors", "leap").support  # x (1 - 0.15) per covered demo, + 0.02 per failure
    lv = np.array([0.5, 0.5, 0.5, 0.5, 0.99])
    done = np.array([False, True, True, True, True])
    early = np.array([False, False, False, True, True])
    covered = np.array([1.0, 0.5, 1.0, 0.3, 0.2])
    err = np.array([0.0, 0.005, 0.05, 0.1, 0.001])  # the third tracked too badly to count
    new = np.asarray(support.update_level(lv, done, early, covered, err, c))
    np.testing.assert_allclose(new, [0.5, 0.5 * 0.85 ** 0.5, 0.5, 0.52, 1.0], rtol=1e-6)


def test_scale_free_up_step_settles_at_the_same_success_at_every_level():
    c = default_config("scissors", "leap").support
    c.up, c.up_scale = 0.002, 0.15
    lv = np.array([0.08, 0.01, 0.95])
    ones = np.ones(3, bool)
    new = np.asarray(support.update_level(lv, ones, ones, np.full(3, 0.2), np.zeros(3), c))
    np.testing.assert_allclose(new, [0.08 * 1.15 + 0.002, 0.01 * 1.15 + 0.002, 1.0], rtol=1e-6)
    # the balance p * down * L = (1 - p) * (up_scale * L + up) for a fully covering success rate p
    for level in (0.08, 0.02):
        p = (c.up_scale * level + c.up) / (c.down * level + c.up_scale * level + c.up)
        grow = (1 - p) * (np.asarray(support.update_level(np.array([level]), ones[:1], ones[:1], np.ones(1),
                                                         np.zeros(1), c))[0] - level)
        fall = p * (level - np.asarray(support.update_level(np.array([level]), ones[:1], ~ones[:1], np.ones(1),
                                                            np.zeros(1), c))[0])
        assert grow == pytest.approx(fall, rel=1e-5)
        p_fixed = 0.02 / (c.down * level + 0.02)  # the same balance with a fixed +0.02
        assert 0.5 < p < 0.63 and p <= p_fixed  # p_fixed: 0.62 at 0.08, 0.87 at 0.02


def test_a_good_episode_below_zero_below_ends_the_support_and_failures_bring_it_back():
    c = load_config("screwdriver", "leap").support  # the recipe: zero_below 0.05, up 0.002, up_scale 0.15
    assert c.zero_below == 0.05 and (c.up, c.up_scale) == (0.002, 0.15)
    lv = np.array([0.049, 0.051, 0.0, 0.03, 0.03])
    done = np.ones(5, bool)
    early = np.array([False, False, False, False, True])
    err = np.array([0.005, 0.005, 0.005, 0.05, 0.005])  # the fourth tracked too badly to count
    new = np.asarray(support.update_level(lv, done, early, np.ones(5), err, c))
    np.testing.assert_allclose(new, [0.0, 0.051 * 0.85, 0.0, 0.03, 0.03 * 1.15 + 0.002], rtol=1e-6)
    # from 0, n failures reach up ((1 + s) ** n - 1) / s, the geometric series of the up-step
    level, n = np.zeros(1), 0
    while level[0] < 0.04:
        level = np.asarray(support.update_level(level, done[:1], early[4:], np.ones(1), np.zeros(1), c))
        n += 1
        assert level[0] == pytest.approx(c.up * ((1 + c.up_scale) ** n - 1) / c.up_scale, rel=1e-5)
    assert n == 10
    # off by default: the multiplicative fade alone never reaches 0
    c.zero_below = 0.0
    assert np.asarray(support.update_level(np.array([0.01]), done[:1], ~done[:1], np.ones(1), np.zeros(1), c))[0] \
        == pytest.approx(0.0085)


def test_pickup_gate_lets_only_episodes_through_the_pickup_lower_the_level():
    c = load_config("scissors", "leap").support  # the recipe gates the fade on the pickup
    assert c.pickup_gate
    lv = np.full(4, 0.2)
    done = np.ones(4, bool)
    early = np.array([False, False, True, True])
    through = np.array([True, False, True, False])  # started at or before the pickup?
    new = np.asarray(support.update_level(lv, done, early, np.ones(4), np.zeros(4), c, through))
    up = 0.2 * (1 + c.up_scale) + c.up
    # a good late start keeps the level; failures raise it wherever they started
    np.testing.assert_allclose(new, [0.2 * (1 - c.down), 0.2, up, up], rtol=1e-6)
    c.pickup_gate = False
    new = np.asarray(support.update_level(lv, done, early, np.ones(4), np.zeros(4), c, through))
    np.testing.assert_allclose(new[:2], 0.2 * (1 - c.down), rtol=1e-6)
