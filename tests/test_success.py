"""Success criteria on constructed trajectories (scissors sweeps while upright; screwdriver spin):
each task module's JAX hooks as the env steps them (stages.env.success) and its numpy rule."""

import numpy as np
import pytest

from stages.common import jmath
from stages.common.geometry import axis_angle_to_quat, quat_mul
from stages.common.task_success import judge, success_params
from stages.env import success as suc
from stages.tasks import scissors, screwdriver

S = 2.0  # object scale (LEAP scissors)
UP_Z = 0.05 * S + 0.02  # lifted high enough
# body +x along world -y: Rz(-90 deg)
Q_UP = axis_angle_to_quat(np.array([0.0, 0.0, -np.pi / 2]))
Q_FLAT = axis_angle_to_quat(np.array([0.0, 0.0, 0.0]))  # blades along +x: not upright


def _ramp(a, b, n):
    return np.linspace(a, b, n)


def scissors_traj(sweeps_deg, lose_upright_between=False):
    """Rest on the table, lift upright, then for each sweep (signed degrees) move theta by it."""
    z, q, th = [0.0] * 5, [Q_UP] * 5, [0.0] * 5  # lying on the table: z - z0 = 0
    z += [UP_Z] * 5
    q += [Q_UP] * 5
    th += [0.0] * 5
    cur = 0.0
    for k, s in enumerate(sweeps_deg):
        if lose_upright_between and k > 0:
            z += [UP_Z] * 4
            q += [Q_FLAT] * 4
            th += [cur] * 4
        seg = _ramp(cur, cur + np.deg2rad(s), 20)
        z += [UP_Z] * 20
        q += [Q_UP] * 20
        th += list(seg)
        cur = seg[-1]
    pos = np.zeros((len(z), 3))
    pos[:, 2] = z
    return pos, np.array(q), np.array(th)


def scissors_upright(pos, quat, theta, z0, scale):
    return scissors.upright(suc.jnp, jmath.quat_to_mat, pos, quat, theta, z0, scale, success_params("scissors"))


def scissors_success(pos, quat, theta, scale):
    return suc.trajectory_success("scissors", pos, quat, theta, scale)


def screwdriver_upright(quat):
    return screwdriver.upright(jmath.quat_to_mat, quat, success_params("screwdriver"))


def screwdriver_success(quat):
    zeros = np.zeros(len(quat))
    return suc.trajectory_success("screwdriver", np.zeros((len(quat), 3)), quat, zeros, 1.0)


def test_scissors_upright_definition():
    # blade mean direction: bottom +x and top rotated by theta; dot with -y = cos(theta/2) when upright
    z0 = 0.0
    assert bool(scissors_upright(np.array([0, 0, UP_Z]), Q_UP, 0.3, z0, S))
    assert not bool(scissors_upright(np.array([0, 0, 0.05 * S - 0.001]), Q_UP, 0.3, z0, S))  # too low
    assert not bool(scissors_upright(np.array([0, 0, UP_Z]), Q_FLAT, 0.3, z0, S))
    # cos(theta/2) = 0.7 at theta = 2 acos(0.7) = 91.1 deg: just below stays upright, above does not
    assert bool(scissors_upright(np.array([0, 0, UP_Z]), Q_UP, np.deg2rad(90.0), z0, S))
    assert not bool(scissors_upright(np.array([0, 0, UP_Z]), Q_UP, np.deg2rad(92.5), z0, S))


@pytest.mark.parametrize("sweeps,expect", [
    ((25.0, -25.0), True),   # open then close 25 deg while upright
    ((15.0, -15.0), False),  # below the 20 deg threshold
    ((25.0,), False),        # opening only
    ((-0.0, 25.0, -25.0), True),
])
def test_scissors_sweeps(sweeps, expect):
    pos, q, th = scissors_traj(sweeps)
    assert bool(scissors_success(pos, q, th, S)) is expect


def test_scissors_upright_lost_between_sweeps_fails():
    pos, q, th = scissors_traj((25.0, -25.0), lose_upright_between=True)
    assert not bool(scissors_success(pos, q, th, S))
    # the same sweeps in one segment succeed (the loss is what fails it)
    pos, q, th = scissors_traj((25.0, -25.0), lose_upright_between=False)
    assert bool(scissors_success(pos, q, th, S))


# screwdriver: body -y along world +z is Rx(-90 deg)
Q_SD_UP = axis_angle_to_quat(np.array([-np.pi / 2, 0.0, 0.0]))


def screwdriver_traj(segments, tilt_deg=0.0):
    """segments: list of (spin_deg, upright) pieces, 2 deg per step."""
    qs = [Q_SD_UP]
    psi = 0.0
    tilt = axis_angle_to_quat(np.array([np.deg2rad(tilt_deg), 0.0, 0.0]))
    for spin, upright in segments:
        n = max(int(abs(spin) / 2.0), 1)
        for a in np.linspace(psi, psi + np.deg2rad(spin), n + 1)[1:]:
            base = quat_mul(tilt, Q_SD_UP) if upright else axis_angle_to_quat(np.array([0.0, 0.0, 0.0]))
            qs.append(quat_mul(axis_angle_to_quat(np.array([0.0, 0.0, a])), base))
        psi += np.deg2rad(spin)
    return np.array(qs)


def test_screwdriver_upright_definition():
    assert bool(screwdriver_upright(Q_SD_UP))
    # tilt 20 deg: cos 20 = 0.94 > 0.9; tilt 30 deg: 0.87 < 0.9
    for deg, want in ((20.0, True), (30.0, False)):
        q = quat_mul(axis_angle_to_quat(np.array([np.deg2rad(deg), 0, 0])), Q_SD_UP)
        assert bool(screwdriver_upright(q)) is want


@pytest.mark.parametrize("segments,tilt,expect", [
    ([(370.0, True)], 0.0, True),
    ([(-370.0, True)], 0.0, True),  # either turning direction
    ([(300.0, True)], 0.0, False),
    ([(370.0, True)], 15.0, True),  # spin about world z of a slightly tilted tool still counts fully
    ([(200.0, True), (10.0, False), (200.0, True)], 0.0, False),  # upright loss resets the count
    ([(200.0, True), (10.0, False), (370.0, True)], 0.0, True),   # ... and counting restarts
    ([(370.0, True), (4.0, False)], 0.0, False),  # final step must be upright
])
def test_screwdriver_spin(segments, tilt, expect):
    q = screwdriver_traj(segments, tilt)
    assert bool(screwdriver_success(q)) is expect


def test_screwdriver_spin_value():
    q = screwdriver_traj([(370.0, True)])
    s, p = suc.init("screwdriver", 0.0), success_params("screwdriver")
    for qi in q:
        s, _ = suc.update("screwdriver", s, np.zeros(3), qi, 0.0, 1.0, p)
    assert float(s.spin) == pytest.approx(np.deg2rad(370.0), abs=1e-4)


def _hook_success(task, pos, quat, theta, scale):
    """Success of a trajectory stepped through the task module's env hooks (as the env steps it)."""
    from stages.common import pairs
    from stages.env.config import default_config

    spec, params = pairs.task(task), default_config(task, "leap").success
    s = spec.env_success_init(suc, pos[0, 2])
    ok = False
    for p, q, t in zip(pos, quat, theta, strict=True):
        s, ok = spec.env_success_update(suc, s, p, q, t, scale, params)
    return bool(ok)


@pytest.mark.parametrize("sweeps,expect", [([30, -30], True), ([30], False), ([-30, 30], True)])
def test_task_env_hooks_match_the_whole_trajectory_checks(sweeps, expect):
    pos, q, th = scissors_traj(sweeps)
    assert _hook_success("scissors", pos, q, th, S) is expect is bool(scissors_success(pos, q, th, S))
    assert judge("scissors", pos, q, th, S) is expect  # the numpy rule (deploy's verdict)
    for segments, want in (([(400.0, True)], True), ([(300.0, True)], False), ([(200.0, True), (10, False), (200.0, True)], False)):
        qs = screwdriver_traj(segments)
        zeros = np.zeros((len(qs), 3))
        assert _hook_success("screwdriver", zeros, qs, np.zeros(len(qs)), 1.0) is want is bool(screwdriver_success(qs))
        assert judge("screwdriver", zeros, qs, np.zeros(len(qs)), 1.0) is want
