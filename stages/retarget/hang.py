"""The hand held where the object, hanging in it, sits at the demo's pose.

The retargeting places the robot hand relative to the object kinematically: fingertips at the
human's contacts, the object where the demo had it. A robot hand whose fingers are thinner than the
scaled human's (LEAP's 19 mm fingers in the 2x scissors' 38 mm rings) cannot clamp the object
there: under gravity it slips until it hangs on the fingers. Held at the reference's own frames in
plain MuJoCo, LEAP's scissors settle 28-40 mm below the demo's pose, pitched 6-12 degrees
(README "Where the remaining error comes from"), and a policy would have to learn a wrist offset of
that size (up to 30 degrees, past the residual's comfortable range) before its keypoint error
could drop below that.

So, where it is on, after the lift the reference moves the whole hand, rigidly, to where it holds the hanging object
at the demo's pose: at key frames every ``every`` frames the reference's grasp is held in the
scene's physics (the pair's own actuators, full gravity), and the hand is moved by the rigid
transform that takes the object's settled pose to the demo's, then held again, ``iterations`` times
(the hang changes as the hand turns). The correction is expressed in the wrist frame, interpolated
between key frames (monotone cubic, no overshoot) and faded in from the pickup (identity there) to
the first key frame, so the hand approaches and grasps exactly as retargeted. The object's
trajectory is the demo's, unchanged: only the hand moves. Key frames whose held object does not
settle within ``max_error`` of the demo's pose (a grasp that drops it) are left out.

Off by default (`RetargetConfig.hang_every` 0): on LEAP's scissors the held frames settle 1-6 mm
off the demo's pose with it, but the best open-loop residual tracks the reference worse in motion
(15.4 mm mean against 11.6 mm without; README "Holding the hanging object").

Poses are (position (3,), rotation (3, 3)) in world coordinates; the wrist chain's last link is the
frame moved (`stages.common.models.scene.chain_pose`), the palm is fixed to it.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.spatial.transform import Rotation

from stages.common.models.scene import WRIST_JOINTS, chain_pose, chain_qpos, mount_of

WRIST = len(WRIST_JOINTS)


@dataclass(frozen=True)
class HangConfig:
    every: int = 24              # key frames every this many reference frames after the lift (0: off)
    clearance: float = 0.03      # [m] a key frame's object lowest keypoint this far above its first-frame height
    settle_s: float = 1.0        # [s] the reference's grasp held before the first correction
    move_s: float = 1.0          # [s] each corrected hold (the wrist targets ramped over its first 0.3 s)
    iterations: int = 3          # corrections per key frame
    max_error: float = 0.01      # [m] a key frame is kept when its held object ends this close to the demo's


@dataclass
class KeyFrame:
    frame: int
    correction: tuple[np.ndarray, np.ndarray]  # wrist-frame (dp, dR): link_new = link_ref * correction
    error_before: tuple[float, float]           # held at the reference: object position [m], angle [rad] off
    error_after: tuple[float, float]            # held at the corrected hand
    kept: bool


def _angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1.0) / 2.0, -1.0, 1.0)))


def _ramp(m: mujoco.MjModel, d: mujoco.MjData, ctrl0: np.ndarray, ctrl1: np.ndarray, secs: float,
          ramp_s: float = 0.3) -> None:
    n = max(1, int(round(secs / m.opt.timestep)))
    nr = max(1, int(round(ramp_s / m.opt.timestep)))
    for i in range(n):
        s = min(1.0, (i + 1) / nr)
        d.ctrl[:] = ctrl0 + s * (ctrl1 - ctrl0)
        mujoco.mj_step(m, d)


def _object_error(d: mujoco.MjData, root: int, p_ref: np.ndarray, R_ref: np.ndarray) -> tuple[float, float]:
    return float(np.linalg.norm(d.xpos[root] - p_ref)), _angle(d.xmat[root].reshape(3, 3), R_ref)


def _score(err: tuple[float, float], length: float = 0.05) -> float:
    """One number for a (position [m], angle [rad]) error: the angle as the arc at ``length``."""
    return err[0] + length * err[1]


def solve_key_frame(m: mujoco.MjModel, qpos: np.ndarray, act_q: np.ndarray, root: int, frame: int,
                    cfg: HangConfig) -> KeyFrame:
    """Hold the reference state ``qpos`` (its own targets, at rest) and correct the wrist until the
    held object's root body sits at its reference pose; ``act_q``: each actuator's qpos address
    (the wrist's 6 first). A correction that leaves the object further off (it slid to another hang)
    is retried at half its size, twice, from the state before it; then the search stops."""
    mount = mount_of(m)
    ref = mujoco.MjData(m)
    ref.qpos[:] = qpos
    mujoco.mj_kinematics(m, ref)
    p_ref, R_ref = ref.xpos[root].copy(), ref.xmat[root].reshape(3, 3).copy()
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    ctrl = qpos[act_q].copy()
    _ramp(m, d, ctrl, ctrl, cfg.settle_s)
    before = err = _object_error(d, root, p_ref, R_ref)
    trial = mujoco.MjData(m)
    for _ in range(cfg.iterations):
        p_o, R_o = d.xpos[root].copy(), d.xmat[root].reshape(3, 3).copy()
        p_w, R_w = chain_pose(d.qpos[:WRIST], mount)
        # the rigid motion taking the settled object to its reference pose, applied to the wrist
        dR = R_ref @ R_o.T
        dp = p_ref + dR @ (p_w - p_o) - p_w
        rotvec = Rotation.from_matrix(dR).as_rotvec()
        for frac in (1.0, 0.5, 0.25):
            target = chain_qpos(p_w + frac * dp, Rotation.from_rotvec(frac * rotvec).as_matrix() @ R_w, mount)
            new = ctrl.copy()
            new[:WRIST] += nearest_angles(target, d.qpos[:WRIST]) - d.qpos[:WRIST]
            mujoco.mj_copyData(trial, m, d)
            _ramp(m, trial, ctrl, new, cfg.move_s)
            trial_err = _object_error(trial, root, p_ref, R_ref)
            if _score(trial_err) < _score(err):
                break
        else:
            break  # no step of the three brought it nearer
        d, trial = trial, d
        ctrl, err = new, trial_err
    p0, R0 = chain_pose(qpos[:WRIST], mount)
    p1, R1 = chain_pose(ctrl[:WRIST], mount)
    correction = (R0.T @ (p1 - p0), R0.T @ R1)
    return KeyFrame(frame, correction, before, err, bool(err[0] <= cfg.max_error))


def key_frames(object_keypoints: np.ndarray, pickup: int, cfg: HangConfig) -> list[int]:
    """Frames after the pickup, every ``cfg.every``, where the object is ``cfg.clearance`` clear of
    where it lay (its lowest keypoint against the first frame's), and the last frame."""
    low = object_keypoints[:, :, 2].min(axis=1)
    clear = np.nonzero((np.arange(len(low)) > pickup) & (low - low[0] >= cfg.clearance))[0]
    if len(clear) == 0:
        return []
    frames = list(range(int(clear[0]), len(low), cfg.every))
    if frames[-1] != len(low) - 1:
        frames.append(len(low) - 1)
    return [f for f in frames if low[f] - low[0] >= cfg.clearance]


def correction_track(n: int, pickup: int, kept: list[KeyFrame]) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame wrist-frame corrections (dp (n, 3), dR (n, 3, 3)): identity up to the pickup, the
    kept key frames' values between them (monotone cubic in position and rotation vector), the last
    key frame's after it."""
    dp = np.zeros((n, 3))
    dR = np.repeat(np.eye(3)[None], n, axis=0)
    if not kept:
        return dp, dR
    x = np.array([pickup] + [k.frame for k in kept], float)
    yp = np.array([np.zeros(3)] + [k.correction[0] for k in kept])
    yr = np.array([np.zeros(3)] + [Rotation.from_matrix(k.correction[1]).as_rotvec() for k in kept])
    t = np.arange(n, dtype=float)
    inside = t > pickup
    tt = np.clip(t[inside], x[0], x[-1])
    dp[inside] = PchipInterpolator(x, yp, axis=0)(tt)
    dR[inside] = Rotation.from_rotvec(PchipInterpolator(x, yr, axis=0)(tt)).as_matrix()
    return dp, dR


def nearest_angles(q: np.ndarray, near: np.ndarray) -> np.ndarray:
    """Wrist joints ``q`` (tx, ty, tz, rx, ry, rz) with the hinge angles replaced by those of the
    same rotation nearest ``near``: of the two intrinsic-XYZ triples of a rotation, (a, b, c) and
    (a + pi, pi - b, c + pi), each shifted by whole turns, the one closer to ``near``."""
    wrap = lambda x: (x + np.pi) % (2 * np.pi) - np.pi  # noqa: E731
    a, b, c = q[3:6]
    best = None
    for tri in (np.array([a, b, c]), np.array([a + np.pi, np.pi - b, c + np.pi])):
        cand = near[3:6] + wrap(tri - near[3:6])
        if best is None or np.abs(cand - near[3:6]).sum() < np.abs(best - near[3:6]).sum():
            best = cand
    return np.r_[q[:3], best]


def corrected_wrist(wrist_qpos: np.ndarray, dp: np.ndarray, dR: np.ndarray, mount: np.ndarray) -> np.ndarray:
    """The wrist joints (T, 6) moved by the wrist-frame corrections, each hinge angle the one
    nearest the original (retargeted wrist angles leave [-pi, pi])."""
    out = np.array(wrist_qpos, dtype=np.float64, copy=True)
    for t in range(len(out)):
        if not np.any(dp[t]) and np.allclose(dR[t], np.eye(3)):
            continue
        p, R = chain_pose(wrist_qpos[t], mount)
        out[t] = nearest_angles(chain_qpos(p + R @ dp[t], R @ dR[t], mount), wrist_qpos[t])
    return out


def compensate(m: mujoco.MjModel, arrays: dict, pickup: int, palm_body: str, sites: dict[str, list[str]],
               cfg: HangConfig, progress=None) -> tuple[dict, list[KeyFrame]]:
    """The reference ``arrays`` with the hand moved to hold the hanging object at the demo's pose
    (module docstring), and the key frames. ``sites``: array name -> the site names whose world
    positions it holds per frame (``fingertip_pos``, ``robot_keypoints``), recomputed with the palm's
    pose (``wrist_pos``, ``wrist_quat``) and ``qpos``/``wrist_qpos``. The scene ``m`` must be the
    reference's (its actuators' targets are the reference's qpos)."""
    from stages.common.grip import object_body_ids

    if cfg.every <= 0:
        return arrays, []
    qpos = np.asarray(arrays["qpos"], np.float64)
    act_q = np.array([m.jnt_qposadr[m.actuator_trnid[i, 0]] for i in range(m.nu)])
    if not np.array_equal(act_q[:WRIST], np.arange(WRIST)):
        raise ValueError("the scene's first 6 actuators must drive the wrist chain (qpos 0-5)")
    root = object_body_ids(m)[0]
    frames = key_frames(np.asarray(arrays["object_keypoints"]), pickup, cfg)
    it = frames if progress is None else progress(frames)
    keys = [solve_key_frame(m, qpos[f], act_q, root, f, cfg) for f in it]
    dp, dR = correction_track(len(qpos), pickup, [k for k in keys if k.kept])
    mount = mount_of(m)
    wrist = corrected_wrist(qpos[:, :WRIST], dp, dR, mount)
    out = dict(arrays)
    out["qpos"] = qpos.copy()
    out["qpos"][:, :WRIST] = wrist
    if "wrist_qpos" in out:
        out["wrist_qpos"] = wrist.copy()
    palm = m.body(palm_body).id
    site_ids = {k: [m.site(s).id for s in names] for k, names in sites.items()}
    d = mujoco.MjData(m)
    pos, quat = np.zeros((len(qpos), 3)), np.zeros((len(qpos), 4))
    site_pos = {k: np.zeros((len(qpos), len(v), 3)) for k, v in site_ids.items()}
    for t in range(len(qpos)):
        d.qpos[:] = out["qpos"][t]
        mujoco.mj_kinematics(m, d)
        pos[t], quat[t] = d.xpos[palm], d.xquat[palm]
        for k, ids in site_ids.items():
            site_pos[k][t] = d.site_xpos[ids]
    out["wrist_pos"], out["wrist_quat"] = pos, quat
    out.update(site_pos)
    return out, keys
