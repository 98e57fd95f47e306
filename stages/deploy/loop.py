"""The control loop: one tick per period (30 Hz), for a policy (``run``) or recorded targets
(``replay``, open loop: the identification protocol).

Tick k is due at t_k = k period on the robot's clock: wait for it, measure (joints, mocap),
build the observation and act (run) or take target k (replay), apply the safety layer, send
(unless dry run), log. A tick is an *overrun* when its work ends after the next tick is due
(late + compute > period, on the wall clock). SIGINT and SIGTERM end the loop after the current
tick; the robot is stopped and the log finished in every case.
"""

from __future__ import annotations

import signal
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from stages.common.policy_obs import TrackingIO

from .log import LogWriter
from .safety import SAFE, TRACK, Safety


@dataclass
class LoopResult:
    ticks: int
    stop_reason: str
    overruns: int
    summary: dict = field(default_factory=dict)


class _StopOnSignal:
    """SIGINT/SIGTERM set a flag (the loop ends after the current tick) while active."""

    def __init__(self):
        self.signal: str | None = None
        self._old = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handle)
        return self

    def _handle(self, signum, frame):
        self.signal = signal.Signals(signum).name

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)
        return False


def control_loop(robot, safety: Safety, log: LogWriter, period: float, *, io: TrackingIO | None = None,
                 actor: Callable[[np.ndarray], np.ndarray] | None = None, targets: np.ndarray | None = None,
                 steps: int | None = None, dry_run: bool = False, start_target: np.ndarray | None = None,
                 on_tick: Callable[[int], None] | None = None) -> LoopResult:
    """Run ticks until the reference ends (policy) or the targets are used up (replay), ``steps``
    ticks, the watchdog's safe pose is reached, or a signal."""
    replay = targets is not None
    if replay == (actor is not None):
        raise ValueError("give either actor (with io) or targets")
    nu = len(safety.lo)
    start = np.asarray(start_target if start_target is not None else (targets[0] if replay else
                                                                        io.reference_targets(0)), np.float64)
    wall = getattr(robot, "wall_now", robot.now)
    truth = getattr(robot, "true_object", None)
    extra_rows = getattr(robot, "log_rows", None)  # hardware parts' own channels (arm joints, mocap frames)
    realtime = bool(getattr(robot, "realtime", True))  # the sim backend may run faster than real time
    nan_obs = np.full(io.observation_size if io is not None else 1, np.nan)
    stop_reason, k, overruns = "steps", 0, 0
    robot.start(start)
    try:
        with _StopOnSignal() as sig:
            j0 = robot.read_joints()
            safety.start(j0.q if replay else start, robot.now())
            if io is not None:
                io.reset(j0.q)
            while True:
                if sig.signal:
                    stop_reason = f"signal ({sig.signal})"
                    break
                if steps is not None and k >= steps:
                    stop_reason = "steps"
                    break
                if replay and k >= len(targets):
                    stop_reason = "replay_end"
                    break
                if not replay and io.done:
                    stop_reason = "reference_end"
                    break
                t_k = k * period
                robot.wait_until(t_k)
                late = max(0.0, wall() - t_k) if realtime else 0.0
                tic = time.perf_counter()
                j = robot.read_joints()
                o = robot.read_object()
                now = robot.now()
                obs, action = nan_obs, np.full(nu, np.nan)
                ref_index = io.ref_index if io is not None else k
                if replay:
                    raw = np.asarray(targets[k], np.float64)
                elif o is None or safety.mode != TRACK:
                    raw = safety.last.copy()  # waiting for mocap, or the watchdog has the robot
                else:
                    obs = io.observe(o.pos, o.quat, o.joint, j.q)
                    action = np.asarray(actor(obs), np.float64)
                    raw = io.target(action)
                tgt, clamped = safety.filter(raw, now, j.t, None if o is None else o.t)
                if not dry_run:
                    robot.send(tgt)
                compute = time.perf_counter() - tic
                over = late + compute > period
                overruns += int(over)
                nan3 = np.full(3, np.nan)
                log.write("/deploy/tick", {
                    "t": now, "ref_index": int(ref_index), "mode": "replay" if replay and safety.mode == TRACK
                    else safety.mode, "q": j.q, "effort": j.effort, "joints_age": now - j.t,
                    "object_pos": nan3 if o is None else o.pos, "object_quat": np.full(4, np.nan) if o is None else o.quat,
                    "object_joint": np.nan if o is None else o.joint, "object_age": np.nan if o is None else now - o.t,
                    "obs": obs, "action": action, "target_policy": raw, "target": tgt, "clamped": int(clamped),
                    "compute_s": compute, "late_s": late, "overrun": bool(over)})
                if truth is not None:
                    p, q, th = truth()
                    log.write("/sim/truth", {"t": now, "object_pos": p, "object_quat": q, "object_joint": th})
                for topic, row in extra_rows() if extra_rows is not None else ():
                    log.write(topic, row)
                log.flush()
                if on_tick is not None:
                    on_tick(k)
                k += 1
                if safety.mode == SAFE and safety.reached_safe:
                    stop_reason = "watchdog"
                    break
    except BaseException:
        stop_reason = "error"
        raise
    finally:
        robot.stop()
        log.meta["stop_reason"] = stop_reason
        log.meta["backend_config"] = robot.config()  # with what the parts learnt at start (e.g. Motive's clock)
    return LoopResult(k, stop_reason, overruns)
