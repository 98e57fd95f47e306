"""A squeeze in the reference's targets: finger target offsets that press each contacting robot
keypoint ``depth`` past the object's surface along the contact normal.

The retargeter leaves the contacting fingertips 0.75 mm off the surface (README "Retargeting",
contact preservation), where a MuJoCo contact pushes nothing, so position targets at the
reference press nothing either: the replayed reference never holds the object. A position servo
presses with kp (target - q), so a target past the surface is what a grip is for such a hand.
Per reference frame and contacting keypoint (the reference's ``contact_mask`` and
``meta.keypoint_sites``): the closest points of the keypoint site's body and the object
(``mj_geomDistance`` over their collision geoms) give the normal n and the signed distance g; the
finger's actuated joints move by damped least-squares Gauss-Newton steps J dq = n (g + depth) on the
Jacobian of the finger's closest point (the wrist's joints left out) until g = -depth; the offsets
of a finger's keypoints in contact add up (a fingertip and its DIP both pressing press harder), and
are smoothed over ``smooth`` frames so a contact's onset does not jump the targets. Computed on the reference's own kinematics (float64,
MuJoCo C), once per env or deploy setup: a pure function of the model and the reference.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

DAMPING = 3e-6  # [m^2] of the least-squares step: a near-singular finger moves less, not wildly
SMOOTH_FRAMES = 12  # 0.1 s at the references' 120 Hz
ITERATIONS = 3  # Gauss-Newton steps per contact: the first alone overshoots a 5 mm move by ~1 mm


def closest_point(m: mujoco.MjModel, d: mujoco.MjData, geoms: Sequence[int], others: Sequence[int]):
    """The closest pair of ``geoms`` (e.g. a finger's) and ``others`` (the object's) in ``d``'s
    kinematics: (signed distance [m], the point on the geom, that geom, the unit normal from it into
    the other), or (distance, None, -1, None) where none is within 5 cm or they touch exactly."""
    fromto = np.zeros(6)
    best, wit, geom = np.inf, None, -1
    for g1 in geoms:
        for g2 in others:
            dist = mujoco.mj_geomDistance(m, d, g1, g2, 0.05, fromto)
            if dist < best:
                best, wit, geom = dist, fromto.copy(), g1
    if wit is None or np.linalg.norm(wit[3:] - wit[:3]) < 1e-9:
        return best, None, -1, None
    n = (wit[3:] - wit[:3]) / np.linalg.norm(wit[3:] - wit[:3])
    return best, wit[:3], geom, n * (1.0 if best > 0 else -1.0)


def squeeze_offsets(m: mujoco.MjModel, qpos: np.ndarray, contact_mask: np.ndarray, keypoint_sites: Sequence[str],
                    object_bodies: Sequence[int], depth: float, num_wrist: int = 6,
                    smooth: int = SMOOTH_FRAMES) -> np.ndarray:
    """(T, nu) target offsets [rad or m per actuator] pressing every contacting keypoint ``depth``
    [m] past the surface of the object (bodies ``object_bodies``); zeros where no keypoint is in
    contact, in the ``num_wrist`` wrist actuators and everywhere for ``depth <= 0``."""
    qpos = np.asarray(qpos, np.float64)
    T = len(qpos)
    out = np.zeros((T, m.nu))
    if depth <= 0 or T == 0:
        return out
    collides = lambda g: bool(m.geom_contype[g] or m.geom_conaffinity[g])  # noqa: E731
    bodies = set(int(b) for b in object_bodies)
    obj_geoms = [g for g in range(m.ngeom) if int(m.geom_bodyid[g]) in bodies and collides(g)]
    sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in keypoint_sites]
    site_geoms = [[g for g in range(m.ngeom) if m.geom_bodyid[g] == m.site_bodyid[s] and collides(g)] for s in sites]
    act_dof = np.array([m.jnt_dofadr[m.actuator_trnid[a, 0]] for a in range(m.nu)])
    act_qadr = np.array([m.jnt_qposadr[m.actuator_trnid[a, 0]] for a in range(m.nu)])
    d = mujoco.MjData(m)
    jac = np.zeros((3, m.nv))
    mask = np.asarray(contact_mask, bool)

    for i in np.flatnonzero(mask.any(axis=1)):
        for k in np.flatnonzero(mask[i]):
            dq = np.zeros(m.nu)
            for _ in range(ITERATIONS):  # Gauss-Newton on the signed distance: a finger's tip moves on an arc
                d.qpos[:] = qpos[i]
                d.qpos[act_qadr] += dq
                mujoco.mj_kinematics(m, d)
                mujoco.mj_comPos(m, d)
                dist, point, geom, n = closest_point(m, d, site_geoms[k], obj_geoms)
                if point is None:
                    break
                # the Jacobian of the finger's witness point (what touches), not of the site
                mujoco.mj_jac(m, d, jac, None, point, int(m.geom_bodyid[geom]))
                cols = [a for a in range(num_wrist, m.nu) if np.abs(jac[:, act_dof[a]]).sum() > 1e-9]
                if not cols:
                    break
                J = jac[:, act_dof[cols]]
                dq[cols] += J.T @ np.linalg.solve(J @ J.T + DAMPING * np.eye(3), n * (dist + depth))
            out[i] += dq
    if smooth > 1:
        pad = np.pad(out, ((smooth // 2, smooth - smooth // 2 - 1), (0, 0)), mode="edge")
        out = np.stack([np.convolve(pad[:, a], np.ones(smooth) / smooth, "valid") for a in range(m.nu)], 1)
    return out


def object_body_ids(m: mujoco.MjModel) -> list[int]:
    """The object's bodies: the tree under the scene's ``object_free`` joint, as
    `stages.common.scene_layout.scene_layout` has them (not imported from there: that module loads
    JAX, which deploy, a user of this one, does not)."""
    free = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "object_free")
    if free < 0:
        raise ValueError("scene has no 'object_free' joint")
    root = m.body_rootid[m.jnt_bodyid[free]]
    return [b for b in range(1, m.nbody) if m.body_rootid[b] == root]


def reference_target_offsets(m: mujoco.MjModel, arrays: dict, meta: dict, action_cfg) -> np.ndarray | None:
    """The squeeze of ``action_cfg.squeeze`` [m] (the env config's ``action``) on a reference
    (arrays: ``qpos``, ``contact_mask``; meta: ``keypoint_sites``), plus the reference's own
    ``target_offset`` (T, nu) where it has one (an open-loop feedforward: regrind-retarget
    feedforward), or None where neither is there: what the tracking env and
    deploy add to the reference's targets."""
    feedforward = arrays.get("target_offset")
    if feedforward is not None:
        feedforward = np.asarray(feedforward, np.float64)
        if feedforward.shape != (len(arrays["qpos"]), m.nu):
            raise ValueError(f"the reference's target_offset has shape {feedforward.shape}; expected "
                             f"({len(arrays['qpos'])}, {m.nu}) (frames, the scene's actuators)")
    depth = float(action_cfg.get("squeeze", 0.0) or 0.0)
    if depth <= 0:
        return feedforward
    if "contact_mask" not in arrays or "keypoint_sites" not in meta:
        raise ValueError("action.squeeze needs the reference's contact_mask and meta.keypoint_sites "
                         "(an interaction-mesh reference)")
    squeeze = squeeze_offsets(m, arrays["qpos"], arrays["contact_mask"], meta["keypoint_sites"], object_body_ids(m), depth)
    return squeeze if feedforward is None else squeeze + feedforward
