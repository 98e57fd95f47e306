"""Coal signed distances between the hand's collision geometry and the object / table.

    col = SceneCollision(scene)                       # or SceneCollision(scene, pin_scene)
    res = col.signed_distances(qpos)                  # pairs within the 0.1 m cutoff
    res.phi, res.pA, res.pB, res.normal, res.pairs    # (K,), (K,3), (K,3), (K,3), (K,2) MuJoCo geom ids

The geometry is Pinocchio's (``pin.buildGeomFromMJCF`` of the scene file: capsules, spheres,
boxes and the table half-space), matched to MuJoCo geoms by name, so it is MuJoCo's geometry.
Candidate pairs are those MuJoCo may collide (collision bits, parent filter, the hand config's
excludes: ``Scene.hand_object_pairs``). ``phi`` < 0 is penetration depth; ``pA`` is the witness
point on the hand geom, ``pB`` on the object/table geom (world frame); ``normal`` is the unit
vector from A to B (for phi > 0 it is (pB - pA)/phi), so the first-order change of phi under
small motions is ``normal . (dpB - dpA)``.
"""

from __future__ import annotations

from typing import NamedTuple

import coal
import numpy as np
import pinocchio as pin

from stages.common.errors import InputError
from stages.common.models.kinematics import PinScene

DISTANCE_CUTOFF = 0.1  # [m]


class Distances(NamedTuple):
    pairs: np.ndarray  # (K, 2) MuJoCo geom ids [hand geom, object/table geom]
    phi: np.ndarray  # (K,) signed distance [m]
    pA: np.ndarray  # (K, 3) witness point on the hand geom, world [m]
    pB: np.ndarray  # (K, 3) witness point on the other geom, world [m]
    normal: np.ndarray  # (K, 3) unit, from A to B


class SceneCollision:
    """Coal distance queries on a scene; geoms indexed by MuJoCo geom id."""

    def __init__(self, scene, pin_scene: PinScene | None = None):
        self.scene = scene
        self.pin = pin_scene if pin_scene is not None else PinScene.from_scene(scene)
        m = self.pin.mj
        self.geom_data = pin.GeometryData(self.pin.geom_model)
        names = {o.name: i for i, o in enumerate(self.pin.geom_model.geometryObjects)}
        self._pin_index = {}
        for g in list(scene.hand_geoms) + list(scene.object_geoms) + [scene.table_geom]:
            n = m.geom(int(g)).name
            if n not in names:
                raise InputError(None, "geom", f"MuJoCo geom {n!r} (id {g}) has no Pinocchio collision object")
            self._pin_index[int(g)] = names[n]
        self.rbound = np.asarray(m.geom_rbound).copy()
        self.is_plane = {int(g): m.geom_type[g] == 0 for g in self._pin_index}
        self.default_pairs = scene.hand_object_pairs(include_table=True)
        self._req = coal.DistanceRequest()
        self._req.enable_signed_distance = True
        self._res = coal.DistanceResult()

    def update(self, qpos: np.ndarray) -> None:
        self.pin.forward(qpos)
        pin.updateGeometryPlacements(self.pin.model, self.pin.data, self.pin.geom_model, self.geom_data)

    def geom_pose(self, g: int) -> pin.SE3:
        """World pose of MuJoCo geom ``g`` (after ``update``)."""
        return self.geom_data.oMg[self._pin_index[int(g)]]

    def signed_distances(self, qpos: np.ndarray, pairs: np.ndarray | None = None,
                         cutoff: float = DISTANCE_CUTOFF) -> Distances:
        """Signed distances of the pairs (default: all hand-object and hand-table candidates)
        whose distance is below ``cutoff`` (bounding spheres cull the rest first)."""
        self.update(qpos)
        pairs = self.default_pairs if pairs is None else np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        objs = self.pin.geom_model.geometryObjects
        out_pairs, phi, pa, pb, nrm = [], [], [], [], []
        for a, b in pairs:
            a, b = int(a), int(b)
            Ma, Mb = self.geom_pose(a), self.geom_pose(b)
            if self.is_plane[b]:
                # half-space: the distance is at least the bounding-sphere centre height minus rbound
                n = Mb.rotation[:, 2]
                if n @ (Ma.translation - Mb.translation) - self.rbound[a] > cutoff:
                    continue
            elif np.linalg.norm(Ma.translation - Mb.translation) - self.rbound[a] - self.rbound[b] > cutoff:
                continue
            self._res.clear()
            d = coal.distance(objs[self._pin_index[a]].geometry, coal.Transform3s(Ma.rotation, Ma.translation),
                              objs[self._pin_index[b]].geometry, coal.Transform3s(Mb.rotation, Mb.translation),
                              self._req, self._res)
            if d > cutoff:
                continue
            p1, p2 = self._res.getNearestPoint1().copy(), self._res.getNearestPoint2().copy()
            n = np.asarray(self._res.normal, dtype=np.float64).copy()
            nn = np.linalg.norm(n)
            if abs(d) > 1e-9 and np.linalg.norm(p2 - p1) > 1e-12:
                n = np.sign(d) * (p2 - p1) / np.linalg.norm(p2 - p1)
            elif nn > 0:
                n = n / nn
            out_pairs.append((a, b))
            phi.append(d)
            pa.append(p1)
            pb.append(p2)
            nrm.append(n)
        k = len(phi)
        return Distances(np.array(out_pairs, dtype=np.int64).reshape(k, 2), np.array(phi, dtype=np.float64),
                         np.array(pa).reshape(k, 3), np.array(pb).reshape(k, 3), np.array(nrm).reshape(k, 3))


def signed_distances(scene, qpos: np.ndarray, pairs: np.ndarray | None = None, cutoff: float = DISTANCE_CUTOFF):
    """One-shot convenience: (phi, pA, pB, normal) arrays for ``pairs`` within ``cutoff``
    (builds a SceneCollision; keep one for repeated queries)."""
    r = SceneCollision(scene).signed_distances(qpos, pairs, cutoff)
    return r.phi, r.pA, r.pB, r.normal
