"""The wrist as the object carries it: the retargeting cost's frame-to-frame terms in the object's frame.

The smoothness and acceleration terms pull each frame's wrist towards the previous frames'. In
world coordinates that is a low-pass filter on the wrist: while the hand holds a tool that turns,
the filtered wrist lags the turn and then overshoots it, and with fingertips kept at their gaps on
a round handle the lag shows up as the tool sliding along its axis in the hand (the LEAP
screwdriver's reference slid 39 mm in the palm during the turn upright, which no grip follows:
README "The reference's wrist lagged the turn"). Measured in the frame of the object the same terms
ask the hand to keep moving as it moved relative to the object: a held object carries the wrist
with it, and where the object rests (before the pickup) nothing changes.

The wrist is the scene's chain of three slides and three hinges (x, then the rotated y, then the
twice-rotated z) on a base rotated by the mount R0 (`Scene.wrist_mount`: the first hinge 45 degrees up from the fingers), with
no offsets between the links, so the last link's world pose is (R0 Rx(a) Ry(b) Rz(c), R0 t):
scipy's intrinsic "XYZ" Euler angles. Poses are (R (3, 3), p (3,)) pairs; wrist variables are
(tx, ty, tz, rx, ry, rz) [m, rad].
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from stages.common.geometry import quat_to_mat
from stages.common.models.scene import chain_pose

Pose = tuple[np.ndarray, np.ndarray]


def wrist_link_pose(qw: np.ndarray, mount: np.ndarray) -> Pose:
    """World pose (R, p) of the wrist chain's last link at the 6 wrist variables."""
    p, R = chain_pose(qw, mount)
    return R, p


def hinge_axes(qw: np.ndarray, mount: np.ndarray) -> np.ndarray:
    """(3, 3) world axes of the three wrist hinges as columns: the rotation part of the wrist
    link's geometric Jacobian."""
    Rx = Rotation.from_euler("X", qw[3]).as_matrix()
    Rxy = Rx @ Rotation.from_euler("Y", qw[4]).as_matrix()
    return mount @ np.stack([np.array([1.0, 0.0, 0.0]), Rx[:, 1], Rxy[:, 2]], axis=1)


def object_pose(object_qpos: np.ndarray) -> Pose:
    """(R, p) of the object's root from its free joint's (pos, quat wxyz)."""
    return quat_to_mat(np.asarray(object_qpos[3:7], float)), np.asarray(object_qpos[:3], float)


def relative(frame: Pose, pose: Pose) -> Pose:
    """``pose`` in ``frame``."""
    (Rf, pf), (R, p) = frame, pose
    return Rf.T @ R, Rf.T @ (p - pf)


def compose(frame: Pose, pose: Pose) -> Pose:
    """``pose`` given in ``frame``, in the world."""
    (Rf, pf), (R, p) = frame, pose
    return Rf @ R, Rf @ p + pf


def toward(qw: np.ndarray, pose: Pose, mount: np.ndarray, damping: float = 0.05) -> np.ndarray:
    """The wrist variables one damped least-squares step from ``qw`` towards ``pose`` (a frame's
    motion away): a warm start, not an inverse of the chain. At the spin's gimbal lock (the middle
    hinge through +-90 degrees, the outer two aligned) an exact inverse jumps between branches
    whose hinges differ by pi; the damped step moves them continuously and leaves what it cannot
    reach there (a few 1e-4 rad) to the solver."""
    q = np.array(qw, float)
    R, q[:3] = pose[0], mount.T @ pose[1]
    err = Rotation.from_matrix(R @ wrist_link_pose(q, mount)[0].T).as_rotvec()  # world frame
    J = hinge_axes(q, mount)
    q[3:6] += np.linalg.solve(J.T @ J + damping ** 2 * np.eye(3), J.T @ err)
    return q


def carried(qw: np.ndarray, obj_from: Pose, obj_to: Pose, mount: np.ndarray) -> Pose:
    """Where the wrist at ``qw`` goes if it keeps its place in the object's frame while the object
    moves from ``obj_from`` to ``obj_to``."""
    return compose(obj_to, relative(obj_from, wrist_link_pose(qw, mount)))


def extrapolated(qw1: np.ndarray, qw2: np.ndarray, obj1: Pose, obj2: Pose, obj_now: Pose, mount: np.ndarray) -> Pose:
    """Constant velocity in the object's frame: the wrist one frame on from ``qw1`` (object at
    ``obj1``) by the same body-frame step it took from ``qw2`` (object at ``obj2``), placed on the
    object at ``obj_now``."""
    R1, p1 = relative(obj1, wrist_link_pose(qw1, mount))
    R2, p2 = relative(obj2, wrist_link_pose(qw2, mount))
    step = (R2.T @ R1, R2.T @ (p1 - p2))               # rel2^-1 rel1
    return compose(obj_now, compose((R1, p1), step))    # obj_now rel1 step


class WristPoseTask:
    """w_p ||p(q) - p*||^2 + w_r ||log(R(q) R*^T)||^2 on the wrist link's pose: the frame-to-frame
    terms on the wrist as a pose, not as joint values. Near the gimbal lock of the spin a joint
    target would have to be an inverse of the chain, which jumps between branches there (an exact
    solve dragged the palm along at 96 rad/s, damped steps drifted 7 cm); the pose residual is
    smooth, and the SQP, with the joint-space smoothness on the hinges, moves them continuously.
    ``weight`` (6,): translation then rotation [cost/m^2, cost/rad^2], the joint terms' weights."""

    def __init__(self, target: Pose, weight: np.ndarray, n: int, mount: np.ndarray):
        self.R, self.p = target
        self.mount = mount
        self.sqrt_w = np.sqrt(np.asarray(weight, float))
        self.n = n

    def residual(self, lin) -> np.ndarray:
        R, p = wrist_link_pose(lin.q[:6], self.mount)
        rot = Rotation.from_matrix(R @ self.R.T).as_rotvec()    # world frame
        return self.sqrt_w * np.concatenate([p - self.p, rot])

    def jacobian(self, lin) -> np.ndarray:
        # d log(R R*^T) / dq ~ the hinge axes for the small errors the term sees (a frame's step)
        J = np.zeros((6, self.n))
        J[:3, :3] = self.mount
        J[3:, 3:6] = hinge_axes(lin.q[:6], self.mount)
        return self.sqrt_w[:, None] * J
