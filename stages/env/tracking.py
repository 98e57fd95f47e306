"""TrackingEnv: a brax ``Env`` on MJX where a residual policy tracks an (augmented) reference.

Control: q_target = q_ref(t + dt_ctrl) + squeeze(t + dt_ctrl) + alpha * a + finger_offset, PD
position actuators (squeeze: ``cfg.action.squeeze``, stages/common/grip.py; none by default),
``decimation`` physics substeps of ``dt`` per policy step. Observations are a dict:
``state`` (actor: noisy, lagged object position, rot6d, joint angle, robot joints at t and t-1,
last action, phase) and ``privileged_state`` (critic: the clean values plus fingertip positions,
joint and object velocities, the reference object pose and the keypoint error).

Episodes: reset at a random reference phase (reference state initialisation) with a fresh
augmentation offset, domain-randomised physics, gravity from the curriculum, observation lag and
push timer. All of that lives in ``state.info``, and the env resets itself: when a step ends an
episode (termination, demo end, or ``episode_steps``), ``step`` returns the terminal reward/done
with a freshly sampled initial state, and it also writes that state into
``info['first_pipeline_state']`` / ``info['first_obs']`` when brax's ``AutoResetWrapper`` put them
there, so brax's wrapper (which restores those cached states on done) restores the fresh sample.
Use ``wrap_for_training(env)`` (Vmap + Episode(episode_steps) + SelfReset, no cached state; it is
a drop-in ``wrap_env_fn`` for brax PPO) or brax's own ``wrap(env, episode_length)``; do not pass
brax a ``randomization_fn`` (it would draw once per env slot for the whole run) and do not give
the EpisodeWrapper an episode length shorter than ``cfg.sim.episode_steps``.

The curriculum counter ``info['counter']`` counts control steps per env and survives resets.
"""

from __future__ import annotations

import contextlib

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import Env, State
from mujoco import mjx

from stages.common import augmentation as aug
from stages.common import grip, jmath, pairs

from . import contacts, curriculum, observation, randomize, starts, support
from . import reward as rew
from . import success as suc
from .reference import (
    SceneLayout,
    check_reference_meta,
    from_arrays,
    object_keypoints_local,
    reference_fingertips,
    scene_layout,
)
from .wrappers import SelfResetWrapper, wrap_for_training  # noqa: F401  (re-exported)

TERMINATIONS = ("workspace", "hand_far", "keypoint_error", "fingertip_force", "nan")


def simplify_collisions(m: mujoco.MjModel, layout: SceneLayout) -> None:
    """Only robot-object, robot-table and object-table pairs collide (bitmasks: robot 1/2,
    object 2/1, table 2/2): no robot self-collision, no object self-collision."""
    coll = (m.geom_contype | m.geom_conaffinity) > 0
    for g in np.where(coll)[0]:
        b = m.geom_bodyid[g]
        if b in set(layout.robot_bodies.tolist()):
            m.geom_contype[g], m.geom_conaffinity[g] = 1, 2
        elif b in set(layout.object_bodies.tolist()):
            m.geom_contype[g], m.geom_conaffinity[g] = 2, 1
        else:
            m.geom_contype[g], m.geom_conaffinity[g] = 2, 2


class TrackingEnv(Env):
    def __init__(self, mj_model: mujoco.MjModel, ref_arrays: dict, ref_meta: dict, cfg,
                 palm_body: str | None = None, fingertip_sites=None, source=None):
        check_reference_meta(ref_meta, cfg, source)  # the reference's rate and object scale are the env's
        self.cfg = cfg
        self._task = pairs.task(cfg.task, "cfg.task")  # the task's hooks (success)
        m = mj_model
        m.opt.timestep = cfg.sim.dt
        m.opt.iterations = cfg.sim.solver_iterations
        m.opt.ls_iterations = cfg.sim.ls_iterations
        if cfg.sim.get("unclamp_unlimited_hinges", True):
            for a in range(m.nu):
                j = m.actuator_trnid[a, 0]
                if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE and not m.jnt_limited[j]:
                    m.actuator_ctrllimited[a] = 0
        self.layout = L = scene_layout(m, palm_body, fingertip_sites)
        if cfg.sim.simplify_collisions:
            simplify_collisions(m, L)
        self.mj_model = m
        self.dr_spec = randomize.make_spec(m, L)
        self.sys = mjx.put_model(m)
        self.ref = from_arrays(ref_arrays, ref_meta, L)
        self._T = self.ref.num_frames
        # the reference's pickup frame (the support's pickup gate, support.update_level)
        self._pickup_index = int(ref_meta.get("pickup_index", 0))
        qpos = np.asarray(ref_arrays["qpos"], np.float64)
        t = np.asarray(ref_arrays["t"], np.float64)
        act_qadr = np.array([m.jnt_qposadr[m.actuator_trnid[a, 0]] for a in range(m.nu)])
        self._act_qadr = act_qadr
        self._robot_qvel_ref = jnp.asarray(np.gradient(qpos[:, act_qadr], t, axis=0) if len(t) > 1
                                           else np.zeros((len(t), m.nu)), jnp.float32)
        th_ref = np.asarray(ref_arrays["object_joint"], np.float64)
        self._hinge_vel_ref = jnp.asarray(np.gradient(th_ref, t) if len(t) > 1 else np.zeros(len(t)), jnp.float32)
        hinge = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "object_hinge")
        self._hinge_dof = int(m.jnt_dofadr[hinge]) if hinge >= 0 else -1
        nh = L.num_hand
        if cfg.action.get("alpha") is not None:
            alpha = np.asarray(cfg.action.alpha, np.float64)
            if alpha.shape != (m.nu,):
                raise ValueError(f"cfg.action.alpha has {alpha.size} values; the scene has {m.nu} actuators")
        else:
            alpha = np.concatenate([np.full(3, cfg.action.alpha_wrist_pos), np.full(3, cfg.action.alpha_wrist_rot),
                                    np.full(m.nu - 6, cfg.action.alpha_finger)])
        self._alpha = jnp.asarray(alpha, jnp.float32)
        self._ctrl_lo = jnp.asarray(np.where(m.actuator_ctrllimited, m.actuator_ctrlrange[:, 0], -np.inf), jnp.float32)
        self._ctrl_hi = jnp.asarray(np.where(m.actuator_ctrllimited, m.actuator_ctrlrange[:, 1], np.inf), jnp.float32)
        local, part = object_keypoints_local(m, L)
        self._kp_local = jnp.asarray(local, jnp.float32)
        self._kp_body = jnp.asarray(np.where(part == 1, L.object_top_body, L.object_body))
        self._fingertips = jnp.asarray(L.fingertip_sites)
        self._n_robot_dof = L.object_dofadr
        self._base = randomize.base_params(self.sys)
        self._z0 = float(np.asarray(ref_arrays["object_pos"])[0, 2])
        self._num_hand = nh
        self._max_condim = int(m.geom_condim.max()) if m.ngeom else 3
        self._elliptic = m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
        self._tips_geoms = np.asarray(L.fingertip_geoms)
        self._table_geoms = np.asarray(L.table_geoms)
        # the contact reward's tables, built only where the term is weighed (it needs the
        # reference's contact_mask and meta.keypoint_sites)
        terms = dict(cfg.reward.terms)
        self._contacts = (contacts.keypoint_contacts(m, ref_arrays, ref_meta, L.object_geoms, L.palm_body, source)
                          if rew.term_weight(terms, "contacts") > 0 else None)
        # the fingertip term's reference: the env's own fingertip sites at the reference's qpos
        # (world; augmentation moves them with the object), built only where the term is weighed
        self._tips_term = rew.term_weight(terms, "fingertips") > 0
        if self._tips_term:
            self.ref.frames["fingertip_pos"] = jnp.asarray(reference_fingertips(m, qpos, L.fingertip_sites), jnp.float32)
        # the squeeze in the targets (a frame field, so the step reads it with the reference's qpos)
        squeeze = grip.reference_target_offsets(m, ref_arrays, ref_meta, cfg.action)
        self._squeeze = squeeze is not None
        if self._squeeze:
            self.ref.frames["target_offset"] = jnp.asarray(squeeze, jnp.float32)

    # ------------------------------------------------------------------ brax contract
    @property
    def action_size(self) -> int:
        return int(self.sys.nu)

    @property
    def observation_size(self):
        nu = self.action_size
        actor = 3 + 6 + 1 + 3 * nu + 1
        nobj = self.layout.nv - self._n_robot_dof
        critic = actor + 3 * len(self.layout.fingertip_sites) + self._n_robot_dof + nobj + 10 + 1 + 1 + 1
        return {"state": (actor,), "privileged_state": (critic,)}

    @property
    def backend(self) -> str:
        return "mjx"

    @property
    def dt(self) -> float:
        return self.cfg.sim.dt * self.cfg.sim.decimation

    @property
    def episode_steps(self) -> int:
        return int(self.cfg.sim.episode_steps)

    # ------------------------------------------------------------------ pieces
    def reference_targets(self, f: dict):
        """The actuators' targets of reference frame ``f`` before the residual: its joints, plus
        the squeeze where the config has one."""
        q = f["qpos"][self._act_qadr]
        return q + f["target_offset"] if self._squeeze else q

    def ref_frame(self, i, off: aug.Offsets) -> dict:
        f = self.ref.frame(i)
        return aug.augment_frame(f, self.ref.t[i], self.ref.t_pickup, self.ref.t_use, off, self.layout.chain,
                                 self.layout.object_qadr)

    def _model(self, params, gravity):
        m = randomize.apply(self.sys, self._base, self.dr_spec, params)
        return m.replace(opt=m.opt.replace(gravity=gravity))

    def _obs_vector(self, qpos):
        oa = self.layout.object_qadr
        th = qpos[self.layout.hinge_qadr][None] if self.layout.hinge_qadr >= 0 else jnp.zeros(1)
        return jnp.concatenate([qpos[oa:oa + 7], th, qpos[self._act_qadr]])

    def object_state(self, data):
        L = self.layout
        oa, od = L.object_qadr, L.object_dofadr
        pos, quat = data.qpos[oa:oa + 3], data.qpos[oa + 3:oa + 7]
        th = data.qpos[L.hinge_qadr] if L.hinge_qadr >= 0 else jnp.zeros(())
        R = jmath.quat_to_mat(quat)
        lin, ang = data.qvel[od:od + 3], R @ data.qvel[od + 3:od + 6]
        kp = data.xpos[self._kp_body] + jnp.einsum("kij,kj->ki", data.xmat[self._kp_body], self._kp_local)
        return pos, quat, th, lin, ang, kp

    def fingertip_table_force(self, data):
        """Sum of normal forces of fingertip-table contacts [N]; the step reports the largest over
        its physics substeps (a bounce can end a step contact-free)."""
        if len(self._tips_geoms) == 0 or len(self._table_geoms) == 0 or data._impl.contact.geom.shape[0] == 0:
            return jnp.zeros(())
        g1, g2, fn, active = contacts.contact_normal_forces(data, self._max_condim, self._elliptic)
        tips, table = jnp.asarray(self._tips_geoms), jnp.asarray(self._table_geoms)
        mask = (jnp.isin(g1, table) & jnp.isin(g2, tips)) | (jnp.isin(g2, table) & jnp.isin(g1, tips))
        return jnp.sum(jnp.where(mask & active, fn, 0.0))

    def contact_miss(self, data, i):
        """The contact reward's error at reference frame ``i`` (stages/env/contacts.py); 0 where the
        term is off or the reference has no contacting keypoint."""
        kc = self._contacts
        if kc is None or data._impl.contact.geom.shape[0] == 0:
            return jnp.zeros(())
        forces = contacts.keypoint_forces(data, kc, self._max_condim, self._elliptic)
        return contacts.contact_miss(forces, kc.mask[i], self.cfg.reward.contact_force)

    def _success_init(self):
        return self._task.env_success_init(suc, self._z0)

    def _success_update(self, s, pos, quat, th):
        return self._task.env_success_update(suc, s, pos, quat, th, self.cfg.object_scale, self.cfg.success)

    # ------------------------------------------------------------------ reset
    def _matmul_precision(self):
        """``cfg.sim.matmul_precision`` for everything traced in reset/step: float32 matmuls are
        TF32 on recent NVIDIA GPUs by default, too coarse for the constraint solver."""
        p = self.cfg.sim.get("matmul_precision")
        return jax.default_matmul_precision(p) if p else contextlib.nullcontext()

    def reset(self, rng: jax.Array) -> State:
        with self._matmul_precision():
            start = jnp.asarray(self.cfg.curriculum.get("start_counter", 0), jnp.int32)  # > 0 on a resumed run
            data, obs, info, metrics = self._reset_episode(rng, start, jnp.asarray(self.support_start(), jnp.float32),
                                                           jnp.zeros(int(self.cfg.rsi.failure_bins), jnp.float32))
        return State(data, obs, jnp.zeros(()), jnp.zeros(()), metrics, info)

    def support_start(self) -> float:
        """The support level of a fresh env (0 where support is off: evaluation, deployment)."""
        sc = self.cfg.get("support")
        return float(sc.start) if sc is not None and sc.enabled else 0.0

    def rsi_range(self) -> int:
        """The last frame a reference-state start may take (at least min_remaining_steps left)."""
        return max(self._T - 1 - self.cfg.rsi.min_remaining_steps * self.cfg.sim.decimation, 0)

    def _reset_episode(self, rng, counter, support_level, fail_hist):
        cfg = self.cfg
        L = self.layout
        keys = jax.random.split(rng, 12)
        if cfg.rsi.enabled:
            i0 = starts.sample(keys[0], fail_hist, self.rsi_range(), float(cfg.rsi.failure_weight))
        else:
            i0 = jnp.zeros((), jnp.int32)
        off = (aug.sample_offsets(keys[1], cfg.augment.max_dxy, cfg.augment.max_dpsi) if cfg.augment.enabled
               else aug.zero_offsets())
        params = (randomize.sample(keys[2], self.dr_spec, cfg.randomize) if cfg.randomize.enabled
                  else randomize.nominal(self.dr_spec))
        cc = cfg.curriculum
        gravity = curriculum.sample_gravity(keys[3], counter, steps=tuple(cc.gravity_steps), g_min=tuple(cc.gravity_min),
                                            g_max=tuple(cc.gravity_max), time_scale=cc.time_scale)
        f = self.ref_frame(i0, off)
        qpos = f["qpos"]
        oa, od = L.object_qadr, L.object_dofadr
        nu = self.action_size
        r = cfg.rsi
        if r.enabled:
            nq_robot = jax.random.uniform(keys[4], (nu,), minval=-1.0, maxval=1.0)
            scale = jnp.concatenate([jnp.full(3, r.wrist_pos_noise), jnp.full(nu - 3, r.robot_qpos_noise)])
            qpos = qpos.at[self._act_qadr].add(nq_robot * scale)
            dxy = jax.random.uniform(keys[5], (2,), minval=-r.object_pos_noise, maxval=r.object_pos_noise)
            dyaw = jax.random.uniform(keys[6], (), minval=-r.object_rot_noise, maxval=r.object_rot_noise)
            qpos = qpos.at[oa:oa + 2].add(dxy)
            qpos = qpos.at[oa + 3:oa + 7].set(jmath.quat_mul(jmath.quat_z(dyaw), qpos[oa + 3:oa + 7]))
        qvel = jnp.zeros(L.nv)
        qvel = qvel.at[jnp.asarray(self._act_dofs())].set(self._robot_qvel_ref[i0])
        R = jmath.quat_to_mat(qpos[oa + 3:oa + 7])
        qvel = qvel.at[od:od + 3].set(f["object_lin_vel"]).at[od + 3:od + 6].set(R.T @ f["object_ang_vel"])
        model = self._model(params, gravity)
        data = mjx.make_data(model)
        ctrl = jnp.clip(self.reference_targets(f) + params["finger_offset"], self._ctrl_lo, self._ctrl_hi)
        data = data.replace(qpos=qpos, qvel=qvel, ctrl=ctrl)
        data = mjx.kinematics(model, data)
        lag = observation.sample_lag(keys[7], cfg.obs.max_lag)
        ov = self._obs_vector(qpos)
        hist = jnp.repeat(ov[None], cfg.obs.max_lag + 1, axis=0)
        push_steps = curriculum.sample_push_interval(keys[8], tuple(cc.push_interval), self.dt)
        info = {
            "rng": keys[9], "ref_index": i0.astype(jnp.int32), "start_index": i0.astype(jnp.int32),
            "step": jnp.zeros((), jnp.int32), "counter": counter.astype(jnp.int32),
            "dp": off.dp, "dpsi": off.dpsi, "dr": params, "gravity": gravity, "lag": lag, "history": hist,
            "last_action": jnp.zeros(nu), "prev_q_obs": qpos[self._act_qadr], "prev_q": qpos[self._act_qadr],
            "push_countdown": push_steps, "success_state": self._success_init(),
            "support": support_level, "episode_error": jnp.zeros(()), "fail_hist": fail_hist,
            # the state a step ended in, before any self-reset (rollout recording; evaluate --rollouts)
            "step_qpos": qpos, "step_ref_index": i0.astype(jnp.int32),
        }
        obs, _ = self._observe(data, info, keys[10], f)
        info["prev_q_obs"] = qpos[self._act_qadr]
        metrics = self._zero_metrics()
        return data, obs, info, metrics

    def _act_dofs(self):
        m = self.mj_model
        return np.array([m.jnt_dofadr[m.actuator_trnid[a, 0]] for a in range(m.nu)])

    def _zero_metrics(self):
        z = jnp.zeros(())
        names = ["keypoint_error", "success", "success_at_end", "terminated", "demo_end", "fingertip_table_force", "gravity",
                 "push_scale", "support"] + [f"reward/{k}" for k in self.cfg.reward.terms] + [f"term/{k}" for k in TERMINATIONS]
        return {k: z for k in names}

    # ------------------------------------------------------------------ observations
    def _observe(self, data, info, rng, f):
        cfg = self.cfg.obs
        nu = self.action_size
        ov = self._obs_vector(data.qpos)
        hist = observation.push_history(info["history"], ov)
        lagged = observation.lagged(hist, info["lag"])
        k1, k2, k3 = jax.random.split(rng, 3)
        pos, quat = observation.noisy_pose(k1, lagged[:3], lagged[3:7], cfg.pos_noise, cfg.rot_noise)
        th = observation.noisy_joints(k2, lagged[7:8], cfg.joint_noise)
        q = lagged[8:]
        qn = q + jnp.concatenate([jax.random.uniform(k3, (3,), minval=-cfg.pos_noise, maxval=cfg.pos_noise),
                                  jax.random.uniform(jax.random.fold_in(k3, 1), (nu - 3,), minval=-cfg.joint_noise,
                                                     maxval=cfg.joint_noise)])
        phase = info["ref_index"].astype(jnp.float32) / max(self._T - 1, 1)
        rot6d = jmath.mat_to_rot6d(jmath.quat_to_mat(quat))
        actor = jnp.concatenate([pos, rot6d, th, qn, info["prev_q_obs"], info["last_action"], phase[None]])
        L = self.layout
        opos, oquat, oth, _, _, kp = self.object_state(data)
        q_clean = data.qpos[self._act_qadr]
        tips = data.site_xpos[self._fingertips].reshape(-1)
        kp_err = jnp.mean(jnp.linalg.norm(kp - f["object_keypoints"], axis=-1))
        th_ref = f["object_joint"][None]
        critic = jnp.concatenate([
            opos, jmath.mat_to_rot6d(jmath.quat_to_mat(oquat)), oth[None], q_clean, info["prev_q"],
            info["last_action"], phase[None], tips, data.qvel[:self._n_robot_dof], data.qvel[L.object_dofadr:],
            f["object_pos"], jmath.mat_to_rot6d(jmath.quat_to_mat(f["object_quat"])), th_ref, kp_err[None],
            info["gravity"][2:3], info["support"][None]])
        info = dict(info, history=hist, prev_q_obs=qn, prev_q=q_clean)
        return {"state": actor, "privileged_state": critic}, info

    # ------------------------------------------------------------------ step
    def step(self, state: State, action: jax.Array) -> State:
        with self._matmul_precision():
            return self._step(state, action)

    def _step(self, state: State, action: jax.Array) -> State:
        cfg = self.cfg
        L = self.layout
        info = dict(state.info)
        rng, k_obs, k_push, k_pi, k_reset = jax.random.split(info["rng"], 5)
        dec = cfg.sim.decimation
        off = aug.Offsets(info["dp"], info["dpsi"])
        i_next = jnp.minimum(info["ref_index"] + dec, self._T - 1)
        f = self.ref_frame(i_next, off)
        params = info["dr"]
        model = self._model(params, info["gravity"])
        a = jnp.clip(action, -cfg.action.clip, cfg.action.clip)  # control; the reward sees the raw action
        target = self.reference_targets(f) + self._alpha * a + params["finger_offset"]
        target = jnp.clip(target, self._ctrl_lo, self._ctrl_hi)

        # random pushes (curriculum)
        cc = cfg.curriculum
        counter = info["counter"] + 1
        pscale = curriculum.push_scale(counter, cc.push_start, cc.push_full, cc.time_scale)
        countdown = info["push_countdown"] - 1
        do_push = (countdown <= 0) & (pscale > 0)
        kv1, kv2 = jax.random.split(k_push)
        v_r, w_r = curriculum.sample_push(kv1, pscale, cc.push_lin_vel, cc.push_ang_vel)
        v_o, w_o = curriculum.sample_push(kv2, pscale, cc.push_lin_vel, cc.push_ang_vel)
        data = state.pipeline_state
        od, oa = L.object_dofadr, L.object_qadr
        R_o = jmath.quat_to_mat(data.qpos[oa + 3:oa + 7])
        kick = jnp.zeros(L.nv).at[0:3].set(v_r).at[3:6].set(w_r).at[od:od + 3].set(v_o).at[od + 3:od + 6].set(R_o.T @ w_o)
        data = data.replace(qvel=data.qvel + jnp.where(do_push, 1.0, 0.0) * kick)
        countdown = jnp.where(countdown <= 0, curriculum.sample_push_interval(k_pi, tuple(cc.push_interval), self.dt),
                              countdown)

        data = data.replace(ctrl=target)

        tc = cfg.termination
        use_force = tc.fingertip_table_force > 0
        level = info["support"]
        use_support = cfg.get("support") is not None and bool(cfg.support.enabled)
        f_sup = dict(f, object_joint_vel=self._hinge_vel_ref[i_next])

        def substep(d, _):
            d = mjx.step(model, d)
            if use_support:  # the object pulled towards the reference (a training aid)
                qpos, qvel = support.blend(d.qpos, d.qvel, level, f_sup, L.object_qadr, L.object_dofadr,
                                           L.hinge_qadr, self._hinge_dof)
                d = d.replace(qpos=qpos, qvel=qvel)
            return d, (self.fingertip_table_force(d) if use_force else jnp.zeros(()))

        data, forces = jax.lax.scan(substep, data, None, length=dec)
        force = jnp.max(forces)  # the largest fingertip-table force over the physics substeps

        pos, quat, th, lin, ang, kp = self.object_state(data)
        wpos, wquat = data.xpos[L.palm_body], data.xquat[L.palm_body]
        errs = rew.errors(kp, f["object_keypoints"], lin, f["object_lin_vel"], ang, f["object_ang_vel"], wpos,
                          f["wrist_pos"], jmath.quat_angle(wquat, f["wrist_quat"]), action, info["last_action"])
        errs["contacts"] = self.contact_miss(data, i_next)
        errs["fingertips"] = (rew.fingertip_error(data.site_xpos[self._fingertips], pos, jmath.quat_to_mat(quat),
                                                  f["fingertip_pos"], f["object_pos"],
                                                  jmath.quat_to_mat(f["object_quat"]))
                              if self._tips_term else jnp.zeros(()))
        term = {
            "workspace": jnp.any(pos < jnp.asarray(tc.workspace_min)) | jnp.any(pos > jnp.asarray(tc.workspace_max)),
            "hand_far": jnp.linalg.norm(wpos - pos) > tc.hand_object_distance,
            "keypoint_error": errs["object_keypoints"] > tc.keypoint_error,
            "fingertip_force": (force > tc.fingertip_table_force) if use_force else jnp.zeros((), bool),
            "nan": ~(jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))),
        }
        terminated = jnp.zeros((), bool)
        for v in term.values():
            terminated = terminated | v
        demo_end = i_next >= self._T - 1
        step_count = info["step"] + 1
        done = terminated | demo_end | (step_count >= cfg.sim.episode_steps)
        early = terminated & ~demo_end
        r, terms = rew.total(errs, cfg.reward.terms, early, cfg.reward.early_termination)
        r = jnp.where(jnp.isfinite(r), r, cfg.reward.early_termination)
        sstate, succ = self._success_update(info["success_state"], pos, quat, th)
        episode_error = info["episode_error"] + errs["object_keypoints"]
        if use_support and cfg.support.get("adaptive", True):
            covered = (i_next - info["start_index"]).astype(jnp.float32) / max(self._T - 1, 1)
            through_pickup = info["start_index"] <= self._pickup_index
            level = support.update_level(level, done, early, covered, episode_error / step_count, cfg.support,
                                         through_pickup)

        info.update(rng=rng, ref_index=i_next, step=step_count, counter=counter, last_action=a,
                    push_countdown=countdown, success_state=sstate, episode_error=episode_error)
        obs, info = self._observe(data, info, k_obs, f)
        metrics = dict(state.metrics)
        metrics.update({"keypoint_error": errs["object_keypoints"], "success": succ.astype(jnp.float32),
                        # the episode's verdict, on its last step only: summed over an episode it
                        # is 1 for a success (brax's evaluator reports it as a success rate)
                        "success_at_end": (succ & done).astype(jnp.float32),
                        "terminated": terminated.astype(jnp.float32), "demo_end": demo_end.astype(jnp.float32),
                        "fingertip_table_force": force, "gravity": -info["gravity"][2], "push_scale": pscale,
                        "support": info["support"]})
        metrics.update({f"reward/{k}": v for k, v in terms.items()})
        metrics.update({f"term/{k}": v.astype(jnp.float32) for k, v in term.items()})
        metrics = {k: jnp.where(jnp.isfinite(v), v, 0.0) for k, v in metrics.items()}

        # self-reset: a fresh episode where done (counter carries over). Only the state mjx.step
        # reads is swapped (qpos, qvel, ctrl, act, warm start, time): the derived fields of a reset
        # env refresh at its next physics step, and the obs comes from the fresh sample's kinematics.
        r_cfg = cfg.rsi
        fail_hist = starts.record(info["fail_hist"], done, early, i_next, self.rsi_range(),
                                  int(round(float(r_cfg.failure_lead_s) / float(cfg.sim.dt))), float(r_cfg.failure_decay))
        d0, obs0, info0, _ = self._reset_episode(k_reset, counter, level, fail_hist)

        def sel(x, y):
            return jnp.where(done, x, y)

        new_data = data.replace(**{k: sel(getattr(d0, k), getattr(data, k))
                                   for k in ("qpos", "qvel", "ctrl", "act", "qacc_warmstart", "time")})
        new_obs = jax.tree_util.tree_map(sel, obs0, obs)
        keep = {k: info[k] for k in info if k not in info0}
        new_info = jax.tree_util.tree_map(sel, {k: info0[k] for k in info0}, {k: info[k] for k in info0})
        new_info.update(keep)
        new_info["counter"] = counter
        new_info["support"] = level  # the level carries over to the env's next episode
        new_info["fail_hist"] = fail_hist  # ... and so do where its episodes failed
        new_info["step_qpos"], new_info["step_ref_index"] = data.qpos, i_next.astype(jnp.int32)
        if "first_pipeline_state" in info:  # brax AutoResetWrapper: it restores these where done
            new_info["first_pipeline_state"] = new_data
            new_info["first_obs"] = new_obs
        return state.replace(pipeline_state=new_data, obs=new_obs, reward=r, done=done.astype(jnp.float32),
                             metrics=metrics, info=new_info)

