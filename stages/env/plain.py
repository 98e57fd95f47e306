"""The tracking env's model and control rule in plain MuJoCo (C, float64), for searches and
diagnoses on the CPU (the reference's feedforward, `stages/retarget/feedforward.py`; benchmarks).

``PlainEnv(task, hand, scene_xml, reference)`` builds the pair's env exactly as training does (its
recipe from ``stages/env/configs``, ``make_env``) and steps its ``mj_model`` the env's way: an
episode from the demo's start, nominal physics (no randomisation, no augmentation, no observation
noise), each policy step holds the targets ``q_ref(i + decimation) + target offsets + offset`` for
``decimation`` physics steps (the reference's ``target_offset`` and the recipe's squeeze,
``grip.reference_target_offsets``, where they are), the object support (optional) blended after
every physics step with the env's own ``support.blend``, and the keypoint-error termination after
each policy step.
"""

from __future__ import annotations

from pathlib import Path

import jax
import mujoco
import numpy as np

from stages.env import support
from stages.env.config import load_config
from stages.env.factory import make_env


class PlainEnv:
    def __init__(self, task: str, hand: str, scene_xml: str | Path | None, reference: str | Path, cfg=None):
        """``scene_xml`` None: the pair's scene built here (``build_scene``)."""
        self.cfg = cfg = load_config(task, hand) if cfg is None else cfg
        self.env = env = make_env(task, hand, scene_xml=scene_xml, reference=Path(reference), cfg=cfg)
        self.m = env.mj_model
        self.d = mujoco.MjData(self.m)
        self.L = env.layout
        frames = env.ref.frames
        self.qref = np.asarray(frames["qpos"], np.float64)
        self.kp_ref = np.asarray(frames["object_keypoints"], np.float64)
        self.T = len(self.qref)
        self.act_q = np.asarray(env._act_qadr)
        self.act_dof = env._act_dofs()
        self.qvel_ref = np.asarray(env._robot_qvel_ref, np.float64)
        # the actuators' reference targets: the joints, plus the reference's feedforward and the
        # recipe's squeeze where they are (the env's frames hold their sum)
        self.target_ref = self.qref[:, self.act_q] + (np.asarray(frames["target_offset"], np.float64)
                                                      if "target_offset" in frames else 0.0)
        self.kp_local = np.asarray(env._kp_local, np.float64)
        self.kp_body = np.asarray(env._kp_body)
        self.dec = int(cfg.sim.decimation)
        self.alpha = np.asarray(env._alpha, np.float64)
        self.lo = np.asarray(env._ctrl_lo, np.float64)
        self.hi = np.asarray(env._ctrl_hi, np.float64)
        self.pickup_step = int(round(float(env.ref.t_pickup) / (cfg.sim.dt * self.dec)))
        self.steps = (self.T - 1) // self.dec  # policy steps from frame 0 to the demo's end
        self.kp_term = float(cfg.termination.keypoint_error)
        L = self.L
        hinge = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, "object_hinge")
        hinge_dof = int(self.m.jnt_dofadr[hinge]) if hinge >= 0 else -1
        self._blend = jax.jit(lambda qpos, qvel, beta, ref: support.blend(
            qpos, qvel, beta, ref, L.object_qadr, L.object_dofadr, L.hinge_qadr, hinge_dof))
        self._sup_ref = [{k: np.asarray(frames[k][i], np.float64) for k in
                          ("object_pos", "object_quat", "object_lin_vel", "object_ang_vel", "object_joint")}
                         | {"object_joint_vel": float(env._hinge_vel_ref[i])} for i in range(self.T)]

    @classmethod
    def from_run(cls, run: str | Path, cfg=None) -> PlainEnv:
        """A run folder ``runs/<task>-<hand>/`` with its scene.xml and reference.npz."""
        run = Path(run)
        task, hand = run.name.split("-", 1)
        return cls(task, hand, run / "scene.xml", run / "reference.npz", cfg)

    def reset(self):
        """The demo's first frame, as the env's evaluation reset sets it; returns a snapshot."""
        m, d = self.m, self.d
        mujoco.mj_resetData(m, d)
        d.qpos[:] = self.qref[0]
        d.qvel[self.act_dof] = self.qvel_ref[0]
        oa, od = self.L.object_qadr, self.L.object_dofadr
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, self.qref[0, oa + 3:oa + 7])
        d.qvel[od:od + 3] = self._sup_ref[0]["object_lin_vel"]
        d.qvel[od + 3:od + 6] = R.reshape(3, 3).T @ self._sup_ref[0]["object_ang_vel"]
        d.ctrl[:] = np.clip(self.target_ref[0], self.lo, self.hi)
        mujoco.mj_forward(m, d)
        return self.snapshot()

    def snapshot(self):
        d = self.d
        return (d.time, d.qpos.copy(), d.qvel.copy(), d.act.copy(), d.ctrl.copy(), d.qacc_warmstart.copy())

    def restore(self, snap) -> None:
        d = self.d
        d.time = snap[0]
        d.qpos[:], d.qvel[:], d.act[:], d.ctrl[:], d.qacc_warmstart[:] = snap[1:]
        mujoco.mj_forward(self.m, d)

    def keypoint_error(self, i: int) -> float:
        """Mean distance [m] of the object keypoints to reference frame i's, as the env's reward."""
        d = self.d
        xmat = d.xmat[self.kp_body].reshape(-1, 3, 3)
        kp = d.xpos[self.kp_body] + np.einsum("kij,kj->ki", xmat, self.kp_local)
        return float(np.linalg.norm(kp - self.kp_ref[i], axis=-1).mean())

    def rollout(self, snap, n0: int, offsets: np.ndarray, support_level: float = 0.0,
                terminate: bool = True) -> np.ndarray:
        """From ``snap`` at policy step n0, one policy step per row of ``offsets`` (N, nu), the
        targets' offsets [rad, m]; the per-step keypoint error [m], cut at the termination."""
        self.restore(snap)
        m, d = self.m, self.d
        err = []
        for k, off in enumerate(offsets):
            i = min((n0 + k + 1) * self.dec, self.T - 1)
            d.ctrl[:] = np.clip(self.target_ref[i] + off, self.lo, self.hi)
            for _ in range(self.dec):
                mujoco.mj_step(m, d)
                if support_level > 0:
                    qpos, qvel = self._blend(d.qpos, d.qvel, support_level, self._sup_ref[i])
                    d.qpos[:], d.qvel[:] = np.asarray(qpos), np.asarray(qvel)
            if support_level > 0:
                mujoco.mj_kinematics(m, d)
            err.append(self.keypoint_error(i))
            if terminate and err[-1] > self.kp_term:
                break
        return np.asarray(err)
