"""Human hand keypoint conventions: 21 keypoints in OpenPose order."""

from __future__ import annotations

import numpy as np

OPENPOSE_NAMES: tuple[str, ...] = (
    "wrist",
    "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip",
    "index_mcp", "index_pip", "index_dip", "index_tip",
    "middle_mcp", "middle_pip", "middle_dip", "middle_tip",
    "ring_mcp", "ring_pip", "ring_dip", "ring_tip",
    "little_mcp", "little_pip", "little_dip", "little_tip",
)
NUM_KEYPOINTS = 21

# openpose[i] = mano[MANO_TO_OPENPOSE[i]] (MANO/ARCTIC joint order: wrist, index1-3, middle1-3,
# little1-3, ring1-3, thumb1-3, then the five tips thumb, index, middle, ring, little)
MANO_TO_OPENPOSE = np.array([0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20])

# (parent, child) bones of the OpenPose skeleton
BONES: tuple[tuple[int, int], ...] = tuple(
    (0 if j % 4 == 1 else j - 1, j) for j in range(1, 21)
)
FINGERTIPS = (4, 8, 12, 16, 20)


def mano_to_openpose(joints: np.ndarray) -> np.ndarray:
    """(..., 21, 3) MANO joint order -> OpenPose order."""
    return np.asarray(joints)[..., MANO_TO_OPENPOSE, :]


def bone_lengths(kp: np.ndarray) -> np.ndarray:
    """(..., 21, 3) -> (..., 20) bone lengths [m] in BONES order."""
    kp = np.asarray(kp)
    parents = np.array([b[0] for b in BONES])
    children = np.array([b[1] for b in BONES])
    return np.linalg.norm(kp[..., children, :] - kp[..., parents, :], axis=-1)


def wrist_frame(kp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The human wrist frame from OpenPose keypoints (..., 21, 3) -> (R (..., 3, 3), p (..., 3)).

    Origin at the wrist keypoint; x towards the middle-finger MCP; z the palmar normal (out of
    the palm, for a right hand: cross(index MCP - wrist, little MCP - wrist)); y = z x x. The hand
    config's `wrist_to_palm` transform is expressed in this frame.
    """
    kp = np.asarray(kp, dtype=np.float64)
    p = kp[..., 0, :]
    x = kp[..., 9, :] - p
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    z = np.cross(kp[..., 5, :] - p, kp[..., 17, :] - p)
    z = z - np.sum(z * x, -1, keepdims=True) * x
    z = z / np.linalg.norm(z, axis=-1, keepdims=True)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=-1), p
