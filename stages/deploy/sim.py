"""The ``sim`` backend: plain MuJoCo on the CPU as the stand-in for the real robot, with the gaps
between the training model and a real system made explicit (all of them go into the log):

- ``delay``: control steps between sending a target and the servos acting on it;
- ``kp``, ``kd``, ``damping``, ``armature``, ``frictionloss``: factors on the hand's actuator gains
  and joint dynamics (`stages.common.hand_sim.HandDynamics`), or ``dynamics`` given per joint;
- ``friction``: factor on every geom's sliding friction; ``object_mass``: factor on the object's
  masses and inertias;
- ``substeps``: physics steps per training physics step (dt / substeps, decimation x substeps:
  the same control period). A real system is continuous; at the training step (8.3 ms) MuJoCo's
  implicitfast lets grips slip that hold at 1-2 ms (README, Deploy, "The physics step"), so a
  transfer check runs the stand-in at a finer step;
- mocap: samples at ``mocap_rate`` (one per physics step at most) with Gaussian ``mocap_pos_noise``
  [m] and ``mocap_rot_noise`` [rad], delivered ``mocap_latency`` [s] late, and stopping for good at
  ``mocap_stop_at`` [s] (a fault); ``joint_noise`` [rad] on the encoders and ``effort_noise`` [N m] on the torque (current)
  readings, ``joints_stop_at`` [s] (the joint stream stops).

The clock is the simulation's: ``wait_until(t)`` runs the physics up to ``t``; with ``realtime``
it then also sleeps until the wall clock since ``start`` reaches ``t`` (what a 30 Hz loop on
hardware sees). ``free_air`` takes every other body out of reach (the identification protocol).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from stages.common.errors import InputError, RegrindError
from stages.common.geometry import quat_mul
from stages.common.hand_sim import ControlSim, HandDynamics, load_model, nominal_dynamics, scaled
from stages.common.rates import MOCAP_RATE_HZ

from .backend import Joints, ObjectPose

MAX_SUBSTEPS = 32  # (0.26 ms at the 8.3 ms training step)


@dataclass
class SimGaps:
    delay: int = 0
    kp: float = 1.0
    kd: float = 1.0
    damping: float = 1.0
    armature: float = 1.0
    frictionloss: float = 1.0
    friction: float = 1.0
    object_mass: float = 1.0
    mocap_rate: float = MOCAP_RATE_HZ
    mocap_pos_noise: float = 0.0
    mocap_rot_noise: float = 0.0
    mocap_latency: float = 0.0
    mocap_stop_at: float | None = None
    joint_noise: float = 0.0
    effort_noise: float = 0.0
    joints_stop_at: float | None = None
    dynamics: dict | None = field(default=None)  # per-joint HandDynamics.to_dict(); overrides the factors
    substeps: int = 1  # physics steps per training physics step (the stand-in's time resolution)

    def __post_init__(self) -> None:
        # checked before anything runs: a NaN, zero or negative factor makes MuJoCo unstable or
        # makes no physical sense (named by the CLI option that sets it)
        for name in ("kp", "friction", "object_mass", "mocap_rate"):
            _check_gap(name, getattr(self, name), positive=True)
        for name in ("kd", "damping", "armature", "frictionloss", "mocap_pos_noise", "mocap_rot_noise",
                     "mocap_latency", "joint_noise", "effort_noise"):
            _check_gap(name, getattr(self, name), positive=False)
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, (int, np.integer)) \
                or not 1 <= self.substeps <= MAX_SUBSTEPS:
            raise InputError(None, "--substeps", f"must be an integer in 1..{MAX_SUBSTEPS}, got {self.substeps!r}")
        for name in ("mocap_stop_at", "joints_stop_at"):
            if getattr(self, name) is not None:
                _check_gap(name, getattr(self, name), positive=False)

    def to_dict(self) -> dict:
        return asdict(self)


# the deploy CLI option that sets each gap
_GAP_OPTION = {"kp": "--kp-scale", "kd": "--kd-scale", "damping": "--damping-scale", "armature": "--armature-scale",
               "frictionloss": "--frictionloss-scale", "friction": "--friction-scale",
               "object_mass": "--object-mass-scale"}


def _check_gap(name: str, value: float, positive: bool) -> None:
    v = float(value)
    if not np.isfinite(v) or v < 0 or (positive and v == 0):
        option = _GAP_OPTION.get(name, "--" + name.replace("_", "-"))
        raise InputError(None, option, f"must be a finite number {'> 0' if positive else '>= 0'}, got {value}")


def _small_rotation(rng, std: float) -> np.ndarray:
    rv = rng.normal(0.0, std, 3)
    ang = float(np.linalg.norm(rv))
    if ang < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    return np.concatenate([[np.cos(ang / 2)], np.sin(ang / 2) * rv / ang])


class SimRobot:
    """MuJoCo scene as a robot. ``qpos0``: the full scene state at the start (at rest)."""

    def __init__(self, scene: str | Path, qpos0: np.ndarray, dt: float, decimation: int, gaps: SimGaps | None = None,
                 seed: int = 0, realtime: bool = False, free_air_mode: bool = False):
        self.scene = Path(scene)
        self.m = load_model(scene, free_air=free_air_mode)
        self.gaps = gaps or SimGaps()
        self.realtime, self.free_air, self.seed = realtime, free_air_mode, seed
        g = self.gaps
        self.m.geom_friction[:, 0] *= g.friction
        obj = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, "object_free")
        self._obj_qadr = int(self.m.jnt_qposadr[obj]) if obj >= 0 else -1
        hinge = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, "object_hinge")
        self._hinge_qadr = int(self.m.jnt_qposadr[hinge]) if hinge >= 0 else -1
        if obj >= 0:
            root = self.m.body_rootid[self.m.jnt_bodyid[obj]]
            bodies = np.where(self.m.body_rootid == root)[0]
            self.m.body_mass[bodies] *= g.object_mass
            self.m.body_inertia[bodies] *= g.object_mass
        nominal = nominal_dynamics(self.m)
        dyn = HandDynamics.from_dict(g.dynamics) if g.dynamics is not None else scaled(
            nominal, g.kp, g.kd, g.damping, g.armature, g.frictionloss, g.delay)
        self.sim = ControlSim(self.m, dt / g.substeps, decimation * g.substeps, dyn.with_(delay=g.delay))
        self.qpos0 = np.asarray(qpos0, np.float64)
        self.rng = np.random.default_rng(seed)
        self._mocap: list[tuple[float, np.ndarray, np.ndarray, float]] = []
        self._last_joints: Joints | None = None
        self._wall0 = 0.0
        self._sample_every = max(1, int(round(1.0 / (g.mocap_rate * self.m.opt.timestep))))
        self._nsub = 0

    # ---------------------------------------------------------------- the Robot interface
    def start(self, target: np.ndarray) -> None:
        self.sim.reset(self.qpos0)
        self._mocap = []
        self._nsub = 0
        self._sample_mocap()
        self._wall0 = time.perf_counter()

    def now(self) -> float:
        return float(self.sim.d.time)

    @property
    def period(self) -> float:
        return self.sim.period

    def wait_until(self, t: float) -> None:
        while self.sim.d.time < t - 1e-9:
            before = self.sim.d.time
            self.sim.advance(self._on_substep)
            # MuJoCo resets the state (time back to 0) after NaN or huge accelerations: without
            # this the loop would wait for a time it never reaches
            if not self.sim.d.time > before:
                raise RegrindError(f"sim: the physics went unstable at t = {before:.3f} s (MuJoCo reset the "
                                   "state after NaN or huge accelerations): check the sim gap factors and the scene")
        if self.realtime:
            left = t - (time.perf_counter() - self._wall0)
            while left > 0:
                if left > 2e-3:
                    time.sleep(left - 1e-3)
                left = t - (time.perf_counter() - self._wall0)

    def wall_now(self) -> float:
        return time.perf_counter() - self._wall0

    def read_joints(self) -> Joints:
        g = self.gaps
        t = self.now()
        if g.joints_stop_at is not None and t > g.joints_stop_at and self._last_joints is not None:
            return self._last_joints
        q, effort = self.sim.measure()
        if g.joint_noise > 0:
            q = q + self.rng.normal(0.0, g.joint_noise, q.shape)
        if g.effort_noise > 0:
            effort = effort + self.rng.normal(0.0, g.effort_noise, effort.shape)
        self._last_joints = Joints(t, q, effort)
        return self._last_joints

    def read_object(self) -> ObjectPose | None:
        """The newest sample that has arrived (capture time + latency <= now)."""
        now = self.now()
        for t, pos, quat, th in reversed(self._mocap):
            if t + self.gaps.mocap_latency <= now + 1e-9:
                return ObjectPose(t, pos.copy(), quat.copy(), th)
        return None

    def send(self, target: np.ndarray) -> None:
        self.sim.command(target)

    def stop(self) -> None:
        pass

    def config(self) -> dict:
        return {"backend": "sim", "scene": str(self.scene), "gaps": self.gaps.to_dict(), "seed": self.seed,
                "realtime": self.realtime, "free_air": self.free_air, "dt": self.m.opt.timestep,
                "decimation": self.sim.decimation, "dynamics": self.sim.dynamics.to_dict()}

    # ---------------------------------------------------------------- truth and mocap
    def true_object(self) -> tuple[np.ndarray, np.ndarray, float]:
        a = self._obj_qadr
        d = self.sim.d
        th = float(d.qpos[self._hinge_qadr]) if self._hinge_qadr >= 0 else 0.0
        return d.qpos[a:a + 3].copy(), d.qpos[a + 3:a + 7].copy(), th

    def _on_substep(self) -> None:
        self._nsub += 1
        if self._nsub % self._sample_every == 0:
            self._sample_mocap()

    def _sample_mocap(self) -> None:
        g = self.gaps
        t = self.now()
        if self._obj_qadr < 0 or (g.mocap_stop_at is not None and t > g.mocap_stop_at):
            return
        pos, quat, th = self.true_object()
        if g.mocap_pos_noise > 0:
            pos = pos + self.rng.normal(0.0, g.mocap_pos_noise, 3)
        if g.mocap_rot_noise > 0:
            quat = quat_mul(_small_rotation(self.rng, g.mocap_rot_noise), quat)
            th = th + float(self.rng.normal(0.0, g.mocap_rot_noise))
        self._mocap.append((t, pos, quat, th))
        if len(self._mocap) > 256:
            del self._mocap[:128]
