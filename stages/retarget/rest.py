"""The robot's object rests where its own shape and mass put it, not where the human's did.

A demo shows the human's tool lying on the table; the robot handles a scaled copy of it (a 3D
print of another mass distribution, README "Objects and scenes"), which may rest in another pose:
the stacked halves of the scissors tip them about their long axis, by 15.7 degrees for the
steel-and-plastic 1x pair and by 10.3 degrees for LEAP's 2x print. Given the captured pose, the
simulator drops its object into its own rest at once, ~8 mm of keypoint error off the reference
before the hand arrives, and the retargeted grasp meets a tool that is not where it was planned.

So the retargeter moves the object's whole trajectory by one constant body-frame offset D that
takes the first captured pose to the robot object's rest (`stages.common.models.rest_pose`) with
the same heading and the same body-origin position on the table: while it lies still the object
is at its rest, and once lifted it moves as captured with the same offset in the hand, where the
hand is retargeted to it. (A tilt about the scissors' blade axis leaves that axis, which their
success criterion reads, unchanged.) Applied only where the demo starts with the object lying
still (its first frames rest and its body z is within 30 degrees of up).
"""

from __future__ import annotations

import numpy as np

from stages.common.geometry import mat_to_quat, quat_mul, quat_rotate, quat_to_mat, resting_frames
from stages.common.models.rest_pose import resting_pose

MAX_LYING_TILT_RAD = np.deg2rad(30.0)  # a first pose tilted more than this is not "lying"
MIN_REST_FRAMES = 2


def rest_offset(obj, pos: np.ndarray, quat: np.ndarray, keypoints: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The body-frame offset (d_pos (3,) [m], d_quat (4,) wxyz) from the first pose of (pos (T, 3),
    quat (T, 4)) to ``obj``'s rest with that pose's heading and table position; None where the
    object does not start lying still (``keypoints`` (T, K, 3): whether it rests)."""
    R0 = quat_to_mat(np.asarray(quat[0], float))
    if resting_frames(keypoints) < MIN_REST_FRAMES or np.arccos(np.clip(R0[2, 2], -1, 1)) > MAX_LYING_TILT_RAD:
        return None
    p_rest, q_rest = resting_pose(obj)
    Rr = quat_to_mat(q_rest)
    yaw = np.arctan2(R0[1, 0], R0[0, 0]) - np.arctan2(Rr[1, 0], Rr[0, 0])  # the body x's heading kept
    c, s = np.cos(yaw), np.sin(yaw)
    Rt = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ Rr
    pt = np.array([pos[0][0], pos[0][1], p_rest[2]])
    d_pos = R0.T @ (pt - np.asarray(pos[0], float))
    return d_pos, mat_to_quat(R0.T @ Rt)


def apply_offset(pos: np.ndarray, quat: np.ndarray, d_pos: np.ndarray, d_quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every pose moved by the body-frame offset: p + R d_pos, q * d_quat."""
    quat = np.asarray(quat, float)
    return np.asarray(pos, float) + quat_rotate(quat, np.broadcast_to(d_pos, np.shape(pos))), \
        quat_mul(quat, np.broadcast_to(d_quat, quat.shape))


def offset_angle_deg(d_quat: np.ndarray) -> float:
    return float(np.degrees(2.0 * np.arccos(np.clip(abs(float(d_quat[0])), 0.0, 1.0))))
