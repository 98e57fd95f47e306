"""The safety layer, always on, between the policy and the robot.

Per tick, in this order:

1. watchdog: when the newest joint reading or mocap sample is older than ``stale_after`` (0.1 s),
   the last safe targets are held; once data has been stale for ``safe_after`` more seconds, the
   targets move to ``safe_pose`` (the hand opened, the wrist where it was) at the rate limit and the
   run ends when it is reached. The watchdog latches: a policy does not resume on data that came
   back (restart the run).
2. the target is clamped to the joint limits (the scene's actuator ranges) and its change per
   tick to ``max_step`` (per joint, m or rad per control step).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

TRACK, HOLD, SAFE = "track", "hold", "safe"


# [m/s, rad/s] the most a tick may change a target by: the retargeter's velocity bounds on the
# wrist's hinges and the fingers (`RetargetConfig.v_angular`, `v_joint`: the fastest a reference
# asks), the wrist's slides at the UR5e's 1 m/s tool speed limit; the fingers' 10 rad/s is under
# the LEAP servos' no-load speed (XC330-M288-T, 103 rpm = 10.8 rad/s). Before, 0.25 m/s, 1.5 and
# 4 rad/s clamped the screwdriver's spin (its palm turns at up to 4.3 rad/s, a hinge at 6.1) and
# the grip's squeeze, and the trained policy that succeeds in plain MuJoCo failed under them
# (README "Sim-to-sim transfer").
WRIST_SPEED, WRIST_TURN, FINGER_SPEED = 1.0, 8.0, 10.0
# with an arm carrying the hand the wrist keeps to 0.25 m/s and 1.5 rad/s, within what the UR5e's
# differential IK follows in a tick at its 180 deg/s joints (tests/test_deploy_hardware.py)
ARM_WRIST_SPEED, ARM_WRIST_TURN = 0.25, 1.5


def default_max_step(nu: int, period: float, arm: bool = False) -> np.ndarray:
    """Rate limits per control step: wrist WRIST_SPEED and WRIST_TURN (ARM_WRIST_* with an arm),
    fingers FINGER_SPEED."""
    v, w = (ARM_WRIST_SPEED, ARM_WRIST_TURN) if arm else (WRIST_SPEED, WRIST_TURN)
    return np.concatenate([np.full(3, v * period), np.full(3, w * period), np.full(nu - 6, FINGER_SPEED * period)])


@dataclass
class Safety:
    lo: np.ndarray
    hi: np.ndarray
    max_step: np.ndarray
    safe_pose: np.ndarray  # hand part used; the wrist stays at its last target
    stale_after: float = 0.1
    safe_after: float = 0.5
    need_object: bool = True
    last: np.ndarray | None = field(default=None, repr=False)
    mode: str = TRACK
    stale_since: float | None = None
    reached_safe: bool = False
    t_start: float = 0.0

    def config(self) -> dict:
        return {"lo": self.lo, "hi": self.hi, "max_step": self.max_step, "safe_pose": self.safe_pose,
                "stale_after_s": self.stale_after, "safe_after_s": self.safe_after, "need_object": self.need_object}

    def start(self, q: np.ndarray, now: float = 0.0) -> None:
        self.last = np.clip(np.asarray(q, np.float64), self.lo, self.hi)
        self.mode, self.stale_since, self.reached_safe, self.t_start = TRACK, None, False, now

    def stale(self, now: float, t_joints: float, t_object: float | None) -> bool:
        if now - t_joints > self.stale_after:
            return True
        if self.need_object:  # no sample yet counts from the start (mocap latency)
            age = now - (self.t_start if t_object is None else t_object)
            return age > self.stale_after
        return False

    def filter(self, target: np.ndarray, now: float, t_joints: float, t_object: float | None) -> tuple[np.ndarray, int]:
        """The target to send and how many joints were clamped."""
        if self.mode == TRACK and self.stale(now, t_joints, t_object):
            self.mode, self.stale_since = HOLD, now
        if self.mode == HOLD and now - self.stale_since >= self.safe_after:
            self.mode = SAFE
        if self.mode == HOLD:
            return self.last.copy(), 0
        if self.mode == SAFE:
            target = np.concatenate([self.last[:6], self.safe_pose[6:]])
        want = np.clip(np.asarray(target, np.float64), self.lo, self.hi)
        step = np.clip(want - self.last, -self.max_step, self.max_step)
        out = self.last + step
        clamped = int(np.sum(~np.isclose(out, target, rtol=0.0, atol=1e-12)))
        if self.mode == SAFE:
            self.reached_safe = bool(np.allclose(out, want, rtol=0.0, atol=1e-9))
            clamped = 0
        self.last = out
        return out.copy(), clamped
