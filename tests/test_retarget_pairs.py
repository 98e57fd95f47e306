"""Retargeting on the synthetic ground-truth demos of all four task-hand pairs (a 1 s contact-rich
slice at 120 Hz each), the baselines beside it, and the CLI end to end."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from stages.common import pairs
from stages.common.artifacts import provenance, read_npz
from stages.common.demo import Demo, write_demo
from stages.common.keypoints import wrist_frame
from stages.common.models.scene import build_scene
from stages.retarget.anchors import finger_ends
from stages.retarget.metrics import reference_metrics
from stages.retarget.model import SceneModel
from stages.retarget.pipeline import (
    detect_phases,
    prepare_inputs,
    reference_arrays,
    reference_meta,
    retarget_config,
    run_method,
)
from stages.retarget.solver import RetargetConfig

PAIRS = pairs.pairs()
SLICE_S = 1.0


@pytest.fixture(scope="module")
def motions():
    from stages.synth.tasks import make_motion

    return {task: make_motion(task) for task in pairs.tasks()}


def demo_of(m, t0=None, t1=None) -> Demo:
    d = Demo(t=m.t, object_pos=m.object_pos, object_quat=m.object_quat, rate_hz=m.rate_hz, source="synth",
             hand_keypoints=m.keypoints, object_joint=m.object_joint, task=m.task)
    if t0 is None:
        return d
    k = (d.t >= t0 - 1e-9) & (d.t <= t1 + 1e-9)
    return replace(d, t=d.t[k], object_pos=d.object_pos[k], object_quat=d.object_quat[k],
                   hand_keypoints=d.hand_keypoints[k],
                   object_joint=None if d.object_joint is None else d.object_joint[k])


def speeds(pos: np.ndarray, quat: np.ndarray, rate: float = 120.0) -> tuple[np.ndarray, np.ndarray]:
    """Per frame step the angular speed [rad/s] and linear speed [m/s] of a pose track (quat wxyz)."""
    r = Rotation.from_quat(np.asarray(quat)[:, [1, 2, 3, 0]])
    return (r[1:] * r[:-1].inv()).magnitude() * rate, np.linalg.norm(np.diff(pos, axis=0), axis=1) * rate


@pytest.mark.slow
@pytest.mark.parametrize("task,hand", PAIRS)
def test_interaction_mesh_on_synthetic_demo(motions, task, hand):
    m = motions[task]
    t0 = m.phases["approach"][1] - 0.2  # just before the grasp closes: grasp, pickup, lift
    demo = demo_of(m, t0, t0 + SLICE_S)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scene = build_scene(task, hand)
    model = SceneModel.from_scene(scene)
    cfg = retarget_config(task, scene.cfg)  # the pair's settings (hand.yaml retarget.<task>), as `make all`
    inp = prepare_inputs(demo, scene.obj, scene.cfg, scene.obj.scale, cfg.rate_hz)
    assert len(inp.t) == int(SLICE_S * 120) + 1
    pickup, use = detect_phases(task, inp.t, inp.object_qpos[:, :3], inp.object_qpos[:, 3:7], inp.object_joint)
    rows = {}
    for method in ("interaction-mesh", "no-depth", "ik", "ik-project"):
        res = run_method("interaction-mesh" if method == "no-depth" else method, model, scene.cfg, inp,
                         replace(cfg, depth_weight=0.0, wall_weight=0.0) if method == "no-depth" else cfg)
        arrays = reference_arrays(res, inp, model, scene.cfg)
        meta = reference_meta(task, scene.cfg, method, inp, model, res, cfg, pickup, use)
        rows[method] = reference_metrics(arrays, meta)
        if method == "interaction-mesh":
            im_arrays = arrays
        if method in ("interaction-mesh", "no-depth"):
            rows[method]["tip_depth_deficit_mm"] = depth_deficit(res, inp, scene.cfg)
    im, ik = rows["interaction-mesh"], rows["ik"]
    print(f"{task}/{hand}: " + "; ".join(f"{k}: pen max {r['penetration_max_mm']:.2f} mm, energy "
                                         f"{r['laplacian_energy_mean']:.3e}" for k, r in rows.items())
          + f"; contact distance median {im['contact_distance_median_mm']:.2f} mm")
    # contact preservation: the fingers the human holds on the object touch it (within a few mm;
    # without the term LEAP's stayed ~16 mm (scissors) / 3 mm (screwdriver) away)
    mask = im_arrays["contact_mask"]
    assert mask.shape == im_arrays["human_keypoints"].shape[:2] and mask.any()
    names = [n for n, c in zip(inp.keypoint_names, mask.any(0), strict=True) if c]
    assert "thumb_tip" in names and "middle_tip" in names
    cd = im_arrays["contact_distance"][mask]
    assert np.all(np.isfinite(cd)) and np.all(np.isnan(im_arrays["contact_distance"][~mask]))
    assert im["contact_distance_median_mm"] <= 3.0
    assert np.all(cd >= -2e-3)
    assert im["penetration_max_mm"] <= 2.0
    # the method's own objective: lower Laplacian energy than per-keypoint IK. With the fingertip
    # depth term (default) the contacting tips leave the human tip keypoints on purpose (towards the
    # human finger's end), which costs energy: measured 1.1x (WUJI screwdriver) to 12x (Allegro
    # screwdriver) the IK's, 1.7x LEAP scissors; printed above
    # (LEAP screwdriver: 1.17x. Its slice's first frame, the fingers just short of the handle,
    # settles in another local minimum since the wrist chain's base turned 45 degrees off the
    # spin's gimbal lock, and later frames stay by it; over the whole demo the energy is 1 % lower
    # than before the turn. The other pairs: 0.73-0.99x)
    # Where the IK goes into the object, though, it buys its energy with that: in the scissors' hook
    # grasp the human fingers pass through a ring 5 mm wider than they are, which the robots'
    # fingers fill or overfill, and there the IK goes 2.1 (LEAP), 7.8 (WUJI) and 14.4 mm (Allegro)
    # into the rings while the mesh keeps out at 1.25x, 3.0x and 1.15x the IK's energy
    # In the hook grasp's pinch pickup (the slice's stretch) the human thumb and fingertips press
    # the rings' walls, 16-20 mm fingers in 29-38 mm holes at 2x: the mesh, keeping the robot's
    # fingers out, costs 1.09x (Allegro) and 1.27x (LEAP) the IK's energy there, the IK itself
    # going nowhere into the rings (0.0 mm)
    bound = 1.2 if (task, hand) == ("screwdriver", "leap") else 1.0
    if task == "scissors":
        bound = 1.4
    if ik["penetration_max_mm"] > 1.0:
        bound = 4.0
    assert rows["no-depth"]["laplacian_energy_mean"] < bound * ik["laplacian_energy_mean"]
    if cfg.depth_weight > 0:
        # the contacting fingertips reach as deep along the human distal bone as the human finger's
        # end (the ground truth: the synthetic finger's end, tip keypoint + its radius); measured median
        # 0.2-0.6 mm with the term (p90 0.3-1.3 mm), 7-30 mm short without it (WUJI 1x, LEAP 2x)
        med, p90 = rows["interaction-mesh"]["tip_depth_deficit_mm"]
        assert med <= 2.0 and p90 <= 4.0
        assert rows["no-depth"]["tip_depth_deficit_mm"][0] >= 5.0
    assert im["joint_limit_violation_max"] <= 1e-9
    assert im["velocity_violation_frames"] == 0
    assert im["flagged_frames"] == 0
    # smooth: no frame-to-frame chatter. Measured 0.53-1.43x on AVX-512 and AVX2 OpenBLAS kernels
    # (OPENBLAS_CORETYPE=SkylakeX|Haswell); with each frame's own Delaunay graph (topology_window=1)
    # LEAP scissors was 2.44x on AVX2 (an edge at the ring fingertip flickering: tests/test_retarget_mesh.py)
    assert rows["no-depth"]["jerk_rms"] < 2.0 * ik["jerk_rms"]
    # the depth term pulls against the mesh and the rings' walls: more jerk than without it (LEAP
    # scissors 2,191 against 30 rad/s^3, where the depth ramps in over the slice's first frames),
    # but well below the per-keypoint IK's chatter (measured 0.0000-0.22x the IK's), except on the
    # scissors. With the pinch pickup the depth term alone reaches 2.5x the IK's on LEAP (3,071 rad/s^3), and
    # the fingertip wall term (LEAP only) 13.7x (16,620): the tips are pulled onto the rings' walls
    # as the held contacts ramp in over the slice's first 48 frames, most of it at frames 40-45 where
    # the ramps end. Over the whole reference the wall term leaves the finger jerk as it is
    # (110 against 109 krad/s^3 RMS) and raises the wrist's by 44 % (11.8 against 8.2), at the
    # contacts' approach (frames 110-123)
    bound = 0.5
    if task == "scissors":
        bound = 15.0 if cfg.wall_weight > 0 else 3.0
    assert im["jerk_rms"] < bound * ik["jerk_rms"]
    # no jolt where a contact starts or ends: the palm moves about as fast as the human hand does
    # (contacts approached ahead of the onset and released over many frames; before, LEAP scissors'
    # palm jumped at 13 rad/s and 2 m/s at the onsets while the human hand turned at < 1 rad/s)
    palm_w, palm_v = speeds(im_arrays["wrist_pos"], im_arrays["wrist_quat"])
    hr, hp = wrist_frame(inp.human_keypoints21)
    human_w, human_v = speeds(hp, Rotation.from_matrix(hr).as_quat()[:, [3, 0, 1, 2]])
    print(f"  palm max {palm_w.max():.2f} rad/s {palm_v.max():.2f} m/s; human hand {human_w.max():.2f} rad/s "
          f"{human_v.max():.2f} m/s")
    assert palm_w.max() <= 2.0 * human_w.max() + 1.0
    assert palm_v.max() <= 2.0 * human_v.max() + 0.1
    for r in rows.values():  # the baselines' penetration is reported beside it
        assert np.isfinite(r["penetration_max_mm"])


def depth_deficit(res, inp, hand) -> tuple[float, float]:
    """Median and 90th percentile [mm] of how far short of the human finger's end (along the distal
    bone) the contacting robot fingertip sites stop, once the depth term has ramped in (a contact
    held from the slice's first frame is approached over contact_lead + contact_ramp frames)."""
    from stages.retarget.anchors import ends_beyond

    cfg = RetargetConfig()
    ends, u, tips = finger_ends(inp.keypoint_names, inp.human_keypoints, inp.human_keypoints21,
                                ends_beyond(hand, cfg.human_finger_radius * inp.scale))
    mask = res.contact_mask & tips[None]
    mask[:cfg.contact_lead + cfg.contact_ramp + 1] = False
    d = np.einsum("tki,tki->tk", u, ends - res.robot_keypoints)[mask]
    return tuple(float(x) for x in np.percentile(d, [50, 90]) * 1000)


def scissors_leap_approach(motions):
    """(scene, SceneModel, RetargetInputs) of LEAP scissors from 1 s before the approach ends to
    0.3 s after: the fingers reaching the rings."""
    m = motions["scissors"]
    t1 = m.phases["approach"][1]
    demo = demo_of(m, t1 - 1.0, t1 + 0.3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scene = build_scene("scissors", "leap")
    return scene, SceneModel.from_scene(scene), prepare_inputs(demo, scene.obj, scene.cfg, scene.obj.scale, 120.0)


@pytest.mark.slow
def test_contact_onsets_are_approached_smoothly(motions):
    """LEAP scissors from before the fingers reach the rings: with the contacts approached ahead of
    their onsets and released gradually the palm moves about as fast as the human hand; an abrupt
    onset (no lead, a 1-frame ramp, no release) is the jolt this replaced. The schedules are
    compared without the acceleration terms (which smooth an abrupt onset too); the default, with
    them, is as smooth."""
    scene, model, inp = scissors_leap_approach(motions)
    hr, hp = wrist_frame(inp.human_keypoints21)
    human_w, human_v = speeds(hp, Rotation.from_matrix(hr).as_quat()[:, [3, 0, 1, 2]])
    out = {}
    plain = dict(wrist_accel_weight=0.0, joint_accel_weight=0.0)
    for name, kw in (("smooth", plain), ("abrupt", dict(plain, contact_lead=0, contact_ramp=1, contact_release=0)),
                     ("default", {})):
        res = run_method("interaction-mesh", model, scene.cfg, inp, replace(RetargetConfig(), **kw))
        assert res.contact_mask[0].sum() < res.contact_mask.any(0).sum()  # onsets inside the slice
        out[name] = speeds(res.wrist_pos, res.wrist_quat)
    print({k: (round(float(w.max()), 2), round(float(v.max()), 2)) for k, (w, v) in out.items()},
          "human", round(float(human_w.max()), 2), round(float(human_v.max()), 2))
    # measured: smooth 1.13 rad/s, 0.43 m/s; abrupt 11.4 rad/s, 1.7 m/s; default 1.19 rad/s, 0.43 m/s;
    # the human hand 0 rad/s, 0.27 m/s (the palm still turns to bring the fingers onto the rings).
    # (With the wrist chain along the fingers, before its base turned 45 degrees, smooth was 1.42
    # rad/s and the acceleration terms brought it to 1.16: now the schedule alone is that smooth)
    # With the pinch pickup (the thumb 6 mm deeper in its ring, against the wall nearer the pivot)
    # the palm turns faster to reach in: smooth 3.17 rad/s, 0.50 m/s; abrupt 8.9 rad/s, 2.55 m/s;
    # default 1.83 rad/s, 0.46 m/s
    w, v = out["smooth"]
    assert w.max() <= 2.0 * human_w.max() + 3.5 and v.max() <= 2.0 * human_v.max() + 0.3
    assert out["abrupt"][0].max() > 2.5 * w.max() and out["abrupt"][1].max() > 2.0 * v.max()
    assert out["default"][0].max() < 1.1 * w.max() and out["default"][1].max() <= v.max() * 1.1


@pytest.mark.slow
def test_wall_term_ramped_from_its_switch_keeps_the_palm_from_jumping(motions):
    """LEAP scissors' pair settings (the fingertip wall term on) over the approach: taking the wall
    term's approach offset when its weight turns on (``wall_ramp_from_on``) instead of when the
    contact's window opened, much earlier, keeps the palm from jumping to the wall anchor at the
    switch (README "Fingertip walls", the known defect)."""
    scene, model, inp = scissors_leap_approach(motions)
    cfg = retarget_config("scissors", scene.cfg)
    assert cfg.wall_weight > 0 and not cfg.wall_ramp_from_on  # the shipped policy's reference
    v = {}
    for flag in (False, True):
        res = run_method("interaction-mesh", model, scene.cfg, inp, replace(cfg, wall_ramp_from_on=flag))
        v[flag] = speeds(res.wrist_pos, res.wrist_quat)[1].max()
    print({k: round(float(x), 2) for k, x in v.items()})
    # measured: 2.70 m/s from the window's opening, 1.39 from the switch (the whole demo's
    # reference: 2.58 and 0.86 m/s; the human hand 0.27 m/s here)
    assert v[True] < 0.65 * v[False]


@pytest.mark.slow
def test_cli_run_compare_plot(motions, tmp_path):
    from stages.retarget.cli import main

    m = motions["scissors"]
    demo_path = tmp_path / "demo.mcap"
    write_demo(demo_path, demo_of(m), provenance("synth"))
    runner = CliRunner()
    outs = []
    for method in ("interaction-mesh", "ik"):
        out = tmp_path / f"{method}.npz"
        r = runner.invoke(main, ["run", str(demo_path), "--task", "scissors", "--hand", "leap", "--out", str(out),
                                 "--method", method, "--frames", "12"])
        assert r.exit_code == 0, r.output
        outs.append(out)
    art = read_npz(outs[0], "reference")
    assert art.data["qpos"].shape == (12, 6 + 16 + 7 + 1)
    assert art.meta["method"] == "interaction-mesh" and art.meta["object_scale"] == 2.0
    # refuses to overwrite without --force
    r = runner.invoke(main, ["run", str(demo_path), "--task", "scissors", "--hand", "leap", "--out", str(outs[0]),
                             "--frames", "12"])
    assert r.exit_code == 2 and "error:" in r.output
    r = runner.invoke(main, ["compare", *map(str, outs), "--out", str(tmp_path / "cmp")])
    assert r.exit_code == 0, r.output
    assert "penetration" in r.output and (tmp_path / "cmp" / "compare.png").stat().st_size > 1000
    r = runner.invoke(main, ["plot", str(outs[0]), "--frame", "5", "--out", str(tmp_path / "plots")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "plots" / "mesh_frame00005.png").stat().st_size > 1000
    assert (tmp_path / "plots" / "trajectories.png").stat().st_size > 1000


@pytest.mark.parametrize("hand", pairs.hands())
def test_pinocchio_kinematics_match_mujoco_on_the_scene(hand):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scene = build_scene("scissors", hand)
    pm = SceneModel.from_scene(scene)
    mm = SceneModel(pm.m, scene.cfg, kinematics="mujoco")
    q = scene.default_qpos()
    rng = np.random.default_rng(0)
    qv = q[pm.qadr] + np.r_[rng.normal(0, 0.02, 3), rng.normal(0, 0.3, 3), np.zeros(pm.n - 6)]
    qv[6:] = np.clip(qv[6:] + rng.normal(0, 0.3, pm.n - 6), pm.lower[6:], pm.upper[6:])
    qv[2] -= 0.12  # fingers near the object and table
    for s in (pm, mm):
        s.set_object(q[pm.obj_qadr:pm.obj_qadr + 3], q[pm.obj_qadr + 3:pm.obj_qadr + 7], 0.0)
        s.forward(qv)
    assert np.abs(pm.keypoints() - mm.keypoints()).max() < 1e-9
    assert np.abs(pm.keypoint_jacobians() - mm.keypoint_jacobians()).max() < 1e-9
    c1, c2 = pm.contacts(), mm.contacts()
    assert len(c1.phi) > 0 and np.abs(c1.jac - c2.jac).max() < 1e-9


@pytest.mark.slow
def test_cli_flags_infeasible_frames_and_strict_fails(motions, tmp_path):
    """The object teleports into the palm (faster than the hand's velocity bounds allow it to get
    out of the way): those frames are flagged, a warning is printed, exit 0; --strict exits 1."""
    from stages.retarget.cli import main

    m = motions["scissors"]
    d = demo_of(m)
    i0 = 40  # during the approach, hand above the scissors
    d.object_pos[i0 + 1:] = d.hand_keypoints[i0 + 1:, 9] - [0.0, 0.0, 0.01]  # into the palm at the middle MCP
    demo_path = tmp_path / "demo.mcap"
    write_demo(demo_path, d, provenance("synth"))
    args = ["run", str(demo_path), "--task", "scissors", "--hand", "leap", "--frames", str(4 * (i0 + 3)),
            "--out", str(tmp_path / "ref.npz")]
    runner = CliRunner()
    r = runner.invoke(main, args)
    assert r.exit_code == 0, r.output
    assert "warning:" in r.output and "flagged" in r.output
    art = read_npz(tmp_path / "ref.npz", "reference")
    flagged = np.nonzero(art.data["flagged"])[0]
    assert len(flagged) > 0 and flagged.min() >= 4 * i0 and art.meta["flagged_frames"] == flagged.tolist()
    r = runner.invoke(main, args + ["--force", "--strict"])
    assert r.exit_code == 1


def test_hand_yaml_retarget_settings_take_switches_as_true_or_false():
    """hand.yaml ``retarget.<task>``: a switch (``wall_ramp_from_on``) takes true/false, a number
    setting a number; either the other way is refused in one line naming the key."""
    from types import SimpleNamespace

    from stages.common.errors import InputError

    def hand(**kw):
        return SimpleNamespace(retarget={"scissors": kw}, path="hand.yaml")

    assert retarget_config("scissors", hand(wall_ramp_from_on=True)).wall_ramp_from_on is True
    assert retarget_config("scissors", hand(wall_weight=300)).wall_weight == 300
    for bad in ({"wall_ramp_from_on": 1}, {"wall_weight": True}):
        with pytest.raises(InputError, match=f"retarget.scissors.{next(iter(bad))}"):
            retarget_config("scissors", hand(**bad))
