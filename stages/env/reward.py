"""Tracking reward: sum_k w_k phi_k(e_k) with phi_lin(e; s) = exp(-e/s), phi_sq(c; s) = exp(-c/s^2),
plus a penalty for early termination (terminated before the demo's end)."""

from __future__ import annotations

import jax.numpy as jnp

# term -> (shaping, scale s, weight); the config copies this table (per-pair edits there)
REWARD_TABLE = {
    "object_keypoints": ("lin", 0.02, 1.5),
    "object_lin_vel": ("sq", 1.0, 1.0),
    "object_ang_vel": ("sq", 3.14, 1.0),
    "wrist_pos": ("lin", 0.02, 0.05),
    "wrist_rot": ("lin", 0.2, 0.05),
    "action_l2": ("sq", 1.0, 0.0),  # a hand may weigh it (hand.yaml env.reward: WUJI 0.5)
    "action_rate": ("sq", 0.5, 1.0),
    "action_oob": ("lin", 1.0, 1.0),
    # normal force on the reference's contacting keypoints (stages/env/contacts.py); a recipe weighs it
    "contacts": ("lin", 0.5, 0.0),
    # the fingertips where the reference has them relative to the object (object frame); a recipe
    # weighs it (fingertip_error)
    "fingertips": ("lin", 0.02, 0.0),
}
CONTACT_FORCE = 0.5  # N: F0 of a keypoint's 1 - exp(-F / F0) (~1/3 of the 0.127 kg scissors print's weight)
EARLY_TERMINATION = -10.0


def phi_lin(e, s):
    return jnp.exp(-e / s)


def phi_sq(c, s):
    return jnp.exp(-c / (s * s))


def fingertip_error(tips, obj_pos, obj_rot, tips_ref, obj_pos_ref, obj_rot_ref):
    """Mean distance [m] between the fingertips (F, 3) and the reference's, both expressed in their
    own object's frame (rotation matrices ``obj_rot``, ``obj_rot_ref``): the hand-object
    interaction the retargeting preserved, wherever the object has gone. Why: the object keypoint
    reward is earned in full by a hand that keeps off a lying tool and snatches it at the pickup,
    and fingertips 0.8 mm off the surface earn no contact reward either, so nothing else asks the
    fingers to be where the grasp needs them before the lift."""
    local = (tips - obj_pos) @ obj_rot
    local_ref = (tips_ref - obj_pos_ref) @ obj_rot_ref
    return jnp.mean(jnp.linalg.norm(local - local_ref, axis=-1), axis=-1)


def errors(obj_kp, obj_kp_ref, v, v_ref, w, w_ref, wrist_pos, wrist_pos_ref, wrist_rot_err, action, last_action):
    """The error / cost of each reward term (see REWARD_TABLE) but ``contacts`` and ``fingertips``,
    which the env adds (they need the step's contact forces and fingertip sites)."""
    return {
        "object_keypoints": jnp.mean(jnp.linalg.norm(obj_kp - obj_kp_ref, axis=-1), axis=-1),
        "object_lin_vel": jnp.sum((v - v_ref) ** 2, axis=-1),
        "object_ang_vel": jnp.sum((w - w_ref) ** 2, axis=-1),
        "wrist_pos": jnp.linalg.norm(wrist_pos - wrist_pos_ref, axis=-1),
        "wrist_rot": wrist_rot_err,
        "action_l2": jnp.mean(action ** 2, axis=-1),
        "action_rate": jnp.mean((action - last_action) ** 2, axis=-1),
        "action_oob": jnp.sum(jnp.maximum(jnp.abs(action) - 1.0, 0.0), axis=-1),
    }


def terms(errs: dict, table: dict) -> dict:
    """Weighted shaped terms w_k phi_k(e_k); ``table`` maps term -> {shaping, scale, weight}."""
    out = {}
    for k, spec in table.items():
        shaping, s, wgt = _spec(spec)
        phi = phi_lin if shaping == "lin" else phi_sq
        out[k] = wgt * phi(errs[k], s)
    return out


def total(errs: dict, table: dict, early_terminated, early_termination=EARLY_TERMINATION):
    t = terms(errs, table)
    return sum(t.values()) + early_termination * early_terminated.astype(jnp.float32), t


def term_weight(table: dict, name: str) -> float:
    """The weight of term ``name`` in a reward table (0 where the table lacks it: an older bundle's)."""
    return float(_spec(table[name])[2]) if name in table else 0.0


def _spec(spec):
    if isinstance(spec, (tuple, list)):
        return spec
    return spec["shaping"], spec["scale"], spec["weight"]
