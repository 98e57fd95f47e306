"""Screwdriver: lift, turn upright (tip down), spin about the vertical (README "Synthetic
captures", "Task phases", "Evaluation")."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from stages.common.geometry import mat_to_quat, quat_conj, quat_mul, quat_to_axis_angle, quat_to_mat
from stages.common.task_spec import Task

USE_SPIN = 1.5                  # [rad/s] spin rate about the long axis that starts the use phase
USE_SPIN_HOLD = 0.1             # [s] ... held this long
USE_UPRIGHT = np.deg2rad(30.0)  # fallback: tip within this angle of straight down


# Dimensions [m] at 1x
DIMENSIONS = dict(handle_len=0.10, handle_radius=0.016, shaft_len=0.12, shaft_radius=0.003, tip_width=0.0015)


def build_object():
    """The object.yaml document and the STL meshes at 1x (the generator, stages.common.models.object_meshes,
    writes them to assets/objects/screwdriver/)."""
    from stages.common.models import object_meshes as om
    from stages.common.models.objects import DENSITY, N_KEYPOINTS, mass_props

    S = DIMENSIONS
    R, L = S["handle_radius"], S["handle_len"]
    ys = [-L, -L, -L + 0.002, -L + 0.006, -L + 0.012, -0.030, -0.014, -0.006, -0.006, 0.0, 0.0]
    rs = [0, 0.010, 0.0135, 0.0152, R, R, 0.0145, 0.011, 0.0085, 0.0075, 0]
    handle = om.lathe(np.array(ys), np.array(rs), 48, flutes=6, depth=0.08)
    r, Ls = S["shaft_radius"], S["shaft_len"]
    shaft = om.lathe(np.array([0.0, 0.0, Ls - 0.008, Ls - 0.0005, Ls]),
                   np.array([0, r, r, S["tip_width"], 0]), 16)
    rng = np.random.default_rng(0)
    meshes = [("handle.stl", handle, "plastic"), ("shaft.stl", shaft, "steel")]
    M, com, diag, iq = mass_props([(m, mat) for _, m, mat in meshes])
    kp = om.farthest_points(om.surface_samples([handle, shaft], 20000, rng), N_KEYPOINTS)
    caps = [{"name": "handle", "type": "capsule", "fromto": om.yaml_round([0, -L + R, 0, 0, -R, 0]), "radius": R},
            {"name": "shaft", "type": "capsule", "fromto": om.yaml_round([0, r, 0, 0, Ls - r, 0]), "radius": r}]
    doc = {
        "name": "screwdriver",
        "description": "220 mm screwdriver: fluted plastic handle and steel shaft",
        "length": om.yaml_round(L + Ls),
        "rest_height": om.yaml_round(R),
        "frame": ("origin at the handle/shaft junction; long axis +y; handle y in [-0.10, 0], shaft y in [0, 0.12], "
                  "tip at +y; upright (working pose) = tip down = body -y along world +z; lying on the table: body "
                  "z up, origin at z=rest_height"),
        "dimensions": dict(S),
        "materials": {"steel": DENSITY["steel"], "plastic": DENSITY["plastic"]},
        "colors": {"steel": [0.75, 0.75, 0.78, 1.0], "plastic": [0.9, 0.35, 0.1, 1.0]},  # visual rgba per material
        "parts": [{"name": "screwdriver", "parent": None, "mass": om.yaml_round(M, -6), "com": om.yaml_round(com),
                   "inertia": {"diag": om.yaml_round(diag, -6), "quat": om.yaml_round(iq)},
                   "meshes": [{"file": f, "material": mat} for f, _, mat in meshes], "collision": caps}],
        "joint": None,
        "keypoints_note": "50 spread (farthest-point) uniformly over the whole surface, seed 0",
        "keypoints": [{"part": "screwdriver", "pos": om.yaml_round(k)} for k in kp],
    }
    return doc, {f: m for f, m, _ in meshes}


def _angular_velocity(quat: np.ndarray, dt: float) -> np.ndarray:
    """(T, 3) world angular velocity from wxyz quaternions (central differences)."""
    q = np.asarray(quat, float)
    dq = quat_mul(q[2:], quat_conj(q[:-2])) if len(q) > 2 else np.zeros((0, 4))
    w = quat_to_axis_angle(dq) / (2 * dt) if len(dq) else np.zeros((0, 3))
    return np.concatenate([w[:1], w, w[-1:]]) if len(w) else np.zeros((len(q), 3))


def use_index(t, pos, quat, joint, pickup: int) -> int:
    """The first frame at or after pickup from which the spin rate about the tool's long axis (body
    y) stays above USE_SPIN for USE_SPIN_HOLD; if it never spins, the first frame with the tip
    within USE_UPRIGHT of straight down; else pickup."""
    T = len(t)
    if T <= 2:
        return pickup
    dt = float(np.median(np.diff(t)))
    w = _angular_velocity(quat, dt)
    axis = quat_to_mat(quat)[:, :, 1]
    spin = np.abs(np.sum(w * axis, axis=1))
    win = max(1, int(round(USE_SPIN_HOLD / dt)))
    fast = spin > USE_SPIN
    run = np.convolve(fast.astype(float), np.ones(win), "full")[:T]  # fast frames in [i - win + 1, i]
    hit = np.nonzero(run[pickup:] >= win)[0]
    if len(hit):
        return max(pickup + int(hit[0]) - (win - 1), pickup)
    up = np.nonzero(axis[pickup:, 2] < -np.cos(USE_UPRIGHT))[0]
    return pickup + int(up[0]) if len(up) else pickup


# [m] the thumb's target along the handle from the grasp centre (body y): across from index and middle
THUMB_AXIAL = -0.01


def synth_motion(kit, duration: float | None = None, rate_hz: float = 30.0, verbose: bool = False):
    """Fingertip grasp of the handle from above (four fingers on the far side, the thumb on the near
    side across from the index and middle), lift, turn upright (body -y along world +z, tip down)
    about the grasp, spin 1.2 turns about the vertical through the screwdriver's axis. ``kit``:
    stages.synth.tasks.TOOLKIT."""
    ik = kit.ik
    obj = kit.load_object("screwdriver", 1.0)
    fld = kit.ObjectField(obj)
    T_end = 8.0 if duration is None else float(duration)
    k = T_end / 8.0
    grip_y = -0.05                                     # grasp centre on the handle (body y)
    p_rest = np.array([0.0, 0.03, obj.rest_height])
    script = kit.ObjectScript(
        p_rest=p_rest, R_rest=np.eye(3), c_local=np.array([0.0, grip_y, 0.0]),
        lift=np.array([0.0, 0.0, 0.21]), t_pick=1.8 * k, t_lift=(2.0 * k, 3.4 * k),
        R_final=kit.rx(-np.pi / 2), t_turn=(2.6 * k, 3.8 * k),
        spin_turns=1.2, t_spin=(4.0 * k, 7.4 * k), duration=T_end,
    )
    t = kit.frames(T_end, rate_hz)
    p_o, R_o, _ = script.state(t)

    # fingertip grasp from above: palm down, fingers along world +x across the handle
    R_ref = np.eye(3) @ np.stack([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]], axis=-1)
    q_ref = np.array([0.3, 0.6, 0.4, 0.4] + [0.0, 0.9, 0.9, 0.5] * 4)
    scene = ik.Scene(fld, p_rest, mat_to_quat(np.eye(3)), None)
    tips = (4, 8, 12, 16, 20)
    c_world = p_rest + np.array([0.0, grip_y, 0.0])
    # the thumb tip on the near side of the handle, across from the index and middle (1 mm of skin
    # gap; the tool lies on its handle, so the rest height is the handle's radius). Left to the skin
    # gaps alone, the thumb settled on the handle's end by the shaft, opposed only by the little
    # finger, and a hand without one (LEAP) kept a grasp no squeeze balances: its three fingers
    # pushed the lying tool round (README "Why the replayed reference drops the object")
    thumb_at = c_world + np.array([-(obj.rest_height + kit.hand.FINGER_RADIUS + 0.001), THUMB_AXIAL, -0.002])
    targets = ik.Targets(points=[(4, thumb_at, 1.0)], gaps=[(k_, 0.001, 3.0) for k_ in tips],
                         heights=[(k_, c_world[2] - 0.002, 0.3) for k_ in tips])
    g = ik.solve(targets, scene, R_ref, c_world + np.array([-0.09, 0.0, 0.05]), q_ref, free_wrist=True,
                 R_ref=R_ref, q_ref=q_ref, w_rot=0.05)
    R_bw, p_bw = g.R, g.p - p_rest

    n = len(t)
    wR, wp, q = np.zeros((n, 3, 3)), np.zeros((n, 3)), np.zeros((n, 20))
    pre = t < script.t_pick
    q_open = g.q.copy()
    q_open[4:] *= 0.35  # the fingers open; the thumb comes in shaped, from the near side, beside the handle
    wR[pre], wp[pre], q[pre] = kit.approach(t[pre], 0.3 * k, script.t_pick - 0.15 * k, g.R, g.p, q_open, g.q,
                                            np.array([-0.04, 0.0, 0.07]), 0.55)
    post = ~pre
    wR[post], wp[post] = kit.held(R_o[post], p_o[post], R_bw, p_bw)
    q[post] = g.q
    return kit.motion("screwdriver", t, wR, wp, q, p_o, R_o, None, script, obj, post, tips,
                      ("spin", script.t_spin), rate_hz)


class SuccessState(NamedTuple):
    """The streaming check's state: the previous orientation and whether it was upright, the twist
    about world +z summed over the current upright stretch, and whether the latest frame is upright."""
    q_prev: Any
    up_prev: Any
    spin: Any
    upright: Any


def upright(quat_to_mat, quat, p):
    """Tip down: (-y_body) . z_world > upright_dot (numpy or JAX, with its ``quat_to_mat``)."""
    return -quat_to_mat(quat)[..., 2, 1] > p["screwdriver_upright_dot"]


def _twist_z(dq: np.ndarray) -> float:
    a = 2.0 * np.arctan2(dq[3], dq[0])
    return float((a + np.pi) % (2 * np.pi) - np.pi)


def trajectory_success(pos, quat, theta, scale: float, p, z0: float | None = None) -> bool:
    """The env's rule over a whole trajectory, in numpy (deploy's verdict): the twist about world +z
    between successive `upright` frames is summed (reset when not upright); success when the last
    frame is upright and |spin| >= spin."""
    quat = np.asarray(quat, np.float64)
    up = upright(quat_to_mat, quat, p)
    total = 0.0
    for i in range(1, len(quat)):
        dpsi = _twist_z(quat_mul(quat[i], quat_conj(quat[i - 1])))
        total = total + dpsi if (up[i] and up[i - 1]) else 0.0
    return bool(up[-1] and abs(total) >= p["screwdriver_spin"])


def env_success_init(kit, z0) -> SuccessState:
    """The spin counts from the episode's first step: the previous orientation starts as the
    identity, which is not upright, so the first step adds no twist."""
    jnp = kit.jnp
    q = jnp.asarray([1.0, 0.0, 0.0, 0.0], jnp.float32)
    up = jnp.zeros((), bool)
    return SuccessState(q, up, jnp.zeros(()), up)


def env_success_update(kit, s: SuccessState, pos, quat, theta, scale, p):
    """Upright (tip down) and spun by at least a turn about the vertical while upright."""
    jm = kit.jmath
    up = upright(jm.quat_to_mat, quat, p)
    dpsi = jm.twist_z(jm.quat_mul(quat, jm.quat_conj(s.q_prev)))
    s = SuccessState(quat, up, kit.jnp.where(up & s.up_prev, s.spin + dpsi, 0.0), up)
    return s, s.upright & (kit.jnp.abs(s.spin) >= p["screwdriver_spin"])


TASK = Task(
    name="screwdriver",
    description="220 mm screwdriver: lift, turn upright (tip down), spin about the vertical",
    build_object=build_object,
    use_index=use_index,
    synth_motion=synth_motion,
    # (-y_body) . z_world for upright, accumulated twist about world +z [rad]
    success={"screwdriver_upright_dot": 0.9, "screwdriver_spin": float(2 * np.pi)},
    # the CoM along the axis only: a body of revolution, whose CoM off the axis would roll it
    randomization={"object_com": [0.0, 0.02, 0.0], "object_geom_scale": {"xy": [1.0, 1.05], "z": [1.0, 1.0]}},
    env_success_init=env_success_init,
    env_success_update=env_success_update,
    trajectory_success=trajectory_success,
)
