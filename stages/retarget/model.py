"""The retargeting view of a scene: the robot's decision variables, its keypoint sites with their
Jacobians, and signed distances (with witness points and normals) between the hand's collision
geometry and the object and table.

Kinematics and Jacobians come from MuJoCo (``mj_kinematics``/``mj_comPos``/``mj_jac``) on the task
scene model, so the reference is expressed in exactly the qpos the env replays; the signed
distances come from Coal (GJK/EPA) on Coal shapes built from the scene's collision geoms (meshes as
their convex hulls). The variables are the scene's 6 wrist DoF followed by the hand joints (all
scalar slide/hinge joints, so q is a plain vector and dq = q - q0); the object's joints are set from
the demo and held fixed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import coal
import mujoco
import numpy as np

from stages.common.errors import InputError
from stages.common.models.scene import mount_of

WRIST_JOINTS = ("wrist_tx", "wrist_ty", "wrist_tz", "wrist_rx", "wrist_ry", "wrist_rz")
OBJECT_FREE = "object_free"
OBJECT_HINGE = "object_hinge"


@dataclass
class Contacts:
    """Hand-geometry / environment pairs closer than the margin at the current q.

    ``phi`` (m,) signed distances [m] (< 0 penetrating); ``normal`` (m, 3) unit vectors from the
    hand witness point towards the environment one; ``point`` (m, 3) the hand witness points;
    ``jac`` (m, n) the rows d(phi)/dq = -normal^T J_hand(point) (the environment does not move with q);
    ``pairs`` (m, 2) geom ids (hand, environment); ``kind`` (m,) 0 object, 1 table.
    """

    phi: np.ndarray
    normal: np.ndarray
    point: np.ndarray
    jac: np.ndarray
    pairs: np.ndarray
    kind: np.ndarray
    index: np.ndarray | None = None   # (m, 2) (hand geom index, environment geom index) into the model's lists

    def extend(self, other: "Contacts") -> "Contacts":
        """These pairs followed by ``other``'s."""
        cat = np.concatenate
        return Contacts(cat([self.phi, other.phi]), cat([self.normal, other.normal]), cat([self.point, other.point]),
                        cat([self.jac, other.jac]), cat([self.pairs, other.pairs]), cat([self.kind, other.kind]),
                        cat([self.index, other.index]))

    @property
    def max_penetration(self) -> float:
        return float(max(0.0, -self.phi.min())) if len(self.phi) else 0.0

    def object_distance(self, margin: float) -> float:
        """Smallest hand-object signed distance [m] (``margin`` when no pair is that close)."""
        d = self.phi[self.kind == 0]
        return float(min(d.min(), margin)) if len(d) else float(margin)


def _field(obj, name, default=None):
    if isinstance(obj, dict):
        return obj.get(name, default)
    return getattr(obj, name, default)


def keypoint_map(hand) -> list[tuple[str, str, float]]:
    """(human keypoint name, robot site, weight) of the hand config's keypoint map (entries may be
    dicts or objects with those attributes)."""
    return [(str(_field(k, "human")), str(_field(k, "site")), float(_field(k, "weight", 1.0) or 1.0))
            for k in hand.keypoints]


def default_pose_vector(hand) -> np.ndarray:
    """The hand config's default pose as a vector in hand.joints order (a list or a name->value map)."""
    dp = hand.default_pose
    if isinstance(dp, dict):
        return np.array([float(dp.get(j, 0.0)) for j in hand.joints])
    return np.asarray(dp, dtype=float).reshape(len(hand.joints))


def _coal_shape(m: mujoco.MjModel, g: int):
    t, size = int(m.geom_type[g]), m.geom_size[g]
    G = mujoco.mjtGeom
    if t == G.mjGEOM_SPHERE:
        return coal.Sphere(float(size[0]))
    if t == G.mjGEOM_CAPSULE:
        return coal.Capsule(float(size[0]), float(2 * size[1]))
    if t == G.mjGEOM_CYLINDER:
        return coal.Cylinder(float(size[0]), float(2 * size[1]))
    if t == G.mjGEOM_BOX:
        return coal.Box(*(2 * size).astype(float))
    if t == G.mjGEOM_ELLIPSOID:
        return coal.Ellipsoid(*size.astype(float))
    if t == G.mjGEOM_PLANE:
        return coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0)
    if t == G.mjGEOM_MESH:
        mid = int(m.geom_dataid[g])
        a, n = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
        verts = np.asarray(m.mesh_vert[a:a + n], dtype=np.float64)
        return coal.Convex.convexHull(verts, False, None)
    raise InputError(None, f"geom {m.geom(g).name or g}", f"unsupported collision geom type {t}")


def _subtree_bodies(m: mujoco.MjModel, root: int) -> set[int]:
    out = {root}
    for b in range(m.nbody):
        p = b
        while p > 0:
            if p in out:
                out.add(b)
                break
            p = int(m.body_parentid[p])
    return out


class SceneModel:
    """Kinematics + collision of one task scene for the retargeter (see the module docstring).

    ``hand`` needs ``palm_body``, ``joints``, ``keypoints`` ([{human, site, weight}]),
    ``collision_exclude`` ([[geom-or-body, geom-or-body]]) and ``default_pose`` (HandConfig).
    """

    def __init__(self, model: mujoco.MjModel, hand, margin: float = 0.1, xml: str | None = None,
                 kinematics: str = "pinocchio"):
        """``xml``: the scene MJCF (text or path) the model was compiled from; needed for the
        Pinocchio kinematics (``kinematics="pinocchio"``, the default); ``"mujoco"`` uses
        MuJoCo's Jacobians instead (same numbers, tests compare them)."""
        self.m = model
        self.d = mujoco.MjData(model)
        self.margin = float(margin)
        m = model

        def jid(name):
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
            if j < 0:
                raise InputError(None, f"scene joint {name}", "not found in the scene model")
            return j

        self.var_names = list(WRIST_JOINTS) + list(hand.joints)
        jids = [jid(n) for n in self.var_names]
        for n, j in zip(self.var_names, jids, strict=False):
            if int(m.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                raise InputError(None, f"scene joint {n}", "must be a hinge or slide joint")
        self.qadr = np.array([m.jnt_qposadr[j] for j in jids])
        self.dadr = np.array([m.jnt_dofadr[j] for j in jids])
        self.n = len(jids)
        lim = np.array([m.jnt_range[j] if m.jnt_limited[j] else (-np.inf, np.inf) for j in jids], float)
        self.lower, self.upper = lim[:, 0].copy(), lim[:, 1].copy()
        self.default = np.zeros(self.n)
        self.default[6:] = default_pose_vector(hand)

        fj = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, OBJECT_FREE)
        self.obj_qadr = int(m.jnt_qposadr[fj]) if fj >= 0 else None
        hj = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, OBJECT_HINGE)
        self.hinge_qadr = int(m.jnt_qposadr[hj]) if hj >= 0 else None

        self.wrist_mount = mount_of(m)  # the wrist chain's base rotation (Scene.wrist_mount)
        self.palm = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, hand.palm_body)
        if self.palm < 0:
            raise InputError(None, "palm_body", f"body {hand.palm_body!r} not in the scene model")
        kmap = keypoint_map(hand)
        self.keypoint_names = [h for h, _, _ in kmap]
        self.keypoint_sites = [site for _, site, _ in kmap]
        self.keypoint_weights = np.array([w for _, _, w in kmap])
        self.sites = []
        for _, site, _ in kmap:
            s = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site)
            if s < 0:
                raise InputError(None, f"keypoints.site {site}", "site not in the scene model")
            self.sites.append(s)
        self.sites = np.array(self.sites)

        # collision geometry: hand = palm subtree, object = object_free body subtree, table = rest
        hand_bodies = _subtree_bodies(m, self.palm)
        obj_bodies = _subtree_bodies(m, int(m.jnt_bodyid[fj])) if fj >= 0 else set()
        coll = [g for g in range(m.ngeom) if (m.geom_contype[g] | m.geom_conaffinity[g]) != 0]
        self.hand_geoms = np.array([g for g in coll if m.geom_bodyid[g] in hand_bodies], int)
        self.env_geoms = np.array([g for g in coll if m.geom_bodyid[g] not in hand_bodies], int)
        self.env_kind = np.array([0 if m.geom_bodyid[g] in obj_bodies else 1 for g in self.env_geoms], int)
        self.shapes = {int(g): _coal_shape(m, int(g)) for g in coll}
        excl = set()
        for a, b in getattr(hand, "collision_exclude", []) or []:
            for ga in self._geoms_named(a):
                for gb in self._geoms_named(b):
                    excl.add((ga, gb))
                    excl.add((gb, ga))
        self.allowed = np.array([[(int(h), int(e)) not in excl for e in self.env_geoms] for h in self.hand_geoms],
                                bool).reshape(len(self.hand_geoms), len(self.env_geoms))
        et = np.array([int(m.geom_type[g]) for g in self.env_geoms], int)
        self._env_box = np.nonzero(et == int(mujoco.mjtGeom.mjGEOM_BOX))[0]
        self._env_plane = np.nonzero(et == int(mujoco.mjtGeom.mjGEOM_PLANE))[0]
        self._env_sphere = np.nonzero((et != int(mujoco.mjtGeom.mjGEOM_BOX)) & (et != int(mujoco.mjtGeom.mjGEOM_PLANE)))[0]
        self._req = coal.DistanceRequest()
        self._req.enable_signed_distance = True
        self._res = coal.DistanceResult()
        self._jacp = np.zeros((3, m.nv))
        self._body_jac: dict = {}   # body -> body_jacobian at the current kinematics
        self._jacr = np.zeros((3, m.nv))
        self._jacs = np.zeros((len(self.sites), 3, m.nv))
        self.timers = {"kinematics": 0.0, "distances": 0.0}
        self.pin = None
        if kinematics == "pinocchio":
            if xml is None:
                raise InputError(None, "kinematics", "the Pinocchio kinematics needs the scene MJCF (xml=...)")
            from .pin_kinematics import PinocchioKinematics

            hand_bodies_with_geoms = sorted({int(m.geom_bodyid[g]) for g in self.hand_geoms})
            self.pin = PinocchioKinematics(xml, m, self.var_names, self.sites, hand_bodies_with_geoms)
        elif kinematics != "mujoco":
            raise InputError(None, "kinematics", f"expected pinocchio or mujoco, got {kinematics!r}")

    @classmethod
    def from_xml(cls, xml: str | Path, hand, **kw) -> "SceneModel":
        """From scene MJCF text or a path to it (MuJoCo model and Pinocchio model from the same file)."""
        text = str(xml)
        if text.lstrip().startswith("<"):
            m = mujoco.MjModel.from_xml_string(text)
        else:
            m = mujoco.MjModel.from_xml_path(text)
        return cls(m, hand, xml=xml, **kw)

    @classmethod
    def from_scene(cls, scene, **kw) -> "SceneModel":
        """From a `stages.common.models.scene.Scene`."""
        return cls(scene.mj_model(), scene.cfg, xml=scene.xml, **kw)

    def _geoms_named(self, name: str) -> list[int]:
        m = self.m
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
        if g >= 0:
            return [g]
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        if b >= 0:
            return [i for i in range(m.ngeom) if m.geom_bodyid[i] == b]
        raise InputError(None, "collision_exclude", f"{name!r} is neither a geom nor a body of the scene")

    # ---------------------------------------------------------------------------------------------
    def set_object(self, pos=None, quat=None, joint=None) -> None:
        """Set the object's free joint (pos, quat wxyz) and hinge angle in the scene qpos."""
        if self.obj_qadr is not None and pos is not None:
            self.d.qpos[self.obj_qadr:self.obj_qadr + 3] = pos
            self.d.qpos[self.obj_qadr + 3:self.obj_qadr + 7] = quat
        if self.hinge_qadr is not None and joint is not None:
            self.d.qpos[self.hinge_qadr] = joint

    def full_qpos(self, q: np.ndarray) -> np.ndarray:
        self.d.qpos[self.qadr] = q
        return self.d.qpos.copy()

    def forward(self, q: np.ndarray) -> None:
        """Kinematics at q (the object as last set)."""
        import time

        t0 = time.perf_counter()
        self.d.qpos[self.qadr] = q
        self._body_jac = {}
        mujoco.mj_kinematics(self.m, self.d)
        if self.pin is not None:
            self.pin.forward(q)
        else:
            mujoco.mj_comPos(self.m, self.d)
        self.timers["kinematics"] += time.perf_counter() - t0

    def keypoints(self) -> np.ndarray:
        """(K, 3) robot keypoint sites in world at the last forward()."""
        if self.pin is not None:
            return self.pin.keypoints()
        return self.d.site_xpos[self.sites].copy()

    def keypoint_jacobians(self) -> np.ndarray:
        """(K, 3, n) d(site position)/dq at the last forward()."""
        import time

        t0 = time.perf_counter()
        if self.pin is not None:
            out = self.pin.keypoint_jacobians()
            self.timers["kinematics"] += time.perf_counter() - t0
            return out
        for i, s in enumerate(self.sites):
            mujoco.mj_jacSite(self.m, self.d, self._jacs[i], None, int(s))
        out = self._jacs[:, :, self.dadr]
        self.timers["kinematics"] += time.perf_counter() - t0
        return out

    def body_jacobian(self, body: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(origin (3,), Jp (3, n), Jr (3, n)): linear Jacobian of the body frame origin and
        angular Jacobian, world-aligned, for the variables (cached until the next ``forward``; read only)."""
        cache = self._body_jac
        out = cache.get(int(body))
        if out is None:
            if self.pin is not None:
                out = self.pin.body_jacobian(int(body))
            else:
                mujoco.mj_jacBody(self.m, self.d, self._jacp, self._jacr, int(body))
                out = self.d.xpos[body].copy(), self._jacp[:, self.dadr].copy(), self._jacr[:, self.dadr].copy()
            cache[int(body)] = out
        return out

    def palm_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self.d.xpos[self.palm].copy(), self.d.xquat[self.palm].copy()

    def site_pos(self, names) -> np.ndarray:
        ids = [mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_SITE, n) for n in names]
        return self.d.site_xpos[ids].copy()

    # ---------------------------------------------------------------------------------------------
    def lower_bounds(self) -> np.ndarray:
        """(hand geoms, env geoms) lower bounds of the pairs' signed distances at the last forward()
        (hand geoms as bounding spheres; environment boxes as oriented boxes, planes as half
        spaces, other geoms as bounding spheres); excluded pairs are +inf."""
        m, d = self.m, self.d
        hc = d.geom_xpos[self.hand_geoms]
        hr = m.geom_rbound[self.hand_geoms]
        dist = np.empty((len(self.hand_geoms), len(self.env_geoms)))
        sph = self._env_sphere
        if len(sph):
            g = self.env_geoms[sph]
            dist[:, sph] = (np.linalg.norm(hc[:, None, :] - d.geom_xpos[g][None], axis=2)
                            - hr[:, None] - m.geom_rbound[g][None])
        for j in self._env_box:
            g = self.env_geoms[j]
            loc = (hc - d.geom_xpos[g]) @ d.geom_xmat[g].reshape(3, 3)
            ex = np.maximum(np.abs(loc) - m.geom_size[g], 0.0)
            dist[:, j] = np.linalg.norm(ex, axis=1) - hr
        for j in self._env_plane:
            g = self.env_geoms[j]
            dist[:, j] = (hc - d.geom_xpos[g]) @ d.geom_xmat[g].reshape(3, 3)[:, 2] - hr
        dist[~self.allowed] = np.inf
        return dist

    def _candidates(self, margin: float) -> tuple[np.ndarray, np.ndarray]:
        """Broadphase: (hand index, env index) pairs whose bounding volumes are within margin."""
        return np.nonzero(self.lower_bounds() < margin)

    def _tf(self, g: int) -> coal.Transform3s:
        return coal.Transform3s(self.d.geom_xmat[g].reshape(3, 3), self.d.geom_xpos[g])

    def contacts(self, margin: float | None = None, jacobians: bool = True, eager: float | None = None,
                 extra: np.ndarray | None = None, lb: np.ndarray | None = None,
                 extra_margin: float | None = None) -> Contacts:
        """Signed distances of every allowed hand/environment pair within ``margin`` (at the last
        forward()); with ``jacobians`` the constraint rows d(phi)/dq.

        ``eager`` < margin computes only the pairs whose broadphase lower bound is below ``eager``
        (plus the pairs of the (hand, env) mask ``extra``): every pair that can penetrate is among
        them; the others are left to `lazy_rows` (the solver's exact constraint generation). The
        ``extra`` pairs are kept within ``extra_margin`` where that is larger than ``margin`` (a
        contact term approaching a finger from farther away needs its distance)."""
        margin = self.margin if margin is None else margin
        lb = self.lower_bounds() if lb is None else lb
        ok = lb < (margin if eager is None else min(eager, margin))
        if extra is None:
            return self.pair_contacts(*np.nonzero(ok), jacobians, margin)
        far = margin if extra_margin is None else max(float(extra_margin), margin)
        ok |= extra & (lb < far)
        hi, ei = np.nonzero(ok)
        return self.pair_contacts(hi, ei, jacobians, np.where(extra[hi, ei], far, margin))

    def pair_contacts(self, hi: np.ndarray, ei: np.ndarray, jacobians: bool = True,
                      margin: float | np.ndarray | None = None) -> Contacts:
        """Coal signed distances (and rows) of the (hand index, env index) pairs, those closer
        than ``margin`` (one value, or one per pair) kept (all when None)."""
        import time

        t0 = time.perf_counter()
        gh_all, ge_all = self.hand_geoms[hi], self.env_geoms[ei]
        used = np.unique(np.concatenate([gh_all, ge_all]))
        xpos, xmat = self.d.geom_xpos, self.d.geom_xmat
        tfs = {int(g): coal.Transform3s(xmat[g].reshape(3, 3), xpos[g]) for g in used}
        shapes, req, res = self.shapes, self._req, self._res
        N = len(gh_all)
        PHI, P1, P2, NRM = np.empty(N), np.empty((N, 3)), np.empty((N, 3)), np.empty((N, 3))
        for k, (gh, ge) in enumerate(zip(gh_all.tolist(), ge_all.tolist(), strict=True)):
            res.clear()
            PHI[k] = coal.distance(shapes[gh], tfs[gh], shapes[ge], tfs[ge], req, res)
            P1[k] = res.getNearestPoint1()  # copied into the buffers (they are views into res)
            P2[k] = res.getNearestPoint2()
            NRM[k] = res.normal
        keep = np.nonzero(PHI < margin)[0] if margin is not None else np.arange(N)
        n = len(keep)
        phi, p1, nrm = PHI[keep], P1[keep], NRM[keep]
        nn = np.linalg.norm(nrm, axis=1)
        bad = nn < 1e-12
        if bad.any():  # no normal reported: fall back to the witness direction
            dp = P2[keep][bad] - p1[bad]
            nrm[bad] = dp
            nn[bad] = np.maximum(np.linalg.norm(dp, axis=1), 1e-12)
        nrm = nrm / nn[:, None]
        pairs = np.stack([gh_all[keep], ge_all[keep]], axis=1) if n else np.zeros((0, 2), int)
        index = np.stack([hi[keep], ei[keep]], axis=1) if n else np.zeros((0, 2), int)
        kind = self.env_kind[ei[keep]] if n else np.zeros(0, int)
        self.timers["distances"] += time.perf_counter() - t0
        jac = np.zeros((n, self.n))
        if jacobians and n:
            t1 = time.perf_counter()
            bodies = self.m.geom_bodyid[pairs[:, 0]]
            for b in np.unique(bodies):
                sel = np.nonzero(bodies == b)[0]
                origin, Jp, Jr = self.body_jacobian(int(b))
                r = p1[sel] - origin
                nb = nrm[sel]
                rxn = np.stack([r[:, 1] * nb[:, 2] - r[:, 2] * nb[:, 1], r[:, 2] * nb[:, 0] - r[:, 0] * nb[:, 2],
                                r[:, 0] * nb[:, 1] - r[:, 1] * nb[:, 0]], axis=1)
                # d(phi) = -n . v(point), v(point) = Jp dq + (Jr dq) x r, n . (w x r) = (r x n) . w
                jac[sel] = -(nb @ Jp + rxn @ Jr)
            self.timers["kinematics"] += time.perf_counter() - t1
        return Contacts(phi=phi, normal=nrm, point=p1, jac=jac, pairs=pairs, kind=kind, index=index)

    def geom_motion_bounds(self, dq: np.ndarray) -> np.ndarray:
        """(hand geoms,) upper bounds on how far any point of each hand geom moves under the
        linearised step dq: |Jp dq| + |Jr dq| (|geom centre - body origin| + geom bounding radius)."""
        bodies = self.m.geom_bodyid[self.hand_geoms]
        ub, inv = np.unique(bodies, return_inverse=True)
        jac = [self.body_jacobian(int(b)) for b in ub]
        origin = np.array([j[0] for j in jac])
        vp = np.linalg.norm(np.array([j[1] for j in jac]) @ dq, axis=1)
        vr = np.linalg.norm(np.array([j[2] for j in jac]) @ dq, axis=1)
        rho = np.linalg.norm(self.d.geom_xpos[self.hand_geoms] - origin[inv], axis=1) + self.m.geom_rbound[self.hand_geoms]
        return vp[inv] + vr[inv] * rho

    def point_object_distances(self, points: np.ndarray, radius: float, cap: float) -> np.ndarray:
        """(P,) signed distance [m] from spheres of ``radius`` at ``points`` to the object's
        collision geoms (at the last kinematics), ``cap`` where no object geom is that close."""
        obj = np.nonzero(self.env_kind == 0)[0]
        out = np.full(len(points), float(cap))
        if not len(obj):
            return out
        g = self.env_geoms[obj]
        xpos, xmat = self.d.geom_xpos, self.d.geom_xmat
        lb = (np.linalg.norm(points[:, None] - xpos[g][None], axis=2) - radius - self.m.geom_rbound[g][None])
        sphere = coal.Sphere(float(max(radius, 1e-6)))
        res = self._res
        for i, j in zip(*np.nonzero(lb < cap), strict=True):
            ge = int(g[j])
            res.clear()
            dist = coal.distance(sphere, coal.Transform3s(np.eye(3), points[i]), self.shapes[ge],
                                 coal.Transform3s(xmat[ge].reshape(3, 3), xpos[ge]), self._req, res)
            out[i] = min(out[i], dist)
        return out
