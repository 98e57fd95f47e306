"""The squeeze in the reference's targets (stages/common/grip.py) against MuJoCo's own collision
distances: the offsets, applied to the joints, put a contacting fingertip ``depth`` inside the
object; nothing else moves."""

import mujoco
import numpy as np
import pytest

from stages.common import grip
from stages.common.models.scene import build_scene


@pytest.fixture(scope="module")
def near_contact():
    """The screwdriver-leap scene at its default pose with the tool moved so that the index tip's
    capsule is 3 mm from it along their closest points' direction."""
    sc = build_scene("screwdriver", "leap", visual=False)
    m = sc.mj_model()
    d = mujoco.MjData(m)
    q = sc.default_qpos()
    bodies = grip.object_body_ids(m)
    free = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE][-1]
    oa = int(m.jnt_qposadr[free])
    tip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "if_ds_tip")
    handle = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "screwdriver_handle")
    fromto = np.zeros(6)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    # put the handle's surface 3 mm from the tip: move the tool along their closest points' line
    # (two passes: the line's direction changes a little as the tool moves)
    for _ in range(2):
        dist = mujoco.mj_geomDistance(m, d, tip, handle, 1.0, fromto)
        n = (fromto[3:] - fromto[:3]) / np.linalg.norm(fromto[3:] - fromto[:3])
        q[oa:oa + 3] -= n * (dist - 0.003)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
    sites = ["if_tip"]
    return m, q, tip, handle, bodies, sites


def gap(m, q, g1, g2):
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    return mujoco.mj_geomDistance(m, d, g1, g2, 1.0, np.zeros(6))


def test_squeeze_puts_the_tip_depth_inside(near_contact):
    m, q, tip, handle, bodies, sites = near_contact
    assert gap(m, q, tip, handle) == pytest.approx(0.003, abs=2e-4)
    # the object's bodies as the env's layout has them (grip keeps a JAX-free twin for deploy)
    from stages.common.scene_layout import scene_layout

    assert bodies == scene_layout(m).object_bodies.tolist()
    T = 5
    qpos = np.repeat(q[None], T, 0)
    mask = np.zeros((T, 1), bool)
    mask[2] = True  # in contact at one frame only
    depth = 0.002
    off = grip.squeeze_offsets(m, qpos, mask, sites, bodies, depth, smooth=1)
    assert off.shape == (T, m.nu)
    assert np.all(off[[0, 1, 3, 4]] == 0.0) and np.all(off[2, :6] == 0.0)  # no contact, no wrist
    act_q = np.array([m.jnt_qposadr[m.actuator_trnid[a, 0]] for a in range(m.nu)])
    names = [m.actuator(a).name for a in range(m.nu)]
    moved = {names[a] for a in np.flatnonzero(off[2])}
    assert moved and all(n.startswith("if_") for n in moved)  # only the index finger's joints
    q2 = q.copy()
    q2[act_q] += off[2]
    # the offsets close the 3 mm gap and go 2 mm past the surface: MuJoCo's signed distance after
    # them (three Gauss-Newton steps on the tip's arc; one alone overshoots by ~1 mm)
    assert gap(m, q2, tip, handle) == pytest.approx(-depth, abs=1e-4)
    # depth 0 or no contact anywhere: nothing
    assert not grip.squeeze_offsets(m, qpos, mask, sites, bodies, 0.0).any()
    assert not grip.squeeze_offsets(m, qpos, np.zeros_like(mask), sites, bodies, depth).any()


def test_smoothing_spreads_an_onset_over_a_tenth_of_a_second(near_contact):
    """A contact from frame 30 on: the smoothed offsets ramp over the 12-frame box around the onset
    and equal the unsmoothed ones where the contact is steady."""
    m, q, tip, handle, bodies, sites = near_contact
    T = 60
    qpos = np.repeat(q[None], T, 0)
    mask = np.zeros((T, 1), bool)
    mask[30:] = True
    raw = grip.squeeze_offsets(m, qpos, mask, sites, bodies, 0.002, smooth=1)
    smooth = grip.squeeze_offsets(m, qpos, mask, sites, bodies, 0.002)
    a = int(np.argmax(np.abs(raw[40])))
    np.testing.assert_allclose(smooth[45:, a], raw[45:, a], rtol=1e-12)
    assert smooth[20, a] == 0.0
    ramp = smooth[24:37, a] / raw[40, a]
    assert np.all(np.diff(ramp) >= -1e-12) and 0.0 < ramp[6] < 1.0



def still_near_contact(q: np.ndarray, scene, ref) -> None:
    """The screwdriver-leap scene written to ``scene`` and a still 40-frame reference at ``q`` to
    ``ref``, the index tip in contact from frame 10."""
    from reference_helpers import write_still_reference

    sc = build_scene("screwdriver", "leap", visual=False)
    sc.write(scene)
    sites_all = [k.site for k in sc.cfg.keypoints]
    contact = np.zeros((40, len(sites_all)), bool)
    contact[10:, sites_all.index("if_tip")] = True
    write_still_reference(ref, sc, T=40, qpos=q, contact_mask=contact, lift=0.0)


def test_env_and_deploy_add_the_same_squeeze(near_contact, tmp_path):
    """A recipe's action.squeeze: the tracking env's reference targets and deploy's TrackingIO are
    the reference's joints plus grip.reference_target_offsets, frame by frame (a still reference
    at the near-contact pose with the index tip in contact from frame 10)."""
    from stages.common import augmentation as aug
    from stages.common.artifacts import read_npz
    from stages.common.policy_obs import TrackingIO
    from stages.env.config import default_config
    from stages.env.factory import make_env

    m, q, tip, handle, bodies, sites = near_contact
    scene, ref = tmp_path / "scene.xml", tmp_path / "reference.npz"
    still_near_contact(q, scene, ref)
    r = read_npz(ref)
    cfg = default_config("screwdriver", "leap")
    cfg.action.squeeze = 0.002
    env = make_env("screwdriver", "leap", scene_xml=scene, reference=ref, cfg=cfg)
    want = grip.reference_target_offsets(env.mj_model, r.data, r.meta, cfg.action)
    assert np.abs(want[20]).max() > 0.01 and not want[:4].any()  # the squeeze is there, and not before the contact
    io = TrackingIO.from_config(env.mj_model, r.data["qpos"], cfg.to_dict(), want)
    for i in (0, 8, 20, 39):
        got = np.asarray(env.reference_targets(env.ref_frame(i, aug.zero_offsets())))
        np.testing.assert_allclose(got, r.data["qpos"][i, io.act_qadr] + want[i], atol=1e-6)
        np.testing.assert_allclose(io.reference_targets(i), got, atol=1e-6)
    # off by default: the reference's own joints
    env0 = make_env("screwdriver", "leap", scene_xml=scene, reference=ref, cfg=default_config("screwdriver", "leap"))
    np.testing.assert_allclose(np.asarray(env0.reference_targets(env0.ref_frame(20, aug.zero_offsets()))),
                               r.data["qpos"][20, io.act_qadr], atol=1e-6)


def test_a_reference_feedforward_adds_to_the_targets_with_the_squeeze(near_contact, tmp_path):
    """A reference's own target_offset (an open-loop feedforward, schema 1.2) reaches the env's and
    deploy's targets as it is, and adds to a recipe's squeeze; a wrong shape is refused."""
    from stages.common import augmentation as aug
    from stages.common.artifacts import provenance, read_npz, write_npz
    from stages.common.policy_obs import TrackingIO
    from stages.env.config import default_config
    from stages.env.factory import make_env

    m, q, tip, handle, bodies, sites = near_contact
    scene, still, ref = tmp_path / "scene.xml", tmp_path / "still.npz", tmp_path / "reference.npz"
    still_near_contact(q, scene, still)
    r = read_npz(still)
    ff = np.outer(np.linspace(0.0, 1.0, 40), np.linspace(-0.02, 0.03, m.nu))
    write_npz(ref, "reference", {**r.data, "target_offset": ff}, provenance("test"), r.meta)
    r = read_npz(ref)
    cfg = default_config("screwdriver", "leap")
    env = make_env("screwdriver", "leap", scene_xml=scene, reference=ref, cfg=cfg)
    io = TrackingIO.from_config(env.mj_model, r.data["qpos"], cfg.to_dict(),
                                grip.reference_target_offsets(env.mj_model, r.data, r.meta, cfg.action))
    for i in (0, 20, 39):
        got = np.asarray(env.reference_targets(env.ref_frame(i, aug.zero_offsets())))
        np.testing.assert_allclose(got, r.data["qpos"][i, io.act_qadr] + ff[i], atol=1e-6)
        np.testing.assert_allclose(io.reference_targets(i), got, atol=1e-6)
    cfg.action.squeeze = 0.002
    squeeze = grip.reference_target_offsets(env.mj_model, {k: v for k, v in r.data.items() if k != "target_offset"},
                                            r.meta, cfg.action)
    both = grip.reference_target_offsets(env.mj_model, r.data, r.meta, cfg.action)
    np.testing.assert_allclose(both, squeeze + ff, atol=1e-12)
    with pytest.raises(ValueError, match="target_offset has shape"):
        grip.reference_target_offsets(env.mj_model, {**r.data, "target_offset": ff[:, :3]}, r.meta, cfg.action)
