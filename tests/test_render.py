"""regrind-render: offscreen pictures of a reference in its scene, checked against pinhole geometry."""

from __future__ import annotations

import numpy as np
import pytest

from stages.common.gl import RenderError


@pytest.fixture(scope="module")
def gl():
    from stages.common.gl import choose_backend, gl_context

    try:
        backend = choose_backend()
        gl_context(16, 16)
    except RenderError as e:
        pytest.skip(f"no headless OpenGL on this machine: {e}")
    return backend


@pytest.fixture(scope="module")
def scene():
    from stages.common.models.scene import build_scene

    return build_scene("scissors", "leap")


def _reference(scene, T: int, shift=(0.0, 0.0, 0.0)) -> tuple[dict, dict]:
    """A schema-valid reference: the scene's default pose, the object translated linearly from
    its default position by 0..shift over the T frames; every per-frame array from MuJoCo's
    kinematics of that qpos."""
    import mujoco

    m = scene.model
    d = mujoco.MjData(m)
    q0 = scene.default_qpos()
    qpos = np.repeat(q0[None], T, 0)
    qpos[:, scene.qpos_object.start:scene.qpos_object.start + 3] += np.linspace(0, 1, T)[:, None] * np.asarray(shift)
    palm = m.body(scene.cfg.palm_body).id
    obj_sites, hand_sites = scene.site_ids(scene.object_keypoint_sites), scene.site_ids(scene.hand_keypoint_sites)
    per_frame = {k: [] for k in ("wrist_pos", "wrist_quat", "object_keypoints", "robot_keypoints")}
    for q in qpos:
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        per_frame["wrist_pos"].append(d.xpos[palm].copy())
        per_frame["wrist_quat"].append(d.xquat[palm].copy())
        per_frame["object_keypoints"].append(d.site_xpos[obj_sites].copy())
        per_frame["robot_keypoints"].append(d.site_xpos[hand_sites].copy())
    arrays = {k: np.array(v) for k, v in per_frame.items()}
    ob = scene.qpos_object.start
    zeros = np.zeros(T)
    arrays.update(
        t=np.arange(T) / 120.0, qpos=qpos, wrist_qpos=qpos[:, :6], joint_pos=qpos[:, scene.qpos_hand],
        object_pos=qpos[:, ob:ob + 3], object_quat=qpos[:, ob + 3:ob + 7],
        object_joint=qpos[:, scene.qpos_hinge][:, 0] if scene.has_hinge else zeros,
        human_keypoints=arrays["robot_keypoints"] + [0.0, 0.0, 0.01], status=np.zeros(T, np.int64),
        flagged=np.zeros(T, bool), objective=zeros, laplacian_energy=zeros, max_penetration=zeros,
        iterations=np.ones(T, np.int64), solve_time=zeros)
    meta = dict(rate_hz=120.0, task=scene.task, hand=scene.hand, method="ik", object_scale=scene.object_scale,
                joint_names=list(scene.cfg.joints), keypoint_names=[k.human for k in scene.cfg.keypoints],
                pickup_index=0, use_index=T - 1)
    return arrays, meta


def test_free_camera_pose_matches_mujoco(gl, scene):
    """Our pinhole model of the free camera = the camera MuJoCo puts in its scene."""
    import mujoco

    from stages.render.render import free_camera_pose

    m = scene.model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    for lookat, dist, az, el in (((0.0, 0.0, 0.05), 0.8, 90.0, -45.0), ((0.1, -0.2, 0.3), 1.3, 217.0, -12.0)):
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:], cam.distance, cam.azimuth, cam.elevation = lookat, dist, az, el
        scn = mujoco.MjvScene(m, maxgeom=1000)
        mujoco.mjv_updateScene(m, d, mujoco.MjvOption(), None, cam, mujoco.mjtCatBit.mjCAT_ALL, scn)
        gc = mujoco.mjv_averageCamera(scn.camera[0], scn.camera[1])  # the two eyes; mono renders their mean
        pc = free_camera_pose(lookat, dist, az, el, float(m.vis.global_.fovy))
        np.testing.assert_allclose(pc.pos, gc.pos, atol=1e-5)
        np.testing.assert_allclose(pc.forward, gc.forward, atol=1e-5)
        np.testing.assert_allclose(pc.up, gc.up, atol=1e-5)
        assert np.tan(np.deg2rad(pc.fovy) / 2) == pytest.approx(gc.frustum_top / gc.frustum_near, rel=1e-5)


def test_marker_lands_at_its_pinhole_projection(gl, scene):
    """A magenta sphere drawn at known 3D points: the centroid of its pixels is the pinhole
    projection of the point (within a pixel), in every frame, with a fixed and a tracking camera."""
    from stages.render.render import CameraSpec, render_reference

    W, H = 160, 120
    arrays, meta = _reference(scene, 3, shift=(0.08, 0.05, 0.0))
    arrays["qpos"][:, 2] += 1.0  # the hand out of view: nothing hides the markers
    pts = np.array([[[0.02, -0.05, 0.04]], [[-0.06, 0.03, 0.02]], [[0.05, 0.06, 0.08]]])
    for camera in (CameraSpec(lookat=(0.0, 0.0, 0.05), distance=0.9, azimuth=100.0, elevation=-50.0),
                   CameraSpec(distance=0.9, azimuth=60.0, elevation=-35.0, track=True)):
        frames, cams = render_reference({**arrays, "meta": meta}, scene, width=W, height=H, frames=[0, 1, 2],
                                        camera=camera, markers=(), marker_radius=0.02,
                                        extra_points=[(pts, (1.0, 0.0, 1.0, 1.0))], return_camera=True)
        assert frames.shape == (3, H, W, 3) and frames.dtype == np.uint8
        for n in range(3):
            f = frames[n].astype(int)
            mask = (f[..., 0] - f[..., 1] > 40) & (f[..., 2] - f[..., 1] > 40)  # magenta, lit or shaded
            assert mask.sum() > 10, "marker not visible"
            vs, us = np.nonzero(mask)
            centroid = np.array([us.mean() + 0.5, vs.mean() + 0.5])
            want = cams[n].project(pts[n, 0], W, H)
            np.testing.assert_allclose(centroid, want, atol=1.0)
            if camera.track:  # the camera looks at the object: its origin projects to the image centre
                o = arrays["object_pos"][n]
                np.testing.assert_allclose(cams[n].project(o, W, H), [W / 2, H / 2], atol=1e-6)


def test_frames_differ_where_the_object_moved(gl, scene):
    """Object moved 10 cm along x between frames: pixels change around its two projections and
    nowhere far from them; the same qpos renders the same picture."""
    from stages.render.render import CameraSpec, render_reference

    W, H = 96, 72
    arrays, meta = _reference(scene, 2, shift=(0.10, 0.0, 0.0))
    # the hand out of the way (1 m up), so only the object (and its shadow) moves
    arrays["qpos"][:, 2] += 1.0
    camera = CameraSpec(lookat=(0.05, 0.0, 0.0), distance=0.8, azimuth=90.0, elevation=-89.0)
    frames, cams = render_reference({**arrays, "meta": meta}, scene, width=W, height=H, frames=[0, 1, 0],
                                    camera=camera, markers=(), return_camera=True)
    np.testing.assert_array_equal(frames[0], frames[2])
    diff = np.abs(frames[0].astype(int) - frames[1].astype(int)).sum(-1) > 30
    assert diff.sum() > 20
    vs, us = np.nonzero(diff)
    np.testing.assert_allclose(arrays["object_quat"][0], [1, 0, 0, 0], atol=1e-9)
    uv0, uv1 = (cams[n].project(arrays["object_pos"][n], W, H) for n in (0, 1))
    assert uv1[0] - uv0[0] > 10  # +x world is +u for this top view (azimuth 90: right = +x)
    # every changed pixel lies in the image box of the scissors in frame 0 or 1 (padded by 3 px),
    # the box from the documented object frame: blade tips x ~ +0.085 m, ring edges x ~ -0.12 m,
    # rings centred at y ~ +-0.022 m, at scale s; both boxes contain changed pixels
    s = scene.object_scale
    corners = np.array(np.meshgrid([-0.125 * s, 0.09 * s], [-0.045 * s, 0.045 * s], [0.0, 0.02 * s])).reshape(3, -1).T
    p = np.stack([us + 0.5, vs + 0.5], 1)
    inside = np.zeros(len(p), bool)
    for n in (0, 1):
        uv = cams[n].project(arrays["object_pos"][n] + corners, W, H)  # object_quat is identity here
        lo, hi = uv.min(0) - 3, uv.max(0) + 3
        here = np.all((p >= lo) & (p <= hi), 1)
        assert here.sum() > 5
        inside |= here
    assert inside.all(), p[~inside]


def test_scene_mismatch_and_bad_markers_are_one_line_errors(scene):
    from stages.common.errors import InputError
    from stages.render.render import render_reference

    arrays, meta = _reference(scene, 2)
    bad = {**arrays, "qpos": arrays["qpos"][:, :-1], "meta": meta}
    with pytest.raises(InputError, match="qpos.*nq = "):
        render_reference(bad, scene, width=32, height=24)
    with pytest.raises(InputError, match="markers"):
        render_reference({**arrays, "meta": meta}, scene, width=32, height=24, markers=("elbow",))


def test_backend_choice_and_missing_library_message(monkeypatch):
    from stages.common import gl

    monkeypatch.setenv("MUJOCO_GL", "bogus")
    with pytest.raises(RenderError, match="MUJOCO_GL"):
        gl.choose_backend()
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    monkeypatch.setattr(gl, "LIBRARIES", {**gl.LIBRARIES, "osmesa": ("libOSMesa_missing.so.9",)})
    with pytest.raises(RenderError, match="MUJOCO_GL=osmesa.*libosmesa6"):
        gl.choose_backend()
    monkeypatch.delenv("MUJOCO_GL")
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    monkeypatch.setattr(gl, "LIBRARIES", {"egl": ("libEGL_missing.so.9",), "osmesa": ("libOSMesa_missing.so.9",)})
    with pytest.raises(RenderError) as e:
        gl.choose_backend()
    msg = str(e.value)
    assert "\n" not in msg and "libegl1" in msg and "libosmesa6" in msg


def test_cli_writes_video_and_sheet_and_refuses_overwrite(gl, scene, tmp_path):
    import imageio.v2 as imageio
    from click.testing import CliRunner
    from PIL import Image

    from stages.common.artifacts import provenance, write_npz
    from stages.render.cli import main

    arrays, meta = _reference(scene, 24, shift=(0.05, 0.0, 0.05))
    ref = write_npz(tmp_path / "reference.npz", "reference", arrays, provenance("test", {}, [], 0), meta)
    out = tmp_path / "reference.mp4"
    args = [str(ref), "--out", str(out), "--width", "96", "--height", "72", "--fps", "30", "--sheet-frames", "4"]
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 0, r.output
    reader = imageio.get_reader(str(out))
    vid = np.array([f for f in reader])
    reader.close()
    assert vid.shape == (24 // 4, 72, 96, 3)  # 120 Hz reference at 30 fps: every 4th frame
    sheet = np.asarray(Image.open(out.with_suffix(".png")))
    assert sheet.shape[0] > 72 and sheet.shape[1] > 2 * 96
    # the video shows the rendered scene: mean colour close to a direct render of the same frames
    from stages.render.render import CameraSpec, render_reference

    direct = render_reference({**arrays, "meta": meta}, scene, width=96, height=72, frames=range(0, 24, 4),
                              camera=CameraSpec())
    assert np.abs(vid.astype(float).mean((0, 1, 2)) - direct.astype(float).mean((0, 1, 2))).max() < 4.0

    r = CliRunner().invoke(main, args)
    assert r.exit_code == 2
    lines = [s for s in r.output.splitlines() if s.strip()]
    assert len(lines) == 1 and "exists" in lines[0] and "--force" in lines[0]

    gif = tmp_path / "ref.gif"
    r = CliRunner().invoke(main, [str(ref), "--out", str(gif), "--width", "48", "--height", "36", "--stride", "8",
                                  "--no-sheet", "--no-markers", "--force"])
    assert r.exit_code == 0, r.output
    im = Image.open(gif)
    assert im.n_frames == 3 and im.size == (48, 36)
    assert not gif.with_suffix(".png").exists()


def test_scene_file_renders_like_the_built_scene(gl, scene, tmp_path):
    """The MJCF regrind-scene writes (relative mesh paths) gives the same picture as the Scene."""
    from stages.render.render import render_reference

    arrays, meta = _reference(scene, 2, shift=(0.03, 0.0, 0.0))
    path = scene.write(tmp_path / "scene.xml")
    a = render_reference({**arrays, "meta": meta}, scene, width=48, height=36, frames=[1])
    b = render_reference({**arrays, "meta": meta}, str(path), width=48, height=36, frames=[1])
    c = render_reference({**arrays, "meta": meta}, None, width=48, height=36, frames=[1])  # from meta task/hand
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)


def _hand_mask(scene, collision=None, W=96, H=72):
    """Pixels of the hand: the default pose rendered with the hand in place vs 1 m away."""
    from stages.render.render import CameraSpec, render_reference

    arrays, meta = _reference(scene, 1)
    away = {**arrays, "qpos": arrays["qpos"] + np.r_[0.0, 0.0, 1.0, np.zeros(scene.nq - 3)], "meta": meta}
    cam = CameraSpec(lookat=(0.0, 0.0, 0.1), distance=0.5, azimuth=90.0, elevation=-30.0)
    kw = dict(width=W, height=H, camera=cam, markers=(), collision=collision)
    here = render_reference({**arrays, "meta": meta}, scene, **kw)[0].astype(int)
    gone = render_reference(away, scene, **kw)[0].astype(int)
    return np.abs(here - gone).sum(-1) > 30


def test_wuji_vendor_meshes_render(gl):
    """The WUJI hand's visuals are the vendor meshes (aiowuji): they draw, and their silhouette
    matches the collision primitives' (shown automatically for a physics-only scene)."""
    pytest.importorskip("aiowuji")
    import mujoco

    from stages.common.models.scene import build_scene
    from stages.render.render import has_visual_geoms

    full, bare = build_scene("scissors", "wuji"), build_scene("scissors", "wuji", visual=False)
    assert np.sum(full.model.geom_type == mujoco.mjtGeom.mjGEOM_MESH) > 10
    assert has_visual_geoms(full.model) and not has_visual_geoms(bare.model)
    meshes, prims = _hand_mask(full), _hand_mask(bare)
    assert meshes.sum() > 150 and prims.sum() > 150
    iou = (meshes & prims).sum() / (meshes | prims).sum()
    assert iou > 0.5, iou
    # the visual scene with its collision geoms drawn too covers at least the meshes' pixels
    both = _hand_mask(full, collision=True)
    assert (both & meshes).sum() >= 0.9 * meshes.sum()


def test_cli_help_keeps_the_example_lines():
    from click.testing import CliRunner

    from stages.render.cli import main

    h = CliRunner().invoke(main, ["--help"]).output
    lines = [ln.strip() for ln in h.splitlines()]  # one example per line, not re-wrapped
    assert "regrind-render reference.npz --out ref.gif --width 320 --height 240 --stride 8 --no-markers" in lines


def test_rendering_reports_progress(gl, scene, monkeypatch):
    """Long renders show a progress bar (stages.common.cli.progress, shown on a terminal only)."""
    from stages.common import cli
    from stages.render.render import CameraSpec, render_reference

    calls = []
    real = cli.progress

    def watch(iterable, total=None, desc="", disable=None):
        calls.append((total, desc))
        return real(iterable, total=total, desc=desc, disable=disable)

    monkeypatch.setattr(cli, "progress", watch)
    arrays, meta = _reference(scene, 3)
    frames = render_reference({**arrays, "meta": meta}, scene, width=16, height=12, frames=[0, 1, 2],
                              camera=CameraSpec(distance=0.8), markers=())
    assert frames.shape == (3, 12, 16, 3) and calls == [(3, "render")]


def test_sheet_or_video_never_replaces_an_input(scene, tmp_path):
    """--sheet naming the reference or the scene is refused even with --force (it once turned the
    reference into a PNG), as are a sheet on the video's path, bad sizes and --episode on a plain
    reference; nothing is rendered or written and the inputs stay as they were."""
    from click.testing import CliRunner

    from stages.common.artifacts import provenance, sha256_of, write_npz
    from stages.render.cli import main

    arrays, meta = _reference(scene, 8)
    ref = write_npz(tmp_path / "reference.npz", "reference", arrays, provenance("test", {}, [], 0), meta)
    scene_xml = tmp_path / "scene.xml"
    scene.write(scene_xml)
    before = {p: sha256_of(p) for p in (ref, scene_xml)}
    out = tmp_path / "r.mp4"
    base = [str(ref), "--out", str(out), "--width", "32", "--height", "24", "--force"]
    for extra, expect in ((["--sheet", str(ref)], "reference.npz: output must end in .png"),
                          (["--sheet", str(scene_xml)], "scene.xml: output must end in .png"),
                          (["--sheet", str(out)], "--sheet is the --out video's path"),
                          (["--out", str(ref)], "video must end in .mp4 or .gif"),
                          (["--marker-radius", "-1"], "'--marker-radius': -1.0 is not in the range x>0"),
                          (["--distance", "nan"], "'--distance': nan is not a finite number"),
                          (["--sheet-frames", "0"], "'--sheet-frames': 0 is not in the range x>=1"),
                          (["--episode", "2"], "is not one")):
        r = CliRunner().invoke(main, base + extra)
        lines = [s for s in r.output.splitlines() if s.strip()]
        assert r.exit_code == 2 and len(lines) == 1 and expect in lines[0], (extra, r.output)
    assert {p: sha256_of(p) for p in (ref, scene_xml)} == before
    assert not out.exists() and not out.with_suffix(".png").exists()


def test_a_rollout_in_another_pairs_scene_is_named_by_file_and_episode(scene, tmp_path):
    """Errors about a rollouts.npz episode name the file and the episode (they read "the
    reference reference"); the episode's qpos is what is rendered."""
    from stages.common.artifacts import provenance, write_npz
    from stages.common.errors import InputError
    from stages.common.models.scene import build_scene
    from stages.render.render import load_rollout, render_reference

    arrays, meta = _reference(scene, 8)
    E, T = 2, 8
    ob = scene.qpos_object.start
    qpos = np.repeat(arrays["qpos"][None], E, 0)
    rollouts = write_npz(tmp_path / "rollouts.npz", "rollouts", {
        "object_pos": qpos[..., ob:ob + 3], "object_quat": qpos[..., ob + 3:ob + 7], "object_joint": np.zeros((E, T)),
        "qpos": qpos, "ref_index": np.tile(np.arange(T), (E, 1)), "length": np.array([T, 5]),
        "success": np.zeros(E, bool), "keypoint_error": np.zeros((E, T))}, provenance("test", {}, [], 0),
        {"task": "scissors", "hand": "leap", "policy": "zero-residual", "settings": "test", "dt_s": 1 / 30,
         "reference": str(tmp_path / "missing.npz")})
    one = load_rollout(rollouts, 1)
    assert one["qpos"].shape == (5, scene.nq) and one["source"].endswith("rollouts.npz (episode 1)")
    build_scene("screwdriver", "leap", visual=False).write(tmp_path / "screwdriver.xml")
    with pytest.raises(InputError, match=r"screwdriver\.xml: field 'task/hand': is a screwdriver-leap scene; the "
                       r"reference .*rollouts\.npz \(episode 1\) is scissors-leap"):
        render_reference(one, str(tmp_path / "screwdriver.xml"), width=32, height=24, frames=[0])
