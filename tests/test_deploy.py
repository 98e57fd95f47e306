"""regrind-deploy on the sim backend and the LEAP backend's real dynamixel-sdk path against a
virtual servo chain; the numpy observation/target/success against the training env's own."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from click.testing import CliRunner
from deploy_helpers import write_pair, write_toy_policy


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    d = tmp_path_factory.mktemp("deploy")
    scene, ref = write_pair(d, T=90)
    return d, scene, ref, write_toy_policy(d / "policy.npz")


def test_observation_and_target_match_the_env(pair):
    """TrackingIO builds the env's actor observation (reset and after a step) from the same state,
    and the env's alpha and target clip limits."""
    import jax
    import mujoco
    from mujoco import mjx

    from stages.common import augmentation as aug
    from stages.common.artifacts import read_npz
    from stages.common.policy_obs import TrackingIO
    from stages.env.config import default_config
    from stages.env.factory import make_env

    d, scene, ref, _ = pair
    cfg = default_config("scissors", "leap")
    cfg.obs.update(pos_noise=0.0, rot_noise=0.0, joint_noise=0.0, max_lag=0)
    env = make_env("scissors", "leap", scene_xml=scene, reference=ref, cfg=cfg)
    io = TrackingIO.from_config(env.mj_model, read_npz(ref).data["qpos"], cfg.to_dict())
    np.testing.assert_allclose(io.alpha, np.asarray(env._alpha), rtol=1e-6)
    np.testing.assert_allclose(io.ctrl_lo, np.asarray(env._ctrl_lo), rtol=1e-6)
    np.testing.assert_allclose(io.ctrl_hi, np.asarray(env._ctrl_hi), rtol=1e-6)
    m = env.mj_model
    rng = np.random.default_rng(0)
    md = mujoco.MjData(m)
    md.qpos[:] = read_npz(ref).data["qpos"][8]
    md.qpos[io.act_qadr] += rng.normal(0, 0.05, m.nu)
    mujoco.mj_forward(m, md)
    q_prev = md.qpos[io.act_qadr] - 0.01
    action = rng.uniform(-1, 1, m.nu)
    class Info(dict):  # critic-only entries the test does not compare read as zeros
        def __missing__(self, key):
            return np.zeros(())

    info = Info({"history": np.asarray(env._obs_vector(md.qpos))[None], "lag": 0, "ref_index": np.int32(8),
                 "prev_q_obs": q_prev, "last_action": action, "prev_q": q_prev, "gravity": np.array([0, 0, -9.81])})
    f = env.ref_frame(8, aug.zero_offsets())
    obs, _ = env._observe(mjx.put_data(m, md), info, jax.random.PRNGKey(0), f)
    io.reset(q_prev, ref_index=4)
    io.target(action)  # advances the index by decimation (4 -> 8) and remembers the action
    oa = m.jnt_qposadr[m.joint("object_free").id]
    got = io.observe(md.qpos[oa:oa + 3], md.qpos[oa + 3:oa + 7], md.qpos[m.jnt_qposadr[m.joint("object_hinge").id]],
                     md.qpos[io.act_qadr])
    np.testing.assert_allclose(got, np.asarray(obs["state"]), atol=2e-6)
    # the target: q_ref(i + decimation) + alpha a, clipped
    io.reset(q_prev, ref_index=0)
    want = np.clip(read_npz(ref).data["qpos"][4][io.act_qadr] + np.asarray(env._alpha) * action,
                   np.asarray(env._ctrl_lo), np.asarray(env._ctrl_hi))
    np.testing.assert_allclose(io.target(action), want, atol=1e-6)


def test_success_criteria_match_the_env():
    from stages.common.geometry import quat_mul
    from stages.common.task_success import judge
    from stages.env import success as env_success

    rng = np.random.default_rng(1)
    T = 60
    for k in range(6):
        z = np.linspace(0, 0.2 * (k % 2), T)
        pos = np.stack([np.zeros(T), np.zeros(T), z], 1)
        ang = rng.uniform(-0.5, 0.5) + np.linspace(0, -np.pi / 2, T) * (k > 1)
        quat = np.stack([np.cos(ang / 2), np.zeros(T), np.zeros(T), np.sin(ang / 2)], 1)
        theta = 0.5 * np.abs(np.sin(np.linspace(0, 2 * np.pi * (k % 3), T)))
        assert judge("scissors", pos, quat, theta, 2.0) == bool(env_success.trajectory_success("scissors", pos, quat, theta, 2.0))
        up = np.array([np.cos(-np.pi / 4), np.sin(-np.pi / 4), 0, 0])  # body -y to world +z
        spin = np.linspace(0, (k + 1) * 1.5, T)
        qz = np.stack([np.cos(spin / 2), np.zeros(T), np.zeros(T), np.sin(spin / 2)], 1)
        qs = quat_mul(qz, up)
        assert judge("screwdriver", pos, qs, theta, 2.0) == bool(env_success.trajectory_success("screwdriver", pos, qs, theta, 2.0))


def test_policy_or_scene_of_another_pair_is_refused(pair, tmp_path):
    """The bundle and the scene are checked against the reference's pair before any work, with the
    checks evaluate and train make (one line naming the file)."""
    from stages.common.errors import InputError
    from stages.common.models.scene import build_scene
    from stages.deploy.deploy import policy_setup

    d, scene, ref, policy = pair
    other = write_toy_policy(tmp_path / "other.npz", task="screwdriver", hand="wuji")
    with pytest.raises(InputError, match=r"other\.npz: field 'meta\.task/hand': is screwdriver-wuji; the reference "
                       r".*reference\.npz is scissors-leap"):
        policy_setup(other, ref, scene)
    build_scene("screwdriver", "leap", visual=False).write(tmp_path / "screwdriver.xml")
    with pytest.raises(InputError, match=r"screwdriver\.xml: field 'task/hand': is a screwdriver-leap scene; the "
                       r"reference .*reference\.npz is scissors-leap"):
        policy_setup(policy, ref, tmp_path / "screwdriver.xml")
    s = policy_setup(policy, ref, scene)
    assert (s.task, s.hand) == ("scissors", "leap")


def test_run_sim_episode_log_and_inspect(pair, tmp_path):
    """A whole episode of the toy policy on the sim backend, judged with the evaluation's criterion;
    the log has every field per tick and regrind-inspect reads it."""
    from stages.common.artifacts import read_mcap
    from stages.deploy.cli import main
    from stages.inspect.cli import main as inspect_main

    d, scene, ref, pol = pair
    out = tmp_path / "run.mcap"
    res = CliRunner().invoke(main, ["run", str(pol), "--reference", str(ref), "--out", str(out), "--no-realtime",
                                    "--delay", "1", "--mocap-pos-noise", "0.001"])
    assert res.exit_code == 0, res.output
    log = read_mcap(out, "deploy_log")
    tick = log.data["/deploy/tick"]
    # the env reaches the demo end of 90 frames after ceil(89 / 4) = 23 policy steps; so does deploy
    assert len(tick["t"]) == int(np.ceil(89 / 4)) and log.meta["stop_reason"] == "reference_end"
    np.testing.assert_allclose(np.diff(tick["t"]), 1 / 30, atol=1e-9)
    assert tick["obs"].shape == (len(tick["t"]), 3 + 6 + 1 + 66 + 1) and tick["q"].shape[1] == 22
    assert log.meta["backend_config"]["gaps"]["delay"] == 1 and log.meta["summary"]["success"] is False
    assert (tick["mode"] == "track").all() and log.meta["summary"]["overruns"] == 0
    assert not (tmp_path / "run.mcap.partial").exists()
    res = CliRunner().invoke(inspect_main, [str(out), "--validate"])
    assert res.exit_code == 0, res.output
    # kept without --force, one line
    res = CliRunner().invoke(main, ["run", str(pol), "--reference", str(ref), "--out", str(out)])
    assert res.exit_code == 2 and "exists" in res.output and len(res.output.strip().splitlines()) == 1


def test_watchdog_holds_when_mocap_stops_and_limits_clamp(pair, tmp_path):
    from stages.common.artifacts import read_mcap
    from stages.deploy.deploy import run_policy
    from stages.deploy.sim import SimGaps

    d, scene, ref, pol = pair
    _, summary = run_policy(pol, ref, scene, tmp_path / "stop.mcap", gaps=SimGaps(mocap_stop_at=0.3))
    tick = read_mcap(tmp_path / "stop.mcap").data["/deploy/tick"]
    age = tick["object_age"]
    held = tick["mode"] != "track"
    # every tick whose newest mocap sample is older than 100 ms holds, none before
    assert np.array_equal(held, age > 0.1) or (held[age > 0.1].all() and not held[age <= 0.1].any())
    first = int(np.argmax(held))
    assert tick["t"][first] - 0.3 <= 0.1 + 1 / 30 and (tick["target"][first] == tick["target"][first - 1]).all()
    assert summary["stop_reason"] == "watchdog" and summary["hold_ticks"] > 0
    # a target beyond a limit is clamped to it
    from stages.deploy.deploy import make_safety, policy_setup

    s = policy_setup(pol, ref, scene)
    safety = make_safety(s)
    q0 = s.io.reference_targets(0)
    safety.start(q0)
    want = q0.copy()
    want[6] = 10.0
    out, n = safety.filter(want, 0.0, 0.0, 0.0)
    assert n == 1 and out[6] == pytest.approx(q0[6] + safety.max_step[6])
    for _ in range(200):
        out, _ = safety.filter(want, 0.0, 0.0, 0.0)
    assert out[6] == pytest.approx(safety.hi[6])


def test_killed_run_leaves_a_recoverable_log(pair, tmp_path):
    d, scene, ref, pol = pair
    out = tmp_path / "killed.mcap"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    p = subprocess.Popen([sys.executable, "-m", "stages.deploy.cli", "run", str(pol), "--reference", str(ref),
                          "--out", str(out), "--steps", "10000"], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    partial = tmp_path / "killed.mcap.partial"
    deadline = time.time() + 60
    while time.time() < deadline and (not partial.exists() or partial.stat().st_size < 20000):
        time.sleep(0.1)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert partial.exists() and not out.exists()
    from stages.common.artifacts import read_mcap
    from stages.deploy.cli import main

    res = CliRunner().invoke(main, ["recover", str(partial)])
    assert res.exit_code == 0, res.output
    log = read_mcap(out, "deploy_log")
    assert log.meta["stop_reason"] == "killed" and len(log.data["/deploy/tick"]["t"]) >= 3


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT"])
def test_sigterm_or_sigint_stops_and_keeps_the_log(pair, tmp_path, sig):
    """SIGTERM, or SIGINT (a Ctrl-C), during a run: the run stops after the tick and its log is
    written whole; no partial stream stays."""
    d, scene, ref, pol = pair
    out = tmp_path / "term.mcap"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    p = subprocess.Popen([sys.executable, "-m", "stages.deploy.cli", "run", str(pol), "--reference", str(ref),
                          "--out", str(out)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    partial = tmp_path / "term.mcap.partial"
    deadline = time.time() + 60
    while time.time() < deadline and (not partial.exists() or partial.stat().st_size < 20000):
        time.sleep(0.1)
    p.send_signal(getattr(signal, sig))
    p.wait(timeout=30)
    from stages.common.artifacts import read_mcap

    log = read_mcap(out, "deploy_log")
    assert log.meta["stop_reason"] == f"signal ({sig})" and not partial.exists()
    assert sorted(q.name for q in tmp_path.iterdir()) == ["term.mcap"]


def test_leap_backend_drives_the_virtual_servo_chain(pair):
    """dynamixel-sdk itself talks Protocol 2.0 to the virtual XC330 chain on a pseudo-terminal."""
    from stages.common.hand_sim import ControlSim, load_model
    from stages.deploy import dxl
    from stages.deploy.backend import WallClock
    from stages.deploy.hands.leap import LEAP_MOTOR_IDS, LeapHand

    d, scene, ref, pol = pair
    m = load_model(scene, free_air=True)
    names = [m.actuator(a).name for a in range(6, m.nu)]
    chain = dxl.VirtualServoChain(ControlSim(m, 1 / 120, 4), {LEAP_MOTOR_IDS[n]: j for j, n in enumerate(names)},
                                  m.qpos0.copy())
    hand = LeapHand(chain.port, names, WallClock(), current_limit_ma=550)
    try:
        target = np.full(16, 0.3)
        target[names.index("if_rot")] = -0.25
        hand.start(target)
        for _ in range(20):
            _, q, effort = hand.read()
            hand.send(target)
            time.sleep(1 / 30)
        np.testing.assert_allclose(q, target, atol=0.05)  # gravity sags the fingers a little
        assert np.all(np.abs(effort) <= 0.551 * dxl.KT_NM_PER_A)
        # id order and +pi: motor id 0 is if_rot (simulator joint 1), at pulse (q + pi) 4096 / 2 pi
        assert chain.value(0, dxl.ADDR_GOAL_POSITION, 4) == round((-0.25 + np.pi) * 4096 / (2 * np.pi))
        assert chain.value(1, dxl.ADDR_GOAL_POSITION, 4) == round((0.3 + np.pi) * 4096 / (2 * np.pi))
        for i in range(16):
            assert chain.value(i, dxl.ADDR_OPERATING_MODE, 1) == 5
            assert chain.value(i, dxl.ADDR_CURRENT_LIMIT, 2) == 550 and chain.value(i, dxl.ADDR_GOAL_CURRENT, 2) == 550
    finally:
        hand.stop()
        assert chain.value(0, dxl.ADDR_TORQUE_ENABLE, 1) == 0
        chain.close()
    # a wrong motor id and an unplugged port: one clear line each
    from stages.common.errors import InputError

    chain = dxl.VirtualServoChain(ControlSim(m, 1 / 120, 4), {i: i for i in range(16)}, m.qpos0.copy())
    try:
        ids = dict(LEAP_MOTOR_IDS, th_ipl=21)
        with pytest.raises(InputError, match=r"motor id 21.*ping \(th_ipl\).*is the id right"):
            LeapHand(chain.port, names, WallClock(), ids=ids).start(np.zeros(16))
    finally:
        chain.close()
    with pytest.raises(InputError, match=r"/dev/ttyUSB97: cannot open the serial port"):
        LeapHand("/dev/ttyUSB97", names, WallClock()).start(np.zeros(16))


def test_bad_gaps_and_outputs_are_refused_before_the_episode(pair, tmp_path):
    """A NaN, zero or negative sim gap (once an endless loop: MuJoCo reset the unstable state and
    the clock never reached the next tick), a bad excitation, --force on another stage's artifact
    and recover without a .partial are one line each, before any tick: no log, no .partial."""
    from stages.common.artifacts import sha256_of
    from stages.deploy.cli import main

    d, scene, ref, pol = pair
    out = tmp_path / "run.mcap"
    run = ["run", str(pol), "--reference", str(ref), "--out", str(out), "--no-realtime", "--steps", "3"]
    for extra, expect in ((["--kp-scale", "nan"], "'--kp-scale': nan is not a finite number"),
                          (["--friction-scale", "0"], "'--friction-scale': 0.0 is not in the range x>0"),
                          (["--object-mass-scale", "inf"], "'--object-mass-scale': inf is not a finite number"),
                          (["--damping-scale", "-1"], "'--damping-scale': -1.0 is not in the range x>=0"),
                          (["--mocap-latency", "-0.5"], "'--mocap-latency': -0.5 is not in the range x>=0"),
                          (["--substeps", "0"], "'--substeps': 0 is not in the range 1<=x<=32")):
        r = CliRunner().invoke(main, run + extra)
        assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1 and expect in r.output, (extra, r.output)
    replay = ["replay", str(ref), "--out", str(out), "--no-realtime"]
    for extra, expect in ((["--amplitude", "nan"], "'--amplitude': nan is not a finite number"),
                          (["--duration", "-1"], "'--duration': -1.0 is not in the range 0.0<x<=3600.0"),
                          (["--duration", "1e7"], "'--duration': 10000000.0 is not in the range 0.0<x<=3600.0")):
        r = CliRunner().invoke(main, replay + extra)
        assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1 and expect in r.output, (extra, r.output)
    # --force replaces a deploy log only: another file is refused before the run, not after it
    foreign = tmp_path / "foreign.mcap"
    foreign.write_bytes(b"\x89MCAP0\r\n not a regrind log")
    digest = sha256_of(foreign)
    r = CliRunner().invoke(main, ["run", str(pol), "--reference", str(ref), "--out", str(foreign), "--no-realtime",
                                  "--steps", "3", "--force"])
    assert r.exit_code == 2 and "--force replaces only a 'deploy_log' artifact" in r.output, r.output
    assert sha256_of(foreign) == digest and not (tmp_path / "foreign.mcap.partial").exists()
    assert not out.exists() and not list(tmp_path.glob("*.partial"))
    r = CliRunner().invoke(main, ["recover", str(foreign)])
    assert r.exit_code == 2 and "is not a .partial log stream" in r.output, r.output


def test_unstable_physics_ends_the_episode_with_one_line(pair):
    """MuJoCo resets a state with NaN accelerations (its clock back to 0): the sim backend stops
    with an error instead of waiting for a time it never reaches."""
    from stages.common.artifacts import read_npz
    from stages.common.errors import RegrindError
    from stages.deploy.sim import SimRobot

    d, scene, ref, _ = pair
    qpos = read_npz(ref).data["qpos"][0]
    robot = SimRobot(scene, qpos, dt=1 / 120, decimation=4)
    robot.start(np.zeros(robot.m.nu))
    robot.wait_until(robot.period)
    robot.sim.d.qvel[:] = np.nan
    with pytest.raises(RegrindError, match=r"sim: the physics went unstable at t = 0\.033 s"):
        robot.wait_until(2 * robot.period)


def test_substeps_refine_the_physics_step_and_keep_the_control_period(pair):
    """--substeps K: the physics step dt / K, K x the steps per control period, the same period and
    clock; the object dropped from rest falls 0.5 g t^2 (free flight, an analytic case) closer to
    the analytic value at the finer step; a K the backend does not take is one line."""
    from stages.common.artifacts import read_npz
    from stages.common.errors import InputError
    from stages.deploy.sim import SimGaps, SimRobot

    d, scene, ref, _ = pair
    qpos = read_npz(ref).data["qpos"][0].copy()
    falls = {}
    for k in (1, 4):
        robot = SimRobot(scene, qpos, dt=1 / 120, decimation=4, gaps=SimGaps(substeps=k))
        assert robot.m.opt.timestep == pytest.approx(1 / 120 / k) and robot.sim.decimation == 4 * k
        assert robot.period == pytest.approx(4 / 120)
        robot.start(np.zeros(robot.m.nu))
        oa = robot._obj_qadr
        robot.sim.d.qpos[oa + 2] += 0.5  # (lifted clear of the table and the hand)
        z0 = robot.sim.d.qpos[oa + 2]
        robot.wait_until(robot.period)
        assert robot.now() == pytest.approx(robot.period)
        falls[k] = z0 - robot.sim.d.qpos[oa + 2]
    exact = 0.5 * 9.81 * (4 / 120) ** 2
    assert abs(falls[4] - exact) < abs(falls[1] - exact) and falls[4] == pytest.approx(exact, rel=0.15)
    for bad in (0, 33, 2.5):
        with pytest.raises(InputError, match="--substeps"):
            SimGaps(substeps=bad)
