"""The tracking policy's observation and action, in numpy: what deploy runs on a robot.

The same vector and the same target as the training env (``stages/env/tracking.py``; a test
checks both against the env itself), without JAX:

    obs = [object position (3), object rotation rot6d (6: R[:, 0], R[:, 1]), object hinge angle (1,
           0 for a rigid object), robot joints at t (nu), robot joints at t-1 (nu), last action (nu),
           phase (1) = ref_index / (T - 1)]
    target = clip(qpos_ref[ref_index + decimation][actuated] + alpha * clip(a, -c, c) + finger_offset,
                  ctrlrange)

"Robot joints" are the actuated joints in actuator order: the 6 floating-wrist coordinates
(wrist_tx, ty, tz [m], rx, ry, rz [rad]) then the hand's joints. On a real robot the wrist
coordinates come from the arm's forward kinematics and the object pose from motion capture;
the env adds noise and lag in training, deploy observes what the sensors give.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import mujoco
import numpy as np

from .errors import InputError
from .geometry import mat_to_rot6d, quat_to_mat

WRIST_JOINTS = ("wrist_tx", "wrist_ty", "wrist_tz", "wrist_rx", "wrist_ry", "wrist_rz")


def rot6d(quat: np.ndarray) -> np.ndarray:
    return mat_to_rot6d(quat_to_mat(quat))


def actuated_qpos_addresses(m: mujoco.MjModel) -> np.ndarray:
    return np.array([m.jnt_qposadr[m.actuator_trnid[a, 0]] for a in range(m.nu)], dtype=int)


def ctrl_limits(m: mujoco.MjModel, unclamp_unlimited_hinges: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) per actuator as the env clips targets (+-inf where not clamped)."""
    limited = np.asarray(m.actuator_ctrllimited, bool).copy()
    if unclamp_unlimited_hinges:
        for a in range(m.nu):
            j = m.actuator_trnid[a, 0]
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE and not m.jnt_limited[j]:
                limited[a] = False
    lo = np.where(limited, m.actuator_ctrlrange[:, 0], -np.inf)
    hi = np.where(limited, m.actuator_ctrlrange[:, 1], np.inf)
    return lo, hi


def alpha_vector(action_cfg: Mapping[str, Any], nu: int) -> np.ndarray:
    """Residual scale per actuator from the env config's ``action`` section."""
    if action_cfg.get("alpha") is not None:
        alpha = np.asarray(action_cfg["alpha"], np.float64)
        if alpha.shape != (nu,):
            raise InputError(None, "env_config.action.alpha", f"has {alpha.size} values; the scene has {nu} actuators")
        return alpha
    return np.concatenate([np.full(3, action_cfg["alpha_wrist_pos"]), np.full(3, action_cfg["alpha_wrist_rot"]),
                           np.full(nu - 6, action_cfg["alpha_finger"])])


@dataclass
class TrackingIO:
    """Observation builder and action-to-target map of one policy on one reference.

    ``qpos_ref`` (T, nq) is the reference's full scene qpos at its rate; one control step advances
    the reference index by ``decimation`` frames (120 Hz reference, 30 Hz control).
    """

    qpos_ref: np.ndarray
    act_qadr: np.ndarray
    alpha: np.ndarray
    ctrl_lo: np.ndarray
    ctrl_hi: np.ndarray
    decimation: int
    action_clip: float = 2.0
    finger_offset: np.ndarray | None = None
    # (T, nu) added to the reference's targets: the env config's squeeze (stages/common/grip.py)
    target_offset: np.ndarray | None = None
    ref_index: int = 0
    prev_q: np.ndarray | None = field(default=None, repr=False)
    last_action: np.ndarray | None = field(default=None, repr=False)

    @classmethod
    def from_config(cls, m: mujoco.MjModel, qpos_ref: np.ndarray, env_config: Mapping[str, Any],
                    target_offset: np.ndarray | None = None) -> "TrackingIO":
        """``target_offset``: the reference's squeeze (`stages.common.grip.reference_target_offsets`)
        where the env config has one."""
        sim = env_config["sim"]
        lo, hi = ctrl_limits(m, bool(sim.get("unclamp_unlimited_hinges", True)))
        qpos_ref = np.asarray(qpos_ref, np.float64)
        if qpos_ref.ndim != 2 or qpos_ref.shape[1] != m.nq:
            raise InputError(None, "qpos", f"has shape {qpos_ref.shape}, the scene has nq = {m.nq}")
        return cls(qpos_ref=qpos_ref, act_qadr=actuated_qpos_addresses(m),
                   alpha=alpha_vector(env_config["action"], m.nu), ctrl_lo=lo, ctrl_hi=hi,
                   decimation=int(sim["decimation"]), action_clip=float(env_config["action"].get("clip", 2.0)),
                   target_offset=None if target_offset is None else np.asarray(target_offset, np.float64))

    @property
    def nu(self) -> int:
        return len(self.act_qadr)

    @property
    def num_frames(self) -> int:
        return int(self.qpos_ref.shape[0])

    @property
    def observation_size(self) -> int:
        return 3 + 6 + 1 + 3 * self.nu + 1

    @property
    def done(self) -> bool:
        """The reference's end is reached (the env's demo end)."""
        return self.ref_index >= self.num_frames - 1

    def reference_targets(self, i: int) -> np.ndarray:
        i = min(i, self.num_frames - 1)
        q = self.qpos_ref[i, self.act_qadr]
        return q if self.target_offset is None else q + self.target_offset[i]

    def reset(self, q: np.ndarray, ref_index: int = 0) -> None:
        """Start an episode at reference frame ``ref_index`` with the robot at joints ``q``."""
        self.ref_index = int(ref_index)
        self.prev_q = np.asarray(q, np.float64).copy()
        self.last_action = np.zeros(self.nu)

    def observe(self, object_pos, object_quat, hinge: float, q) -> np.ndarray:
        """The actor observation now; remembers ``q`` as the next step's previous joints."""
        q = np.asarray(q, np.float64)
        phase = self.ref_index / max(self.num_frames - 1, 1)
        obs = np.concatenate([np.asarray(object_pos, np.float64), rot6d(object_quat), [float(hinge)], q,
                              self.prev_q, self.last_action, [phase]])
        self.prev_q = q.copy()
        return obs

    def target(self, action: np.ndarray) -> np.ndarray:
        """The joint targets for ``action``; advances the reference index by one control step."""
        a = np.clip(np.asarray(action, np.float64), -self.action_clip, self.action_clip)
        i_next = min(self.ref_index + self.decimation, self.num_frames - 1)
        off = 0.0 if self.finger_offset is None else self.finger_offset
        tgt = np.clip(self.reference_targets(i_next) + self.alpha * a + off, self.ctrl_lo, self.ctrl_hi)
        self.ref_index = i_next
        self.last_action = a
        return tgt
