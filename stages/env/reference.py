"""The reference the env tracks: per-frame arrays at 120 Hz plus the scene's layout facts.

Built with numpy + MuJoCo only (``np.load`` of ``reference.npz``; no artifact library, so this
runs on a bare GPU machine), then handed to the env as a pytree of jnp arrays.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple

import jax.numpy as jnp
import mujoco
import numpy as np

# what regrind-augment shares with the env lives in stages/common
from stages.common.geometry import reference_object_velocities
from stages.common.rates import REFERENCE_RATE_HZ
from stages.common.scene_layout import SceneLayout, scene_layout  # noqa: F401 - scene_layout re-exported

FRAME_FIELDS = ("qpos", "wrist_pos", "wrist_quat", "joint_pos", "object_pos", "object_quat", "object_joint",
                "object_keypoints", "object_lin_vel", "object_ang_vel")


class Reference(NamedTuple):
    """``frames`` maps each of FRAME_FIELDS to a (T, ...) array; times in seconds."""

    frames: dict
    t: jnp.ndarray
    t_pickup: jnp.ndarray
    t_use: jnp.ndarray

    @property
    def num_frames(self) -> int:
        return int(self.t.shape[0])

    def frame(self, i) -> dict:
        return {k: v[i] for k, v in self.frames.items()}


# --------------------------------------------------------------------------------------------
# reference arrays


def read_reference_npz(path: str | Path) -> tuple[dict, dict]:
    """(arrays, meta) of a reference.npz, with numpy only (no schema validation)."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    header = json.loads(str(arrays.pop("__header__"))) if "__header__" in arrays else {}
    return arrays, header.get("meta", {})


def check_reference_meta(meta: dict, cfg, source=None) -> None:
    """The env steps its reference one frame per physics step and judges success at its object
    scale: a reference at another rate than 1 / ``cfg.sim.dt`` or of another object scale than the
    config's (hand.yaml ``object_scale.<task>``) is refused in one line (InputError)."""
    from stages.common.errors import InputError

    where = source if source is not None else "the reference"
    rate, dt = meta.get("rate_hz"), float(cfg.sim.dt)
    if rate is not None and abs(float(rate) * dt - 1.0) > 1e-6:
        raise InputError(where, "meta.rate_hz", f"is {float(rate):g} Hz; the env takes one reference frame per physics "
                         f"step, 1 / sim.dt = {1.0 / dt:g} Hz (resample the demo or set sim.dt)")
    scale = meta.get("object_scale")
    if scale is not None and abs(float(scale) - float(cfg.object_scale)) > 1e-9:
        raise InputError(where, "meta.object_scale", f"is {float(scale):g}; the {cfg.task}-{cfg.hand} env's object "
                         f"is at {float(cfg.object_scale):g} (hand.yaml object_scale.{cfg.task})")


def from_arrays(arrays: dict, meta: dict, layout: SceneLayout) -> Reference:
    t = np.asarray(arrays["t"], dtype=np.float64)
    qpos = np.asarray(arrays["qpos"], dtype=np.float64)
    if qpos.shape[1] != layout.nq:
        raise ValueError(f"reference qpos has {qpos.shape[1]} columns, the scene has nq = {layout.nq}")
    lin, ang = reference_object_velocities(t, arrays["object_pos"], arrays["object_quat"], arrays["object_keypoints"])
    frames = {
        "qpos": qpos,
        "wrist_pos": arrays["wrist_pos"],
        "wrist_quat": arrays["wrist_quat"],
        "joint_pos": arrays["joint_pos"],
        "object_pos": arrays["object_pos"],
        "object_quat": arrays["object_quat"],
        "object_joint": arrays["object_joint"],
        "object_keypoints": arrays["object_keypoints"],
        "object_lin_vel": lin,
        "object_ang_vel": ang,
    }
    frames = {k: jnp.asarray(np.asarray(v, dtype=np.float32)) for k, v in frames.items()}
    pick = int(meta.get("pickup_index", 0))
    use = int(meta.get("use_index", len(t) - 1))
    t0 = t[0]
    return Reference(frames, jnp.asarray(t - t0, dtype=jnp.float32), jnp.float32(t[pick] - t0),
                     jnp.float32(t[max(use, pick)] - t0))


def infer_keypoint_parts(arrays: dict, layout: SceneLayout) -> tuple[np.ndarray, np.ndarray]:
    """Local keypoint coordinates (50, 3) and part (0 root, 1 hinged top half) from a reference:
    each point is expressed in the root frame and in the top frame over all frames; the frame in
    which it stays put is its part."""
    p = np.asarray(arrays["object_pos"])
    R = _quat_to_mat_np(np.asarray(arrays["object_quat"]))
    kp = np.asarray(arrays["object_keypoints"])
    loc0 = np.einsum("tji,tkj->tki", R, kp - p[:, None])
    if layout.hinge_qadr < 0:
        return loc0.mean(0), np.zeros(kp.shape[1], dtype=np.int32)
    th = np.asarray(arrays["object_joint"])
    c, s = np.cos(-th), np.sin(-th)
    loc1 = np.stack([c[:, None] * loc0[..., 0] - s[:, None] * loc0[..., 1],
                     s[:, None] * loc0[..., 0] + c[:, None] * loc0[..., 1], loc0[..., 2]], -1)
    var0 = loc0.var(0).sum(-1)
    var1 = loc1.var(0).sum(-1)
    part = (var1 < var0).astype(np.int32)
    local = np.where(part[:, None] == 1, loc1.mean(0), loc0.mean(0))
    return local, part


def object_keypoints_world(local, part, pos, quat, theta):
    """World keypoints (..., 50, 3) of an object pose; hinged points rotate by theta about body z."""
    from stages.common import jmath

    c, s = jnp.cos(theta), jnp.sin(theta)
    top = jnp.stack([c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1], local[:, 2]], -1)
    loc = jnp.where(part[:, None] == 1, top, local)
    R = jmath.quat_to_mat(quat)
    return jnp.einsum("ij,kj->ki", R, loc) + pos


def _quat_to_mat_np(q):
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def keypoints_from_sites(m: mujoco.MjModel, layout: SceneLayout, n: int = 50):
    """Object keypoints (local (n, 3), part (n,)) from the scene's ``object_kp_XX`` sites, or None."""
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"object_kp_{i:02d}") for i in range(n)]
    if min(ids) < 0:
        return None
    ids = np.array(ids)
    body = m.site_bodyid[ids]
    part = (body == layout.object_top_body).astype(np.int32)
    if not np.all((body == layout.object_body) | (body == layout.object_top_body)):
        return None
    return m.site_pos[ids].copy(), part


def reference_fingertips(m: mujoco.MjModel, qpos: np.ndarray, sites) -> np.ndarray:
    """(T, F, 3) world positions [m] of the fingertip ``sites`` at each reference ``qpos`` (T, nq),
    by MuJoCo's forward kinematics of the env's own model."""
    d = mujoco.MjData(m)
    out = np.zeros((len(qpos), len(sites), 3))
    for t, q in enumerate(np.asarray(qpos, np.float64)):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        out[t] = d.site_xpos[list(sites)]
    return out


def object_keypoints_local(m: mujoco.MjModel, layout: SceneLayout, n: int = 50):
    """The scene's keypoint sites, else stand-ins from the collision geoms."""
    kp = keypoints_from_sites(m, layout, n)
    return kp if kp is not None else default_keypoints_local(m, layout, n)


def default_keypoints_local(m: mujoco.MjModel, layout: SceneLayout, n: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """Stand-in keypoints when the object asset's are not at hand: points spread over the object's
    collision geoms' bounding boxes (deterministic), in their part's body frame."""
    pts, parts = [], []
    geoms = [g for g in layout.object_geoms]
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)] + [[0, 0, 0]], float)
    for g in geoms:
        b = int(m.geom_bodyid[g])
        half = m.geom_aabb[g][3:]
        R = _quat_to_mat_np(m.geom_quat[g])
        for sgn in signs:
            local = m.geom_pos[g] + R @ (m.geom_aabb[g][:3] + sgn * half)
            if b == layout.object_top_body:
                parts.append(1)
            else:
                parts.append(0)
                local = local if b == layout.object_body else m.body_pos[b] + _quat_to_mat_np(m.body_quat[b]) @ local
            pts.append(local)
    pts, parts = np.array(pts), np.array(parts, dtype=np.int32)
    idx = np.arange(n) % len(pts)
    return pts[idx], parts[idx]


def default_pose(m: mujoco.MjModel, layout: SceneLayout, clearance: float = 0.08) -> np.ndarray:
    """A resting pose for a bare scene file: its first keyframe if it has one, else ``qpos0`` with
    the wrist raised until the hand's lowest collision geom (bounding sphere) is ``clearance``
    above the object's highest one."""
    if m.nkey > 0:
        return m.key_qpos[0].copy()
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    mujoco.mj_kinematics(m, d)
    coll = (m.geom_contype | m.geom_conaffinity) > 0
    rob = [g for g in layout.robot_geoms if coll[g]]
    obj = [g for g in layout.object_geoms if coll[g]]
    low = min(d.geom_xpos[g][2] - m.geom_rbound[g] for g in rob)
    top = max(d.geom_xpos[g][2] + m.geom_rbound[g] for g in obj) if obj else 0.0
    q = m.qpos0.copy()
    # raised along world z, in the slides' frame (the chain's base is rotated: Scene.wrist_mount)
    q[:3] += np.asarray(layout.chain.R0).T @ np.array([0.0, 0.0, top + clearance - low])
    return q


def synthetic_reference(m: mujoco.MjModel, layout: SceneLayout, num_frames: int = 120, rate_hz: float = REFERENCE_RATE_HZ,
                        keypoints: tuple[np.ndarray, np.ndarray] | None = None, qpos: np.ndarray | None = None,
                        settle_steps: int = 0) -> tuple[dict, dict]:
    """A reference (arrays, meta) satisfying the reference schema's fields the env reads, holding the
    scene's default pose (``qpos0`` or ``qpos``) still; with ``settle_steps`` the pose is first
    simulated under the wrist/hand position controllers so the object rests on the table."""
    d = mujoco.MjData(m)
    d.qpos[:] = default_pose(m, layout) if qpos is None else qpos
    if settle_steps:
        d.ctrl[:] = d.qpos[:m.nu]
        for _ in range(settle_steps):
            mujoco.mj_step(m, d)
        d.qvel[:] = 0
    mujoco.mj_kinematics(m, d)
    local, part = keypoints if keypoints is not None else object_keypoints_local(m, layout)
    oa = layout.object_qadr
    pos, quat = d.qpos[oa:oa + 3].copy(), d.qpos[oa + 3:oa + 7].copy()
    theta = float(d.qpos[layout.hinge_qadr]) if layout.hinge_qadr >= 0 else 0.0
    kp = np.asarray(object_keypoints_world(jnp.asarray(local), jnp.asarray(part), jnp.asarray(pos),
                                           jnp.asarray(quat), theta))
    T = num_frames
    rep = lambda x: np.repeat(np.asarray(x, np.float64)[None], T, axis=0)  # noqa: E731
    arrays = {
        "t": np.arange(T) / rate_hz,
        "qpos": rep(d.qpos),
        "wrist_qpos": rep(d.qpos[:6]),
        "wrist_pos": rep(d.xpos[layout.palm_body]),
        "wrist_quat": rep(d.xquat[layout.palm_body]),
        "joint_pos": rep(d.qpos[6:oa]),
        "object_pos": rep(pos),
        "object_quat": rep(quat),
        "object_joint": np.full(T, theta),
        "object_keypoints": rep(kp),
        "contact_mask": np.zeros((T, 0), bool),  # no keypoints, no contacts (the contact reward is constant)
    }
    # nothing is picked up: w(t) = 1 throughout, so an augmentation is a rigid planar offset
    meta = {"rate_hz": rate_hz, "pickup_index": T - 1, "use_index": T - 1, "keypoint_sites": []}
    return arrays, meta
