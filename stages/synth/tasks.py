"""Scripted task motions of the synthetic hand with the project's objects (1x, object frames of
`stages.common.models.objects`), sampled at 30 Hz.

Each script defines the object's motion analytically (`ObjectScript.state(t)`, any time, so the
120 Hz mocap samples the same motion) and the hand follows it: the grasp is solved once by IK on
the object lying on the table (fingers placed on the object surface: skin gap ~1 mm, nothing
deeper than `ik.PEN_MARGIN` short of the surface), the hand approaches it from above, and after
pickup the object moves rigidly with the grasp (the wrist pose in the object frame is fixed).

- scissors: thumb tip in the top half's ring, middle fingertip in the bottom half's ring (grasped
  from above, reaching from the blade side: with the scissors lying body z up, that is the side
  where a right thumb meets the top half's ring, at body -y); lift while turning the blades to
  world -y (body +x -> world -y); open and close twice to 0.65 rad (37 deg). The bottom half
  follows the hand (middle finger); the top half follows the thumb, whose joints are re-solved
  every frame to keep its tip in the moving ring.
- screwdriver: fingertip grasp of the handle from above (four fingers on the far side, thumb on
  the near side), lift, turn upright (body -y along world +z, tip down) about the grasp, spin
  1.2 turns about the vertical through the screwdriver's axis.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ..common.geometry import mat_to_quat, quat_to_mat
from ..common.models.objects import ObjectModel, load_object
from . import hand as H
from . import ik
from .contact import ObjectField

RATE_HZ = 30.0
TASKS = ("scissors", "screwdriver")


def minjerk(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk profile on [0, 1] (clamped): 0 -> 1 with zero velocity and acceleration at both ends."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s * s)


def phase(t, t0: float, t1: float) -> np.ndarray:
    return minjerk((np.asarray(t, dtype=np.float64) - t0) / (t1 - t0))


def _slerp_mats(R0: np.ndarray, R1: np.ndarray, s: np.ndarray) -> np.ndarray:
    rot = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([R0, R1])))
    return rot(np.clip(np.atleast_1d(s), 0, 1)).as_matrix()


def _continuous(q: np.ndarray) -> np.ndarray:
    """(T, 4) quaternions with the sign of each chosen nearest the previous one (w >= 0 first)."""
    q = np.array(q, dtype=np.float64)
    if q[0, 0] < 0:
        q[0] = -q[0]
    for i in range(1, len(q)):
        if q[i] @ q[i - 1] < 0:
            q[i] = -q[i]
    return q


def _rz(a: float) -> np.ndarray:
    return Rotation.from_euler("z", a).as_matrix()


def _rx(a: float) -> np.ndarray:
    return Rotation.from_euler("x", a).as_matrix()


# --------------------------------------------------------------------------------------------
# object scripts


@dataclass
class ObjectScript:
    """Object motion: rest pose until ``t_pick``, then about the grasp centre ``c_local`` (body
    frame) its world position ``c(t)`` and orientation ``R(t)`` (an extra spin about world z
    through c), and the joint angle ``theta(t)``."""

    p_rest: np.ndarray
    R_rest: np.ndarray
    c_local: np.ndarray
    lift: np.ndarray                    # world displacement of the grasp centre
    t_pick: float
    t_lift: tuple[float, float]
    R_final: np.ndarray
    t_turn: tuple[float, float]
    spin_turns: float = 0.0
    t_spin: tuple[float, float] = (0.0, 1.0)
    theta_max: float = 0.0
    theta_cycles: int = 0
    t_theta: tuple[float, float] = (0.0, 1.0)
    duration: float = 1.0

    def state(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Times (N,) -> body-origin position (N, 3), rotation (N, 3, 3), joint angle (N,) [rad]."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        c_rest = self.p_rest + self.R_rest @ self.c_local
        c = c_rest + phase(t, *self.t_lift)[:, None] * self.lift
        R = _slerp_mats(self.R_rest, self.R_final, phase(t, *self.t_turn))
        if self.spin_turns:
            ang = 2 * np.pi * self.spin_turns * phase(t, *self.t_spin)
            R = Rotation.from_euler("z", ang[:, None]).as_matrix() @ R
        p = c - np.einsum("nij,j->ni", R, self.c_local)
        theta = np.zeros(len(t))
        if self.theta_cycles:
            u = np.clip((t - self.t_theta[0]) / (self.t_theta[1] - self.t_theta[0]), 0, 1)
            theta = self.theta_max * 0.5 * (1 - np.cos(2 * np.pi * self.theta_cycles * u))
        return p, R, theta


# --------------------------------------------------------------------------------------------
# the motion


@dataclass
class Motion:
    """A scripted demonstration at ``rate_hz``: hand and object ground truth."""

    task: str
    t: np.ndarray                   # (T,) s
    keypoints: np.ndarray           # (T, 21, 3) m
    wrist_R: np.ndarray             # (T, 3, 3)
    wrist_p: np.ndarray             # (T, 3)
    q: np.ndarray                   # (T, 20) rad
    object_pos: np.ndarray          # (T, 3)
    object_quat: np.ndarray         # (T, 4) wxyz
    object_joint: np.ndarray | None  # (T,) rad
    contact: np.ndarray             # (T, 21) bool: keypoints meant to touch the object
    script: ObjectScript
    obj: ObjectModel
    phases: dict[str, tuple[float, float]] = field(default_factory=dict)
    rate_hz: float = RATE_HZ

    def object_state(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Object (pos (N, 3), quat wxyz (N, 4), joint (N,) or None) at any times [s]."""
        p, R, th = self.script.state(t)
        return p, mat_to_quat(R), (th if self.object_joint is not None else None)


def _frames(duration: float, rate_hz: float) -> np.ndarray:
    return np.arange(int(round(duration * rate_hz)) + 1) / rate_hz


def _approach(t: np.ndarray, t0: float, t1: float, R_g, p_g, q_from, q_to, lift: np.ndarray, close_from: float):
    """Wrist from ``p_g + lift`` down to the grasp pose over [t0, t1]; fingers from ``q_from`` to
    ``q_to`` over the last part (from fraction ``close_from``)."""
    s = phase(t, t0, t1)
    p = p_g[None] + (1 - s)[:, None] * lift[None]
    u = np.clip((np.clip((t - t0) / (t1 - t0), 0, 1) - close_from) / (1 - close_from), 0, 1)
    c = minjerk(u)
    q = q_from[None] + c[:, None] * (q_to - q_from)[None]
    return np.repeat(R_g[None], len(t), 0), p, q


def _progress(iterable, desc: str, verbose: bool):
    from ..common.cli import progress

    return progress(iterable, total=len(iterable), desc=desc, disable=None if verbose else True)


def scissors_motion(duration: float | None = None, rate_hz: float = RATE_HZ, verbose: bool = False) -> Motion:
    obj = load_object("scissors", 1.0)
    fld = ObjectField(obj)
    T_end = 8.0 if duration is None else float(duration)
    k = T_end / 8.0  # the script's times scale with the duration
    ring_x = -0.082
    top_local = np.array([ring_x, -0.022, 0.003])     # thumb tip in the top half's ring hole (top frame)
    bot_local = np.array([ring_x, 0.022, 0.0005])     # middle tip in the bottom half's ring hole
    p_rest = np.array([0.02, 0.0, obj.rest_height])
    script = ObjectScript(
        p_rest=p_rest, R_rest=np.eye(3), c_local=np.array([ring_x, 0.0, 0.0]),
        lift=np.array([0.0, 0.0, 0.14]), t_pick=1.6 * k, t_lift=(1.8 * k, 3.4 * k),
        R_final=_rz(-np.pi / 2), t_turn=(2.0 * k, 3.6 * k),
        theta_max=0.65, theta_cycles=2, t_theta=(3.8 * k, 7.4 * k), duration=T_end,
    )
    t = _frames(T_end, rate_hz)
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

    n = len(t)
    wR, wp, q = np.zeros((n, 3, 3)), np.zeros((n, 3)), np.zeros((n, 20))
    pre = t < script.t_pick
    wR[pre], wp[pre], q[pre] = _approach(t[pre], 0.3 * k, script.t_pick - 0.2 * k, g.R, g.p, g.q, g.q,
                                         np.array([0.0, 0.0, 0.08]), 0.0)
    post = ~pre
    wR[post] = np.einsum("nij,jk->nik", R_o[post], R_bw)
    wp[post] = p_o[post] + np.einsum("nij,j->ni", R_o[post], p_bw)
    q[post] = g.q
    # the thumb follows the top half's ring while the scissors open and close: with the wrist
    # rigid in the bottom half's frame the thumb's IK depends on theta only, so it is solved on a
    # grid of theta (warm-started) and interpolated per frame
    grid = np.linspace(0.0, script.theta_max, 14)
    q_grid = [g.q]
    for th in _progress(grid[1:], "scissors: thumb IK over the opening", verbose):
        _, pq = obj.part_poses(p_rest, mat_to_quat(np.eye(3)), th)
        R_top = quat_to_mat(pq[1])
        sc = ik.Scene(fld, p_rest, mat_to_quat(np.eye(3)), float(th))
        tgt = p_rest + R_top @ top_local
        s = ik.solve(ik.Targets(points=[(4, tgt, 1.0)], directions=[(3, 4, -R_top[:, 2], 0.01)]), sc, g.R, g.p,
                     q_grid[-1], free_joints=range(0, 4), q_ref=g.q, w_ref=0.001, max_nfev=60)
        q_grid.append(s.q)
    q_grid = np.array(q_grid)
    for j in range(4):
        q[post, j] = np.interp(theta[post], grid, q_grid[:, j])
    kp = H.forward(wR, wp, q)
    contact = np.zeros((n, 21), dtype=bool)
    contact[post, 4] = contact[post, 12] = True
    return Motion("scissors", t, kp, wR, wp, q, p_o, _continuous(mat_to_quat(R_o)), theta, contact, script, obj,
                  phases={"approach": (0.0, script.t_pick), "lift_turn": script.t_lift[:1] + script.t_turn[1:],
                          "open_close": script.t_theta}, rate_hz=rate_hz)


def screwdriver_motion(duration: float | None = None, rate_hz: float = RATE_HZ, verbose: bool = False) -> Motion:
    obj = load_object("screwdriver", 1.0)
    fld = ObjectField(obj)
    T_end = 8.0 if duration is None else float(duration)
    k = T_end / 8.0
    grip_y = -0.05                                     # grasp centre on the handle (body y)
    p_rest = np.array([0.0, 0.03, obj.rest_height])
    script = ObjectScript(
        p_rest=p_rest, R_rest=np.eye(3), c_local=np.array([0.0, grip_y, 0.0]),
        lift=np.array([0.0, 0.0, 0.21]), t_pick=1.8 * k, t_lift=(2.0 * k, 3.4 * k),
        R_final=_rx(-np.pi / 2), t_turn=(2.6 * k, 3.8 * k),
        spin_turns=1.2, t_spin=(4.0 * k, 7.4 * k), duration=T_end,
    )
    t = _frames(T_end, rate_hz)
    p_o, R_o, _ = script.state(t)

    # fingertip grasp from above: palm down, fingers along world +x across the handle
    R_ref = np.eye(3) @ np.stack([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]], axis=-1)
    q_ref = np.array([0.3, 0.6, 0.4, 0.4] + [0.0, 0.9, 0.9, 0.5] * 4)
    scene = ik.Scene(fld, p_rest, mat_to_quat(np.eye(3)), None)
    tips = (4, 8, 12, 16, 20)
    c_world = p_rest + np.array([0.0, grip_y, 0.0])
    targets = ik.Targets(gaps=[(k_, 0.001, 3.0) for k_ in tips],
                         heights=[(k_, c_world[2] - 0.002, 0.3) for k_ in tips])
    g = ik.solve(targets, scene, R_ref, c_world + np.array([-0.09, 0.0, 0.05]), q_ref, free_wrist=True,
                 R_ref=R_ref, q_ref=q_ref, w_rot=0.05)
    R_bw, p_bw = g.R, g.p - p_rest

    n = len(t)
    wR, wp, q = np.zeros((n, 3, 3)), np.zeros((n, 3)), np.zeros((n, 20))
    pre = t < script.t_pick
    q_open = g.q.copy()
    q_open[4:] *= 0.35
    q_open[:4] = 0.5 * g.q[:4]
    wR[pre], wp[pre], q[pre] = _approach(t[pre], 0.3 * k, script.t_pick - 0.15 * k, g.R, g.p, q_open, g.q,
                                         np.array([0.0, 0.0, 0.07]), 0.55)
    post = ~pre
    wR[post] = np.einsum("nij,jk->nik", R_o[post], R_bw)
    wp[post] = p_o[post] + np.einsum("nij,j->ni", R_o[post], p_bw)
    q[post] = g.q
    kp = H.forward(wR, wp, q)
    contact = np.zeros((n, 21), dtype=bool)
    contact[np.ix_(post, list(tips))] = True
    return Motion("screwdriver", t, kp, wR, wp, q, p_o, _continuous(mat_to_quat(R_o)), None, contact, script, obj,
                  phases={"approach": (0.0, script.t_pick), "lift_turn": script.t_lift[:1] + script.t_turn[1:],
                          "spin": script.t_spin}, rate_hz=rate_hz)


MOTIONS: dict[str, Callable[..., Motion]] = {"scissors": scissors_motion, "screwdriver": screwdriver_motion}


def make_motion(task: str, duration: float | None = None, rate_hz: float = RATE_HZ, verbose: bool = False) -> Motion:
    if task not in MOTIONS:
        from ..common.errors import InputError

        raise InputError(None, "task", f"unknown task {task!r}; expected one of {', '.join(TASKS)}")
    return MOTIONS[task](duration=duration, rate_hz=rate_hz, verbose=verbose)
