"""Domain randomisation as pure functions of (model, rng).

``sample(rng, spec, cfg)`` draws one env's physical parameters (factors and offsets, a few hundred
numbers); ``fields(base, spec, draws)`` makes the mjx.Model fields they stand for and
``apply(model, base, spec, draws)`` puts those into a model; ``randomize(model, rng, spec, cfg)`` is the brax
``randomization_fn`` form: rng of shape (N, 2) -> (model with batched fields, in_axes).

The tracking env does NOT rely on brax's per-slot ``randomization_fn`` (sampled once for the
whole run): it draws ``sample`` again at every reset, keeps the draws in ``state.info`` and makes
the fields from them once per policy step (elementwise work and scatters into small tables; not
yet timed against keeping the fields on a GPU).

Ranges (config ``randomize``): object CoM offset (uniform +- per body axis), object geometry
scale (x, y share one factor so the hinged half scales consistently; capsule radii and lengths
follow the scaled geom axes), friction (robot vs table+object), mass x factor with inertia x the
same factor, per-actuator kp (gainprm[0] and biasprm[1] = -kp together) and kd (biasprm[2] and
the joint's damping), and finger target offsets.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

FIELDS = ("body_mass", "body_inertia", "body_ipos", "geom_friction", "actuator_gainprm", "actuator_biasprm",
          "dof_damping", "geom_size", "geom_pos", "geom_rbound")


@dataclass(frozen=True)
class Spec:
    """Static index sets (numpy) for randomisation, from the MjModel and scene layout."""

    robot_bodies: np.ndarray
    object_bodies: np.ndarray
    robot_geoms: np.ndarray
    other_geoms: np.ndarray  # table + object collision geoms
    object_geoms: np.ndarray  # object collision geoms (scaled)
    object_geom_type: np.ndarray
    object_geom_R: np.ndarray  # (G, 3, 3) geom axes in their body frame
    act_dof: np.ndarray  # (nu,) dof of each actuator's joint
    finger_act: np.ndarray  # (nu,) bool


def make_spec(m: mujoco.MjModel, layout) -> Spec:
    coll = (m.geom_contype | m.geom_conaffinity) > 0
    robot_geoms = np.array([g for g in layout.robot_geoms if coll[g]], dtype=int)
    obj_geoms = np.array([g for g in layout.object_geoms if coll[g] and m.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH],
                         dtype=int)
    other = np.concatenate([layout.table_geoms, obj_geoms]).astype(int)
    R = np.zeros((len(obj_geoms), 3, 3))
    for i, g in enumerate(obj_geoms):
        mujoco.mju_quat2Mat(R[i].reshape(-1), m.geom_quat[g])
    act_dof = np.array([m.jnt_dofadr[m.actuator_trnid[a, 0]] for a in range(m.nu)], dtype=int)
    finger = np.arange(m.nu) >= 6
    return Spec(np.asarray(layout.robot_bodies, int), np.asarray(layout.object_bodies, int), robot_geoms, other,
                obj_geoms, m.geom_type[obj_geoms].copy(), R, act_dof, finger)


def base_params(model) -> dict:
    return {k: getattr(model, k) for k in FIELDS}


def _u(key, shape, lo, hi):
    return jax.random.uniform(key, shape, minval=lo, maxval=hi)


def sample(rng, spec: Spec, cfg) -> dict:
    """One env's draws: the factors and offsets themselves, not the model fields they make
    (``fields`` makes those), so an env's state holds a few hundred numbers instead of whole
    per-body and per-geom tables, and a training checkpoint of thousands of envs stays small.

    mass_robot / mass_object (per robot / object body), com (object bodies, 3), friction_robot /
    friction_other (per geom), kp / kd (per actuator), finger_offset (per actuator, 0 on the wrist)
    and, where the config scales the object's geometry, geom_scale (x = y, z), and where it has a
    ``friction_all`` range, friction_all (one factor on every geom)."""
    ks = jax.random.split(rng, 10)
    nu = len(spec.act_dof)
    com = jnp.asarray(cfg.object_com, jnp.float32)
    d = {"mass_robot": _u(ks[0], (len(spec.robot_bodies),), *cfg.mass_robot),
         "mass_object": _u(ks[1], (len(spec.object_bodies),), *cfg.mass_object),
         "com": _u(ks[2], (len(spec.object_bodies), 3), -com, com),
         "friction_robot": _u(ks[3], (len(spec.robot_geoms),), *cfg.friction_robot),
         "friction_other": _u(ks[4], (len(spec.other_geoms),), *cfg.friction_other),
         "kp": _u(ks[5], (nu,), *cfg.kp),
         "kd": _u(ks[6], (nu,), *cfg.kd)}
    gs = cfg.object_geom_scale
    if gs is not None and len(spec.object_geoms):
        d["geom_scale"] = jnp.stack([_u(ks[7], (), *gs["xy"]), _u(ks[8], (), *gs["z"])])
    d["finger_offset"] = jnp.where(jnp.asarray(spec.finger_act), _u(ks[9], (nu,), -cfg.finger_offset, cfg.finger_offset),
                                   0.0)
    fa = cfg.get("friction_all")
    if fa is not None:  # (its own key: the other draws stay those of a config without it)
        d["friction_all"] = _u(jax.random.fold_in(rng, 10), (), *fa)
    return d


def nominal(spec: Spec) -> dict:
    """The draws of the nominal model: every factor 1, every offset 0, the geometry as built."""
    nu = len(spec.act_dof)
    return {"mass_robot": jnp.ones(len(spec.robot_bodies)), "mass_object": jnp.ones(len(spec.object_bodies)),
            "com": jnp.zeros((len(spec.object_bodies), 3)), "friction_robot": jnp.ones(len(spec.robot_geoms)),
            "friction_other": jnp.ones(len(spec.other_geoms)), "kp": jnp.ones(nu), "kd": jnp.ones(nu),
            "finger_offset": jnp.zeros(nu)}


def fields(base: dict, spec: Spec, draws: dict) -> dict:
    """The model fields (``FIELDS``) that ``draws`` (from ``sample`` or ``nominal``) make of the
    nominal ``base`` (``base_params``)."""
    p = dict(base)
    # masses, inertia with the same factor
    mass = base["body_mass"]
    f = jnp.ones_like(mass).at[spec.robot_bodies].set(draws["mass_robot"]).at[spec.object_bodies].set(draws["mass_object"])
    p["body_mass"] = mass * f
    p["body_inertia"] = base["body_inertia"] * f[:, None]
    p["body_ipos"] = base["body_ipos"].at[spec.object_bodies].add(draws["com"])
    # friction (sliding coefficient)
    fr = base["geom_friction"]
    fr = fr.at[spec.robot_geoms, 0].multiply(draws["friction_robot"])
    fr = fr.at[spec.other_geoms, 0].multiply(draws["friction_other"])
    if "friction_all" in draws:
        fr = fr.at[:, 0].multiply(draws["friction_all"])
    p["geom_friction"] = fr
    # actuator gains: kp in gainprm[:, 0] and biasprm[:, 1] = -kp; kd in biasprm[:, 2] and dof damping
    kp = base["actuator_gainprm"][:, 0] * draws["kp"]
    p["actuator_gainprm"] = base["actuator_gainprm"].at[:, 0].set(kp)
    p["actuator_biasprm"] = base["actuator_biasprm"].at[:, 1].set(-kp).at[:, 2].multiply(draws["kd"])
    p["dof_damping"] = base["dof_damping"].at[spec.act_dof].multiply(draws["kd"])
    # object geometry scale
    if "geom_scale" in draws:
        sxy, sz = draws["geom_scale"][0], draws["geom_scale"][1]
        s = jnp.stack([sxy, sxy, sz])
        R = jnp.asarray(spec.object_geom_R, jnp.float32)
        fax = jnp.linalg.norm(s[None, :, None] * R, axis=1)  # (G, 3): stretch of each geom axis
        t = spec.object_geom_type
        size = base["geom_size"][spec.object_geoms]
        is_box = jnp.asarray((t == mujoco.mjtGeom.mjGEOM_BOX) | (t == mujoco.mjtGeom.mjGEOM_ELLIPSOID))[:, None]
        is_sph = jnp.asarray(t == mujoco.mjtGeom.mjGEOM_SPHERE)[:, None]
        line = jnp.stack([fax[:, :2].mean(1), fax[:, 2], jnp.ones(len(t))], -1)  # capsule / cylinder
        sph = jnp.repeat(fax.mean(1, keepdims=True), 3, axis=1)
        fsize = jnp.where(is_box, fax, jnp.where(is_sph, sph, line))
        p["geom_size"] = base["geom_size"].at[spec.object_geoms].set(size * fsize)
        p["geom_pos"] = base["geom_pos"].at[spec.object_geoms].multiply(s)
        p["geom_rbound"] = base["geom_rbound"].at[spec.object_geoms].multiply(fax.max(1) * 1.01)
    return p


def apply(model, base: dict, spec: Spec, draws: dict):
    """``model`` with the fields ``draws`` make of ``base``."""
    return model.replace(**fields(base, spec, draws))


def randomize(model, rng, spec: Spec, cfg):
    """brax ``randomization_fn``: rng (N, 2) -> (model with batched fields, in_axes)."""
    base = base_params(model)
    batched = jax.vmap(lambda k: fields(base, spec, sample(k, spec, cfg)))(rng)
    model_v = model.replace(**batched)
    in_axes = jax.tree_util.tree_map(lambda x: None, model)
    in_axes = in_axes.replace(**{k: 0 for k in FIELDS})
    return model_v, in_axes
