"""regrind-synth: the hand model, the scripted motions against the task spec (object API), contact
and penetration bounds against the exact object meshes, and the capture folder it renders."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import trimesh

from stages.common.artifacts import read_json
from stages.common.cameras import cameras_from_calibration, make_rig
from stages.common.demo import read_demo
from stages.common.geometry import quat_to_mat
from stages.common.keypoints import bone_lengths, wrist_frame
from stages.synth import hand as H
from stages.synth import ik
from stages.synth.contact import ObjectField, exact_signed_distance, mesh_signed_distance
from stages.synth.render import NoiseModel, render_capture
from stages.synth.tasks import make_motion

CONTACT_MAX = 0.005      # [m] skin gap of a contacting keypoint
PENETRATION_MAX = 0.003  # [m] deepest allowed skin penetration


@pytest.fixture(scope="module")
def scissors():
    return make_motion("scissors")


@pytest.fixture(scope="module")
def screwdriver():
    return make_motion("screwdriver")


@pytest.fixture(scope="module", params=["scissors", "screwdriver"])
def motion(request, scissors, screwdriver):
    return {"scissors": scissors, "screwdriver": screwdriver}[request.param]


# ------------------------------------------------------------------------------------ hand


def test_hand_forward_kinematics_frame_and_proportions():
    rng = np.random.default_rng(0)
    lim = H.JOINT_LIMITS
    q = rng.uniform(lim[:, 0], lim[:, 1], (50, 20))
    from scipy.spatial.transform import Rotation

    R = Rotation.random(50, random_state=1).as_matrix()
    p = rng.normal(size=(50, 3)) * 0.2
    kp = H.forward(R, p, q)
    # the model's wrist frame is the shared convention's wrist frame, for any pose
    Rw, pw = wrist_frame(kp)
    assert np.abs(Rw - R).max() < 1e-9 and np.abs(pw - p).max() < 1e-12
    # bone lengths do not depend on the pose; adult proportions
    L = bone_lengths(kp)
    assert np.ptp(L, axis=0).max() < 1e-12
    kp0 = H.forward_local(np.zeros(20))
    assert np.linalg.norm(kp0[9] - kp0[0]) == pytest.approx(0.090)                 # palm
    assert 0.17 < np.linalg.norm(kp0[12] - kp0[0]) < 0.20                           # hand length
    # flexion curls towards the palm (+z of the wrist frame), abduction of the index towards the little finger
    q1 = np.zeros(20)
    q1[5:8] = [0.5, 0.5, 0.5]
    assert H.forward_local(q1)[8, 2] > 0.02
    q2 = np.zeros(20)
    q2[4] = 0.3
    assert H.forward_local(q2)[8, 1] > kp0[8, 1] + 0.01


def test_hand_limits_are_anatomical():
    lim = dict(zip(H.JOINT_NAMES, H.JOINT_LIMITS, strict=True))
    assert np.degrees(lim["index_mcp_flex"][1]) == pytest.approx(90, abs=1)
    assert np.degrees(lim["index_pip_flex"][1]) == pytest.approx(110, abs=1)
    assert np.degrees(lim["middle_dip_flex"][1]) == pytest.approx(80, abs=1)
    assert np.degrees(lim["ring_mcp_abd"]).tolist() == pytest.approx([-20, 20], abs=1)
    assert lim["index_pip_flex"][0] == 0.0 and lim["thumb_ip_flex"][0] < 0


# ------------------------------------------------------------------------------------ contact model


def test_exact_signed_distance_matches_analytic_box():
    box = trimesh.creation.box(extents=[0.04, 0.02, 0.01])
    pts = np.array([[0.0, 0.0, 0.0], [0.03, 0.0, 0.0], [0.0, 0.0, 0.012], [0.025, 0.015, 0.0], [0.018, 0.0, 0.0]])
    want = np.array([-0.005, 0.01, 0.007, np.hypot(0.005, 0.005), -0.002])
    assert mesh_signed_distance(box, pts) == pytest.approx(want, abs=1e-12)


def test_fast_field_agrees_with_exact_distance(scissors):
    obj = scissors.obj
    fld = ObjectField(obj)
    rng = np.random.default_rng(3)
    pos, quat = obj.default_pose()
    pts = rng.uniform([-0.13, -0.05, -0.005], [0.09, 0.05, 0.03], (300, 3))
    exact = exact_signed_distance(obj, pts, pos, quat, 0.4)
    fast = fld.signed_distance(pts, pos, quat, 0.4)
    near = np.abs(exact) < 0.02
    assert near.sum() > 50
    outside = near & (exact > 0)
    assert np.abs(fast - exact)[outside].max() < 6e-4
    assert np.all(fast[near & (exact <= 0)] < exact[near & (exact <= 0)] + 6e-4)   # inside: never shallower
    assert np.all(np.sign(fast[np.abs(exact) > 1e-3]) == np.sign(exact[np.abs(exact) > 1e-3]))


def test_ik_recovers_a_reachable_pose():
    """Fingertip targets taken from a known pose within the limits (the analytic answer)."""
    rng = np.random.default_rng(4)
    lim = H.JOINT_LIMITS
    q_true = H.RELAXED + rng.uniform(-0.2, 0.2, 20)
    q_true = np.clip(q_true, lim[:, 0] + 0.05, lim[:, 1] - 0.05)
    kp = H.forward_local(q_true)
    targets = ik.Targets(points=[(k, kp[k], 1.0) for k in (2, 4, 6, 8, 10, 12, 14, 16, 18, 20)])
    sol = ik.solve(targets, ik.Scene(table=False), np.eye(3), np.zeros(3), H.RELAXED, w_ref=1e-5)
    assert sol.max_point_error < 5e-4
    assert H.within_limits(sol.q)


def test_thumb_opposes_every_finger():
    """Pad-to-pad pinch (tip centres 16 mm apart = two finger radii) reachable with the index,
    middle and ring fingers (the little finger comes within ~6 mm)."""
    from scipy.optimize import least_squares

    for tip in (8, 12, 16):
        def res(q, tip=tip):
            k = H.forward_local(q)
            return np.r_[np.linalg.norm(k[4] - k[tip]) - 2 * H.FINGER_RADIUS, 1e-3 * (q - H.RELAXED)]

        s = least_squares(res, H.RELAXED, bounds=(H.JOINT_LIMITS[:, 0], H.JOINT_LIMITS[:, 1]), max_nfev=30)
        k = H.forward_local(s.x)
        assert np.linalg.norm(k[4] - k[tip]) < 2 * H.FINGER_RADIUS + 0.003


# ------------------------------------------------------------------------------------ motions


def test_motion_hand_consistent(motion):
    assert motion.rate_hz == 30.0
    assert np.allclose(np.diff(motion.t), 1 / 30)
    assert motion.t[-1] <= 12.0
    L = bone_lengths(motion.keypoints)
    assert np.ptp(L, axis=0).max() < 1e-9
    assert H.within_limits(motion.q, tol=1e-9)
    Rw, pw = wrist_frame(motion.keypoints)
    assert np.abs(Rw - motion.wrist_R).max() < 1e-8 and np.abs(pw - motion.wrist_p).max() < 1e-10
    # object quaternions unit and sign-continuous (no flips between frames)
    assert np.allclose(np.linalg.norm(motion.object_quat, axis=-1), 1.0)
    assert np.all(np.sum(motion.object_quat[1:] * motion.object_quat[:-1], axis=-1) > 0.99)
    # smooth: no keypoint jumps more than 2 cm between frames (0.6 m/s)
    assert np.linalg.norm(np.diff(motion.keypoints, axis=0), axis=-1).max() < 0.02


def test_object_starts_resting_on_table(motion):
    obj = motion.obj
    pos0, quat0 = motion.object_pos[0], motion.object_quat[0]
    assert pos0[2] == pytest.approx(obj.rest_height, abs=1e-12)
    assert quat_to_mat(quat0)[:, 2] == pytest.approx([0, 0, 1], abs=1e-12)   # body z up
    # resting: the lowest mesh point touches z = 0
    pp, pq = obj.part_poses(pos0, quat0, None if motion.object_joint is None else motion.object_joint[0])
    low = min(((m.vertices @ quat_to_mat(pq[k]).T) + pp[k])[:, 2].min()
              for k, name in enumerate(obj.parts) for m in obj.visual_meshes()[name])
    assert low == pytest.approx(0.0, abs=1e-6)


def test_scissors_task_spec(scissors):
    m, obj = scissors, scissors.obj
    theta = m.object_joint
    lifted = m.object_pos[:, 2] > obj.rest_height + 0.05
    blades = obj.blade_axes_world(m.object_pos, m.object_quat, theta)       # (T, 2, 3) bottom, top
    minus_y = np.array([0.0, -1.0, 0.0])
    # open-close cycles while lifted with the (bottom) blade along world -y
    cycles, opened = 0, False
    for i in np.flatnonzero(lifted):
        if theta[i] >= np.radians(30):
            assert blades[i, 0] @ minus_y > np.cos(np.radians(5))
            assert blades[i, 1] @ minus_y > np.cos(theta[i] + 1e-6)
            opened = True
        if opened and theta[i] < np.radians(3):
            cycles, opened = cycles + 1, False
    assert cycles >= 2
    assert theta.max() <= obj.hinge.range[1] and theta.min() >= obj.hinge.range[0]
    # the hook grasp: thumb in the top half's ring, index, middle and ring fingers in the bottom
    # half's (ring centre (-0.078, +-0.022), inner semi-axes 0.036 x 0.0105, 8 mm thick, in the part
    # frame): every contacting tip inside its hole at the pickup, the thumb 6 mm deep and towards
    # the pivot (the pinch across the rings); once lifted and turned the three fingers pass
    # through the bottom ring (DIP inside the hole, tip below the ring's underside, z < -8 mm, by
    # more than a finger radius), the tips no further towards the far band than the hole's centre
    # line (y < 0.022)
    grasped = m.contact[:, 4]
    pick = int(np.flatnonzero(grasped)[0])
    pp, pq = obj.part_poses(m.object_pos, m.object_quat, theta)

    def local(k, part):
        R = quat_to_mat(pq[:, part])
        return np.einsum("nji,nj->ni", R, m.keypoints[:, k] - pp[:, part])

    def in_hole(p, y_c):
        return ((p[..., 0] + 0.078) / 0.036) ** 2 + ((p[..., 1] - y_c) / 0.0105) ** 2 < 1.0

    thumb = local(4, 1)[grasped]
    assert in_hole(thumb, -0.022).all() and np.abs(thumb[:, 2]).max() < 0.012
    assert set(np.flatnonzero(m.contact[pick])) == {4, 8, 12, 16}
    # the pinch: the thumb's pad (8 mm) within 1 mm of the wall nearer the pivot (y = -0.0115)
    assert local(4, 1)[pick, 2] < 0.003 and abs(-0.0115 - local(4, 1)[pick, 1] - 0.008) < 0.001
    through = lifted & (m.t >= m.script.t_turn[1])
    for tip in (8, 12, 16):
        assert in_hole(local(tip, 0)[pick], 0.022) and abs(local(tip, 0)[pick, 2]) < 0.012
        dip, end = local(tip - 1, 0)[through], local(tip, 0)[through]
        assert in_hole(dip, 0.022).all()
        assert end[:, 2].max() < -0.008 - 0.008 and end[:, 1].max() < 0.022
    # three fingers spread along the handle: the outer two tips >= 25 mm apart along body x
    assert np.ptp(local(8, 0)[lifted][:, 0] - local(16, 0)[lifted][:, 0]) < 0.01
    assert np.abs(local(16, 0)[lifted][:, 0] - local(8, 0)[lifted][:, 0]).min() > 0.025


def test_screwdriver_task_spec(screwdriver):
    m, obj = screwdriver, screwdriver.obj
    axis = obj.long_axis_world(m.object_quat)        # body +y (towards the tip)
    upright = axis @ np.array([0.0, 0.0, -1.0]) > np.cos(np.radians(5))
    assert upright.sum() > 60
    # spin about +z accumulated while upright: unwrap the heading of body x
    bx = quat_to_mat(m.object_quat)[:, :, 0]
    heading = np.unwrap(np.arctan2(bx[:, 1], bx[:, 0]))
    idx = np.flatnonzero(upright)
    assert np.all(np.diff(idx) == 1)                 # one upright stretch
    assert abs(heading[idx[-1]] - heading[idx[0]]) > 2 * np.pi
    # lifted clear of the table while upright (the tip is the lowest point)
    tip = m.object_pos + 0.12 * axis
    assert tip[upright, 2].min() > 0.02


def test_contacts_and_penetration_against_exact_meshes(motion):
    """Contacting keypoints within 5 mm of the surface (skin gap = distance - finger radius);
    nothing on the finger centre lines (nor the palm, 12 mm thick each side) more than 3 mm inside
    the object or the table."""
    obj = motion.obj
    fld = ObjectField(obj)
    joint = motion.object_joint
    T = len(motion.t)
    worst_pen, worst_contact = np.inf, 0.0
    for i in range(T):
        th = None if joint is None else joint[i]
        pts = H.bone_points(motion.keypoints[i])
        gaps = fld.signed_distance(pts, motion.object_pos[i], motion.object_quat[i], th) - H.FINGER_RADIUS
        palm = ik.palm_points(motion.keypoints[i])
        palm_gaps = fld.signed_distance(palm, motion.object_pos[i], motion.object_quat[i], th) - ik.PALM_RADIUS
        worst_pen = min(worst_pen, gaps.min(), palm_gaps.min(), (pts[:, 2] - H.FINGER_RADIUS).min(),
                        (palm[:, 2] - ik.PALM_RADIUS).min())
    assert worst_pen > -PENETRATION_MAX + 6e-4       # fast field, with its error bound
    # exact mesh distances at every 10th frame: contacts and the closest finger points
    for i in range(0, T, 10):
        th = None if joint is None else joint[i]
        idx = np.flatnonzero(motion.contact[i])
        pts = H.bone_points(motion.keypoints[i])
        fast = fld.signed_distance(pts, motion.object_pos[i], motion.object_quat[i], th)
        close = pts[np.argsort(fast)[:4]]
        d = exact_signed_distance(obj, np.concatenate([motion.keypoints[i, idx], close]),
                                  motion.object_pos[i], motion.object_quat[i], th) - H.FINGER_RADIUS
        worst_pen = min(worst_pen, d.min())
        if len(idx):
            worst_contact = max(worst_contact, np.abs(d[: len(idx)]).max())
    assert worst_pen > -PENETRATION_MAX
    assert worst_contact < CONTACT_MAX
    assert motion.contact.any()


def test_object_follows_the_grasp(motion):
    """Once the object is 4 cm up and turned the wrist is rigid in the (root) object frame (the
    scissors' hook grasp moves the wrist 11 mm down as the fingers push through the ring, over the
    turn's second half)."""
    post = (motion.contact.any(axis=1) & (motion.object_pos[:, 2] > motion.obj.rest_height + 0.04)
            & (motion.t >= motion.script.t_turn[1]))
    R_o = quat_to_mat(motion.object_quat[post])
    rel_R = np.einsum("nji,njk->nik", R_o, motion.wrist_R[post])
    rel_p = np.einsum("nji,nj->ni", R_o, motion.wrist_p[post] - motion.object_pos[post])
    assert np.ptp(rel_R, axis=0).max() < 1e-9 and np.ptp(rel_p, axis=0).max() < 1e-9
    # and the object really moves with it from the pickup
    assert np.ptp(motion.object_pos[motion.contact.any(axis=1), 2]) > 0.1


# ------------------------------------------------------------------------------------ capture folder


def _read_jsonl(path):
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


@pytest.fixture(scope="module")
def capture(tmp_path_factory, scissors):
    out = tmp_path_factory.mktemp("cap") / "capture"
    render_capture(scissors, out, seed=0, preview=False)
    return out


def test_capture_folder_format_and_rates(capture, scissors):
    man = read_json(capture / "capture.json", "capture")
    data = man.data
    assert man.meta["task"] == "scissors" and man.meta["synthetic"] is True
    cams = cameras_from_calibration(json.loads((capture / data["calibration"]).read_text()))
    assert [c.id for c in cams] == list(data["detections"]) and len(cams) == 4
    assert all(c.image_size == (1280, 720) for c in cams)
    assert all(0.7 < np.linalg.norm(c.center - [0, 0, 0.1]) < 0.9 for c in cams)
    n_frames = n_dropped = n_kp = n_out = 0
    for cam in cams:
        recs = _read_jsonl(capture / data["detections"][cam.id])
        assert [r["frame"] for r in recs] == list(range(len(scissors.t)))
        assert np.allclose([r["timestamp"] for r in recs], scissors.t, atol=1e-6)
        clean = cam.project(scissors.keypoints)
        assert np.all(cam.in_image(clean))
        for r, c in zip(recs, clean, strict=True):
            n_frames += 1
            if r["keypoints"] is None:
                n_dropped += 1
                continue
            uvc = np.array(r["keypoints"])
            assert uvc.shape == (21, 3) and np.all((uvc[:, 2] >= 0) & (uvc[:, 2] <= 1))
            err = np.linalg.norm(uvc[:, :2] - c, axis=-1)
            n_kp += 21
            n_out += int((err > 20).sum())  # 5 sigma of the noisiest inliers
    assert abs(n_dropped / n_frames - 0.05) < 0.03
    assert abs(n_out / n_kp - 0.10) < 0.01
    assert data["noise"]["counts"]["dropped_frames"] == n_dropped
    gt = read_demo(capture / data["ground_truth"])
    assert gt.source == "synth" and gt.rate_hz == 30.0
    assert np.allclose(gt.hand_keypoints, scissors.keypoints) and np.allclose(gt.object_joint, scissors.object_joint)


def test_noiseless_detections_are_the_projections(tmp_path, scissors):
    out = tmp_path / "cap"
    render_capture(scissors, out, seed=1, noise=NoiseModel(pixel_sigma=0.0, outlier_rate=0.0, drop_rate=0.0),
                   calibration=make_rig(n=2), preview=False)
    data = read_json(out / "capture.json").data
    cams = cameras_from_calibration(json.loads((out / "calibration.json").read_text()))
    for cam in cams:
        uv = np.array([r["keypoints"] for r in _read_jsonl(out / data["detections"][cam.id])])[..., :2]
        assert np.abs(uv - cam.project(scissors.keypoints)).max() < 1e-3   # the files round to 1e-3 px


def test_mocap_csv_is_motive_style_with_offset_and_noise(capture, scissors):
    data = read_json(capture / "capture.json").data
    rows = list(csv.reader(open(capture / data["mocap"], newline="")))
    head = dict(zip(rows[0][::2], rows[0][1::2], strict=False))
    assert rows[0][:2] == ["Format Version", "1.23"]
    assert head["Rotation Type"] == "Quaternion" and head["Length Units"] == "Millimeters"
    assert float(head["Export Frame Rate"]) == 120.0 and rows[1] == []
    assert rows[2][1] == "Type" and rows[3][1] == "Name" and rows[4][1] == "ID"
    assert rows[5][2:] == ["Rotation"] * 4 + ["Position"] * 3 + ["Mean Marker Error", "Joint Angle"]
    assert rows[6][:9] == ["Frame", "Time (Seconds)", "X", "Y", "Z", "W", "X", "Y", "Z"]
    body = [r for r in rows[7:] if r[2]]
    tau = np.array([float(r[1]) for r in body])
    xyzw = np.array([[float(v) for v in r[2:6]] for r in body])
    pos_mm = np.array([[float(v) for v in r[6:9]] for r in body])
    joint_deg = np.array([float(r[10]) for r in body])
    assert np.allclose(np.diff(tau)[np.diff(tau) < 0.009], 1 / 120, atol=1e-6)
    pos, quat, joint = scissors.object_state(tau + data["mocap_time_offset_s"])
    err = pos_mm / 1000 - pos
    assert 0.0003 < err.std() < 0.0007 and np.abs(err.mean(0)).max() < 1e-4
    dots = np.abs(np.sum(xyzw[:, [3, 0, 1, 2]] * quat, axis=-1))
    ang = np.degrees(2 * np.arccos(np.clip(dots, 0, 1)))
    assert 0.15 < np.sqrt(np.mean(ang**2)) < 0.45
    assert np.degrees(joint).max() > 30 and np.abs(joint_deg - np.degrees(joint)).std() < 0.5
    assert -0.5 < data["mocap_time_offset_s"] < 0.0


def test_ingest_reads_the_capture(capture, scissors):
    ingest = pytest.importorskip("stages.ingest.capture")
    demo = ingest.load_capture(capture)
    assert demo.detections_uvc.shape == (len(scissors.t), 4, 21, 3)
    assert np.abs(demo.object_pos - scissors.object_pos).max() < 0.003
    assert np.abs(demo.object_joint - scissors.object_joint).max() < np.radians(2)


def test_deterministic_and_atomic(tmp_path, scissors):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    render_capture(scissors, a, seed=5)
    render_capture(scissors, b, seed=5)
    render_capture(scissors, c, seed=6, preview=False)
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert {str(f) for f in files} >= {"capture.json", "calibration.json", "mocap.csv", "ground_truth.mcap",
                                       "preview.png", "detections/cam0.jsonl"}
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    assert (a / "detections/cam0.jsonl").read_bytes() != (c / "detections/cam0.jsonl").read_bytes()
    # an existing folder is kept without force, replaced with it; no temporary folders remain
    from stages.common.errors import OutputExistsError

    with pytest.raises(OutputExistsError):
        render_capture(scissors, a, seed=6)
    assert (a / "mocap.csv").read_bytes() == (b / "mocap.csv").read_bytes()
    render_capture(scissors, a, seed=6, preview=False, force=True)
    assert (a / "mocap.csv").read_bytes() == (c / "mocap.csv").read_bytes()
    assert not (a / "preview.png").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b", "c"]


def test_cli_refuses_bad_input_before_any_work(tmp_path):
    from click.testing import CliRunner

    from stages.synth.cli import main

    out = tmp_path / "capture"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    r = CliRunner().invoke(main, ["--task", "scissors", "--out", str(out)])
    assert r.exit_code == 2 and "exists; pass --force" in r.output
    assert (out / "keep.txt").exists()
    r = CliRunner().invoke(main, ["--task", "scissors", "--out", str(tmp_path / "new"), "--outlier-rate", "1.5"])
    assert r.exit_code == 2 and "outlier-rate" in r.output and len(r.output.strip().splitlines()) == 1
    assert not (tmp_path / "new").exists()
    r = CliRunner().invoke(main, ["--task", "hammer", "--out", str(tmp_path / "new")])
    assert r.exit_code != 0 and not (tmp_path / "new").exists()
    # --force never replaces a file (e.g. a demo.mcap given by mistake) with a capture folder
    (tmp_path / "demo.mcap").write_bytes(b"keep")
    r = CliRunner().invoke(main, ["--task", "scissors", "--out", str(tmp_path / "demo.mcap"), "--force"])
    assert r.exit_code == 2 and "is a file; expected a folder" in r.output and len(r.output.strip().splitlines()) == 1
    assert (tmp_path / "demo.mcap").read_bytes() == b"keep"
    r = CliRunner().invoke(main, ["--task", "scissors", "--out", str(tmp_path / "new"), "--distance", "-0.8"])
    assert r.exit_code == 2 and "field '--distance': must be > 0 m" in r.output and not (tmp_path / "new").exists()
    # task options: KEY=NUMBER, and only the task script's own
    r = CliRunner().invoke(main, ["--task", "scissors", "--out", str(tmp_path / "new"), "--task-option", "roll"])
    assert r.exit_code == 2 and "expected KEY=NUMBER" in r.output and len(r.output.strip().splitlines()) == 1
    r = CliRunner().invoke(main, ["--task", "screwdriver", "--out", str(tmp_path / "new"), "--task-option", "roll=1"])
    assert r.exit_code == 2 and "the screwdriver script has no such option; its options: none" in r.output
    assert not (tmp_path / "new").exists()


def test_scissors_options_roll_and_the_tip_grasp(scissors):
    """``roll``: the scripted turn ends rolled about the blades' axis (body +x) by that much, the
    hand keeping its grasp in the object's frame (default -pi/2: upright, the finger ring below);
    ``hook=0``: the earlier fingertip grasp, thumb and middle tips only."""
    from scipy.spatial.transform import Rotation

    from stages.common.geometry import quat_to_mat
    from stages.synth.tasks import task_options

    assert task_options("scissors") == {"hook": 1.0, "roll": -np.pi / 2} and task_options("screwdriver") == {}
    rolled = make_motion("scissors", options={"roll": -1.2})
    R0, R1 = quat_to_mat(scissors.object_quat[-1]), quat_to_mat(rolled.object_quat[-1])
    np.testing.assert_allclose(R1, R0 @ Rotation.from_euler("x", -1.2 + np.pi / 2).as_matrix(), atol=1e-9)
    np.testing.assert_allclose(R0 @ np.array([1.0, 0, 0]), [0, -1, 0], atol=1e-9)  # blades to world -y either way
    np.testing.assert_allclose(R0 @ np.array([0, 1.0, 0]), [0, 0, -1], atol=1e-9)  # the bottom half's ring below
    # the wrist in the object's frame is the default's (the grasp is the same)
    np.testing.assert_allclose(R1.T @ rolled.wrist_R[-1], R0.T @ scissors.wrist_R[-1], atol=1e-9)
    np.testing.assert_array_equal(rolled.object_quat[0], scissors.object_quat[0])  # the same rest pose
    tip = make_motion("scissors", options={"hook": 0.0, "roll": 0.0})
    held = tip.contact.any(axis=1)
    assert set(np.flatnonzero(tip.contact[held].any(axis=0))) == {4, 12}
    np.testing.assert_allclose(quat_to_mat(tip.object_quat[-1]) @ np.array([0, 0, 1.0]), [0, 0, 1], atol=1e-9)  # flat
