"""The robot's object rests where its own shape and mass put it, not where the human's did.

A demo shows the human's tool lying on the table; the robot handles a scaled copy of it (a 3D
print of another mass distribution, README "Objects and scenes"), which may rest in another pose:
the stacked halves of the scissors tip them about their long axis, by 15.7 degrees for the
steel-and-plastic 1x pair and by 10.3 degrees for LEAP's 2x print. Given the captured pose, the
simulator drops its object into its own rest at once, ~8 mm of keypoint error off the reference
before the hand arrives, and the retargeted grasp meets a tool that is not where it was planned.

So the retargeter moves the object's whole trajectory by one constant body-frame offset D that
takes the first captured pose to the robot object's rest nearest to it (`resting_pose` tipped from
that pose about its body x and y: the heading and a round handle's roll stay) with the same
body-origin position on the table: while it lies still the object
is at its rest, and once lifted it moves as captured with the same offset in the hand, where the
hand is retargeted to it. (A tilt about the scissors' blade axis leaves that axis, which their
success criterion reads, unchanged.) Applied only where the demo starts with the object lying
still: its first frames rest, its lowest point is within 1 cm of the table, and the rest it tips
into is within 30 degrees of the first pose.
"""

from __future__ import annotations

import numpy as np

from stages.common.geometry import mat_to_quat, quat_angle, quat_mul, quat_rotate, quat_to_mat, resting_frames
from stages.common.models.rest_pose import lowest_point, resting_pose

# a first pose further than this from the rest it tips into is not the object lying on the table
# (it is held, or stands on an end), and is left as captured
MAX_REST_OFFSET_DEG = 30.0
MIN_REST_FRAMES = 2
# a first pose whose lowest point is higher than this above the table is held, not lying
MAX_TABLE_GAP_M = 0.01


def rest_offset(obj, pos: np.ndarray, quat: np.ndarray, keypoints: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The body-frame offset (d_pos (3,) [m], d_quat (4,) wxyz) from the first pose of (pos (T, 3),
    quat (T, 4)) to ``obj``'s rest nearest to it at that pose's table position; None where the
    object does not start lying still (``keypoints`` (T, K, 3): whether it rests)."""
    if resting_frames(keypoints) < MIN_REST_FRAMES or lowest_point(obj, pos[0], quat[0]) > MAX_TABLE_GAP_M:
        return None
    R0 = quat_to_mat(np.asarray(quat[0], float))
    pt, qt = resting_pose(obj, quat[0], pos[0][0], pos[0][1])
    d_quat = mat_to_quat(R0.T @ quat_to_mat(qt))
    if offset_angle_deg(d_quat) > MAX_REST_OFFSET_DEG:
        return None
    return R0.T @ (pt - np.asarray(pos[0], float)), d_quat


def apply_offset(pos: np.ndarray, quat: np.ndarray, d_pos: np.ndarray, d_quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every pose moved by the body-frame offset: p + R d_pos, q * d_quat."""
    quat = np.asarray(quat, float)
    return np.asarray(pos, float) + quat_rotate(quat, np.broadcast_to(d_pos, np.shape(pos))), \
        quat_mul(quat, np.broadcast_to(d_quat, quat.shape))


def offset_angle_deg(d_quat: np.ndarray) -> float:
    return float(np.degrees(quat_angle(np.array([1.0, 0.0, 0.0, 0.0]), np.asarray(d_quat, float))))
