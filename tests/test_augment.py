"""Trajectory augmentation: blend weight, the transforms (analytic and vs MuJoCo kinematics),
velocities vs finite differences, seed determinism, and the regrind-augment CLI."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from reference_helpers import write_still_reference as _write_reference

from stages.common import augmentation as aug
from stages.common.geometry import axis_angle_to_quat, quat_angle, quat_mul, quat_to_mat, rot_z


def test_blend_weight():
    tp, tu = 1.0, 3.0
    t = np.array([0.0, 0.999, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0])
    w = np.asarray(aug.blend_weight(t, tp, tu))
    np.testing.assert_allclose(w, [1, 1, 1, 0.75, 0.5, 0.25, 0, 0], atol=1e-6)
    wr = np.asarray(aug.blend_weight_rate(t, tp, tu))
    np.testing.assert_allclose(wr, [0, 0, 0, -0.5, -0.5, -0.5, 0, 0], atol=1e-6)


def test_sample_offsets_ranges_and_determinism():
    keys = jax.random.split(jax.random.PRNGKey(3), 2000)
    off = jax.vmap(lambda k: aug.sample_offsets(k, 0.05, np.deg2rad(30)))(keys)
    dp, dpsi = np.asarray(off.dp), np.asarray(off.dpsi)
    assert np.all(dp[:, 2] == 0) and np.abs(dp[:, :2]).max() <= 0.05 and np.abs(dpsi).max() <= np.deg2rad(30) + 1e-6
    assert np.abs(dp[:, :2]).max() > 0.048 and np.abs(dpsi).max() > np.deg2rad(29)  # covers the range
    again = jax.vmap(lambda k: aug.sample_offsets(k, 0.05, np.deg2rad(30)))(keys)
    np.testing.assert_array_equal(np.asarray(again.dp), dp)


def test_transforms_analytic():
    p_obj = np.array([0.1, -0.2, 0.05])
    off = aug.Offsets(jnp.array([0.03, -0.04, 0.0]), jnp.float32(np.pi / 2))
    # w = 1: a point 1 m along +x from the object rotates to +y, then shifts by dp
    x = p_obj + np.array([1.0, 0.0, 0.3])
    got = np.asarray(aug.transform_points(jnp.asarray(x), jnp.asarray(p_obj), 1.0, off))
    np.testing.assert_allclose(got, p_obj + np.array([0.0, 1.0, 0.3]) + [0.03, -0.04, 0.0], atol=1e-6)
    # w = 0.5: half the yaw and half the offset
    got = np.asarray(aug.transform_points(jnp.asarray(x), jnp.asarray(p_obj), 0.5, off))
    want = rot_z(np.pi / 4) @ np.array([1.0, 0, 0.3]) + p_obj + 0.5 * np.array([0.03, -0.04, 0])
    np.testing.assert_allclose(got, want, atol=1e-6)
    # object: position shifts, orientation pre-multiplied by Rz(w dpsi); the object itself does not orbit
    q = axis_angle_to_quat(np.array([0.3, -0.2, 0.5]))
    p2, q2 = aug.transform_object(jnp.asarray(p_obj), jnp.asarray(q), 0.5, off)
    np.testing.assert_allclose(np.asarray(p2), p_obj + 0.5 * np.array([0.03, -0.04, 0]), atol=1e-7)
    np.testing.assert_allclose(quat_to_mat(np.asarray(q2)), rot_z(np.pi / 4) @ quat_to_mat(q), atol=1e-6)
    # w = 0: identity
    got = np.asarray(aug.transform_points(jnp.asarray(x), jnp.asarray(p_obj), 0.0, off))
    np.testing.assert_allclose(got, x, atol=1e-7)


def _smooth_reference(T=241, rate=120.0):
    """A moving object/wrist (analytic curves) in the dict form augment_frame reads."""
    t = np.arange(T) / rate
    p = np.stack([0.1 * np.sin(t), 0.05 * t, 0.02 + 0.1 * t ** 2], -1)
    aa = np.stack([0.3 * t, 0.2 * np.sin(2 * t), 0.8 * t], -1)
    q = axis_angle_to_quat(aa)
    w = p + np.array([0.0, 0.0, 0.12]) + 0.02 * np.stack([np.cos(t), np.sin(t), 0 * t], -1)
    return t, p, q, w


def test_velocities_match_finite_differences():
    from stages.common.geometry import object_velocities

    t, p, q, _ = _smooth_reference()
    v, om = object_velocities(t, p, q)
    tp, tu = t[60], t[180]
    off = aug.Offsets(jnp.array([0.04, -0.03, 0.0]), jnp.float32(np.deg2rad(25)))
    w = np.asarray(aug.blend_weight(t, tp, tu))
    wr = np.asarray(aug.blend_weight_rate(t, tp, tu))
    ps, qs = jax.vmap(lambda a, b, c: aug.transform_object(a, b, c, off))(jnp.asarray(p), jnp.asarray(q), jnp.asarray(w))
    vs, oms = jax.vmap(lambda a, b, c, d: aug.transform_velocity(a, b, c, d, off))(
        jnp.asarray(v), jnp.asarray(om), jnp.asarray(w), jnp.asarray(wr))
    v_fd, om_fd = object_velocities(t, np.asarray(ps, float), np.asarray(qs, float))
    # central differences are accurate away from the ends and the blend's corners
    corner = (np.abs(t - tp) < 2 / 120) | (np.abs(t - tu) < 2 / 120)
    ok = ~corner
    ok[:2] = ok[-2:] = False
    np.testing.assert_allclose(np.asarray(vs)[ok], v_fd[ok], atol=2e-3)
    np.testing.assert_allclose(np.asarray(oms)[ok], om_fd[ok], atol=5e-3)
    # and the augmented velocity differs from the unaugmented one by w' dp inside the blend
    mid = (t > tp + 0.05) & (t < tu - 0.05)
    np.testing.assert_allclose(np.asarray(vs)[mid] - v[mid], np.outer(wr[mid], [0.04, -0.03, 0.0]), atol=1e-5)


@pytest.fixture(scope="module")
def leap_scene():
    from stages.common.models.scene import build_scene

    return build_scene("scissors", "leap", visual=False)


def test_wrist_joints_reproduce_augmented_palm_pose(leap_scene):
    """augment_frame's wrist joints, put through MuJoCo kinematics, give the augmented palm pose."""
    from stages.env.reference import scene_layout

    m = leap_scene.mj_model()
    L = scene_layout(m, leap_scene.cfg.palm_body)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    q0 = leap_scene.default_qpos()
    oa = L.object_qadr
    # wrist angles as retargeted references have them: beyond [-pi, pi], ry past pi/2
    wrists = [rng.uniform(-0.8, 0.8, 3) for _ in range(3)] + [np.array([0.1, -7.6, 0.3]), np.array([2.9, 2.0, -3.5])]
    for k, wr in enumerate(wrists):
        qpos = q0.copy()
        qpos[:3] += rng.uniform(-0.1, 0.1, 3)
        qpos[3:6] = wr
        qpos[oa:oa + 3] += [0.05, -0.03, 0.1]
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        frame = {
            "qpos": jnp.asarray(qpos, jnp.float32), "wrist_pos": jnp.asarray(d.xpos[L.palm_body]),
            "wrist_quat": jnp.asarray(d.xquat[L.palm_body]), "object_pos": jnp.asarray(qpos[oa:oa + 3]),
            "object_quat": jnp.asarray(qpos[oa + 3:oa + 7]), "object_keypoints": jnp.zeros((50, 3)),
            "object_lin_vel": jnp.zeros(3), "object_ang_vel": jnp.zeros(3),
        }
        off = aug.Offsets(jnp.array([0.04, -0.05, 0.0]), jnp.float32(np.deg2rad(-28 + 14 * k)))
        out = aug.augment_frame(frame, 0.0, 1.0, 2.0, off, L.chain, oa)  # t < pickup: w = 1
        want_p = rot_z(float(off.dpsi)) @ (d.xpos[L.palm_body] - qpos[oa:oa + 3]) + qpos[oa:oa + 3] + np.asarray(off.dp)
        want_q = quat_mul(axis_angle_to_quat(np.array([0, 0, float(off.dpsi)])), d.xquat[L.palm_body])
        d.qpos[:] = np.asarray(out["qpos"], float)
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(d.xpos[L.palm_body], want_p, atol=1e-5)
        assert quat_angle(d.xquat[L.palm_body], want_q) < 1e-3
        # finger joints unchanged, object moved by dp
        np.testing.assert_allclose(np.asarray(out["qpos"])[6:oa], qpos[6:oa], atol=1e-6)
        np.testing.assert_allclose(np.asarray(out["qpos"])[oa:oa + 3], qpos[oa:oa + 3] + np.asarray(off.dp), atol=1e-6)
        # continuity: the joints stay next to the reference's (no 2 pi jumps, no Euler branch flip)
        assert np.abs(np.asarray(out["qpos"])[3:6] - qpos[3:6]).max() < 1.2


def test_cli_writes_samples_and_plot_deterministically(tmp_path, leap_scene):
    from click.testing import CliRunner

    from stages.augment.cli import main
    from stages.common.artifacts import read_npz

    ref = tmp_path / "reference.npz"
    arrays, meta = _write_reference(ref, leap_scene)
    leap_scene.write(tmp_path / "scene.xml")
    runner = CliRunner()
    outs = []
    for name, seed in (("a.npz", 0), ("b.npz", 0), ("c.npz", 1)):
        r = runner.invoke(main, [str(ref), "--out", str(tmp_path / name), "--seed", str(seed), "--num", "4"])
        assert r.exit_code == 0, r.output
        outs.append(read_npz(tmp_path / name, "augment"))
    assert (tmp_path / "a.png").stat().st_size > 1000
    a, b, c = (o.data for o in outs)
    for k in a:  # same seed, same samples
        np.testing.assert_array_equal(a[k], b[k])
    assert not np.allclose(a["dp"], c["dp"])
    assert a["qpos"].shape == (4, 90, arrays["qpos"].shape[1])
    # before pickup the object is shifted by the full dp; after use it is the reference again
    pick, use = meta["pickup_index"], meta["use_index"]
    np.testing.assert_allclose(a["object_pos"][:, 0] - arrays["object_pos"][0], a["dp"], atol=1e-6)
    np.testing.assert_allclose(a["object_pos"][:, use + 1:], np.broadcast_to(arrays["object_pos"][use + 1:], a["object_pos"][:, use + 1:].shape), atol=1e-6)
    assert 0 < a["blend_weight"][(pick + use) // 2] < 1
    # refuses to overwrite without --force
    r = runner.invoke(main, [str(ref), "--out", str(tmp_path / "a.npz")])
    assert r.exit_code == 2 and "exists" in r.output


def test_cli_same_bytes_for_references_that_differ_only_in_solve_time(tmp_path, leap_scene, monkeypatch):
    """A reference's solve_time is a measurement (differs between identical retarget runs): the
    sha256 that augment records for it leaves it out, so the augment files are byte-identical;
    any other change to the reference changes that hash."""
    from click.testing import CliRunner

    from stages.augment.cli import main
    from stages.common.artifacts import read_npz, sha256_of, write_npz
    from stages.inspect.summary import validate

    _write_reference(tmp_path / "base.npz", leap_scene)
    base = read_npz(tmp_path / "base.npz", "reference")
    runs = {}
    for name, solve_time, dz in (("run1", 0.01, 0.0), ("run2", 0.02, 0.0), ("moved", 0.01, 1e-6)):
        d = tmp_path / name
        d.mkdir()
        arrays = dict(base.data, solve_time=np.random.default_rng(len(runs)).uniform(0, solve_time, len(base.data["t"])))
        arrays["qpos"] = arrays["qpos"] + dz
        write_npz(d / "reference.npz", "reference", arrays, base.provenance, base.meta)
        leap_scene.write(d / "scene.xml")
        monkeypatch.chdir(d)  # the recorded input paths are the same relative ones
        r = CliRunner().invoke(main, ["reference.npz", "--out", "augment.npz", "--seed", "0", "--num", "2"])
        assert r.exit_code == 0, r.output
        runs[name] = d
    r1, r2, moved = runs["run1"], runs["run2"], runs["moved"]
    assert sha256_of(r1 / "reference.npz") != sha256_of(r2 / "reference.npz")
    assert (r1 / "augment.npz").read_bytes() == (r2 / "augment.npz").read_bytes()
    assert (r1 / "augment.png").read_bytes() == (r2 / "augment.png").read_bytes()
    inp = {i["path"]: i for i in read_npz(r1 / "augment.npz", "augment").provenance["inputs"]}["reference.npz"]
    assert inp["sha256_excludes"] == ["solve_time"]
    moved_inp = read_npz(moved / "augment.npz", "augment").provenance["inputs"][0]
    assert moved_inp["sha256"] != inp["sha256"]
    # inspect --validate recomputes the hash the same way: no "changed since" warning
    monkeypatch.chdir(r2)
    assert validate("augment.npz") == ([], [])
    monkeypatch.chdir(moved)  # run1's relative input path now names moved/reference.npz: a real change
    assert any("reference.npz has changed" in w for w in validate(r1 / "augment.npz")[1])


def test_cli_bad_scene_and_suffix_one_line(tmp_path, leap_scene):
    from click.testing import CliRunner

    from stages.augment.cli import main

    ref = tmp_path / "reference.npz"
    _write_reference(ref, leap_scene)
    (tmp_path / "bad.xml").write_text("<mujoco><worldbody>\n<body>\n")
    for args, match in ((["--scene", str(tmp_path / "bad.xml")], "does not load in MuJoCo"),
                        (["--scene", str(tmp_path / "none.xml")], "does not exist"),
                        (["--out", str(tmp_path / "a.mcap")], "output must end in .npz"),
                        (["--max-dxy", "-0.01"], "field '--max-dxy': is -0.01 m; expected 0 to 0.3 m"),
                        (["--max-dxy", "100"], "field '--max-dxy': is 100.0 m; expected 0 to 0.3 m"),
                        (["--max-dpsi", "nan"], "field '--max-dpsi'")):
        r = CliRunner().invoke(main, [str(ref), "--out", str(tmp_path / "a.npz")] + args)
        lines = [ln for ln in r.output.splitlines() if ln.strip()]
        assert r.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error: ") and match in lines[0], r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.xml", "reference.npz"]
    # the plot beside the output is not overwritten without --force either (refused before any work)
    (tmp_path / "a.png").write_bytes(b"keep")
    r = CliRunner().invoke(main, [str(ref), "--out", str(tmp_path / "a.npz")])
    assert r.exit_code == 2 and "a.png: exists" in r.output and not (tmp_path / "a.npz").exists()
    assert (tmp_path / "a.png").read_bytes() == b"keep"
