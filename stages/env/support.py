"""Object support: the object's state is pulled towards the reference after every physics substep
while the policy learns to hold it, and the pull fades per env as that env's episodes succeed.

Why: the retargeted fingertips rest 0.75-1 mm off the object, so replaying the reference drops the
object at pickup, every episode ends there, and PPO never sees the rest of the demo. With the
object carried, the policy sees whole episodes from the first iteration and learns where its
fingers must be; as the carrying fades it must produce the grip itself. Evaluation and deployment
run without support (level 0): it is a training aid, never part of the modelled physics.

A state blend rather than a force: the hand's exploration pushes the object with up to the
wrist's 20 N, which a PD wrench gentle enough to stay stable at the 120 Hz physics step cannot
resist, while a blend stays exact at level 1 and stable at every level. After each substep, with
beta = level (per-substep fraction of the error removed):

    p <- p + beta (p_ref - p)            v <- v + beta (v_ref - v)       (world frame)
    q <- normalize(slerp-free nlerp(q, q_ref, beta))    w <- w + beta (w_ref - w)
    theta <- theta + beta (theta_ref - theta)      thetadot <- thetadot + beta (thetadot_ref - thetadot)

Under gravity alone this settles at a sag e = (1 - beta) g dt^2 / beta^2 below the reference
(about 6 cm at beta = 0.1, 1.4 mm at 0.5 for dt = 1/120 s): the support is strong down to ~0.1
and gone below ~0.02.

The level lives in ``state.info['support']`` and survives the env's resets. At an episode's end it
moves by the episode's verdict: down by the factor (1 - down) ** covered (covered: the fraction of
the demo the episode ran through) when the episode reached the demo's end (or its step limit)
without an early termination and with mean keypoint error below ``success_error``; up to
level * (1 + up_scale) + up when it ended early; clipped to [0, 1]. Multiplicative decay slows as
the level nears 0, where each step matters most; the up-step brings support back to envs whose
episodes collapse.

Why the up-step can scale with the level (``up_scale``): with a purely additive up-step the level
settles where p * down * level = (1 - p) * up for the envs' success fraction p, so at level 0.08
it holds at p ~ 0.62 (down 0.15, up 0.02: what the screwdriver-leap link plateaued at) and must
reach p ~ 0.87 to pass 0.02, where a policy trained for full gravity without support needs
practice most. A scale-free up-step (up small, up_scale ~ down) settles at about the same p at
every level, so the level keeps falling wherever half the episodes succeed.

Why a pickup gate (``pickup_gate``): a start after the pickup finds the object already in the
hand, so its good episodes say nothing of the one thing only a grip can do, lift the object off
the table. The scissors-leap hook chain (fresh, 28 M env steps,
``benchmarks/results/train_link_scissors_leap_hook_chain1_nvidia_h200.json``) let them count:
the level fell from 0.3 to 0.007 within 16 M env steps, held there by the good episodes of late
starts, while no episode from the demo's start lifted the scissors (evaluation 0 %, every
episode ended at step 71, as with no residual). With the gate only episodes that went through the
pickup lower the level, so it fades as fast as the pickup is learned.

Why the last step is to zero (``zero_below``): a small level is not a small help. The blend takes
``level`` of the velocity error out at every substep, a damping with a time constant of
dt / level (0.2 s at 0.04 and 120 Hz) that stops a tool tipping in a two-finger pinch long after
its weight is no longer carried (the sag formula above: 0.4 m at 0.04). The screwdriver-leap
chain's policy at 61 M env steps, its envs settled at a mean level of 0.038, evaluated with the
support held fixed (``benchmarks/policy_support_levels.py``, 8 demo-start episodes per level):
8 of 8 ran to the demo's end at 0.04 and 0.08, 1 of 8 at 0.02, none at 0.01, 0.005 or 0,
where every episode ended at steps 74-104, 6-36 policy steps after the pickup (step 68). The multiplicative fade only nears 0,
so the policy learns at levels where its grip is the support's. Below ``zero_below`` a good
episode sets the level to 0: that env then practises the evaluation's condition, and its failures
bring the support back up through the small levels (from 0, ``n`` failures reach
up ((1 + up_scale) ** n - 1) / up_scale: 10 to pass 0.04 at up 0.002, up_scale 0.15).
"""

from __future__ import annotations

import jax.numpy as jnp

from stages.common import jmath


def blend(qpos, qvel, beta, ref, qadr: int, dofadr: int, hinge_qadr: int, hinge_dofadr: int):
    """(qpos, qvel) with the object's state pulled a fraction ``beta`` towards ``ref`` (a dict with
    object_pos, object_quat (wxyz), object_lin_vel, object_ang_vel (world), object_joint and
    object_joint_vel). The free joint's angular velocity is in the body frame, as MuJoCo keeps it."""
    pos, quat = qpos[qadr:qadr + 3], qpos[qadr + 3:qadr + 7]
    ang = jmath.quat_to_mat(quat) @ qvel[dofadr + 3:dofadr + 6]  # world, from the frame it was measured in
    q_ref = ref["object_quat"]
    q_ref = jnp.where(jnp.dot(q_ref, quat) < 0, -q_ref, q_ref)
    quat = jmath.quat_normalize(quat + beta * (q_ref - quat))
    pos = pos + beta * (ref["object_pos"] - pos)
    lin = qvel[dofadr:dofadr + 3]
    lin = lin + beta * (ref["object_lin_vel"] - lin)
    ang = ang + beta * (ref["object_ang_vel"] - ang)
    qpos = qpos.at[qadr:qadr + 3].set(pos).at[qadr + 3:qadr + 7].set(quat)
    # back to the body frame of the blended orientation
    qvel = qvel.at[dofadr:dofadr + 3].set(lin).at[dofadr + 3:dofadr + 6].set(jmath.quat_to_mat(quat).T @ ang)
    if hinge_qadr >= 0:
        th, thd = qpos[hinge_qadr], qvel[hinge_dofadr]
        qpos = qpos.at[hinge_qadr].set(th + beta * (ref["object_joint"] - th))
        qvel = qvel.at[hinge_dofadr].set(thd + beta * (ref["object_joint_vel"] - thd))
    return qpos, qvel


def steady_sag(beta: float, g: float, dt: float) -> float:
    """Height [m] below the reference at which a blended free object settles under gravity (the
    velocity-first Euler step, then the blend): (1 - beta) g dt^2 / beta^2."""
    return (1.0 - beta) * g * dt * dt / (beta * beta)


def update_level(level, done, early, covered, mean_error, cfg, through_pickup=True):
    """The env's next support level after a step: moves only where the episode ended (``done``).

    early: ended by a termination before the demo's end; covered: fraction of the demo the
    episode ran through (0..1); mean_error: its mean object keypoint error [m]; through_pickup:
    the episode started at or before the reference's pickup. With ``cfg.pickup_gate`` only such
    episodes lower the level (failures raise it wherever they start)."""
    good = done & ~early & (mean_error < cfg.success_error)
    if cfg.get("pickup_gate", False):
        good = good & through_pickup
    down = level * (1.0 - cfg.down) ** covered
    new = jnp.where(good, jnp.where(level < cfg.get("zero_below", 0.0), 0.0, down), level)
    new = jnp.where(done & early, level * (1.0 + cfg.up_scale) + cfg.up, new)
    return jnp.clip(new, 0.0, 1.0)
