"""A parametric adult human right hand: 21 keypoints (OpenPose order) from a wrist pose and
20 joint angles, with anatomical joint limits.

Wrist frame (the frame of `stages.common.keypoints.wrist_frame`): origin at the wrist keypoint,
x towards the middle-finger MCP, z the palmar normal (out of the palm), y = z x x (towards the
little finger for a right hand). The model is built so that ``wrist_frame(forward(R, p, q)) ==
(R, p)`` exactly.

Every finger is a chain of segments; a segment frame has x along the bone and z on the flexion
side. ``flex`` rotates a segment's x towards its z (about local -y); ``abd`` rotates x towards
local y (about local z), i.e. towards the little finger for the four long fingers. Joint angles
[rad], in `JOINT_NAMES` order; zero = flat hand with the thumb resting beside the palm.

Proportions: adult palm (wrist to middle MCP) 0.090 m; phalanx lengths per finger from published
anthropometry of the adult hand (proximal/middle/distal, distal measured to the fingertip centre):
index 40/23/20 mm, middle 45/27/21 mm, ring 42/26/21 mm, little 33/19/18 mm, thumb metacarpal/
proximal/distal 42/32/27 mm. Limits (rad): MCP flexion -0.35..1.57 (20 deg extension, 90 deg
flexion), MCP ab/adduction +-0.35 (+-20 deg), PIP 0..1.92 (110 deg), DIP 0..1.40 (80 deg); thumb
CMC flexion -0.50..1.00, CMC abduction -0.60..0.70, MCP flexion -0.20..1.00 (55 deg), IP
-0.30..1.40 (15 deg hyperextension, 80 deg flexion).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# keypoint indices per finger: base keypoint then the three joints/tip it carries
FINGER_KEYPOINTS: dict[str, tuple[int, int, int, int]] = {
    "thumb": (1, 2, 3, 4),
    "index": (5, 6, 7, 8),
    "middle": (9, 10, 11, 12),
    "ring": (13, 14, 15, 16),
    "little": (17, 18, 19, 20),
}
FINGERS: tuple[str, ...] = tuple(FINGER_KEYPOINTS)

JOINT_NAMES: tuple[str, ...] = (
    "thumb_cmc_abd", "thumb_cmc_flex", "thumb_mcp_flex", "thumb_ip_flex",
    "index_mcp_abd", "index_mcp_flex", "index_pip_flex", "index_dip_flex",
    "middle_mcp_abd", "middle_mcp_flex", "middle_pip_flex", "middle_dip_flex",
    "ring_mcp_abd", "ring_mcp_flex", "ring_pip_flex", "ring_dip_flex",
    "little_mcp_abd", "little_mcp_flex", "little_pip_flex", "little_dip_flex",
)
NUM_JOINTS = len(JOINT_NAMES)

_FINGER_LIMITS = [(-0.35, 0.35), (-0.35, 1.57), (0.0, 1.92), (0.0, 1.40)]
_THUMB_LIMITS = [(-0.60, 0.70), (-0.50, 1.00), (-0.20, 1.00), (-0.30, 1.40)]
JOINT_LIMITS = np.array(_THUMB_LIMITS + _FINGER_LIMITS * 4)  # (20, 2) rad

# a relaxed, slightly curled hand
RELAXED = np.array([0.0, 0.2, 0.2, 0.2] + [0.0, 0.3, 0.4, 0.2] * 4)

# finger radius [m]: keypoints lie on the finger's centre line; the skin is this far from it
FINGER_RADIUS = 0.008


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def _frame(x, z_hint) -> np.ndarray:
    """Rotation whose columns are x, y = z x x, z (z_hint orthogonalised against x)."""
    x = _unit(x)
    z = np.asarray(z_hint, dtype=np.float64)
    z = _unit(z - (z @ x) * x)
    return np.stack([x, np.cross(z, x), z], axis=-1)


def _splay(angle: float) -> np.ndarray:
    """Rest frame of a long finger pointing at ``angle`` [rad] from x towards y, flexing to +z."""
    return _frame([np.cos(angle), np.sin(angle), 0.0], [0.0, 0.0, 1.0])


@dataclass(frozen=True)
class HandModel:
    """Geometry of one hand: per finger the base keypoint (wrist frame), the rest frame of its
    first segment and its three segment lengths [m]."""

    base: dict[str, np.ndarray]
    rest: dict[str, np.ndarray]
    lengths: dict[str, np.ndarray]
    limits: np.ndarray = field(default_factory=lambda: JOINT_LIMITS.copy())  # (20, 2) rad

    @property
    def palm_length(self) -> float:
        return float(np.linalg.norm(self.base["middle"]))


def default_hand(scale: float = 1.0) -> HandModel:
    """An adult right hand (palm 0.090 m); ``scale`` scales every length."""
    base = {
        "thumb": np.array([0.025, -0.020, 0.010]),
        "index": np.array([0.085, -0.024, 0.0]),
        "middle": np.array([0.090, 0.0, 0.0]),
        "ring": np.array([0.085, 0.020, 0.0]),
        "little": np.array([0.077, 0.038, 0.0]),
    }
    rest = {
        # thumb metacarpal: radially out of the palm, slightly palmar; flexes across the palm
        "thumb": _frame([0.62, -0.74, 0.25], [0.0, 0.6, 0.8]),
        "index": _splay(-0.10),
        "middle": _splay(0.0),
        "ring": _splay(0.08),
        "little": _splay(0.18),
    }
    lengths = {
        "thumb": np.array([0.042, 0.032, 0.027]),
        "index": np.array([0.040, 0.023, 0.020]),
        "middle": np.array([0.045, 0.027, 0.021]),
        "ring": np.array([0.042, 0.026, 0.021]),
        "little": np.array([0.033, 0.019, 0.018]),
    }
    return HandModel({k: v * scale for k, v in base.items()}, rest, {k: v * scale for k, v in lengths.items()})


def _rot_abd(a: np.ndarray) -> np.ndarray:
    """(...,) -> (..., 3, 3): rotation about local z by a (x towards y)."""
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(np.shape(a) + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


def _rot_flex(a: np.ndarray) -> np.ndarray:
    """(...,) -> (..., 3, 3): rotation about local -y by a (x towards z)."""
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(np.shape(a) + (3, 3))
    R[..., 0, 0], R[..., 0, 2], R[..., 2, 0], R[..., 2, 2], R[..., 1, 1] = c, -s, s, c, 1.0
    return R


def forward_local(q: np.ndarray, model: HandModel | None = None) -> np.ndarray:
    """Joint angles (..., 20) [rad] -> keypoints (..., 21, 3) [m] in the wrist frame."""
    model = model or default_hand()
    q = np.asarray(q, dtype=np.float64)
    out = np.zeros(q.shape[:-1] + (21, 3))
    for f, name in enumerate(FINGERS):
        kp = FINGER_KEYPOINTS[name]
        qa, q1, q2, q3 = (q[..., 4 * f + k] for k in range(4))
        L = model.lengths[name]
        p = np.broadcast_to(model.base[name], q.shape[:-1] + (3,))
        R = model.rest[name] @ _rot_abd(qa) @ _rot_flex(q1)
        out[..., kp[0], :] = p
        for k, (ang, length) in enumerate(zip((None, q2, q3), L, strict=True)):
            if ang is not None:
                R = R @ _rot_flex(ang)
            p = p + R[..., :, 0] * length
            out[..., kp[k + 1], :] = p
    return out


def forward(R_wrist: np.ndarray, p_wrist: np.ndarray, q: np.ndarray, model: HandModel | None = None) -> np.ndarray:
    """World keypoints (..., 21, 3) of a hand with wrist pose (R (..., 3, 3), p (..., 3)) and
    joint angles q (..., 20)."""
    local = forward_local(q, model)
    return np.einsum("...ij,...kj->...ki", np.asarray(R_wrist, float), local) + np.asarray(p_wrist, float)[..., None, :]


def bone_points(kp: np.ndarray, per_bone: int = 4, fingers: tuple[str, ...] = FINGERS) -> np.ndarray:
    """Points along the finger bones' centre lines (MCP/CMC..tip; not the palm), including the
    keypoints: (..., 21, 3) -> (..., len(fingers) * (3 * per_bone + 1), 3)."""
    kp = np.asarray(kp)
    pts = []
    s = np.arange(per_bone) / per_bone
    for name in fingers:
        idx = FINGER_KEYPOINTS[name]
        for a, b in zip(idx[:-1], idx[1:], strict=True):
            pa, pb = kp[..., a, :], kp[..., b, :]
            pts.append(pa[..., None, :] + s[:, None] * (pb - pa)[..., None, :])
        pts.append(kp[..., idx[-1], :][..., None, :])
    return np.concatenate(pts, axis=-2)


def clip_to_limits(q: np.ndarray, model: HandModel | None = None) -> np.ndarray:
    lim = (model or default_hand()).limits
    return np.clip(q, lim[:, 0], lim[:, 1])


def within_limits(q: np.ndarray, tol: float = 1e-9, model: HandModel | None = None) -> bool:
    lim = (model or default_hand()).limits
    q = np.asarray(q)
    return bool(np.all(q >= lim[:, 0] - tol) and np.all(q <= lim[:, 1] + tol))
