"""MJX tracking env on CPU: brax contract, zero-residual replay, each termination on a constructed
state, self-reset re-sampling under brax's AutoResetWrapper; plus the pure pieces (randomisation,
curricula, reward shaping, observation lag).

One LEAP scissors env is compiled once for the module (batch 2, brax training wrappers); the
WUJI-only fingertip-table force term is switched on for it so every termination runs here.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from stages.common import jmath
from stages.common.errors import InputError
from stages.env import curriculum, observation, randomize, reward
from stages.env.config import ConfigDict, default_config, load_config

BATCH = 2


def _cfg():
    cfg = default_config("scissors", "leap")
    cfg.termination.fingertip_table_force = 10.0  # WUJI's term, exercised on the one compiled env
    cfg.reward.terms["fingertips"]["weight"] = 1.0  # the recipes' term, exercised here too
    # no CoM offsets: a shifted CoM changes which capsules the lying scissors rest on (a tilt of
    # about a centimetre at the tips) and the still reference was settled with the nominal CoM
    cfg.randomize.object_com = [0.0, 0.0, 0.0]
    cfg.rsi.robot_qpos_noise = cfg.rsi.wrist_pos_noise = 0.0
    cfg.rsi.object_pos_noise = cfg.rsi.object_rot_noise = 0.0
    n = len(cfg.curriculum.gravity_steps)
    cfg.curriculum.gravity_min = [9.81] * n  # full gravity, no pushes: physics as deployed
    cfg.curriculum.gravity_max = [9.81] * n
    cfg.curriculum.push_start = cfg.curriculum.push_full = 10 ** 9
    return cfg


@pytest.fixture(scope="module")
def env():
    from stages.env.factory import make_env

    return make_env("scissors", "leap", cfg=_cfg(), synthetic_frames=240)


@pytest.fixture(scope="module")
def wrapped(env):
    """brax's own training wrappers (Vmap, Episode, AutoReset with its cached first state): the
    stricter path; `wrap_for_training` is the same env without the cache."""
    from brax.envs.wrappers.training import wrap

    w = wrap(env, episode_length=env.episode_steps)
    return w, jax.jit(w.reset), jax.jit(w.step)


@pytest.fixture(scope="module")
def state0(wrapped):
    _, reset, _ = wrapped
    return reset(jax.random.split(jax.random.PRNGKey(0), BATCH))


# --------------------------------------------------------------------------------------------
# brax contract


@pytest.mark.mjx
@pytest.mark.slow
def test_brax_contract(env, wrapped, state0):
    from brax.envs.base import Env, State

    w, _, step = wrapped
    assert isinstance(env, Env) and env.backend == "mjx"
    assert env.action_size == w.action_size == 22  # 6 wrist + 16 LEAP joints
    sizes = env.observation_size
    assert isinstance(state0, State)
    for k, shape in sizes.items():
        assert state0.obs[k].shape == (BATCH,) + tuple(shape)
    s1 = step(state0, jnp.zeros((BATCH, env.action_size)))
    assert s1.reward.shape == (BATCH,) and s1.done.shape == (BATCH,)
    assert jax.tree_util.tree_structure(s1) == jax.tree_util.tree_structure(state0)
    assert np.all(np.isfinite(np.asarray(s1.obs["state"])))
    assert np.all(np.asarray(s1.info["counter"]) == 1)


# --------------------------------------------------------------------------------------------
# replay


@pytest.mark.mjx
@pytest.mark.slow
def test_zero_residual_replay_tracks_reference(env, wrapped, state0):
    """With a = 0 the PD targets are the (augmented) reference. The synthetic reference holds the
    scissors where they physically rest on the table (settled in MuJoCo) with the hand 8 cm above,
    so the object should stay where the reference says. What the reference allows: the rigid
    augmentation offset is exact; the remaining deviations are mass/friction randomisation and
    the contact's soft penetration under gravity (MuJoCo's default solref 0.02 s: below a
    millimetre). We allow 3 mm mean keypoint error; an object falling, tipping, sliding or being
    hit shows centimetres (the unsettled pose tips by 13 mm). The wrist sags under its weight
    against the servo (kp 2000 N/m, ~0.7 kg incl. mass randomisation: ~4 mm), so 1 cm."""
    _, _, step = wrapped
    s = state0
    kp_err, wrist_err = [], []
    for _ in range(20):
        s = step(s, jnp.zeros((BATCH, env.action_size)))
        assert not np.any(np.asarray(s.done))
        kp_err.append(np.asarray(s.metrics["keypoint_error"]))
        # wrist_pos reward = 0.05 exp(-e / 0.02) -> e
        wrist_err.append(-0.02 * np.log(np.asarray(s.metrics["reward/wrist_pos"]) / 0.05))
    kp_err, wrist_err = np.array(kp_err), np.array(wrist_err)
    assert kp_err.max() < 3e-3, kp_err.max(0)
    assert wrist_err.max() < 1e-2, wrist_err.max(0)
    # the replay really used different augmentations / phases per env
    assert not np.allclose(np.asarray(state0.info["dp"])[0], np.asarray(state0.info["dp"])[1])


@pytest.mark.mjx
@pytest.mark.slow
def test_fingertip_term_follows_the_object(env, wrapped, state0):
    """The fingertip term on the compiled env: near zero in the replay (the servos' tracking
    error), and 3 cm when the object is moved 3 cm from under the hand."""
    _, _, step = wrapped
    zero = jnp.zeros((BATCH, env.action_size))
    w = env.cfg.reward.terms["fingertips"]["weight"]
    s = step(state0, zero)
    e0 = -0.02 * np.log(np.asarray(s.metrics["reward/fingertips"]) / w)  # 1.0 exp(-e / 0.02) -> e
    assert e0.max() < 1e-2, e0  # the wrist sags ~4 mm under its weight (above)
    oa = env.layout.object_qadr

    def slide(q, v):
        q[:, oa] += 0.03
        return q, v

    s2 = step(_edit(s, env, slide), zero)
    assert not np.any(np.asarray(s2.done))
    e1 = -0.02 * np.log(np.asarray(s2.metrics["reward/fingertips"]) / w)
    np.testing.assert_allclose(e1, 0.03, atol=e0.max() + 2e-3)


# --------------------------------------------------------------------------------------------
# terminations on constructed states


def _edit(s, env, fn):
    """Apply fn(qpos (B, nq), qvel (B, nv)) -> (qpos, qvel) to the state and the cached first state."""
    d = s.pipeline_state
    qpos, qvel = fn(np.array(d.qpos), np.array(d.qvel))
    return s.replace(pipeline_state=d.replace(qpos=jnp.asarray(qpos), qvel=jnp.asarray(qvel)))


@pytest.mark.mjx
@pytest.mark.slow
def test_each_termination_fires(env, wrapped, state0):
    _, _, step = wrapped
    L = env.layout
    oa = L.object_qadr
    zero = jnp.zeros((BATCH, env.action_size))

    base = step(state0, zero)
    for k in ("workspace", "hand_far", "keypoint_error", "fingertip_force", "nan"):
        assert np.all(np.asarray(base.metrics[f"term/{k}"]) == 0), k

    def case(fn, action=zero):
        s = _edit(state0, env, fn)
        return step(s, action)

    def out_of_workspace_and_kp(q, v):
        q[0, oa] += 0.8  # env 0: object 0.8 m away in x (> 0.6 workspace)
        q[1, oa + 1] += 0.2  # env 1: object 0.2 m off in y: keypoint error 0.2 > 0.15, hand still < 0.5 m away
        return q, v

    s = case(out_of_workspace_and_kp)
    assert float(s.metrics["term/workspace"][0]) == 1.0
    assert float(s.metrics["term/keypoint_error"][1]) == 1.0
    assert float(s.metrics["term/workspace"][1]) == 0.0 and float(s.metrics["term/hand_far"][1]) == 0.0
    # early termination penalty (-10) in the reward, done set
    assert np.all(np.asarray(s.done) == 1.0) and np.all(np.asarray(s.reward) < -5.0)

    # the wrist slides move along the chain's base axes (Scene.wrist_mount turns them): world z in them
    up = np.asarray(env.layout.chain.R0).T @ np.array([0.0, 0.0, 1.0])

    def far_and_nan(q, v):
        q[0, :3] += 0.9 * up  # env 0: wrist 0.9 m up: hand > 0.5 m from the object
        v[1, 0] = np.nan  # env 1: NaN velocity
        return q, v

    s = case(far_and_nan)
    assert float(s.metrics["term/hand_far"][0]) == 1.0 and float(s.metrics["term/keypoint_error"][0]) == 0.0
    assert float(s.metrics["term/nan"][1]) == 1.0
    assert np.all(np.isfinite(np.asarray(s.pipeline_state.qpos)))  # the NaN episode was replaced
    assert np.all(np.isfinite(np.asarray(s.reward)))

    tips = env.layout.fingertip_geoms
    d0 = state0.pipeline_state
    low = float(np.min(np.asarray(d0.geom_xpos)[0, tips, 2] - env.mj_model.geom_size[tips, 0]))

    def press(q, v):
        q[0, :3] -= (low + 0.015) * up  # env 0: the lowest fingertip 1.5 cm into the table, moving down
        v[0, :3] = -0.5 * up
        return q, v

    act = np.zeros((BATCH, env.action_size), np.float32)
    act[0, :3] = -2.0 * up
    s = case(press, jnp.asarray(act))
    assert float(s.metrics["fingertip_table_force"][0]) > 10.0, s.metrics["fingertip_table_force"]
    assert float(s.metrics["term/fingertip_force"][0]) == 1.0
    assert float(s.metrics["term/fingertip_force"][1]) == 0.0


# --------------------------------------------------------------------------------------------
# auto-reset


@pytest.mark.mjx
@pytest.mark.slow
def test_auto_reset_resamples_episode(env, wrapped, state0):
    """A done env comes back with a fresh phase/offset/physics sample, its pipeline state being the
    augmented reference at the new phase (RSI noise is off here), under brax's AutoResetWrapper."""
    from stages.common import augmentation as aug

    _, _, step = wrapped
    s = _edit(state0, env, lambda q, v: (q, np.where(np.arange(BATCH)[:, None] == 0, np.nan, v)))
    s1 = step(s, jnp.zeros((BATCH, env.action_size)))
    assert float(s1.done[0]) == 1.0 and float(s1.done[1]) == 0.0
    i_old, i_new = np.asarray(state0.info["start_index"]), np.asarray(s1.info["start_index"])
    assert i_new[1] == i_old[1]
    assert not np.allclose(np.asarray(s1.info["dp"])[0], np.asarray(state0.info["dp"])[0])  # re-sampled
    assert not np.allclose(np.asarray(s1.info["dr"]["mass_object"])[0], np.asarray(state0.info["dr"]["mass_object"])[0])
    assert int(s1.info["ref_index"][0]) == i_new[0] and int(s1.info["step"][0]) == 0
    assert int(s1.info["counter"][0]) == 1  # the curriculum counter survives the reset
    # where the episode failed is kept (stages/env/starts.py): one count, in the bin 0.5 s before
    # the failing frame, for the NaN episode only
    from stages.env import starts

    hist = np.asarray(s1.info["fail_hist"])
    assert hist.shape == (BATCH, env.cfg.rsi.failure_bins) and hist[0].sum() == 1.0 and hist[1].sum() == 0.0
    lead = round(env.cfg.rsi.failure_lead_s / env.cfg.sim.dt)
    edges = np.asarray(starts.bin_edges(env.rsi_range(), env.cfg.rsi.failure_bins))
    frame = max(int(s.info["ref_index"][0]) + env.cfg.sim.decimation - lead, 0)
    assert hist[0, np.searchsorted(edges, frame, side="right") - 1] == 1.0
    off = aug.Offsets(s1.info["dp"][0], s1.info["dpsi"][0])
    f = env.ref_frame(int(i_new[0]), off)
    np.testing.assert_allclose(np.asarray(s1.pipeline_state.qpos[0]), np.asarray(f["qpos"]), atol=1e-5)
    phase = float(s1.obs["state"][0, -1])
    assert phase == pytest.approx(i_new[0] / (env.ref.num_frames - 1), abs=1e-6)
    # the next step continues the new episode from there
    s2 = step(s1, jnp.zeros((BATCH, env.action_size)))
    assert int(s2.info["ref_index"][0]) == i_new[0] + env.cfg.sim.decimation
    assert float(s2.done[0]) == 0.0


def test_wrap_for_training_refuses_what_would_break_resets(env):
    from brax.envs.wrappers.training import EpisodeWrapper, VmapWrapper

    from stages.env.tracking import SelfResetWrapper, wrap_for_training

    w = wrap_for_training(env)
    assert isinstance(w, SelfResetWrapper) and isinstance(w.env, EpisodeWrapper)
    assert isinstance(w.env.env, VmapWrapper) and w.env.episode_length == 270
    with pytest.raises(ValueError, match="randomization_fn"):
        wrap_for_training(env, randomization_fn=lambda sys: (sys, None))
    with pytest.raises(ValueError, match="shorter"):
        wrap_for_training(env, episode_length=100)


# --------------------------------------------------------------------------------------------
# pure pieces


def test_randomize_model_fields(env):
    cfg = default_config("scissors", "leap").randomize  # the env fixture's has the CoM offsets off
    m = env.sys
    mv, in_axes = randomize.randomize(m, jax.random.split(jax.random.PRNGKey(1), 64), env.dr_spec, cfg)
    assert in_axes.body_mass == 0 and in_axes.geom_size == 0 and in_axes.body_pos is None
    base_m, base_i = np.asarray(m.body_mass), np.asarray(m.body_inertia)
    fm = np.asarray(mv.body_mass) / np.where(base_m > 0, base_m, 1)
    fi = np.asarray(mv.body_inertia) / np.where(base_i > 0, base_i, 1)
    rb, ob = env.dr_spec.robot_bodies, env.dr_spec.object_bodies
    np.testing.assert_allclose(fi[:, rb], np.repeat(fm[:, rb, None], 3, 2), rtol=1e-5)  # inertia with mass
    assert fm[:, rb].min() >= 0.95 - 1e-6 and fm[:, rb].max() <= 1.05 + 1e-6
    assert fm[:, ob].min() >= 0.8 - 1e-6 and fm[:, ob].max() <= 1.2 + 1e-6 and fm[:, ob].std() > 0.05
    kp = np.asarray(mv.actuator_gainprm)[:, :, 0]
    np.testing.assert_allclose(np.asarray(mv.actuator_biasprm)[:, :, 1], -kp)
    f = kp / np.asarray(m.actuator_gainprm)[None, :, 0]
    assert f.min() >= 0.9 - 1e-6 and f.max() <= 1.1 + 1e-6
    com = np.asarray(mv.body_ipos)[:, ob] - np.asarray(m.body_ipos)[None, ob]
    assert np.all(np.abs(com) <= np.asarray(cfg.object_com) + 1e-7)
    assert np.all(np.abs(com).max((0, 1)) > 0.8 * np.asarray(cfg.object_com))


def test_randomize_shared_friction_factor(env):
    """``friction_all``: one factor per env on every geom's sliding friction, on top of the per-geom
    draws, which it leaves as they were without it (its own PRNG stream)."""
    cfg = default_config("scissors", "leap").randomize
    spec, base = env.dr_spec, randomize.base_params(env.sys)
    key = jax.random.PRNGKey(3)
    plain = randomize.sample(key, spec, cfg)
    assert "friction_all" not in plain
    cfg2 = ConfigDict(cfg.to_dict(), type_safe=False)
    cfg2.friction_all = [0.6, 0.7]
    shared = randomize.sample(key, spec, cfg2)
    for k in plain:
        np.testing.assert_array_equal(np.asarray(shared[k]), np.asarray(plain[k]), err_msg=k)
    a = float(shared["friction_all"])
    assert 0.6 <= a <= 0.7
    f0 = np.asarray(randomize.fields(base, spec, plain)["geom_friction"])
    f1 = np.asarray(randomize.fields(base, spec, shared)["geom_friction"])
    np.testing.assert_allclose(f1[:, 0], a * f0[:, 0], rtol=1e-6)  # every geom, the table's too
    np.testing.assert_array_equal(f1[:, 1:], f0[:, 1:])  # torsional and rolling as they were
    draws = jax.vmap(lambda k: randomize.sample(k, spec, cfg2)["friction_all"])(jax.random.split(key, 200))
    assert float(draws.min()) >= 0.6 and float(draws.max()) <= 0.7 and float(draws.std()) > 0.02


def test_friction_all_override_is_checked(tmp_path):
    p = tmp_path / "f.yaml"
    p.write_text("randomize:\n  friction_all: [0.6, 1.1]\n")
    assert load_config("screwdriver", "leap", p).randomize.friction_all == [0.6, 1.1]
    for bad in ("[1.1, 0.6]", "[0, 1]", "0.7", "[0.6, 0.8, 1.0]"):
        p.write_text(f"randomize:\n  friction_all: {bad}\n")
        with pytest.raises(InputError, match=r"f\.yaml.*randomize\.friction_all.*range \[lo, hi\]"):
            load_config("screwdriver", "leap", p)
    p.write_text("randomize:\n  friction_all: null\n")
    assert load_config("screwdriver", "leap", p).randomize.friction_all is None


def test_randomize_draws_are_compact_and_nominal_is_the_model(env, state0):
    """An env's state keeps the draws, not the model fields they make: a few hundred numbers an env
    (the fields would be ~7 KB), and the nominal draws make exactly the nominal model."""
    dr = state0.info["dr"]
    per_env = sum(np.asarray(v)[0].size for v in dr.values())
    nb, ng, nu = len(env.dr_spec.robot_bodies) + len(env.dr_spec.object_bodies), env.sys.ngeom, env.sys.nu
    assert per_env <= nb * 4 + ng + 3 * nu + 2
    base = randomize.base_params(env.sys)
    made = randomize.fields(base, env.dr_spec, randomize.nominal(env.dr_spec))
    for k in randomize.FIELDS:
        np.testing.assert_array_equal(np.asarray(made[k]), np.asarray(base[k]), err_msg=k)


def test_randomize_geometry_scale_wuji():
    """WUJI scissors: x, y scaled by one factor in [1, 1.05], z in [0.95, 1]: capsule geoms lying in
    the body x-y plane keep their radius ratio and stretch in length; positions scale."""
    import mujoco
    from mujoco import mjx

    from stages.env.reference import scene_layout

    links = ""
    for k, name in enumerate(("wrist_tx", "wrist_ty", "wrist_tz", "wrist_rx", "wrist_ry", "wrist_rz")):
        axis = ("1 0 0", "0 1 0", "0 0 1")[k % 3]
        kind = "slide" if k < 3 else "hinge"
        links += (f'<body name="{name}"><joint name="{name}" type="{kind}" axis="{axis}"/>'
                  '<geom size=".01" contype="0" conaffinity="0"/>')
    acts = "".join(f'<position joint="{n}" kp="10"/>' for n in ("wrist_tx", "wrist_ty", "wrist_tz", "wrist_rx",
                                                                "wrist_ry", "wrist_rz"))
    xml = f"""<mujoco><worldbody><geom name="table" type="plane" size="1 1 .1"/>{links}
      <body name="palm" pos="0 0 .3"><geom type="sphere" size=".03"/></body>{"</body>" * 6}
      <body name="obj" pos="0 0 .02"><freejoint name="object_free"/>
        <geom name="cap" type="capsule" fromto="-.1 .02 0 .1 .02 0" size=".01"/></body></worldbody>
      <actuator>{acts}</actuator></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    L = scene_layout(m)
    spec = randomize.make_spec(m, L)
    cfg = default_config("scissors", "wuji").randomize
    mx = mjx.put_model(m)
    g = int(spec.object_geoms[0])
    for seed in range(5):
        p = randomize.fields(randomize.base_params(mx), spec, randomize.sample(jax.random.PRNGKey(seed), spec, cfg))
        pos = np.asarray(p["geom_pos"])[g]
        s_xy = pos[1] / m.geom_pos[g][1]
        assert 1.0 <= s_xy <= 1.05
        size = np.asarray(p["geom_size"])[g]
        # capsule along body x: half-length x s_xy; radius x mean(s_y, s_z) (its two cross axes)
        assert size[1] == pytest.approx(m.geom_size[g][1] * s_xy, rel=1e-5)
        assert 0.975 * m.geom_size[g][0] - 1e-7 <= size[0] <= 1.025 * m.geom_size[g][0] + 1e-7


def test_gravity_curriculum_table():
    want = {0: (0, 0), 19_999: (0, 0), 20_000: (0, 1), 30_000: (0.5, 2), 65_000: (3, 5), 100_000: (7, 9), 110_000: (8, 9.81),
            129_999: (9, 9.81), 130_000: (9.81, 9.81), 10 ** 7: (9.81, 9.81)}
    for c, (lo, hi) in want.items():
        got = curriculum.gravity_range(c)
        assert float(got[0]) == pytest.approx(lo) and float(got[1]) == pytest.approx(hi), c
    # time scale 0.1: the same table at a tenth of the counter
    assert float(curriculum.gravity_range(13_000, time_scale=0.1)[0]) == pytest.approx(9.81)
    g = jax.vmap(lambda k: curriculum.sample_gravity(k, 30_000))(jax.random.split(jax.random.PRNGKey(0), 500))
    g = np.asarray(g)
    assert np.all(g[:, :2] == 0) and -g[:, 2].min() >= 0.5 and -g[:, 2].max() <= 2.0


def test_push_curriculum():
    assert float(curriculum.push_scale(129_999)) == 0.0
    assert float(curriculum.push_scale(150_000)) == pytest.approx(0.5)
    assert float(curriculum.push_scale(170_000)) == 1.0 and float(curriculum.push_scale(10 ** 6)) == 1.0
    v, w = curriculum.sample_push(jax.random.PRNGKey(0), 1.0)
    assert np.abs(np.asarray(v)).max() <= 0.5 and np.abs(np.asarray(w)).max() <= 1.0
    n = np.asarray(jax.vmap(lambda k: curriculum.sample_push_interval(k))(jax.random.split(jax.random.PRNGKey(1), 300)))
    assert n.min() >= 30 and n.max() <= 150  # 1-5 s at 30 Hz


def test_reward_shaping_and_table():
    cfg = default_config("scissors", "wuji")
    t = cfg.reward.terms
    assert t["object_keypoints"]["scale"] == 0.02 and t["object_keypoints"]["weight"] == 1.5
    assert t["action_l2"]["weight"] == 0.5 and default_config("scissors", "leap").reward.terms["action_l2"]["weight"] == 0.0
    errs = {"object_keypoints": 0.02, "object_lin_vel": 1.0, "object_ang_vel": 3.14 ** 2, "wrist_pos": 0.0,
            "wrist_rot": 0.2, "action_l2": 0.0, "action_rate": 0.25, "action_oob": 0.0, "contacts": 0.5,
            "fingertips": 0.02}
    terms = reward.terms(errs, t)
    assert float(terms["contacts"]) == 0.0 == float(terms["fingertips"])  # weighed by the recipes only
    t["contacts"]["weight"] = 2.0
    assert float(reward.terms(errs, t)["contacts"]) == pytest.approx(2.0 * np.exp(-1))
    t["contacts"]["weight"] = 0.0
    assert float(terms["object_keypoints"]) == pytest.approx(1.5 * np.exp(-1))
    assert float(terms["object_lin_vel"]) == pytest.approx(np.exp(-1))
    assert float(terms["object_ang_vel"]) == pytest.approx(np.exp(-1))
    assert float(terms["wrist_pos"]) == pytest.approx(0.05)
    assert float(terms["action_rate"]) == pytest.approx(np.exp(-1))
    total, _ = reward.total(errs, t, jnp.array(True))
    assert float(total) == pytest.approx(sum(float(v) for v in terms.values()) - 10.0)
    e = reward.errors(jnp.zeros((50, 3)), jnp.zeros((50, 3)), jnp.zeros(3), jnp.zeros(3), jnp.zeros(3), jnp.zeros(3),
                      jnp.zeros(3), jnp.zeros(3), 0.0, jnp.array([1.5, -2.0, 0.5]), jnp.zeros(3))
    assert float(e["action_oob"]) == pytest.approx(0.5 + 1.0)


def test_fingertip_error_is_the_tips_offset_in_the_objects_frame():
    rng = np.random.default_rng(0)
    tips_ref, p_ref = rng.normal(size=(4, 3)) * 0.05, np.array([0.1, -0.2, 0.03])
    R_ref = np.asarray(jmath.quat_to_mat(jnp.asarray([np.cos(0.3), 0.0, np.sin(0.3), 0.0])))
    # the object and the hand moved together (any rigid motion): nothing is off
    R = np.asarray(jmath.quat_to_mat(jnp.asarray([np.cos(1.1), np.sin(1.1) * 0.6, 0.0, np.sin(1.1) * 0.8])))
    p = np.array([-0.3, 0.4, 0.2])
    moved = (tips_ref - p_ref) @ R_ref @ R.T + p  # the same object-frame points, placed with (p, R)
    assert float(reward.fingertip_error(moved, p, R, tips_ref, p_ref, R_ref)) == pytest.approx(0.0, abs=1e-6)
    # one tip 5 mm off along the object's own z, another 3 mm along its x: the mean of the offsets
    off = moved.copy()
    off[1] += 0.005 * R[:, 2]
    off[3] += 0.003 * R[:, 0]
    assert float(reward.fingertip_error(off, p, R, tips_ref, p_ref, R_ref)) == pytest.approx(0.008 / 4, rel=1e-5)
    # the object slid 2 cm from under a still hand: every tip is 2 cm off in its frame
    assert float(reward.fingertip_error(tips_ref, p_ref + [0.02, 0, 0], R_ref, tips_ref, p_ref, R_ref)) \
        == pytest.approx(0.02, rel=1e-5)


def test_reference_fingertips_match_pinocchio():
    """The term's reference tips (MuJoCo forward kinematics of the scene) against Pinocchio's of
    the same scene file, at random joint values."""
    from stages.common.models.kinematics import PinScene
    from stages.common.models.scene import build_scene
    from stages.env.reference import reference_fingertips, scene_layout

    scene = build_scene("screwdriver", "leap")
    m = scene.mj_model()
    L = scene_layout(m, scene.cfg.palm_body)
    rng = np.random.default_rng(1)
    qpos = np.tile(scene.default_qpos(), (3, 1))
    for j in range(m.njnt):
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE and m.jnt_limited[j]:
            qpos[:, m.jnt_qposadr[j]] = rng.uniform(*m.jnt_range[j], size=3)
    got = reference_fingertips(m, qpos, L.fingertip_sites)
    pin_scene = PinScene.from_scene(scene)
    names = [m.site(i).name for i in L.fingertip_sites]
    want = np.stack([pin_scene.site_positions(q, names) for q in qpos])
    np.testing.assert_allclose(got, want, atol=1e-9)


def test_observation_lag_and_noise():
    h = jnp.zeros((3, 2))
    for i in range(1, 5):
        h = observation.push_history(h, jnp.full(2, float(i)))
    assert [float(observation.lagged(h, k)[0]) for k in range(3)] == [4.0, 3.0, 2.0]
    lags = np.asarray(jax.vmap(lambda k: observation.sample_lag(k, 2))(jax.random.split(jax.random.PRNGKey(0), 300)))
    assert set(lags.tolist()) == {0, 1, 2}
    from stages.common.geometry import quat_angle

    q = jnp.array([1.0, 0, 0, 0])
    for k in jax.random.split(jax.random.PRNGKey(2), 20):
        p, qn = observation.noisy_pose(k, jnp.zeros(3), q)
        assert np.abs(np.asarray(p)).max() <= 0.002 and quat_angle(np.asarray(qn), np.asarray(q)) <= 0.02 * np.sqrt(3) + 1e-6


def test_config_overrides(tmp_path):
    p = tmp_path / "o.yaml"
    p.write_text("curriculum:\n  time_scale: 0.2\naction:\n  alpha_finger: 0.1\n")
    c = load_config("screwdriver", "leap", p)
    assert c.curriculum.time_scale == 0.2 and c.action.alpha_finger == 0.1 and c.task == "screwdriver"
    p.write_text("curriculum:\n  no_such_key: 1\n")
    with pytest.raises(InputError, match=r"o\.yaml.*curriculum\.no_such_key.*no such key"):
        load_config("screwdriver", "leap", p)
    p.write_text("curriculum: [1, 2\n")
    with pytest.raises(InputError, match="not valid YAML"):
        load_config("screwdriver", "leap", p)
    with pytest.raises(InputError, match=r"missing\.yaml.*does not exist"):  # a named file must exist
        load_config("screwdriver", "leap", tmp_path / "missing.yaml")


def test_config_overrides_in_order(tmp_path):
    """A fine-tune's files: the recipe, then sysid's overrides, which must not drop the recipe."""
    from stages.env.config import CONFIG_DIR, default_config

    sysid = tmp_path / "sysid_env.yaml"
    sysid.write_text("obs:\n  max_lag: 1\naction:\n  alpha_finger: 0.1\n")
    recipe = CONFIG_DIR / "screwdriver-leap.yaml"
    both = load_config("screwdriver", "leap", [recipe, sysid])
    assert both.obs.max_lag == 1 and both.action.alpha_finger == 0.1
    assert both.action.squeeze == 0.003 and both.support.enabled  # the recipe's, kept
    alone = load_config("screwdriver", "leap", sysid)  # one file replaces the recipe, as before
    assert alone.action.squeeze == default_config("screwdriver", "leap").action.squeeze == 0.0
    later = tmp_path / "later.yaml"
    later.write_text("obs:\n  max_lag: 2\n")
    assert load_config("screwdriver", "leap", [recipe, sysid, later]).obs.max_lag == 2  # the last file wins


def test_per_dof_alpha(env):
    from stages.env.tracking import TrackingEnv

    np.testing.assert_allclose(np.asarray(env._alpha), [0.04] * 3 + [0.25] * 3 + [0.3] * 16, rtol=1e-6)
    arrays = {k: np.asarray(v) for k, v in env.ref.frames.items()}
    arrays["t"] = np.asarray(env.ref.t)
    meta = {"pickup_index": 0, "use_index": 0, "rate_hz": 120.0}
    cfg = default_config("scissors", "leap")
    cfg.action.alpha = [0.1] * 21
    with pytest.raises(ValueError, match="22 actuators"):
        TrackingEnv(env.mj_model, arrays, meta, cfg)
    cfg.action.alpha = list(np.linspace(0.01, 0.22, 22))
    e2 = TrackingEnv(env.mj_model, arrays, meta, cfg)
    np.testing.assert_allclose(np.asarray(e2._alpha), np.linspace(0.01, 0.22, 22), rtol=1e-6)


def test_unlimited_wrist_hinge_targets_are_not_clamped(env):
    """Retargeted wrist angles leave [-pi, pi]; the wrist hinges are unlimited, so their targets
    must not be clamped to the actuators' ctrlrange (fingers keep theirs)."""
    m = env.mj_model
    for a in range(m.nu):
        j = m.actuator_trnid[a, 0]
        unlimited_hinge = m.jnt_type[j] == 3 and not m.jnt_limited[j]
        if unlimited_hinge:
            assert not m.actuator_ctrllimited[a]
            assert np.isinf(float(env._ctrl_hi[a])) and np.isinf(float(env._ctrl_lo[a]))
    assert np.all(np.isfinite(np.asarray(env._ctrl_hi)[6:]))
