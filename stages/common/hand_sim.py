"""The hand's actuation in plain MuJoCo (CPU): per-joint dynamics, actuation delay, and one control
step, shared by the deploy ``sim`` backend (the stand-in for hardware) and ``regrind-sysid`` (which
replays logged targets through the very same step to fit those dynamics).

Actuators are MuJoCo ``position`` servos: force = kp (u - q) - kv qdot, clamped to the actuator's
force range (a current-limited servo's torque limit); the joint adds damping, armature (rotor inertia through
the gearbox) and Coulomb friction (``frictionloss``). ``HandDynamics`` holds, per hand actuator
(the actuators after the 6 floating-wrist ones), the scales of kp and kv and the absolute damping
[N m s/rad], armature [kg m^2] and friction loss [N m], plus the delay in control steps between
sending a target and the servo acting on it.

Control step (30 Hz): ``measure()`` gives the joint angles and the actuator forces (what a servo's
encoder and current sensor report), ``command(u)`` queues a target, ``advance()`` runs
``decimation`` physics steps with the target sent ``delay`` steps earlier.
"""

from __future__ import annotations

from collections import deque
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Mapping

import mujoco
import numpy as np

from .errors import InputError, one_line

NUM_WRIST = 6
PARAMS = ("kp_scale", "kd_scale", "damping", "armature", "frictionloss")


@dataclass(frozen=True)
class HandDynamics:
    kp_scale: np.ndarray
    kd_scale: np.ndarray
    damping: np.ndarray
    armature: np.ndarray
    frictionloss: np.ndarray
    delay: int = 0

    @property
    def num_joints(self) -> int:
        return len(self.kp_scale)

    def to_dict(self) -> dict:
        return {k: (np.asarray(v).tolist() if k in PARAMS else int(v)) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "HandDynamics":
        return cls(**{k: np.asarray(d[k], np.float64) for k in PARAMS}, delay=int(d.get("delay", 0)))

    def with_(self, **kw) -> "HandDynamics":
        return replace(self, **{k: (np.asarray(v, np.float64) if k in PARAMS else v) for k, v in kw.items()})


def hand_actuators(m: mujoco.MjModel) -> np.ndarray:
    return np.arange(NUM_WRIST, m.nu)


def hand_dofs(m: mujoco.MjModel) -> np.ndarray:
    return np.array([m.jnt_dofadr[m.actuator_trnid[a, 0]] for a in hand_actuators(m)], dtype=int)


def nominal_dynamics(m: mujoco.MjModel) -> HandDynamics:
    """The model's own values (scales 1)."""
    dofs = hand_dofs(m)
    n = len(dofs)
    return HandDynamics(np.ones(n), np.ones(n), m.dof_damping[dofs].copy(), m.dof_armature[dofs].copy(),
                        m.dof_frictionloss[dofs].copy(), 0)


def scaled(nominal: HandDynamics, kp=1.0, kd=1.0, damping=1.0, armature=1.0, frictionloss=1.0, delay=0) -> HandDynamics:
    """``nominal`` with every joint's values multiplied by the given factors (a simulated gap)."""
    n = nominal.num_joints
    return HandDynamics(np.full(n, kp) * nominal.kp_scale, np.full(n, kd) * nominal.kd_scale, nominal.damping * damping,
                        nominal.armature * armature, nominal.frictionloss * frictionloss, int(delay))


class DynamicsSetter:
    """Writes a ``HandDynamics`` into a model, relative to the model's values when this was built."""

    def __init__(self, m: mujoco.MjModel):
        self.m = m
        self.acts = hand_actuators(m)
        self.dofs = hand_dofs(m)
        for a in self.acts:
            if m.actuator_biastype[a] != mujoco.mjtBias.mjBIAS_AFFINE or m.actuator_gaintype[a] != mujoco.mjtGain.mjGAIN_FIXED:
                raise InputError(None, f"actuator {m.actuator(a).name}", "is not a position servo (fixed gain, affine bias)")
        self.kp0 = m.actuator_gainprm[self.acts, 0].copy()
        self.kv0 = -m.actuator_biasprm[self.acts, 2].copy()

    def apply(self, dyn: HandDynamics) -> None:
        if dyn.num_joints != len(self.acts):
            raise InputError(None, "dynamics", f"has {dyn.num_joints} joints; the model's hand has {len(self.acts)}")
        m, a, d = self.m, self.acts, self.dofs
        kp = self.kp0 * dyn.kp_scale
        m.actuator_gainprm[a, 0] = kp
        m.actuator_biasprm[a, 1] = -kp
        m.actuator_biasprm[a, 2] = -self.kv0 * dyn.kd_scale
        m.dof_damping[d] = dyn.damping
        m.dof_armature[d] = dyn.armature
        m.dof_frictionloss[d] = dyn.frictionloss


def load_model(scene: str | Path, free_air: bool = False) -> mujoco.MjModel:
    """The scene's MuJoCo model; ``free_air``: the hand in free air (the identification protocol):
    only the robot's own geoms collide and every other body floats (gravity compensated)."""
    try:
        spec = mujoco.MjSpec.from_file(str(scene))
        m = spec.compile()
    except ValueError as e:
        raise InputError(scene, None, f"is not a loadable MJCF scene ({one_line(e)})") from None
    if not free_air:
        return m
    wrist = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "wrist_tx")
    if wrist < 0:
        raise InputError(scene, "wrist_tx", "the scene has no floating wrist joint")
    robot = m.body_rootid == m.body_rootid[m.jnt_bodyid[wrist]]
    bodies = list(spec.bodies)
    assert [b.name for b in bodies] == [m.body(i).name for i in range(m.nbody)]
    for i, b in enumerate(bodies):
        if i > 0 and not robot[i]:
            b.gravcomp = 1.0
    m = spec.compile()
    for g in range(m.ngeom):
        if not robot[m.geom_bodyid[g]]:
            m.geom_contype[g] = 0
            m.geom_conaffinity[g] = 0
    return m


class ControlSim:
    """One MuJoCo model stepped at the control rate with a delayed target queue."""

    def __init__(self, m: mujoco.MjModel, dt: float, decimation: int, dynamics: HandDynamics | None = None):
        self.m = m
        m.opt.timestep = float(dt)
        self.decimation = int(decimation)
        self.d = mujoco.MjData(m)
        self.setter = DynamicsSetter(m)
        self.nominal = nominal_dynamics(m)
        self.dynamics = dynamics or self.nominal
        self.setter.apply(self.dynamics)
        self.act_qadr = np.array([m.jnt_qposadr[m.actuator_trnid[a, 0]] for a in range(m.nu)], dtype=int)
        self.act_dofs = np.array([m.jnt_dofadr[m.actuator_trnid[a, 0]] for a in range(m.nu)], dtype=int)
        self.hand = hand_actuators(m)
        self._queue: deque = deque()

    @property
    def period(self) -> float:
        return self.m.opt.timestep * self.decimation

    def set_dynamics(self, dyn: HandDynamics) -> None:
        self.dynamics = dyn
        self.setter.apply(dyn)

    def reset(self, qpos: np.ndarray, ctrl: np.ndarray | None = None, qvel: np.ndarray | None = None) -> None:
        mujoco.mj_resetData(self.m, self.d)
        self.d.qpos[:] = qpos
        if qvel is not None:
            self.d.qvel[:] = qvel
        u = self.d.qpos[self.act_qadr].copy() if ctrl is None else np.asarray(ctrl, np.float64)
        self.d.ctrl[:] = u
        self._queue = deque([u.copy()] * (self.dynamics.delay + 1), maxlen=self.dynamics.delay + 1)
        mujoco.mj_forward(self.m, self.d)

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """(actuated joint angles (nu,), hand actuator forces (J,)) now."""
        return self.d.qpos[self.act_qadr].copy(), self.d.actuator_force[self.hand].copy()

    def command(self, u: np.ndarray) -> None:
        self._queue.append(np.asarray(u, np.float64).copy())

    def advance(self, on_substep=None) -> None:
        """One control period; ``on_substep()`` (if given) runs after each physics step."""
        self.d.ctrl[:] = self._queue[0]
        if on_substep is None:
            mujoco.mj_step(self.m, self.d, nstep=self.decimation)
            return
        for _ in range(self.decimation):
            mujoco.mj_step(self.m, self.d)
            on_substep()

    def replay(self, qpos0: np.ndarray, targets: np.ndarray, ctrl0: np.ndarray | None = None):
        """Measurements (q (K, nu), effort (K, J)) at each of K ticks when ``targets[k]`` is sent
        at tick k: the same order as a logged run (measure, send, advance)."""
        self.reset(qpos0, ctrl0)
        K = len(targets)
        q = np.empty((K, self.m.nu))
        e = np.empty((K, len(self.hand)))
        for k in range(K):
            q[k], e[k] = self.measure()
            self.command(targets[k])
            self.advance()
        return q, e
