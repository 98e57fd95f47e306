"""Scissors: lift, turn the blades to world -y, open and close (README "Synthetic captures",
"Task phases", "Evaluation")."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from stages.common.geometry import mat_to_quat, quat_to_mat
from stages.common.task_spec import Task

USE_JOINT = 0.1  # [rad] hinge change from its value at pickup that starts the use phase


# Dimensions [m] at 1x: an 8-inch (205 mm) pair with large plastic rings.
DIMENSIONS = dict(
    tip_x=0.085, ring_center=(-0.078, 0.022), ring_outer=(0.042, 0.0165), ring_band=0.006, handle_thick=0.008,
    blade_thick=0.0025, pivot_radius=0.0045,
    blade=[(-0.014, -0.010), (0.020, -0.011), (0.070, -0.004), (0.085, 0.0), (0.060, 0.004), (0.020, 0.007), (-0.014, 0.010)],
    shank=[(-0.006, 0.002), (-0.020, 0.008), (-0.034, 0.016), (-0.040, 0.021)],
)


def _half_bottom():
    """Meshes (name, mesh, material), capsules and handle meshes of the bottom half (ring at +y,
    z <= 0). The top half is this rotated by pi about x (y -> -y, z -> -z)."""
    import trimesh

    from stages.common.models import object_meshes as om

    S = DIMENSIONS
    h, bt = S["handle_thick"], S["blade_thick"]
    blade = om.extrude(np.array(S["blade"]), -bt, 0.0)
    ring_c = np.array(S["ring_center"])
    a_c, b_c = S["ring_outer"][0] - S["ring_band"] / 2, S["ring_outer"][1] - S["ring_band"] / 2
    prof = om.rounded_rect(S["ring_band"] / 2, h / 2, 0.0025, per_corner=2)
    prof[:, 1] -= h / 2
    ring = om.sweep(om.ellipse(ring_c, a_c, b_c, 40), prof, closed=True)
    sh = np.array(S["shank"])
    sh_dense = np.stack([np.interp(np.linspace(0, len(sh) - 1, 12), np.arange(len(sh)), sh[:, k]) for k in range(2)], 1)
    prof_s = om.rounded_rect(0.004, h / 2, 0.0025, per_corner=2)
    prof_s[:, 1] -= h / 2
    shank = om.sweep(sh_dense, prof_s, closed=False)
    pivot = om.lathe(np.array([-0.0035, -0.0035, 0.0035, 0.0035]), np.array([0, S["pivot_radius"], S["pivot_radius"], 0]), 24)
    pivot.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))  # y axis -> z axis
    meshes = [("blade", blade, "steel"), ("ring", ring, "plastic"), ("shank", shank, "plastic")]
    zc = -h / 2
    r_ring = h / 2
    caps = [("blade0", (-0.010, 0.0, -bt / 2), (0.040, -0.002, -bt / 2), 0.004),
            ("blade1", (0.040, -0.002, -bt / 2), (0.080, -0.0005, -bt / 2), 0.002),
            ("shank", (sh[0, 0], sh[0, 1], zc), (sh[-1, 0], sh[-1, 1], zc), h / 2)]
    pts = om.ellipse(ring_c, a_c, b_c, 8)
    for k in range(8):
        p0, p1 = pts[k], pts[(k + 1) % 8]
        caps.append((f"ring{k}", (p0[0], p0[1], zc), (p1[0], p1[1], zc), r_ring))
    return meshes, pivot, caps, [ring, shank]


def build_object():
    """The object.yaml document and the STL meshes at 1x (the generator, stages.common.models.object_meshes,
    writes them to assets/objects/scissors/)."""
    import trimesh

    from stages.common.models import object_meshes as om
    from stages.common.models.objects import DENSITY, HINGE_JOINT, N_KEYPOINTS, mass_props

    meshes_b, pivot, caps_b, handle_b = _half_bottom()
    Rx = trimesh.transformations.rotation_matrix(np.pi, [1, 0, 0])
    out_parts = []
    rng = np.random.default_rng(0)
    files = {}
    for part, flip in (("scissors_bottom", False), ("scissors_top", True)):
        tag = part.split("_")[1]
        ms = []
        for nm, m, mat in meshes_b:
            m2 = m.copy()
            if flip:
                m2.apply_transform(Rx)
            ms.append((f"{tag}_{nm}.stl", m2, mat))
        if not flip:
            ms.append(("pivot.stl", pivot, "steel"))
        handle = [m.copy() for m in handle_b]
        if flip:
            for m in handle:
                m.apply_transform(Rx)
        caps = []
        for nm, p0, p1, r in caps_b:
            p0, p1 = np.array(p0), np.array(p1)
            if flip:
                p0, p1 = p0 * [1, -1, -1], p1 * [1, -1, -1]
            caps.append({"name": nm, "type": "capsule", "fromto": om.yaml_round(np.r_[p0, p1]), "radius": r})
        M, com, diag, iq = mass_props([(m, mat) for _, m, mat in ms])
        kp = om.farthest_points(om.surface_samples(handle, 4000, rng), N_KEYPOINTS // 2)
        for f, m, _ in ms:
            files[f] = m
        out_parts.append(dict(part=part, meshes=ms, caps=caps, mass=M, com=com, diag=diag, iq=iq, kp=kp))
    S = DIMENSIONS
    doc_parts = []
    kps = []
    for i, p in enumerate(out_parts):
        doc_parts.append({
            "name": p["part"], "parent": None if i == 0 else "scissors_bottom",
            "mass": om.yaml_round(p["mass"], -6), "com": om.yaml_round(p["com"]), "inertia": {"diag": om.yaml_round(p["diag"], -6), "quat": om.yaml_round(p["iq"])},
            "meshes": [{"file": f, "material": mat} for f, _, mat in p["meshes"]],
            "collision": p["caps"],
        })
        kps += [{"part": p["part"], "pos": om.yaml_round(k)} for k in p["kp"]]
    doc = {
        "name": "scissors",
        "description": "8-inch (205 mm) scissors with large plastic finger rings; two rigid halves on one hinge",
        "length": om.yaml_round(S["tip_x"] + S["ring_outer"][0] - S["ring_center"][0]),
        "rest_height": om.yaml_round(max(-min(c["fromto"][2], c["fromto"][5]) + c["radius"] for p in out_parts for c in p["caps"])),
        "frame": ("origin at the pivot; scissors in the body x-y plane; hinge axis +z; blades along +x (tips at "
                  "x=+0.085), handles along -x (ring centres x=-0.078, outer edge x=-0.12); bottom half ring at "
                  "y=+0.022 (z<=0), top half ring at y=-0.022 (z>=0); theta=0 closed, opening theta>0; blade "
                  "axes = each half's +x; lying on the table: body z up, origin at z=rest_height"),
        "dimensions": {"tip_x": S["tip_x"], "ring_center": list(S["ring_center"]), "ring_outer_semi_axes": list(S["ring_outer"]),
                       "ring_band_width": S["ring_band"], "handle_thickness": S["handle_thick"], "blade_thickness": S["blade_thick"]},
        "materials": {"steel": DENSITY["steel"], "plastic": DENSITY["plastic"]},
        "colors": {"steel": [0.75, 0.75, 0.78, 1.0], "plastic": [0.1, 0.3, 0.8, 1.0]},  # visual rgba per material
        "parts": doc_parts,
        "joint": {"name": HINGE_JOINT, "type": "hinge", "child": "scissors_top", "axis": [0.0, 0.0, 1.0], "pos": [0.0, 0.0, 0.0],
                  "range": [0.0, 1.0], "damping": 0.002, "frictionloss": 0.002, "armature": 1.0e-5},
        "keypoints_note": "25 per half, spread (farthest-point) over the ring and shank surfaces fingers touch, seed 0",
        "keypoints": kps,
    }
    return doc, files


def use_index(t, pos, quat, joint, pickup: int) -> int:
    """The first frame at or after pickup where the hinge differs from its value at pickup by more
    than USE_JOINT (pickup without a hinge signal or when it never does)."""
    if joint is None:
        return pickup
    hit = np.nonzero(np.abs(joint - joint[pickup])[pickup:] > USE_JOINT)[0]
    return pickup + int(hit[0]) if len(hit) else pickup


def synth_motion(kit, duration: float | None = None, rate_hz: float = 30.0, verbose: bool = False,
                 hook: float = 1.0, roll: float = -np.pi / 2):
    """Lift the scissors, turn the blades to world -y, open and close twice to 0.65 rad (37 deg).
    ``kit``: stages.synth.tasks.TOOLKIT.

    ``hook`` = 1 (the default): the hook grasp (`_hook_grasp`): index, middle and ring fingers dip
    into the bottom half's large ring, thumb into the top half's; once lifted the three fingers
    push through the ring, and the turn rolls the scissors upright
    (``roll`` [rad] about the blade axis, body +x; -pi/2 puts the finger ring below the thumb's),
    so the ring hangs on three fingers spread along the handle. ``hook`` = 0: the earlier
    fingertip grasp (`_tip_grasp`), thumb and middle tips pointing down into the rings, which a
    ring slides off (README "The reference's scissors grasp carries nothing"); it was made with
    ``roll`` = 0 (the scissors stay flat)."""
    if hook:
        return _hook_grasp(kit, duration, rate_hz, verbose, float(roll))
    return _tip_grasp(kit, duration, rate_hz, verbose, float(roll))


def _script(kit, obj, T_end: float, roll: float, ring_x: float):
    """The object's motion (both grasps): pickup at 1.6 s, lift 0.14 m over 1.8-3.4 s while turning
    the blades to world -y (and rolling by ``roll`` about them) over 2.0-3.6 s, then two opening
    and closing cycles over 3.8-7.4 s (times for an 8 s duration; they scale with it)."""
    k = T_end / 8.0
    p_rest = np.array([0.02, 0.0, obj.rest_height])
    return kit.ObjectScript(
        p_rest=p_rest, R_rest=np.eye(3), c_local=np.array([ring_x, 0.0, 0.0]),
        lift=np.array([0.0, 0.0, 0.14]), t_pick=1.6 * k, t_lift=(1.8 * k, 3.4 * k),
        R_final=kit.rz(-np.pi / 2) @ kit.rx(roll), t_turn=(2.0 * k, 3.6 * k),
        theta_max=0.65, theta_cycles=2, t_theta=(3.8 * k, 7.4 * k), duration=T_end,
    )


def _thumb_over_opening(kit, obj, fld, script, R_w, p_w, q0, top_local, verbose: bool,
                        table: bool, w_pen: float = 5.0, n: int = 14) -> tuple[np.ndarray, np.ndarray]:
    """The thumb's joints keeping its tip at ``top_local`` (the top half's frame) while the
    scissors open, the wrist (R_w, p_w) rigid in the bottom half's frame at rest: with the wrist
    rigid the thumb's IK depends on theta only, so it is solved on a grid of theta (warm-started)
    for interpolation per frame; ``table``: keep clear of the table (the lying pose) or not (a
    pose that only exists lifted); ``w_pen``: the IK's penetration weight; ``n``: grid points.
    -> (grid (n,), thumb joints (n, 4))."""
    ik = kit.ik
    p_rest = script.p_rest
    grid = np.linspace(0.0, script.theta_max, n)
    q_grid = [q0]
    for th in kit.progress(grid[1:], "scissors: thumb IK over the opening", verbose):
        _, pq = obj.part_poses(p_rest, mat_to_quat(np.eye(3)), th)
        R_top = quat_to_mat(pq[1])
        sc = ik.Scene(fld, p_rest, mat_to_quat(np.eye(3)), float(th), table=table)
        tgt = p_rest + R_top @ top_local
        s = ik.solve(ik.Targets(points=[(4, tgt, 1.0)], directions=[(3, 4, -R_top[:, 2], 0.01)]), sc, R_w, p_w,
                     q_grid[-1], free_joints=range(0, 4), q_ref=q0, w_ref=0.001, w_pen=w_pen, max_nfev=60)
        q_grid.append(s.q)
    return grid, np.array(q_grid)[:, :4]


HOOK_TIPS = {8: -0.094, 12: -0.078, 16: -0.062}  # [m] body x of the index, middle, ring tips in the ring


def _approach(kit, t, script, g):
    """Wrist and joint arrays over ``t`` with the approach filled in (down onto the grasp ``g``
    from 8 cm above, before the pickup) and the frames from the pickup on (``post``) to fill."""
    n = len(t)
    k = script.duration / 8.0
    wR, wp, q = np.zeros((n, 3, 3)), np.zeros((n, 3)), np.zeros((n, 20))
    pre = t < script.t_pick
    wR[pre], wp[pre], q[pre] = kit.approach(t[pre], 0.3 * k, script.t_pick - 0.2 * k, g.R, g.p, g.q, g.q,
                                            np.array([0.0, 0.0, 0.08]), 0.0)
    return wR, wp, q, ~pre


# the hook grasp's IK (about 30 s), solved once per process: it depends only on the rest pose and the opening
_HOOK_SOLUTIONS: dict = {}


def _hook_solution(kit, obj, script, verbose: bool):
    """The hook grasp's inverse kinematics: the lying grasp ``g``, the hand through the ring ``b``
    (its wrist ``b_p`` at the rest pose), and the thumb's joints over the opening (grid, (n, 4))."""
    key = (id(kit), float(script.theta_max), tuple(script.p_rest))
    if key in _HOOK_SOLUTIONS:
        return _HOOK_SOLUTIONS[key]
    ik = kit.ik
    fld = kit.ObjectField(obj)
    p_rest = script.p_rest
    I = mat_to_quat(np.eye(3))
    # fingers down (world -z), little finger +x, palm facing -y
    R_ref = np.stack([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]], axis=-1)
    q_ref = np.array([0.3, 0.6, 0.3, 0.3] + [0.0, 0.3, 0.3, 0.2] * 3 + [0.2, 0.3, 0.3, 0.2])
    top_local = np.array([-0.085, -0.022, 0.004])   # thumb tip in the top half's ring hole (top frame)
    down = np.array([0.0, 0.0, -1.0])
    # the pickup is a pinch across the closed rings (nothing else can lift them off the table):
    # the thumb 6 mm deep in its ring against the wall nearer the pivot, across from the three
    # fingertips in the bottom ring (a human finger fills that hole to 2.8 mm; the retarget's
    # fingertip wall term puts a robot's against its wall nearer the pivot), so that closing the
    # grip presses the rings together, which the closed hinge's limit reacts (README "Synthetic
    # captures")
    pinch_top = np.array([-0.085, -0.0195, 0.0015])
    lying = ik.Scene(fld, p_rest, I, 0.0)

    def lying_grasp(thumb_at, thumb_w):
        targets = ik.Targets(
            points=[(4, p_rest + thumb_at, thumb_w)] + [(tip, p_rest + [x, 0.022, 0.0005], 1.0) for tip, x in HOOK_TIPS.items()],
            directions=[(tip - 1, tip, down, 0.01) for tip in HOOK_TIPS] + [(3, 4, down, 0.005)],
        )
        return ik.solve(targets, lying, R_ref, p_rest + np.array([-0.08, 0.03, 0.17]), q_ref,
                        free_wrist=True, R_ref=R_ref, q_ref=q_ref, max_nfev=400)

    g = lying_grasp(pinch_top, 3.0)
    # the through pose is solved from the thumb's shallower lying pose: from the pinch's the fingers
    # stay curled above the hole (tips 18 mm short of their targets)
    seed = lying_grasp(top_local, 1.0)
    # the fingers through the ring, solved with the scissors 0.1 m up (no table beneath): tips
    # 24 mm below the ring's plane, DIPs at its mid-plane
    up = np.array([0.0, 0.0, 0.10])
    through = ik.Targets(
        points=[(tip, p_rest + up + [x, 0.022, -0.024], 1.0) for tip, x in HOOK_TIPS.items()]
        + [(tip - 1, p_rest + up + [x, 0.022, -0.004], 0.5) for tip, x in HOOK_TIPS.items()]
        + [(4, p_rest + up + top_local, 1.0)],
        directions=[(3, 4, down, 0.005)],
    )
    b = ik.solve(through, ik.Scene(fld, p_rest + up, I, 0.0), seed.R, seed.p + up, seed.q, free_wrist=True,
                 R_ref=seed.R, q_ref=seed.q, w_ref=0.001, w_pen=50.0, max_nfev=600)
    b_p = b.p - up
    grid, thumb = _thumb_over_opening(kit, obj, fld, script, b.R, b_p, b.q, top_local, verbose, table=False,
                                      w_pen=50.0, n=27)
    _HOOK_SOLUTIONS[key] = (g, b, b_p, grid, thumb)
    return _HOOK_SOLUTIONS[key]


def _hook_grasp(kit, duration, rate_hz, verbose, roll):
    """The hook grasp. On the lying scissors, the hand above the rings with its palm vertical,
    facing the top half's ring (body -y), fingers pointing down, little finger towards the blades:
    index, middle and ring tips 16 mm apart along the bottom half's ring hole (body x
    -0.094..-0.062), thumb tip 6 mm deep in the top half's ring against its wall nearer the
    pivot (the pickup's pinch). Over the turn's second half the three fingers push through the
    hole, tips 24 mm below the ring's plane: the ring then hangs on three fingers
    spread over 32 mm, which hold it against pitching as well as against falling (the hole is 5 mm
    wider than a finger). The turn's roll stands the scissors upright with that ring below the
    thumb's. The thumb opens and closes them, by palmar abduction: the rings part along the palm's
    normal."""
    obj = kit.load_object("scissors", 1.0)
    T_end = 8.0 if duration is None else float(duration)
    script = _script(kit, obj, T_end, roll, ring_x=-0.078)
    p_rest = script.p_rest
    t = kit.frames(T_end, rate_hz)
    p_o, R_o, theta = script.state(t)
    g, b, b_p, grid, thumb = _hook_solution(kit, obj, script, verbose)

    wR, wp, q, post = _approach(kit, t, script, g)
    # how far through the ring: while the turn rolls the scissors upright (its second half), so
    # that the pinch carries them only until the ring hangs on the fingers, and the fingers slide
    # through it across its weight, not against it
    h = kit.minjerk((kit.minjerk((t - script.t_turn[0]) / (script.t_turn[1] - script.t_turn[0])) - 0.5) / 0.4)
    R_bw = kit.slerp(g.R, b.R, h)
    p_bw = (1 - h)[:, None] * (g.p - p_rest) + h[:, None] * (b_p - p_rest)
    wR[post], wp[post] = kit.held(R_o[post], p_o[post], R_bw[post], p_bw[post])
    q[post] = (1 - h[post])[:, None] * g.q + h[post][:, None] * b.q
    for j in range(4):
        q[post, j] = (1 - h[post]) * g.q[j] + h[post] * np.interp(theta[post], grid, thumb[:, j])
    m = kit.motion("scissors", t, wR, wp, q, p_o, R_o, theta, script, obj, post, (4, *HOOK_TIPS),
                   ("open_close", script.t_theta), rate_hz)
    # through the ring, the fingers touch it with their distal phalanges (at the DIPs), the tips
    # hang below it
    through_ring = post & (h >= 0.5)
    m.contact[np.ix_(through_ring, list(HOOK_TIPS))] = False
    m.contact[np.ix_(through_ring, [tip - 1 for tip in HOOK_TIPS])] = True
    return m


def _tip_grasp(kit, duration, rate_hz, verbose, roll):
    """The fingertip grasp: thumb tip in the top half's ring, middle tip in the bottom half's ring
    (grasped from above, reaching from the blade side: with the scissors lying body z up, that is
    the side where a right thumb meets the top half's ring, at body -y). The bottom half follows
    the hand (middle finger); the top half follows the thumb, whose joints are re-solved along the
    opening to keep its tip in the moving ring."""
    ik = kit.ik
    obj = kit.load_object("scissors", 1.0)
    fld = kit.ObjectField(obj)
    T_end = 8.0 if duration is None else float(duration)
    ring_x = -0.082
    top_local = np.array([ring_x, -0.022, 0.003])     # thumb tip in the top half's ring hole (top frame)
    bot_local = np.array([ring_x, 0.022, 0.0005])     # middle tip in the bottom half's ring hole
    script = _script(kit, obj, T_end, roll, ring_x)
    p_rest = script.p_rest
    t = kit.frames(T_end, rate_hz)
    p_o, R_o, theta = script.state(t)

    # grasp on the lying scissors: palm down, fingers towards body -x
    R_ref = np.stack([[-1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0]], axis=-1)
    q_ref = np.array([0.0, 0.5, 0.2, 0.4] + [0.0, 0.7, 0.8, 0.4] + [0.0, 1.4, 0.3, 0.1] + [0.0, 1.1, 1.2, 0.6] * 2)
    scene = ik.Scene(fld, p_rest, mat_to_quat(np.eye(3)), 0.0)
    targets = ik.Targets(
        points=[(4, p_rest + top_local, 1.0), (12, p_rest + bot_local, 1.0)],
        directions=[(3, 4, np.array([0, 0, -1.0]), 0.01), (11, 12, np.array([0, 0, -1.0]), 0.01)],
    )
    g = ik.solve(targets, scene, R_ref, p_rest + np.array([0.06, 0.0, 0.09]), q_ref, free_wrist=True,
                 R_ref=R_ref, q_ref=q_ref)
    # wrist in the (bottom half's) body frame
    R_bw = g.R
    p_bw = g.p - p_rest

    wR, wp, q, post = _approach(kit, t, script, g)
    wR[post], wp[post] = kit.held(R_o[post], p_o[post], R_bw, p_bw)
    q[post] = g.q
    grid, thumb = _thumb_over_opening(kit, obj, fld, script, g.R, g.p, g.q, top_local, verbose, table=True)
    for j in range(4):
        q[post, j] = np.interp(theta[post], grid, thumb[:, j])
    return kit.motion("scissors", t, wR, wp, q, p_o, R_o, theta, script, obj, post, (4, 12),
                      ("open_close", script.t_theta), rate_hz)


class SuccessState(NamedTuple):
    """The streaming check's state: the episode's first object height, the hinge's lowest and highest
    value in the current upright stretch (+-inf outside one), whether that stretch holds an opening
    and a closing sweep, and whether any stretch held both."""
    z0: Any
    th_min: Any
    th_max: Any
    opened: Any
    closed: Any
    success: Any


def upright(xp, quat_to_mat, pos, quat, theta, z0, scale: float, p):
    """Lifted by more than height x scale above z0, and the mean of the two blades' body +x axes
    (the top blade's turned by the hinge angle about body z), normalised, has a dot product >
    blade_dot with world -y. ``xp``: numpy or jax.numpy, with its ``quat_to_mat``; over leading axes."""
    R = quat_to_mat(quat)
    top = xp.einsum("...ij,...j->...i", R, xp.stack([xp.cos(theta), xp.sin(theta), xp.zeros_like(theta)], -1))
    mean = R[..., :, 0] + top
    mean = mean / xp.maximum(xp.linalg.norm(mean, axis=-1, keepdims=True), 1e-9)
    return (pos[..., 2] - z0 > p["scissors_height"] * scale) & (-mean[..., 1] > p["scissors_blade_dot"])


def _sweep_step(xp, s: SuccessState, up, theta, sweep: float) -> SuccessState:
    """One frame: the stretch's hinge range restarts when not upright; an opening (closing) sweep is
    the hinge >= sweep above its stretch minimum (below its maximum)."""
    th_min = xp.where(up, xp.minimum(s.th_min, theta), xp.inf)
    th_max = xp.where(up, xp.maximum(s.th_max, theta), -xp.inf)
    opened = up & (s.opened | (theta - th_min >= sweep))
    closed = up & (s.closed | (th_max - theta >= sweep))
    return SuccessState(s.z0, th_min, th_max, opened, closed, s.success | (opened & closed))


def trajectory_success(pos, quat, theta, scale: float, p, z0: float | None = None) -> bool:
    """The env's rule over a whole trajectory, in numpy float64 (deploy's verdict): success when one
    contiguous stretch of `upright` frames holds both an opening and a closing sweep of >= sweep rad."""
    pos, theta = np.asarray(pos, np.float64), np.asarray(theta, np.float64)
    z0 = float(pos[0, 2]) if z0 is None else float(z0)
    up = upright(np, quat_to_mat, pos, np.asarray(quat, np.float64), theta, z0, scale, p)
    s = SuccessState(z0, np.inf, -np.inf, False, False, False)
    for u, th in zip(up, theta, strict=True):
        s = _sweep_step(np, s, u, th, p["scissors_sweep"])
        if s.success:
            return True
    return False


def env_success_init(kit, z0) -> SuccessState:
    jnp = kit.jnp
    f = jnp.zeros((), bool)
    return SuccessState(jnp.asarray(z0, jnp.float32), jnp.full((), jnp.inf, jnp.float32),
                        jnp.full((), -jnp.inf, jnp.float32), f, f, f)


def env_success_update(kit, s: SuccessState, pos, quat, theta, scale, p):
    """Lifted, blades towards world -y, and an opening and a closing sweep in one such stretch."""
    up = upright(kit.jnp, kit.jmath.quat_to_mat, pos, quat, theta, s.z0, scale, p)
    s = _sweep_step(kit.jnp, s, up, theta, p["scissors_sweep"])
    return s, s.success


TASK = Task(
    name="scissors",
    description="205 mm scissors: lift, turn the blades to world -y, open and close",
    build_object=build_object,
    use_index=use_index,
    synth_motion=synth_motion,
    # lifted height / object scale, blades' dot with world -y, opening and closing sweep [rad]
    success={"scissors_height": 0.05, "scissors_blade_dot": 0.7, "scissors_sweep": float(np.deg2rad(20.0))},
    randomization={"object_com": [0.012, 0.005, 0.002], "object_geom_scale": {"xy": [1.0, 1.05], "z": [0.95, 1.0]}},
    env_success_init=env_success_init,
    env_success_update=env_success_update,
    trajectory_success=trajectory_success,
)
