"""Robot hands (LEAP, WUJI): MuJoCo vs Pinocchio kinematics, LEAP vs the official URDF, hand configs."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest
import yaml

from stages.common import pairs
from stages.common.errors import InputError
from stages.common.geometry import quat_to_mat
from stages.common.keypoints import wrist_frame
from stages.common.models.hand_config import HANDS_DIR, load_hand_config
from stages.common.models.hands import PRIMITIVES, hand_model, hand_pinocchio, hand_spec, hand_xml
from stages.common.models.urdf_check import check_against_urdf

HANDS = pairs.hands()
LEAP_URDF = Path(os.environ.get(
    "REGRIND_LEAP_URDF", Path(__file__).resolve().parents[2] / "shared/reference/leap_hand/LEAP_Hand_Sim_robot.urdf"
))
OFFICIAL_THUMB = {"th_cmc": (-0.349, 2.094), "th_axl": (-0.47, 2.443), "th_mcp": (-1.20, 1.90), "th_ipl": (-1.34, 1.88)}


@pytest.fixture(scope="module", params=HANDS)
def hand(request):
    cfg = load_hand_config(request.param)
    return cfg, hand_model(cfg)


def test_pinocchio_and_mujoco_agree_on_every_site(hand):
    cfg, m = hand
    d = mujoco.MjData(m)
    pm = hand_pinocchio(cfg)
    pd = pm.createData()
    sites = [m.site(i).name for i in range(m.nsite)]
    assert {k.site for k in cfg.keypoints} <= set(sites)
    # Pinocchio's own MJCF parse yields every site outside the jointless palm
    with_joint = [s for s in sites if m.body_jntnum[m.site_bodyid[m.site(s).id]] > 0]
    assert all(pm.frames[pm.getFrameId(s)].type == pin.FrameType.OP_FRAME for s in sites)
    assert len(with_joint) >= len(sites) - 1
    qmap = [(m.jnt_qposadr[m.joint(j).id], pm.joints[pm.getJointId(j)].idx_q) for j in cfg.joints]
    assert pm.nq == len(cfg.joints) == m.nq
    np.testing.assert_allclose(pm.lowerPositionLimit[[b for _, b in qmap]], cfg.joint_ranges[:, 0])
    np.testing.assert_allclose(pm.upperPositionLimit[[b for _, b in qmap]], cfg.joint_ranges[:, 1])
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(100):
        q = rng.uniform(cfg.joint_ranges[:, 0], cfg.joint_ranges[:, 1])
        qp = np.zeros(pm.nq)
        for k, (a, b) in enumerate(qmap):
            d.qpos[a] = q[k]
            qp[b] = q[k]
        mujoco.mj_kinematics(m, d)
        pin.framesForwardKinematics(pm, pd, qp)
        for s in sites:
            worst = max(worst, float(np.linalg.norm(pd.oMf[pm.getFrameId(s)].translation - d.site_xpos[m.site(s).id])))
    assert worst < 1e-6


@pytest.mark.skipif(not LEAP_URDF.is_file(), reason=f"official LEAP URDF not found at {LEAP_URDF} (set REGRIND_LEAP_URDF)")
def test_leap_fingertips_match_official_urdf():
    report = check_against_urdf("leap", LEAP_URDF, n=200, seed=0)
    assert report["n"] == 200
    assert report["max_error_m"] < 2e-3, report
    assert report["joint_range_max_diff_rad"] < 1e-9
    assert report["passed"]


def test_leap_thumb_ranges_are_official():
    cfg = load_hand_config("leap")
    m = hand_model(cfg)
    raw = mujoco.MjModel.from_xml_path(str(HANDS_DIR / "leap" / "leap_right.xml"))
    for j, (lo, hi) in OFFICIAL_THUMB.items():
        for model in (m, raw):
            assert tuple(model.jnt_range[model.joint(j).id]) == (lo, hi)
        assert tuple(m.actuator_ctrlrange[m.actuator(j).id]) == (lo, hi)


def test_leap_masses_are_official():
    m = hand_model(load_hand_config("leap"))
    assert abs(m.body_mass.sum() - 0.746) < 1e-6
    assert m.body_mass[m.body("palm").id] == pytest.approx(0.237)
    assert m.body_mass[m.body("th_ds").id] == pytest.approx(0.049)


def test_hand_models_are_scene_ready(hand):
    cfg, m = hand
    palm = m.body(cfg.palm_body).id
    assert m.body_parentid[palm] == 0 and m.body_jntnum[palm] == 0
    collide = [g for g in range(m.ngeom) if m.geom_contype[g] or m.geom_conaffinity[g]]
    assert collide and set(m.geom_type[collide]) <= {int(t) for t in PRIMITIVES.values()}
    # one position actuator per joint, in hand.yaml order, with its gains and limits
    assert [m.actuator(i).name for i in range(m.nu)] == list(cfg.joints)
    assert [m.joint(m.actuator_trnid[i, 0]).name for i in range(m.nu)] == list(cfg.joints)
    np.testing.assert_allclose(m.actuator_gainprm[:, 0], cfg.kp)
    np.testing.assert_allclose(-m.actuator_biasprm[:, 2], cfg.kd)
    np.testing.assert_allclose(m.actuator_forcerange[:, 1], cfg.force_limit)
    np.testing.assert_allclose(m.actuator_ctrlrange, cfg.joint_ranges)
    # no self-contact at the default pose even with every collision bit on
    for g in collide:
        m.geom_contype[g] = m.geom_conaffinity[g] = 1
    d = mujoco.MjData(m)
    d.qpos[:] = cfg.default_pose
    mujoco.mj_forward(m, d)
    assert d.ncon == 0
    # a visual-free variant keeps every collision primitive and site
    light = hand_model(cfg, visual=False)
    assert light.nmesh == 0 and light.nsite == m.nsite and light.ngeom == len(collide)


def test_hand_attaches_under_a_floating_wrist(hand):
    cfg, m = hand
    parent = mujoco.MjSpec()
    wrist = parent.worldbody.add_body(name="wrist", pos=[0, 0, 0.2])
    wrist.add_freejoint(name="wrist_free")
    parent.worldbody.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.5, 0.5, 0.01], pos=[0, 0, -0.01],
                              contype=4, conaffinity=3)
    parent.option.timestep = 1 / 120
    child = hand_spec(cfg, options_from=parent)
    assert child.option.timestep == parent.option.timestep
    wrist.add_frame().attach_body(child.body(cfg.palm_body), "hand/", "")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no attach conflicts
        sm = parent.compile()
    assert sm.nu == m.nu and sm.nq == 7 + m.nq and sm.nsite == m.nsite
    assert sm.actuator(0).name == f"hand/{cfg.joints[0]}"
    assert sm.nexclude == m.nexclude
    d = mujoco.MjData(sm)
    mujoco.mj_step(sm, d)
    assert np.isfinite(d.qpos).all()


def test_wrist_to_palm_matches_the_robot_keypoints(hand):
    """The human wrist frame computed from the robot's own keypoint sites ~ the configured transform."""
    cfg, m = hand
    d = mujoco.MjData(m)
    d.qpos[:] = cfg.default_pose
    mujoco.mj_kinematics(m, d)
    kp = np.full((21, 3), np.nan)
    for k in cfg.keypoints:
        kp[k.index] = d.site_xpos[m.site(k.site).id]
    if np.isnan(kp[17]).any():  # four-fingered hand: the ring MCP stands in for the little MCP
        kp[17] = kp[13]
    R_wrist_in_palm, p_wrist_in_palm = wrist_frame(kp)
    R_palm_in_wrist = quat_to_mat(cfg.wrist_to_palm_quat)
    np.testing.assert_allclose(p_wrist_in_palm, -R_palm_in_wrist.T @ cfg.wrist_to_palm_pos, atol=1e-6)
    dR = R_wrist_in_palm.T @ R_palm_in_wrist.T
    assert np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))) < 5.0


def test_hand_xml_is_self_contained(hand, tmp_path):
    cfg, m = hand
    path = tmp_path / "h.xml"
    path.write_text(hand_xml(cfg))
    again = mujoco.MjModel.from_xml_path(str(path))
    assert (again.nq, again.nu, again.nsite, again.ngeom) == (m.nq, m.nu, m.nsite, m.ngeom)


# ---- malformed hand configs: one line naming the file and the field ------------------------------------
def _write(tmp_path, edit) -> Path:
    src = HANDS_DIR / "leap" / "hand.yaml"
    raw = yaml.safe_load(src.read_text())
    raw["mjcf"] = str(HANDS_DIR / "leap" / "leap_right.xml")
    edit(raw)
    path = tmp_path / "hand.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


@pytest.mark.parametrize(
    "edit, field, words",
    [
        (lambda r: r.pop("palm_body"), "palm_body", ["missing"]),
        (lambda r: r.pop("object_scale"), "object_scale", ["missing"]),
        (lambda r: r["keypoints"][3].update(site="kp_nope"), "keypoints[3].site", ["kp_nope", "valid sites", "if_tip"]),
        (lambda r: r["fingertip_sites"].update(index="if_tipp"), "fingertip_sites.index", ["if_tipp", "valid sites"]),
        (lambda r: r["joints"].__setitem__(2, "if_pipx"), "joints[2]", ["if_pipx", "valid joints", "if_pip"]),
        (lambda r: r["joints"].reverse(), "joints", ["tree (qpos) order"]),
        (lambda r: r["joints"].remove("if_dip"), "joints", ["omits", "if_dip", "every joint"]),
        (lambda r: r.update(palm_body="hand"), "palm_body", ["'hand'", "valid bodies", "palm"]),
        (lambda r: r["default_pose"].pop(), "default_pose", ["16 numbers", "15 values"]),
        (lambda r: r["wrist_to_palm"].update(quat=[1, 0, 0]), "wrist_to_palm.quat", ["4 numbers"]),
        (lambda r: r["wrist_to_palm"].update(pos=[102.1, -37.8, -19.5]), "wrist_to_palm.pos",
         ["110.6 m long", "in metres", "millimetres"]),
        (lambda r: r["keypoints"][0].update(human="pinky_tip"), "keypoints[0].human", ["pinky_tip", "little_tip"]),
        (lambda r: r["collision_exclude"].append(["palm", "nobody"]), "collision_exclude[12][1]", ["nobody"]),
        (lambda r: r["actuators"]["default"].pop("kd"), "actuators.if_mcp.kd", ["missing"]),
        (lambda r: r["default_pose"].__setitem__(0, 3.0), "default_pose[0]", ["outside", "if_mcp"]),
        (lambda r: r.update(mjcf="pkg:no_such_pkg_xyz/a.xml"), "mjcf", ["no_such_pkg_xyz", "not installed"]),
        (lambda r: r.update(mjcf="missing.xml"), "mjcf", ["not found"]),
        (lambda r: r.update(colour="red"), "colour", ["unknown field"]),
        (lambda r: r["object_scale"].update(hammer=1.0), "object_scale.hammer", ["unknown key", "scissors"]),
        (lambda r: r["fingertip_sites"].pop("thumb"), "fingertip_sites.thumb", ["missing"]),
    ],
)
def test_malformed_hand_config_fails_with_one_clear_line(tmp_path, edit, field, words):
    path = _write(tmp_path, edit)
    with pytest.raises(InputError) as exc:
        load_hand_config(path)
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith(str(path)) and f"field '{field}'" in msg, msg
    for w in words:
        assert w in msg, msg


def test_unknown_hand_name_lists_the_hands():
    with pytest.raises(InputError, match="leap, wuji"):
        load_hand_config("no_such_hand")


def test_hand_config_fields():
    leap, wuji = load_hand_config("leap"), load_hand_config("wuji")
    assert leap.num_joints == 16 and wuji.num_joints == 20
    assert leap.dropped_keypoints == ("little_mcp", "little_pip", "little_dip", "little_tip")
    assert wuji.dropped_keypoints == ()
    assert leap.object_scale == {"scissors": 2.0, "screwdriver": 1.5}
    assert wuji.object_scale == {"scissors": 1.0, "screwdriver": 1.0}
    assert wuji.mjcf.is_file() and "aiowuji" in str(wuji.mjcf)
    assert leap.keypoint_indices.tolist() == sorted(leap.keypoint_indices.tolist())


@pytest.mark.skipif(not LEAP_URDF.is_file(), reason=f"official LEAP URDF not found at {LEAP_URDF} (set REGRIND_LEAP_URDF)")
def test_a_hand_config_beside_a_urdf(tmp_path):
    """A user's hand from a URDF (compiled by MuJoCo): here the official LEAP URDF, whose tip sites
    (added by the config) must follow regrind's own LEAP MJCF exactly."""
    tips = {"if_tip": "fingertip", "mf_tip": "fingertip_2", "rf_tip": "fingertip_3", "th_tip": "thumb_fingertip"}
    order = ["1", "0", "2", "3", "5", "4", "6", "7", "9", "8", "10", "11", "12", "13", "14", "15"]
    motor = dict(zip(["if_rot", "if_mcp", "if_pip", "if_dip", "mf_rot", "mf_mcp", "mf_pip", "mf_dip", "rf_rot",
                      "rf_mcp", "rf_pip", "rf_dip", "th_cmc", "th_axl", "th_mcp", "th_ipl"],
                     [str(i) for i in range(16)], strict=True))
    (tmp_path / "collision.yaml").write_text(yaml.safe_dump({"geoms": [
        {"name": f"{s}_col", "body": link, "type": "capsule", "size": [0.009], "tip": True,
         "fromto": [0, -0.02, 0.015 * (1 if s != "th_tip" else -1), 0, -0.04, 0.015 * (1 if s != "th_tip" else -1)]}
        for s, link in tips.items()]}))
    raw = {
        "name": "leap_urdf", "mjcf": str(LEAP_URDF), "collision": "collision.yaml", "palm_body": "palm_lower",
        "joints": order, "actuators": {"default": {"kp": 3.0, "kd": 0.1, "force_limit": 0.22}},
        "default_pose": [0.0] * 16,
        "sites": [{"name": s, "body": link, "pos": [0.0, -0.048, 0.015] if s != "th_tip" else [0.0, -0.06, -0.015]}
                  for s, link in tips.items()],
        "keypoints": [{"human": h, "site": s, "weight": 1.0}
                      for h, s in zip(["thumb_tip", "index_tip", "middle_tip", "ring_tip"],
                                      ["th_tip", "if_tip", "mf_tip", "rf_tip"], strict=True)],
        "fingertip_sites": {"thumb": "th_tip", "index": "if_tip", "middle": "mf_tip", "ring": "rf_tip"},
        "collision_exclude": [["palm_lower", "mcp_joint"]],
        "wrist_to_palm": {"pos": [0.1, 0.0, 0.0], "quat": [0.0, 1.0, 0.0, 0.0]},
        "object_scale": {"scissors": 2.0, "screwdriver": 1.5},
    }
    (tmp_path / "hand.yaml").write_text(yaml.safe_dump(raw))
    cfg = load_hand_config(tmp_path / "hand.yaml")
    mu = hand_model(cfg)
    assert mu.nu == 16 and mu.nsite == 4 and mu.body(mu.body_parentid[mu.body("palm_lower").id]).name == "world"
    ours_cfg = load_hand_config("leap")
    ours = hand_model(ours_cfg)
    du, do = mujoco.MjData(mu), mujoco.MjData(ours)
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(50):
        q = rng.uniform(ours_cfg.joint_ranges[:, 0], ours_cfg.joint_ranges[:, 1])
        for k, j in enumerate(ours_cfg.joints):
            do.qpos[ours.jnt_qposadr[ours.joint(j).id]] = q[k]
            du.qpos[mu.jnt_qposadr[mu.joint(motor[j]).id]] = q[k]
        mujoco.mj_kinematics(mu, du)
        mujoco.mj_kinematics(ours, do)
        for s in tips:
            worst = max(worst, float(np.linalg.norm(du.site_xpos[mu.site(s).id] - do.site_xpos[ours.site(s).id])))
    assert worst < 1e-6


def test_urdf_check_reads_its_map_from_the_hand_yaml():
    """A hand brings its own URDF comparison (hand.yaml urdf_check); one without it is told so."""
    from stages.common.models.urdf_check import urdf_map

    joints, tips = urdf_map(load_hand_config("leap"))
    assert list(joints)[:2] == ["if_rot", "if_mcp"] and joints["th_ipl"] == "15"
    assert tips["th_tip"] == ("thumb_fingertip", (0.0, -0.06, -0.015))
    skeleton = Path(__file__).parent / "assets" / "skeleton_hand" / "hand.yaml"
    with pytest.raises(InputError, match="urdf_check"):
        check_against_urdf(skeleton, "robot.urdf")
