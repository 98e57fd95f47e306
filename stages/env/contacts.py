"""Contact forces in an MJX step, and the reference's contacts the policy is rewarded for making.

Why a contact term: the retargeted fingertips rest 0.75-1 mm off the object, where MuJoCo's contacts
give no force, so tracking the reference exactly holds nothing. The keypoint reward alone says the
object must stay on its path but not how; while the object support carries it, the policy earns the
keypoint reward without touching it. Rewarding a normal force on the robot body of each keypoint the
reference has in contact (``contact_mask``, from the retargeting's human finger gaps) tells it where
the grip must come from, before the support fades (as DexMachina's contact reward on the retargeted
contacts, and ManipTrans's fingertip-force reward do).

The per-keypoint term is ``1 - exp(-F_k / F0)`` of the summed normal force ``F_k`` between the
keypoint body's collision geoms and the object's; the reward's error is the mean miss
``exp(-F_k / F0)`` over the keypoints in contact at that reference frame (0 where none is).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import mujoco
import numpy as np

from stages.common.errors import InputError


def contact_normal_forces(data, max_condim: int, elliptic: bool = False):
    """(geom1, geom2, normal force [N], active) of each contact slot of an MJX ``data``. A
    pyramidal cone's normal force is the sum of its facet forces; an elliptic or frictionless
    contact's is its first row (``elliptic``: the model's ``opt.cone``)."""
    c = data._impl.contact
    efc = data._impl.efc_force
    nrows = jnp.where(c.dim == 1, 1, 2 * (c.dim - 1)) if not elliptic else jnp.ones_like(c.dim)
    j = jnp.arange(max(1, 2 * (max_condim - 1)))
    idx = jnp.clip(c.efc_address[:, None] + j[None], 0, max(efc.shape[0] - 1, 0))
    fn = jnp.sum(jnp.where(j[None] < nrows[:, None], efc[idx], 0.0), axis=1)
    return c.geom[:, 0], c.geom[:, 1], fn, c.efc_address >= 0


class KeypointContacts(NamedTuple):
    """Static tables of the reference's contacting keypoints: ``mask`` (T, C) float (1 where the
    reference has keypoint c in contact), ``geom_keypoint`` (ngeom,) int (the contacting keypoint
    whose body carries the geom, -1 for none), ``object_geom`` (ngeom,) bool; C >= 1."""

    mask: jnp.ndarray
    geom_keypoint: jnp.ndarray
    object_geom: jnp.ndarray
    names: tuple

    @property
    def num(self) -> int:
        return len(self.names)


def keypoint_contacts(m: mujoco.MjModel, arrays: dict, meta: dict, object_geoms, palm_body: int,
                      source=None) -> KeypointContacts | None:
    """The contacting keypoints of a reference (those in contact on some frame, on a robot body
    other than the palm, with collision geoms), or None where it has none. The reference must
    carry ``contact_mask`` and ``meta.keypoint_sites`` (regrind-retarget writes both; a reference
    without keypoints has a (T, 0) mask and no sites)."""
    where = source if source is not None else "the reference"
    if "contact_mask" not in arrays:
        raise InputError(where, "contact_mask", "missing; the contact reward needs the interaction-mesh "
                         "retargeting's contacts (re-run regrind-retarget --method interaction-mesh)")
    sites = meta.get("keypoint_sites")
    if sites is None:
        raise InputError(where, "meta.keypoint_sites", "missing; the contact reward finds each keypoint's "
                         "robot body through it (re-run regrind-retarget with this version)")
    mask = np.asarray(arrays["contact_mask"], bool)
    if mask.ndim != 2 or mask.shape[1] != len(sites):
        raise InputError(where, "contact_mask", f"has shape {mask.shape}; expected (T, {len(sites)}), one column "
                         "per meta.keypoint_sites entry")
    collides = (m.geom_contype | m.geom_conaffinity) > 0
    geom_kp = np.full(m.ngeom, -1, np.int32)
    keep, names = [], []
    for k, site in enumerate(sites):
        s = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site)
        if s < 0:
            raise InputError(where, f"meta.keypoint_sites[{k}]", f"site {site!r} is not in the scene")
        body = int(m.site_bodyid[s])
        geoms = np.nonzero((m.geom_bodyid == body) & collides)[0]
        if body == palm_body or len(geoms) == 0 or not mask[:, k].any():
            continue
        geom_kp[geoms] = len(keep)
        keep.append(k)
        names.append(site)
    if not keep:
        return None
    obj = np.zeros(m.ngeom, bool)
    obj[np.asarray(object_geoms, int)] = True
    return KeypointContacts(jnp.asarray(mask[:, keep], jnp.float32), jnp.asarray(geom_kp), jnp.asarray(obj),
                            tuple(names))


def keypoint_forces(data, kc: KeypointContacts, max_condim: int, elliptic: bool = False):
    """(C,) summed normal force [N] between each contacting keypoint's body and the object."""
    g1, g2, fn, active = contact_normal_forces(data, max_condim, elliptic)
    o1, o2 = kc.object_geom[g1], kc.object_geom[g2]
    kp = jnp.where(o2, kc.geom_keypoint[g1], jnp.where(o1, kc.geom_keypoint[g2], -1))
    valid = active & (kp >= 0) & (o1 != o2)
    return jnp.zeros(kc.num).at[jnp.where(valid, kp, 0)].add(jnp.where(valid, fn, 0.0))


def contact_miss(forces, expected, force_scale: float):
    """The contact reward's error: mean over the expected keypoints of exp(-F / force_scale)
    (0 where none is expected)."""
    n = jnp.sum(expected)
    return jnp.sum(expected * jnp.exp(-forces / force_scale)) / jnp.maximum(n, 1.0)
