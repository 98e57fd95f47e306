"""Rotations and rigid transforms, vectorised over leading axes.

Conventions: quaternions are wxyz (scalar first) and unit; rotation matrices act on column
vectors (x_world = R @ x_body); rot6d is the first two columns of R, flattened column-major
(r00, r10, r20, r01, r11, r21). scipy (xyzw) is used only here, converted at the edge.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp


def normalize(v: np.ndarray, axis: int = -1) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=axis, keepdims=True)


def quat_to_scipy(q_wxyz: np.ndarray) -> Rotation:
    q = np.asarray(q_wxyz, dtype=np.float64)
    return Rotation.from_quat(q[..., [1, 2, 3, 0]].reshape(-1, 4) if q.ndim > 1 else q[[1, 2, 3, 0]])


def scipy_to_quat(r: Rotation) -> np.ndarray:
    return r.as_quat()[..., [3, 0, 1, 2]]


def quat_canonical(q: np.ndarray) -> np.ndarray:
    """Same rotation with w >= 0 (q and -q are one rotation)."""
    q = np.asarray(q, dtype=np.float64)
    return np.where(q[..., :1] < 0, -q, q)


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = np.moveaxis(np.asarray(a, float), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, float), -1, 0)
    return np.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], axis=-1)


def quat_conj(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.moveaxis(normalize(q), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def mat_to_quat(R: np.ndarray) -> np.ndarray:
    R = np.asarray(R, dtype=np.float64)
    flat = R.reshape(-1, 3, 3)
    q = scipy_to_quat(Rotation.from_matrix(flat))
    return quat_canonical(q).reshape(R.shape[:-2] + (4,))


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("...ij,...j->...i", quat_to_mat(q), v)


def axis_angle_to_quat(aa: np.ndarray) -> np.ndarray:
    aa = np.asarray(aa, dtype=np.float64)
    angle = np.linalg.norm(aa, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(half)/angle -> 1/2 as angle -> 0
    k = np.where(angle > 1e-12, np.sin(half) / np.where(angle > 1e-12, angle, 1.0), 0.5)
    return np.concatenate([np.cos(half), aa * k], axis=-1)


def quat_to_axis_angle(q: np.ndarray) -> np.ndarray:
    q = quat_canonical(normalize(q))
    s = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    k = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return q[..., 1:] * k


def quat_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle [rad] of the rotation taking a to b."""
    d = np.abs(np.sum(normalize(a) * normalize(b), axis=-1))
    return 2.0 * np.arccos(np.clip(d, -1.0, 1.0))


def euler_xyz_to_quat(e: np.ndarray) -> np.ndarray:
    """Extrinsic x-y-z Euler angles [rad] (R = Rz @ Ry @ Rx) -> wxyz."""
    e = np.asarray(e, dtype=np.float64)
    return quat_canonical(scipy_to_quat(Rotation.from_euler("xyz", e.reshape(-1, 3))).reshape(e.shape[:-1] + (4,)))


def quat_to_euler_xyz(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    return quat_to_scipy(q.reshape(-1, 4)).as_euler("xyz").reshape(q.shape[:-1] + (3,))


def rot_z(angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    z, o = np.zeros_like(c), np.ones_like(c)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def mat_to_rot6d(R: np.ndarray) -> np.ndarray:
    R = np.asarray(R)
    return np.concatenate([R[..., :, 0], R[..., :, 1]], axis=-1)


def rot6d_to_mat(r: np.ndarray) -> np.ndarray:
    a, b = r[..., :3], r[..., 3:]
    x = normalize(a)
    y = normalize(b - np.sum(x * b, -1, keepdims=True) * x)
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=-1)


def slerp_quats(times: np.ndarray, quats: np.ndarray, new_times: np.ndarray) -> np.ndarray:
    """Spherical interpolation of wxyz quaternions sampled at ``times`` onto ``new_times``
    (clamped to the sampled span)."""
    t = np.asarray(times, dtype=np.float64)
    nt = np.clip(np.asarray(new_times, dtype=np.float64), t[0], t[-1])
    return quat_canonical(scipy_to_quat(Slerp(t, quat_to_scipy(np.asarray(quats)))(nt)))


def se3(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.zeros(np.shape(R)[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def transform_points(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply 4x4 transform(s) T (..., 4, 4) to points (..., N, 3)."""
    return np.einsum("...ij,...nj->...ni", T[..., :3, :3], pts) + T[..., None, :3, 3]


def object_velocities(t: np.ndarray, pos: np.ndarray, quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World linear and angular velocity by central differences (omega = 2 qdot q^*)."""
    q = np.array(quat, dtype=np.float64)
    for i in range(1, len(q)):  # sign continuity
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    if len(t) < 2:
        return np.zeros_like(pos), np.zeros_like(pos)
    v = np.gradient(pos, t, axis=0)
    qd = np.gradient(q, t, axis=0)
    w, x, y, z = q.T
    conj = np.stack([w, -x, -y, -z], -1)
    aw, ax, ay, az = qd.T
    bw, bx, by, bz = conj.T
    vec = np.stack([aw * bx + ax * bw + ay * bz - az * by,
                    aw * by - ax * bz + ay * bw + az * bx,
                    aw * bz + ax * by - ay * bx + az * bw], -1)
    return v, 2.0 * vec


# Mean keypoint displacement [m] from the first frame below which a captured object counts as
# still resting: the triangulated tools wander 1.3-3.5 mm while they lie on the table (synthetic
# captures of all four pairs) and leave it by more than 5 mm only within 0.1 s of the pickup.
REST_TOLERANCE_M = 0.005


def resting_frames(keypoints: np.ndarray, tol: float = REST_TOLERANCE_M) -> int:
    """How many leading frames the object rests in: until its keypoints (T, K, 3) first move a mean
    of more than ``tol`` [m] from the first frame's (all T if they never do)."""
    kp = np.asarray(keypoints, np.float64)
    moved = np.linalg.norm(kp - kp[0], axis=-1).mean(-1) > tol
    return int(np.argmax(moved)) if moved.any() else len(kp)


def reference_object_velocities(t: np.ndarray, pos: np.ndarray, quat: np.ndarray,
                                keypoints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The velocities an env resets the object to and rewards: central differences
    (`object_velocities`), zero while the object rests (`resting_frames`). Why: differences of a
    capture's noise give a resting tool 2-3 cm/s, and a body of revolution on a table (the
    screwdriver, no rolling resistance in the model) keeps rolling at that speed: reset so at the
    demo's start, the LEAP screwdriver rolled 67 degrees and 28 mm away before the hand reached it,
    where the reference's lies still."""
    v, w = object_velocities(t, pos, quat)
    n = resting_frames(keypoints)
    v[:n] = 0.0
    w[:n] = 0.0
    return v, w
