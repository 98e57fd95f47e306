"""Interaction-mesh retargeting: the analytic skeleton-hand case, Jacobians vs finite differences,
non-penetration, scaling, phase detection, failure handling."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stages.common.demo import Demo
from stages.common.errors import InputError
from stages.common.geometry import axis_angle_to_quat
from stages.common.keypoints import OPENPOSE_NAMES
from stages.common.models.hand_config import load_hand_config
from stages.retarget.mesh import InteractionMesh, delaunay_edges, laplacian_matrix, neighbor_laplacian
from stages.retarget.model import SceneModel
from stages.retarget.pipeline import detect_phases, prepare_inputs
from stages.retarget.problem import LaplacianTask, Linearization
from stages.retarget.solver import RetargetConfig, retarget_interaction_mesh

SKEL = Path(__file__).parent / "assets" / "skeleton_hand"
BOX_HALF = np.array([0.04, 0.03, 0.02])
BOX_POS = np.array([0.0, 0.0, 0.02])


@pytest.fixture(scope="module")
def skeleton():
    hand = load_hand_config(SKEL / "hand.yaml")
    return hand, SceneModel.from_xml(SKEL / "scene_box.xml", hand)


def box_keypoints(n=50, seed=0):
    rng = np.random.default_rng(seed)
    u = rng.uniform(-1, 1, (n, 3))
    ax = rng.integers(0, 3, n)
    u[np.arange(n), ax] = np.sign(u[np.arange(n), ax])
    return u * BOX_HALF + BOX_POS


def skeleton_demo(sm: SceneModel, T=48, height=0.085, seed=1):
    """Ground truth: robot (= human skeleton) joint trajectories, palm down above the box."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / 120.0
    q = np.zeros((T, sm.n))
    q[:, 0] = -0.04 + 0.2 * t
    q[:, 1] = 0.01 * np.sin(5 * t)
    q[:, 2] = height + 0.01 * np.sin(4 * t)
    q[:, 3] = np.pi
    q[:, 5] = 0.3 * np.sin(2 * t)
    amp = rng.uniform(-0.35, 0.35, sm.n - 6)
    ph = rng.uniform(0, 2 * np.pi, sm.n - 6)
    q[:, 6:] = amp * np.sin(6 * t[:, None] + ph)
    sm.set_object(BOX_POS, np.array([1.0, 0, 0, 0]))
    kp = []
    for i in range(T):
        sm.forward(q[i])
        kp.append(sm.keypoints())
    kp = np.array(kp)
    order = [OPENPOSE_NAMES.index(n) for n in sm.keypoint_names]
    kp21 = np.zeros((T, 21, 3))
    kp21[:, order] = kp
    return q, kp, kp21


def run_skeleton(skeleton, kp, kp21, cfg=None):
    hand, sm = skeleton
    T = len(kp)
    objq = np.broadcast_to(np.r_[BOX_POS, 1.0, 0, 0, 0], (T, 7))
    okp = np.broadcast_to(box_keypoints(), (T, 50, 3))
    return retarget_interaction_mesh(sm, hand, objq, None, okp, kp, kp21, cfg or RetargetConfig())


def test_skeleton_hand_recovers_the_demo_within_1mm(skeleton):
    hand, sm = skeleton
    q, kp, kp21 = skeleton_demo(sm)
    # ground truth is penetration-free
    sm.forward(q[0])
    assert sm.contacts().max_penetration == 0.0
    # lambda ||q_t - q_{t-1}||^2 makes the solution lag a moving target by ~ lambda * velocity, and
    # mu ||q_t - 2 q_{t-1} + q_{t-2}||^2 pulls it towards the constant-velocity prediction: with
    # lambda = 1e-4 and mu = 0 the skeleton tracks within 1 mm; the defaults (1e-3; mu 1 on the
    # wrist, 0.01 on the joints, whose fingers swing 0.35 rad at 1 Hz here) within 2 mm
    res = run_skeleton(skeleton, kp, kp21, RetargetConfig(smooth_weight=1e-4, wrist_accel_weight=0.0,
                                                          joint_accel_weight=0.0))
    err = np.linalg.norm(res.robot_keypoints - kp, axis=-1)
    assert err.max() < 1e-3, err.max(axis=1)
    assert res.penetration.max() <= 2e-3
    assert not res.flagged.any()
    # wrist pose recovered too (palm frame = human wrist frame for this hand)
    assert np.abs(res.q[:, :3] - q[:, :3]).max() < 1e-3
    default = run_skeleton(skeleton, kp, kp21)
    assert np.linalg.norm(default.robot_keypoints - kp, axis=-1).max() < 2e-3


def test_non_penetration_holds_when_the_demo_pushes_into_the_object(skeleton):
    hand, sm = skeleton
    # palm 4.5 cm lower: the human palm goes ~1 cm into the box
    q, kp, kp21 = skeleton_demo(sm, T=24, height=0.04, seed=3)
    sm.set_object(BOX_POS, np.array([1.0, 0, 0, 0]))
    pen_demo = []
    for i in range(len(q)):
        sm.forward(q[i])
        pen_demo.append(sm.contacts().max_penetration)
    assert max(pen_demo) > 5e-3
    res = run_skeleton(skeleton, kp, kp21)
    assert res.penetration.max() <= 2e-3
    # (the contact term, two-sided, would push penetrating fingers out too: off for this ablation)
    unconstrained = run_skeleton(skeleton, kp, kp21, RetargetConfig(constraints=False, contact=False))
    assert unconstrained.penetration.max() > 5e-3


def test_laplacian_residual_jacobian_matches_finite_differences(skeleton):
    hand, sm = skeleton
    q, kp, kp21 = skeleton_demo(sm, T=2)
    rng = np.random.default_rng(0)
    q0 = q[0] + rng.normal(0, 0.05, sm.n)
    mesh = InteractionMesh(box_keypoints(), kp[0])
    task = LaplacianTask(mesh, rng.uniform(0.5, 2.0, len(mesh.source)))

    check_task_jacobian(sm, task, q0)


def keypoint_linearization(sm: SceneModel, q: np.ndarray) -> Linearization:
    sm.forward(q)
    return Linearization(q, sm.keypoints(), sm.keypoint_jacobians())


def check_task_jacobian(sm: SceneModel, task, q0: np.ndarray, eps: float = 1e-6) -> None:
    """A keypoint task's Jacobian at q0 against central finite differences of its residual."""
    J = task.jacobian(keypoint_linearization(sm, q0))
    Jfd = np.zeros_like(J)
    for k in range(sm.n):
        dq = np.zeros(sm.n)
        dq[k] = eps
        Jfd[:, k] = (task.residual(keypoint_linearization(sm, q0 + dq))
                     - task.residual(keypoint_linearization(sm, q0 - dq))) / (2 * eps)
    assert np.abs(J - Jfd).max() < 1e-6 * max(1.0, np.abs(Jfd).max())


def test_contact_jacobian_matches_finite_differences(skeleton):
    hand, sm = skeleton
    q, kp, kp21 = skeleton_demo(sm, T=1, height=0.06)
    sm.set_object(BOX_POS, np.array([1.0, 0, 0, 0]))
    sm.forward(q[0])
    c = sm.contacts()
    assert len(c.phi) > 5
    eps = 1e-6
    checked = 0
    for i in np.argsort(c.phi)[:4]:
        for k in (0, 2, 4, 8, 20):
            vals = []
            for s in (1, -1):
                dq = np.zeros(sm.n)
                dq[k] = s * eps
                sm.forward(q[0] + dq)
                c2 = sm.contacts()
                j = np.nonzero((c2.pairs == c.pairs[i]).all(1))[0][0]
                vals.append(c2.phi[j])
            fd = (vals[0] - vals[1]) / (2 * eps)
            assert abs(fd - c.jac[i, k]) < 1e-4, (i, k, fd, c.jac[i, k])
            checked += 1
    assert checked == 20


def test_laplacian_matches_definition():
    rng = np.random.default_rng(2)
    P = rng.normal(size=(30, 3))
    L = neighbor_laplacian(P)
    assert np.allclose(L, laplacian_matrix(30, delaunay_edges(P)))
    e = delaunay_edges(P)
    for i in (0, 7, 29):
        nb = np.r_[e[e[:, 0] == i, 1], e[e[:, 1] == i, 0]]
        assert np.allclose((L @ P)[i], P[i] - P[nb].mean(0))
    # Laplacian coordinates are invariant to translation
    assert np.allclose(L @ (P + [1, 2, 3]), L @ P)


def _demo(T=30, rate=30.0, task="scissors"):
    t = np.arange(T) / rate
    kp = np.tile(np.linspace(0, 0.1, 21)[:, None] * [1, 0.5, 0.2], (T, 1, 1)) + [0.3, 0.1, 0.05]
    return Demo(t=t, object_pos=np.tile([0.3, 0.1, 0.01], (T, 1)), object_quat=np.tile([1.0, 0, 0, 0], (T, 1)),
                rate_hz=rate, source="test", hand_keypoints=kp, object_joint=np.zeros(T), task=task)


class _Obj:
    hinge = None

    def keypoints_world(self, pos, quat, joint=None):
        return np.asarray(pos)[..., None, :] + np.zeros((50, 3))


def test_prepare_inputs_scales_about_the_table_pivot(skeleton):
    hand, _ = skeleton
    d = _demo()
    inp = prepare_inputs(d, _Obj(), hand, scale=2.0, settle=False)
    assert len(inp.t) == int((d.t[-1] - d.t[0]) * 120) + 1
    assert np.allclose(inp.pivot, [0.3, 0.1, 0.0])
    # object at z 0.01 -> 0.02 (table stays at z = 0), xy fixed; keypoints scaled about the pivot
    assert np.allclose(inp.object_qpos[:, :3], [0.3, 0.1, 0.02])
    src = d.hand_keypoints[0, 4]
    assert np.allclose(inp.human_keypoints21[0, 4], inp.pivot + 2.0 * (src - inp.pivot))


def test_nan_hand_keypoints_are_an_error_naming_the_frames(skeleton):
    hand, _ = skeleton
    d = _demo()
    d.hand_keypoints[5, 8] = np.nan
    with pytest.raises(InputError, match=r"NaN.*: 1[6-9]|NaN.*: 2[0-4]"):
        prepare_inputs(d, _Obj(), hand, scale=1.0, settle=False)


def test_phase_detection():
    T, rate = 240, 120.0
    t = np.arange(T) / rate
    pos = np.tile([0.0, 0.0, 0.01], (T, 1))
    pos[60:, 2] += np.linspace(0, 0.1, T - 60)          # lifted from frame 60: > 1 cm at frame 60 + 18
    quat = np.tile([1.0, 0, 0, 0], (T, 1))
    joint = np.zeros(T)
    joint[150:] = np.linspace(0, 0.8, T - 150)           # opens from frame 150: > 0.1 rad at 150 + 12
    p, u = detect_phases("scissors", t, pos, quat, joint)
    assert p == 78 and u == 162
    # screwdriver: tip turned down (body -y along +z) then spun about its axis at 3 rad/s from frame 180
    tilt = axis_angle_to_quat(np.array([np.pi / 2, 0, 0]))
    spin = np.where(t > 1.5, 3.0 * (t - 1.5), 0.0)
    from stages.common.geometry import quat_mul

    q = np.array([quat_mul(tilt, axis_angle_to_quat(np.array([0, s, 0]))) for s in spin])
    p, u = detect_phases("screwdriver", t, pos, q, None)
    assert p == 78
    assert 179 <= u <= 182


def test_infeasible_frames_keep_the_last_iterate_and_are_flagged(skeleton):
    """The object jumps into a hand that may not move (zero velocity bounds): every QP is
    infeasible, the frame keeps the previous solution, is flagged and the run goes on."""
    hand, sm = skeleton
    q, kp, kp21 = skeleton_demo(sm, T=6)
    T = len(kp)
    objq = np.tile(np.r_[BOX_POS, 1.0, 0, 0, 0], (T, 1))
    objq[3:, :3] = kp[3:, 9] + [0, 0, -0.01]   # the box centre 1 cm under the middle MCP from frame 3
    okp = box_keypoints()[None] - BOX_POS + objq[:, None, :3]
    cfg = RetargetConfig(v_linear=0.0, v_angular=0.0, v_joint=0.0)
    res = retarget_interaction_mesh(sm, hand, objq, None, okp, kp, kp21, cfg)
    assert not res.flagged[:3].any()
    assert res.flagged[3:].all() and (res.status[3:] == 2).all()
    assert np.allclose(res.q[3:], res.q[2])


def test_pinocchio_and_mujoco_kinematics_agree(skeleton):
    """Keypoints, keypoint Jacobians and contact rows: Pinocchio (default) vs MuJoCo backends."""
    hand, sm = skeleton
    mj = SceneModel(sm.m, hand, kinematics="mujoco")
    q, kp, kp21 = skeleton_demo(sm, T=1, height=0.06)
    q0 = q[0] + np.random.default_rng(5).normal(0, 0.1, sm.n)
    for s in (sm, mj):
        s.set_object(BOX_POS, np.array([1.0, 0, 0, 0]))
        s.forward(q0)
    assert np.abs(sm.keypoints() - mj.keypoints()).max() < 1e-10
    assert np.abs(sm.keypoint_jacobians() - mj.keypoint_jacobians()).max() < 1e-10
    c1, c2 = sm.contacts(), mj.contacts()
    assert len(c1.phi) > 5 and np.array_equal(c1.pairs, c2.pairs)
    assert np.abs(c1.jac - c2.jac).max() < 1e-10


def test_reference_metrics_on_constructed_arrays():
    from stages.retarget.metrics import reference_metrics

    T, rate = 10, 120.0
    t = np.arange(T) / rate
    wrist = np.zeros((T, 6))
    joints = np.zeros((T, 2))
    joints[:, 0] = 0.5 * t ** 3            # jerk = 3 rad/s^3 exactly
    joints[6, 1] = 1.2                     # above the upper limit 1.0 by 0.2, and a jump
    arrays = {"t": t, "wrist_qpos": wrist, "joint_pos": joints, "max_penetration": np.r_[0.003, np.zeros(T - 1)],
              "laplacian_energy": np.full(T, 2.0), "robot_keypoints": np.zeros((T, 3, 3)),
              "human_keypoints": np.full((T, 3, 3), [0.0, 0.0, 0.004]), "flagged": np.zeros(T, bool),
              "solve_time": np.full(T, 0.01)}
    meta = {"rate_hz": rate, "variable_range": [[-1, 1]] * 6 + [[-1.0, 1.0]] * 2, "velocity_limit": [1.0] * 8}
    m = reference_metrics(arrays, meta)
    assert m["penetration_max_mm"] == pytest.approx(3.0) and m["penetration_mean_mm"] == pytest.approx(0.3)
    assert m["joint_limit_violation_max"] == pytest.approx(0.2)
    assert m["velocity_violation_frames"] == 2     # into and out of the 1.2 rad spike at 120 Hz
    assert m["keypoint_error_mean_mm"] == pytest.approx(4.0)
    assert m["laplacian_energy_mean"] == 2.0 and m["solve_time_mean_ms"] == pytest.approx(10.0)
    arrays["joint_pos"] = joints * [1.0, 0.0]  # only the cubic: jerk 3 rad/s^3 on one of two joints
    assert reference_metrics(arrays, meta)["jerk_rms"] == pytest.approx(3.0 / np.sqrt(2.0), rel=1e-6)


def test_contact_flags_hysteresis_and_short_runs():
    from stages.retarget.contact import contact_flags

    g = np.array([20, 12, 9, 11, 14, 16, 9, 8, 30, 30, 30, 9, 30, 30, 30], float)[:, None] * 1e-3
    F, T = False, True
    f = contact_flags(g, on=0.010, off=0.015, min_frames=1)[:, 0]
    # starts below 10 mm, holds while <= 15 mm (11, 14), ends at 16; again from 9 until 30
    assert f.tolist() == [F, F, T, T, T, F, T, T, F, F, F, T, F, F, F]
    f3 = contact_flags(g, on=0.010, off=0.015, min_frames=3)[:, 0]
    # the 1-frame break at index 5 is filled, the lone contact at index 11 dropped
    assert f3.tolist() == [F, F, T, T, T, T, T, T, F, F, F, F, F, F, F]


def test_contact_approach_and_release_weights():
    from stages.retarget.contact import approach_progress, release_weights

    f = np.zeros((40, 2), bool)
    f[20:30, 0] = True   # an onset at 20, released at 30
    f[0:5, 1] = True     # held from the first frame: no onset to approach
    p = approach_progress(f, lead=8, ramp=4)
    x = (np.arange(12, 24) - 12 + 1) / 13.0
    np.testing.assert_allclose(p[12:24, 0], x * x * (3 - 2 * x), atol=1e-12)  # smoothstep over [12, 24)
    assert np.all(p[:12, 0] == 0) and np.all(p[24:30, 0] == 1) and np.all(p[30:, 0] == 0)
    assert np.all(np.diff(p[12:24, 0]) > 0)
    assert p[:5, 1].tolist() == [1.0] * 5 and np.all(p[5:, 1] == 0)
    r = release_weights(f, frames=10, decades=5.0)
    # ten frames after each release, falling by a decade every two frames; nothing elsewhere
    np.testing.assert_allclose(r[30:40, 0], 10.0 ** (-0.5 * np.arange(1, 11)), rtol=1e-12)
    np.testing.assert_allclose(r[5:15, 1], 10.0 ** (-0.5 * np.arange(1, 11)), rtol=1e-12)
    assert np.all(r[:30, 0] == 0) and np.all(r[:5, 1] == 0) and np.all(r[15:, 1] == 0)


def test_point_object_distances_against_the_box(skeleton):
    import mujoco

    hand, sm = skeleton
    sm.set_object(BOX_POS, np.array([1.0, 0, 0, 0]))
    mujoco.mj_kinematics(sm.m, sm.d)
    top = BOX_POS[2] + BOX_HALF[2]
    pts = np.array([[0.01, 0.0, top + 0.02], [0.0, 0.0, top + 0.5], [BOX_HALF[0] + 0.013, 0.0, BOX_POS[2]]])
    d = sm.point_object_distances(pts, 0.008, cap=0.1)
    assert np.allclose(d, [0.012, 0.1, 0.005], atol=1e-6)


def test_contact_term_drives_a_finger_onto_the_box(skeleton):
    """A single finger (the index tip's body) pulled by the contact term alone ends at the target
    distance from the box (Coal soft-min of its geom pairs; checked with MuJoCo's own geom
    distance), and the non-penetration rows keep it out."""
    import mujoco

    from stages.retarget.contact import contact_groups
    from stages.retarget.problem import (
        ContactTask,
        JointLimit,
        NonPenetration,
        SmoothnessTask,
        TrustRegion,
        build_qp,
        solve_qp,
    )

    hand, sm = skeleton
    q, _, _ = skeleton_demo(sm, T=1, height=0.05, seed=2)
    q = q[0]
    sm.set_object(BOX_POS, np.array([1.0, 0, 0, 0]))
    k = sm.keypoint_names.index("index_tip")
    group = contact_groups(sm)[k]
    assert len(group) > 0
    target = 7.5e-4
    task = ContactTask([group], 100.0, target, cap=0.1)
    extra = np.zeros((len(sm.hand_geoms), len(sm.env_geoms)), bool)
    extra[np.ix_(group, np.nonzero(sm.env_kind == 0)[0])] = True

    def lin_at(qq):
        sm.forward(qq)
        return Linearization(qq, sm.keypoints(), sm.keypoint_jacobians(), sm.contacts(extra=extra))

    lin = lin_at(q)
    d0 = task.distances(lin.contacts)[0]
    assert 0.01 < d0 < 0.09  # ~7 cm
    radius = np.r_[np.full(3, 0.005), np.full(sm.n - 3, 0.05)]
    for _ in range(30):
        qp = build_qp(lin, [task, SmoothnessTask(q, 1e-8)], [JointLimit(sm.lower, sm.upper), TrustRegion(radius)],
                      [NonPenetration(lin.contacts, 5e-4)], 1e-10)
        dq = solve_qp(qp)
        assert dq is not None
        q = q + dq
        lin = lin_at(q)
    d = task.distances(lin.contacts)[0]
    soft = task.softmin(lin.contacts)[0][0]
    assert abs(soft - target) < 5e-5
    assert 5e-4 - 5e-5 <= d <= target + 5e-4
    assert lin.contacts.max_penetration == 0.0
    box = mujoco.mj_name2id(sm.m, mujoco.mjtObj.mjOBJ_GEOM, "box_geom")
    assert box >= 0
    mj = min(mujoco.mj_geomDistance(sm.m, sm.d, int(sm.hand_geoms[g]), box, 0.05, None) for g in group)
    assert abs(mj - d) < 1e-4


def test_lazy_non_penetration_rows_give_the_full_qp_solution(skeleton):
    """Pairs farther than the eager margin enter the QP only when a step could reach them: the
    retargeted trajectory equals the one with every pair within 0.1 m in every QP."""
    q, kp, kp21 = skeleton_demo(skeleton[1], T=12, height=0.04, seed=3)
    lazy = run_skeleton(skeleton, kp, kp21, RetargetConfig())
    full = run_skeleton(skeleton, kp, kp21, RetargetConfig(eager_margin=None))
    assert np.abs(lazy.q - full.q).max() < 1e-4
    assert np.abs(lazy.penetration - full.penetration).max() < 1e-5
    assert np.allclose(lazy.object_distance, full.object_distance, atol=1e-5)


def test_cli_bad_arguments_one_line_before_any_work(tmp_path):
    """A missing demo, a folder, --frames 0, an unloadable --scene or a wrong --out suffix: one
    'error:' line, exit 2, nothing written (checked before the scene is built or any frame solved)."""
    from click.testing import CliRunner

    from stages.common.artifacts import provenance
    from stages.common.demo import write_demo
    from stages.retarget.cli import main

    demo = write_demo(tmp_path / "d.mcap", _demo(T=4), provenance("test"))
    (tmp_path / "bad.xml").write_text("<mujoco><worldbody>\n<body>\n")
    (tmp_path / "dir.mcap").mkdir()
    out = tmp_path / "r.npz"
    base = ["run", "--task", "scissors", "--hand", "leap", "--out", str(out)]
    cases = [([str(tmp_path / "nope.mcap")], "does not exist"),
             ([str(tmp_path / "dir.mcap")], "is a folder"),
             ([str(demo), "--frames", "0"], "field '--frames': must be >= 1"),
             ([str(demo), "--depth-weight", "-1"], "field '--depth-weight': must be >= 0"),
             ([str(demo), "--wall-weight", "-1"], "field '--wall-weight': must be >= 0"),
             ([str(demo), "--hang-every", "-1"], "field '--hang-every': must be >= 0"),
             ([str(demo), "--scene", str(tmp_path / "none.xml")], "field '--scene'"),
             ([str(demo), "--scene", str(tmp_path / "bad.xml"), "--frames", "2"], "does not load in MuJoCo")]
    for extra, match in cases:
        r = CliRunner().invoke(main, base[:1] + extra + base[1:])
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert r.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error: ") and match in lines[0], r.output
    r = CliRunner().invoke(main, ["run", str(demo), "--task", "scissors", "--hand", "leap", "--out",
                                  str(tmp_path / "r.mcap")])
    assert r.exit_code == 2 and "output must end in .npz" in r.stderr
    assert not out.exists() and not (tmp_path / "r.mcap").exists()


def test_cli_help_describes_inputs_outputs_and_units():
    from click.testing import CliRunner

    from stages.retarget.cli import main

    h = CliRunner().invoke(main, ["run", "--help"]).output
    for s in ("demo MCAP", "120 Hz", "[rad]", "[m]", "solve_time", "--task", "must match the demo", "ik-project baselines"):
        assert s in " ".join(h.split()), s
    assert "Folder for the PNGs" in CliRunner().invoke(main, ["plot", "--help"]).output


def test_plot_and_compare_refuse_existing_pngs_before_any_work_and_write_atomically(tmp_path):
    from click.testing import CliRunner

    from stages.common.errors import OutputExistsError
    from stages.retarget.cli import main
    from stages.retarget.plots import plot_compare

    missing = str(tmp_path / "missing.npz")  # never read: the existing output is refused first
    old = b"\x89PNG\r\n\x1a\nold"  # a PNG this stage wrote before (--force replaces only PNGs)
    (tmp_path / "trajectories.png").write_bytes(old)
    (tmp_path / "compare.png").write_bytes(old)
    for args in (["plot", missing, "--out", str(tmp_path)], ["compare", missing, "--out", str(tmp_path)]):
        r = CliRunner().invoke(main, args)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert r.exit_code == 2 and len(lines) == 1 and "exists; pass --force" in lines[0], r.output
        r = CliRunner().invoke(main, args + ["--force"])  # gets past the check, to the missing input
        assert r.exit_code == 2 and "missing.npz" in r.stderr and "exists" not in r.stderr, r.output
    r = CliRunner().invoke(main, ["plot", missing, "--out", str(tmp_path / "compare.png"), "--force"])
    assert r.exit_code == 2 and "is a file" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert (tmp_path / "trajectories.png").read_bytes() == old

    T = 5
    arrays = {"t": np.arange(T) / 120.0, "max_penetration": np.linspace(0, 1e-3, T), "laplacian_energy": np.ones(T)}
    with pytest.raises(OutputExistsError):
        plot_compare(["a"], [arrays], tmp_path)
    p = plot_compare(["a"], [arrays], tmp_path, force=True)
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(f.name for f in tmp_path.iterdir()) == ["compare.png", "trajectories.png"]  # no temp files left
