"""Baselines: `ik` (keypoint IK ignoring the object, with mink on the MuJoCo scene model) and
`ik-project` (the IK result pushed out of penetration by settling it in MuJoCo, as DexMachina does:
the object held kinematically at its reference pose, the hand's position actuators driven to the IK
targets, a few physics steps so the contacts push the hand out)."""

from __future__ import annotations

import copy
import time

import mink
import mujoco
import numpy as np

from .model import SceneModel
from .solver import BASELINE, QP_FAILED, RetargetConfig, Timers, initial_guess, velocity_bounds


def _frame_result_arrays(model: SceneModel, Q: np.ndarray, obj_qpos, obj_joint):
    kps, wp, wq, qpos, pen, dist = [], [], [], [], [], []
    t0 = time.perf_counter()
    for t, q in enumerate(Q):
        model.set_object(obj_qpos[t, :3], obj_qpos[t, 3:7], None if obj_joint is None else obj_joint[t])
        model.forward(q)
        kps.append(model.keypoints())
        p, qt = model.palm_pose()
        wp.append(p)
        wq.append(qt)
        qpos.append(model.full_qpos(q))
        c = model.contacts(jacobians=False)
        pen.append(c.max_penetration)
        dist.append(c.object_distance(model.margin))
    return (np.array(kps), np.array(wp), np.array(wq), np.array(qpos), np.array(pen), np.array(dist),
            time.perf_counter() - t0)


class MinkIK:
    """Per-frame keypoint IK with mink: one position-only FrameTask per keypoint site (weight from
    the keypoint map), a small posture task, configuration and velocity limits."""

    def __init__(self, model: SceneModel, hand, cfg: RetargetConfig):
        self.sm, self.cfg = model, cfg
        self.configuration = mink.Configuration(model.m)
        self.tasks = []
        for site, w in zip(model.sites, model.keypoint_weights, strict=False):
            name = mujoco.mj_id2name(model.m, mujoco.mjtObj.mjOBJ_SITE, int(site))
            self.tasks.append(mink.FrameTask(name, "site", position_cost=float(w), orientation_cost=0.0,
                                             lm_damping=1e-6))
        self.posture = mink.PostureTask(model.m, cost=1e-4)
        self.tasks.append(self.posture)
        vmax = velocity_bounds(model, cfg, hand)
        self.limits = [mink.ConfigurationLimit(model.m),
                       mink.VelocityLimit(model.m, {n: float(v) for n, v in zip(model.var_names, vmax, strict=False)})]
        self.dt = 1.0 / cfg.rate_hz

    def solve(self, qpos_full: np.ndarray, targets: np.ndarray, iters: int) -> tuple[np.ndarray, bool]:
        c = self.configuration
        c.update(qpos_full)
        self.posture.set_target(qpos_full)
        for task, p in zip(self.tasks, targets, strict=False):
            task.set_target(mink.SE3.from_translation(p))
        ok = True
        obj = np.ones(self.sm.m.nv, bool)
        obj[self.sm.dadr] = False
        for _ in range(iters):
            try:
                vel = mink.solve_ik(c, self.tasks, self.dt, solver="osqp", damping=1e-6, limits=self.limits)
            except mink.NoSolutionFound:
                ok = False
                break
            vel[obj] = 0.0  # the object follows the demo
            c.integrate_inplace(vel, self.dt)
        return c.q[self.sm.qadr].copy(), ok


def retarget_ik(model: SceneModel, hand, object_qpos, object_joint, human_keypoints, human_keypoints21,
                cfg: RetargetConfig | None = None, first_iterations: int = 30, iterations: int = 8,
                progress=None):
    from .solver import RetargetResult

    cfg = cfg or RetargetConfig()
    ik = MinkIK(model, hand, cfg)
    T = len(object_qpos)
    Q, status, times = [], [], []
    t_all = time.perf_counter()
    q = None
    for t in (range(T) if progress is None else progress(range(T))):
        t0 = time.perf_counter()
        model.set_object(object_qpos[t, :3], object_qpos[t, 3:7], None if object_joint is None else object_joint[t])
        if q is None:
            q = initial_guess(model, hand, human_keypoints21[0])
        full = model.full_qpos(q)
        q, ok = ik.solve(full, human_keypoints[t], first_iterations if t == 0 else iterations)
        Q.append(q)
        status.append(BASELINE if ok else QP_FAILED)
        times.append(time.perf_counter() - t0)
    Q = np.array(Q)
    kps, wp, wq, qpos, pen, dist, _ = _frame_result_arrays(model, Q, object_qpos, object_joint)
    status = np.array(status, int)
    return RetargetResult(q=Q, qpos=qpos, status=status, objective=np.full(T, np.nan), energy=np.full(T, np.nan),
                          penetration=pen, iterations=np.full(T, iterations, int), solve_time=np.array(times),
                          robot_keypoints=kps, wrist_pos=wp, wrist_quat=wq, flagged=status == QP_FAILED,
                          object_distance=dist,
                          timers=Timers(total=time.perf_counter() - t_all))


def project_out(model: SceneModel, Q: np.ndarray, object_qpos, object_joint, steps: int = 25,
                progress=None) -> np.ndarray:
    """Settle each IK frame in MuJoCo (no gravity): the object is reset to its reference pose after
    every step (kinematic), the position actuators hold the IK targets, contacts push the hand out."""
    m2 = copy.copy(model.m)
    m2.opt.gravity[:] = 0.0
    d = mujoco.MjData(m2)
    # actuator -> variable index (by the joint each actuator drives)
    var_of_dof = {int(a): i for i, a in enumerate(model.dadr)}
    act_var = []
    for a in range(m2.nu):
        j = int(m2.actuator_trnid[a, 0])
        act_var.append(var_of_dof.get(int(m2.jnt_dofadr[j]), -1))
    obj_q = []
    if model.obj_qadr is not None:
        obj_q = list(range(model.obj_qadr, model.obj_qadr + 7))
    if model.hinge_qadr is not None:
        obj_q.append(model.hinge_qadr)
    obj_v = [i for i in range(m2.nv) if i not in set(model.dadr.tolist())]
    out = []
    for t in (range(len(Q)) if progress is None else progress(range(len(Q)))):
        model.set_object(object_qpos[t, :3], object_qpos[t, 3:7], None if object_joint is None else object_joint[t])
        full = model.full_qpos(Q[t])
        d.qpos[:] = full
        d.qvel[:] = 0.0
        for a, i in enumerate(act_var):
            if i >= 0:
                d.ctrl[a] = Q[t][i]
        for _ in range(steps):
            mujoco.mj_step(m2, d)
            d.qpos[obj_q] = full[obj_q]
            d.qvel[obj_v] = 0.0
        out.append(np.clip(d.qpos[model.qadr], model.lower, model.upper))
    return np.array(out)


def retarget_ik_project(model: SceneModel, hand, object_qpos, object_joint, human_keypoints, human_keypoints21,
                        cfg: RetargetConfig | None = None, progress=None, steps: int = 25):
    ik = retarget_ik(model, hand, object_qpos, object_joint, human_keypoints, human_keypoints21, cfg,
                     progress=progress)
    t0 = time.perf_counter()
    Q = project_out(model, ik.q, object_qpos, object_joint, steps=steps)
    dt = (time.perf_counter() - t0) / len(Q)
    kps, wp, wq, qpos, pen, dist, _ = _frame_result_arrays(model, Q, object_qpos, object_joint)
    ik.q, ik.qpos, ik.robot_keypoints, ik.wrist_pos, ik.wrist_quat, ik.penetration = Q, qpos, kps, wp, wq, pen
    ik.object_distance = dist
    ik.solve_time = ik.solve_time + dt
    return ik
