"""Task-hand scenes: one MJCF read identically by MuJoCo, Pinocchio, Coal and MJX."""

import mujoco
import numpy as np
import pytest

from stages.common import pairs
from stages.common.geometry import quat_to_mat
from stages.common.models.collision import DISTANCE_CUTOFF, SceneCollision
from stages.common.models.kinematics import PinScene
from stages.common.models.scene import TIMESTEP, WRIST_JOINTS, build_scene
from stages.common.yaml_file import read_yaml_mapping

PAIRS = pairs.pairs()
_SCENES = {}


def scene(task, hand):
    if (task, hand) not in _SCENES:
        _SCENES[task, hand] = build_scene(task, hand)
    return _SCENES[task, hand]


def random_qpos(s, rng, near_object=False):
    """Random in-range hand joints, random wrist orientation, random object pose/opening; with
    ``near_object`` the wrist is shifted so that a random hand geom sits within ~1 cm of a random
    object keypoint."""
    m, d = s.model, mujoco.MjData(s.model)
    q = s.default_qpos()
    lo, hi = s.cfg.joint_ranges.T
    q[s.qpos_hand] = rng.uniform(lo, hi)
    q[3:6] = rng.uniform(-np.pi, np.pi, 3)
    u = rng.normal(size=4)
    q[s.qpos_object] = np.r_[rng.normal(size=3) * 0.05 + [0, 0, 0.1], u / np.linalg.norm(u)]
    if s.has_hinge:
        q[s.qpos_hinge] = rng.uniform(*s.obj.hinge.range)
    if near_object:
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        g = rng.choice(s.hand_geoms)
        kp = d.site(s.object_keypoint_sites[rng.integers(50)]).xpos
        q[:3] += kp - d.geom_xpos[g] + rng.normal(size=3) * 0.01
    else:
        q[:3] = rng.normal(size=3) * 0.2
    return q


@pytest.mark.parametrize("task, hand", PAIRS)
def test_layout_and_default_pose(task, hand):
    s = scene(task, hand)
    m = s.model
    assert m.opt.timestep == TIMESTEP and m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert (m.nq, m.nv, m.nu) == (s.nq, s.nv, s.nu)
    names = [m.joint(i).name for i in range(m.njnt)]
    expect = list(WRIST_JOINTS) + list(s.cfg.joints) + ["object_free"] + (["object_hinge"] if task == "scissors" else [])
    assert names == expect
    assert [m.jnt_qposadr[m.joint(n).id] for n in expect[6:6 + len(s.cfg.joints)]] == list(range(6, 6 + len(s.cfg.joints)))
    assert m.jnt_qposadr[m.joint("object_free").id] == s.qpos_object.start
    assert [m.actuator(i).name for i in range(m.nu)] == list(WRIST_JOINTS) + list(s.cfg.joints)
    # the scene's object scale is the hand.yaml's (read here as plain YAML, beside the config loader)
    assert s.object_scale == s.cfg.object_scale[task] == read_yaml_mapping(pairs.hand_yaml(hand))["object_scale"][task]
    # wrist qpos -> palm pose: R = R0 Rx Ry Rz, position = R0 t; R0 palm-down (identity for LEAP)
    d = mujoco.MjData(m)
    q = s.default_qpos()
    q[:6] = [0.1, -0.2, 0.3, 0.4, -0.5, 0.6]
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    palm = d.body(s.cfg.palm_body)
    c, sn = np.cos(q[3:6]), np.sin(q[3:6])
    Rx = np.array([[1, 0, 0], [0, c[0], -sn[0]], [0, sn[0], c[0]]])
    Ry = np.array([[c[1], 0, sn[1]], [0, 1, 0], [-sn[1], 0, c[1]]])
    Rz = np.array([[c[2], -sn[2], 0], [sn[2], c[2], 0], [0, 0, 1]])
    R0 = s.wrist_mount
    np.testing.assert_allclose(palm.xpos, R0 @ q[:3], atol=1e-12)
    np.testing.assert_allclose(palm.xmat.reshape(3, 3), R0 @ Rx @ Ry @ Rz, atol=1e-12)
    np.testing.assert_allclose(s.wrist_qpos(palm.xmat.reshape(3, 3), palm.xpos), q[:6], atol=1e-9)
    from stages.common.models.scene import chain_pose

    p, R = chain_pose(q[:6], R0)  # (deploy's UR5e frames use it and its inverse)
    np.testing.assert_allclose(p, palm.xpos, atol=1e-12)
    np.testing.assert_allclose(R, palm.xmat.reshape(3, 3), atol=1e-12)
    # the first hinge's axis 45 degrees up from the fingers (away from the tasks' gimbal lock)
    np.testing.assert_allclose(R0[:, 0], np.array([1.0, 0.0, 1.0]) / np.sqrt(2.0), atol=1e-5)  # the MJCF stores ~7 digits
    # at palm_down_angles the palm faces the table: human wrist frame x = world +x, z = world -z
    c, sn = np.cos(s.palm_down_angles), np.sin(s.palm_down_angles)
    Rx = np.array([[1, 0, 0], [0, c[0], -sn[0]], [0, sn[0], c[0]]])
    Ry = np.array([[c[1], 0, sn[1]], [0, 1, 0], [-sn[1], 0, c[1]]])
    Rz = np.array([[c[2], -sn[2], 0], [sn[2], c[2], 0], [0, 0, 1]])
    Rw = R0 @ Rx @ Ry @ Rz @ quat_to_mat(s.cfg.wrist_to_palm_quat).T
    np.testing.assert_allclose(Rw[:, 0], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(Rw[:, 2], [0, 0, -1], atol=1e-12)
    # default: object at rest on the table, nothing touches the hand, hand above
    d.qpos[:] = s.default_qpos()
    mujoco.mj_forward(m, d)
    hand, obj = set(s.hand_geoms), set(s.object_geoms)
    for c in d.contact[: d.ncon]:
        assert {c.geom1, c.geom2} & obj and s.table_geom in (c.geom1, c.geom2), "only object-table contacts"
        assert abs(c.dist) < 1e-3
    assert d.ncon >= 2
    assert not (hand & {int(c.geom1) for c in d.contact[: d.ncon]} | hand & {int(c.geom2) for c in d.contact[: d.ncon]})
    # object keypoint sites = the object model's numpy kinematics
    pos, quat = d.qpos[s.qpos_object][:3], d.qpos[s.qpos_object][3:]
    kw = s.obj.keypoints_world(pos, quat, d.qpos[s.qpos_hinge][0] if s.has_hinge else None)
    np.testing.assert_allclose(np.array([d.site(n).xpos for n in s.object_keypoint_sites]), kw, atol=1e-6)
    # collision geometry is primitives only (+ the table plane)
    for g in list(s.hand_geoms) + list(s.object_geoms):
        assert int(m.geom_type[g]) in (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_SPHERE), int(mujoco.mjtGeom.mjGEOM_BOX))
    assert m.geom_type[s.table_geom] == mujoco.mjtGeom.mjGEOM_PLANE and m.geom_pos[s.table_geom][2] == 0


@pytest.mark.parametrize("task, hand", PAIRS)
def test_pinocchio_matches_mujoco_sites_and_jacobians(task, hand):
    s = scene(task, hand)
    ps = PinScene.from_scene(s)
    m, d = s.model, mujoco.MjData(s.model)
    names = list(s.keypoint_sites) + list(s.fingertip_sites.values())
    ids = s.site_ids(names)
    rng = np.random.default_rng(0)
    worst = 0.0
    for k in range(100):
        q = random_qpos(s, rng)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        worst = max(worst, np.abs(ps.site_positions(q, names) - d.site_xpos[ids]).max())
        assert np.allclose(ps.qpos_from_q(ps.q_from_qpos(q)), q, atol=1e-12)
        if k < 10:  # Jacobians in MuJoCo's qvel convention, against mj_jacSite
            mujoco.mj_comPos(m, d)
            J = ps.site_jacobians(q, names)
            for i, sid in enumerate(ids):
                jp = np.zeros((3, m.nv))
                mujoco.mj_jacSite(m, d, jp, None, sid)
                np.testing.assert_allclose(J[i], jp, atol=1e-9)
    assert worst < 1e-6


@pytest.mark.parametrize("task, hand", [("scissors", "leap"), ("screwdriver", "wuji"), ("scissors", "wuji")])
def test_coal_distances_match_mujoco(task, hand):
    s = scene(task, hand)
    col = SceneCollision(s)
    m, d = s.model, mujoco.MjData(s.model)
    rng = np.random.default_rng(1)
    n_pairs = n_close = 0
    for _ in range(100):
        q = random_qpos(s, rng, near_object=True)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        r = col.signed_distances(q)
        assert np.all(r.phi < DISTANCE_CUTOFF)
        for (a, b), phi, pa, pb, nrm in zip(r.pairs, r.phi, r.pA, r.pB, r.normal, strict=True):
            ft = np.zeros(6)
            dm = mujoco.mj_geomDistance(m, d, a, b, DISTANCE_CUTOFF, ft)
            boxes = int(mujoco.mjtGeom.mjGEOM_BOX) in (int(m.geom_type[a]), int(m.geom_type[b]))
            # MuJoCo's box colliders report a contact depth, not the exact signed distance, once
            # a box penetrates more than a few mm: compare those only down to -3 mm
            if boxes and min(phi, dm) < -3e-3:
                continue
            assert abs(dm - phi) < 5e-4, (m.geom(a).name, m.geom(b).name, dm, phi)
            n_pairs += 1
            if phi > 1e-4:  # witness points and normal for separated pairs
                np.testing.assert_allclose(pa, ft[:3], atol=5e-4)
                np.testing.assert_allclose(pb, ft[3:], atol=5e-4)
                np.testing.assert_allclose(nrm, (pb - pa) / np.linalg.norm(pb - pa), atol=1e-9)
            n_close += phi < 0.01
    assert n_pairs > 1000 and n_close > 100


def test_coal_excludes_and_cutoff():
    s = scene("scissors", "leap")
    col = SceneCollision(s)
    q = s.default_qpos()
    r = col.signed_distances(q)
    # default pose: hand 8 cm above the table and the object, so only pairs within 0.1 m appear,
    # none penetrating; no hand-hand or object-object pairs
    assert len(r.phi) > 0 and r.phi.min() > 0.07
    hand = set(s.hand_geoms)
    assert all(a in hand and b not in hand for a, b in r.pairs)
    far = q.copy()
    far[2] += 1.0
    assert len(col.signed_distances(far).phi) == 0


def test_scene_file_roundtrip(tmp_path):
    s = scene("scissors", "leap")
    p = s.write(tmp_path / "scene.xml")
    m = mujoco.MjModel.from_xml_path(str(p))
    assert m.nq == s.nq and m.nmesh == s.model.nmesh > 0
    ps = PinScene.from_file(p)
    q = s.default_qpos()
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    np.testing.assert_allclose(ps.site_positions(q, s.keypoint_sites), d.site_xpos[s.site_ids(s.keypoint_sites)], atol=1e-12)
    from stages.common.errors import OutputExistsError

    with pytest.raises(OutputExistsError):
        s.write(p)


def test_blade_axes_in_scene():
    s = scene("scissors", "wuji")
    m, d = s.model, mujoco.MjData(s.model)
    q = random_qpos(s, np.random.default_rng(3))
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    ax = s.obj.blade_axes_world(q[s.qpos_object][:3], q[s.qpos_object][3:], q[s.qpos_hinge][0])
    np.testing.assert_allclose(ax[0], d.body("scissors_bottom").xmat.reshape(3, 3)[:, 0], atol=1e-12)
    np.testing.assert_allclose(ax[1], d.body("scissors_top").xmat.reshape(3, 3)[:, 0], atol=1e-12)
    R = quat_to_mat(q[s.qpos_object][3:])
    np.testing.assert_allclose(np.arccos(ax[0] @ ax[1]), q[s.qpos_hinge][0], atol=1e-9)
    assert abs(ax[1] @ R[:, 2]) < 1e-12


# ---- MJX: 2,000 steps per scene under random actions on CPU ----

N_STEPS = 2000


def random_walk_bounds(s, m):
    """Random actions: a random walk of the position targets (wrist <= 1 mm/step = 0.12 m/s,
    joints <= 0.02 rad/step), the wrist within 12 cm / 1 rad of the default pose over the object."""
    lo, hi = m.actuator_ctrlrange.T.copy()
    c0 = s.default_ctrl()
    lo[:3], hi[:3] = c0[:3] - 0.12, c0[:3] + 0.12
    lo[3:6], hi[3:6] = c0[3:6] - 1.0, c0[3:6] + 1.0
    step = np.r_[[0.001] * 3, [0.02] * (m.nu - 3)]
    return lo, hi, step


@pytest.mark.mjx
@pytest.mark.slow
@pytest.mark.parametrize("task, hand", PAIRS)
def test_mjx_random_actions_stable(task, hand):
    import jax
    import jax.numpy as jp
    from mujoco import mjx

    s = build_scene(task, hand, visual=False)
    m = s.mj_model()
    mx = mjx.put_model(m)
    d0 = mujoco.MjData(m)
    d0.qpos[:] = s.default_qpos()
    d0.ctrl[:] = s.default_ctrl()
    mujoco.mj_forward(m, d0)
    dx = mjx.put_data(m, d0)
    lo, hi, step = (jp.asarray(a) for a in random_walk_bounds(s, m))

    def body(carry, key):
        d, ctrl = carry
        ctrl = jp.clip(ctrl + jax.random.uniform(key, ctrl.shape, minval=-1.0, maxval=1.0) * step, lo, hi)
        d = mjx.step(mx, d.replace(ctrl=ctrl))
        return (d, ctrl), (jp.min(d._impl.contact.dist), d.qpos)

    @jax.jit
    def rollout(d, key):
        (d, _), (dist, qs) = jax.lax.scan(body, (d, d.ctrl), jax.random.split(key, N_STEPS))
        return dist, qs

    dist, qs = rollout(dx, jax.random.PRNGKey(0))
    qs, dist = np.asarray(qs), np.asarray(dist)
    assert np.isfinite(qs).all()
    assert dist.min() > -5e-3, f"MJX penetration {-dist.min() * 1000:.1f} mm"
    # independent check of penetration with MuJoCo's full collision detection every 10 steps
    d = mujoco.MjData(m)
    worst = 0.0
    for q in qs[::10]:
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        if d.ncon:
            worst = min(worst, d.contact.dist[: d.ncon].min())
    assert worst > -5e-3, f"MuJoCo penetration {-worst * 1000:.1f} mm"
    # the hand actually moved and touched something
    assert np.abs(qs[-1, :3] - qs[0, :3]).max() > 0.01
    assert dist.min() < 0.0


@pytest.mark.parametrize("task, hand", PAIRS)
def test_mujoco_cpu_random_actions_stable(task, hand):
    """The same random actions for 2,000 steps with MuJoCo on CPU (cheap)."""
    s = scene(task, hand)
    m = s.mj_model()
    d = mujoco.MjData(m)
    d.qpos[:] = s.default_qpos()
    ctrl = s.default_ctrl()
    mujoco.mj_forward(m, d)
    lo, hi, step = random_walk_bounds(s, m)
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(N_STEPS):
        ctrl = np.clip(ctrl + rng.uniform(-1, 1, m.nu) * step, lo, hi)
        d.ctrl[:] = ctrl
        mujoco.mj_step(m, d)
        if d.ncon:
            worst = min(worst, d.contact.dist[: d.ncon].min())
    assert np.isfinite(d.qpos).all()
    assert worst > -5e-3, f"penetration {-worst * 1000:.1f} mm"


def test_a_copied_scene_file_loads_anywhere(tmp_path):
    """Mesh paths are absolute (this checkout's assets): a scene written inside the repository
    (runs/, where `make all` puts it) and copied elsewhere still loads, and it has the same bytes
    as one written outside the repository."""
    import re
    import shutil
    import tempfile
    from pathlib import Path

    from stages.common.models.scene import REPO_ROOT

    s = scene("scissors", "leap")
    (REPO_ROOT / "runs").mkdir(exist_ok=True)
    inside = Path(tempfile.mkdtemp(dir=REPO_ROOT / "runs", prefix=".test-scene-"))
    try:
        written = s.write(inside / "scene.xml")
        moved = tmp_path / "elsewhere" / "deeper"
        moved.mkdir(parents=True)
        copy = Path(shutil.copy(written, moved / "scene.xml"))
    finally:
        shutil.rmtree(inside)
    text = copy.read_text()
    files = re.findall(r'\bfile="([^"]*)"', text)
    assert len(files) >= 7 and all(Path(f).is_absolute() and Path(f).is_file() for f in files)
    assert copy.read_bytes() == s.write(tmp_path / "outside.xml").read_bytes()
    m = mujoco.MjModel.from_xml_path(str(copy))
    assert m.nq == s.nq and m.nmesh == s.model.nmesh > 0
    assert PinScene.from_file(copy) is not None


def test_regrind_scene_cli(tmp_path):
    from click.testing import CliRunner

    from stages.scene.cli import main

    out = tmp_path / "screwdriver-leap" / "scene.xml"
    r = CliRunner().invoke(main, ["--task", "screwdriver", "--hand", "leap", "--out", str(out)])
    assert r.exit_code == 0, r.output
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.nq == scene("screwdriver", "leap").nq and m.nkey == 1
    r = CliRunner().invoke(main, ["--task", "screwdriver", "--hand", "leap", "--out", str(out)])
    assert r.exit_code == 2 and "exists" in r.output and "--force" in r.output
    r = CliRunner().invoke(main, ["--task", "screwdriver", "--out", str(out), "--force"])
    assert r.exit_code == 2 and "--hand" in r.output
    # physics-only files reference no mesh file: they load anywhere (the MJX benchmark's input)
    r = CliRunner().invoke(main, ["--task", "scissors", "--hand", "wuji", "--out", str(tmp_path / "p.xml"), "--no-visual"])
    assert r.exit_code == 0, r.output
    text = (tmp_path / "p.xml").read_text()
    assert "file=" not in text
    assert mujoco.MjModel.from_xml_string(text).nq == scene("scissors", "wuji").nq
    # --force replaces a scene whose provenance header (every mesh file's hash) fills the first
    # 4 KB, where the file's kind was looked for: WUJI's visual scene
    w = tmp_path / "w.xml"
    for extra in ([], ["--force"]):
        r = CliRunner().invoke(main, ["--task", "scissors", "--hand", "wuji", "--out", str(w), *extra])
        assert r.exit_code == 0, r.output
    assert w.read_bytes().index(b"<mujoco") > 4096


def test_cli_help_keeps_the_example_lines():
    from click.testing import CliRunner

    from stages.scene.cli import main

    h = CliRunner().invoke(main, ["--help"]).output
    lines = [ln.strip() for ln in h.splitlines()]  # one example per line, not re-wrapped
    assert ("regrind-scene --task TASK --hand HAND --out runs/TASK-HAND/scene.xml --force   # HAND: a name or a "
            "hand.yaml") in lines


def test_scene_file_records_its_provenance_and_stays_deterministic(tmp_path):
    """The leading comment: stage "scene", version, task, hand, scale and the sha256 of every asset
    file (hand.yaml, hand MJCF, object.yaml, meshes); same bytes twice; MuJoCo and Pinocchio load it."""
    from stages.common.artifacts import __version__, sha256_of
    from stages.common.models.scene import REPO_ROOT, header_info

    s = scene("scissors", "leap")
    a, b = s.write(tmp_path / "a.xml"), s.write(tmp_path / "b.xml")
    text = a.read_text()
    assert a.read_bytes() == b.read_bytes() == build_scene("scissors", "leap").write(tmp_path / "c.xml").read_bytes()
    info = header_info(text)
    prov = info["provenance"]
    assert info["schema"]["name"] == "scene" and prov["stage"] == "scene" and prov["package_version"] == __version__
    assert prov["config"]["task"] == "scissors" and prov["config"]["hand"] == "leap"
    assert prov["config"]["object_scale"] == 2.0 and prov["config"]["visual"] is True
    inputs = {i["path"]: i["sha256"] for i in prov["inputs"]}
    for rel in ("assets/hands/leap/hand.yaml", "assets/hands/leap/leap_right.xml",
                "assets/objects/scissors/object.yaml", "assets/objects/scissors/top_ring.stl"):
        assert inputs[rel] == sha256_of(REPO_ROOT / rel), rel
    import re
    from pathlib import Path

    files = {Path(f).relative_to(REPO_ROOT).as_posix() for f in re.findall(r'\bfile="([^"]*)"', s.xml)}
    assert len(files) >= 7 and files <= set(inputs)  # every mesh file the MJCF references
    assert text.index("regrind-header:") < text.index("<mujoco")
    assert mujoco.MjModel.from_xml_path(str(a)).nq == s.nq
    assert PinScene.from_file(a) is not None
