"""Distances from hand points to an object's surface, fast enough for IK.

Convention: keypoints lie on the finger's centre line; a finger point's *skin gap* is its signed
distance to the object surface (positive outside) minus `hand.FINGER_RADIUS`. Contact = gap
within a few millimetres; penetration = negative gap. The table top (z = 0) is a surface too.

`SurfaceField` answers signed distances from a dense, area-uniform sample of the part meshes
(nearest sample by k-d tree, sign from that sample's face normal): within ~0.5 mm (99 % within 0.15 mm) of the exact
mesh distance at finger-scale distances (tests compare it with trimesh's exact signed distance).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ..common.geometry import quat_to_mat
from ..common.models.objects import ObjectModel


@dataclass
class SurfaceField:
    """Signed distance (positive outside) to the union of one part's meshes, in the part frame."""

    points: np.ndarray    # (N, 3) surface samples
    normals: np.ndarray   # (N, 3) outward normals
    tree: cKDTree

    @classmethod
    def from_meshes(cls, meshes: list[trimesh.Trimesh], spacing: float = 0.0006, seed: int = 0) -> "SurfaceField":
        rng = np.random.default_rng(seed)
        pts, nrm = [], []
        for m in meshes:
            tri = m.triangles                                         # (F, 3, 3)
            area = m.area_faces
            n = max(int(np.ceil(area.sum() / spacing**2)), 100)
            face = rng.choice(len(tri), size=n, p=area / area.sum())
            r1, r2 = rng.random(n), rng.random(n)
            s = np.sqrt(r1)
            w = np.stack([1 - s, s * (1 - r2), s * r2], -1)            # uniform barycentric
            pts.append(np.einsum("nk,nkj->nj", w, tri[face]))
            nrm.append(m.face_normals[face])
            # the exact vertices too, so sharp edges and corners are represented
            pts.append(m.vertices)
            vn = m.vertex_normals
            nrm.append(vn)
        P, N = np.concatenate(pts), np.concatenate(nrm)
        return cls(P, N, cKDTree(P))

    def signed_distance(self, pts: np.ndarray, max_distance: float = np.inf) -> np.ndarray:
        """(..., 3) points in the part frame -> (...) signed distance [m], positive outside;
        points farther than ``max_distance`` get ``max_distance`` (a much faster query)."""
        pts = np.asarray(pts, dtype=np.float64)
        flat = pts.reshape(-1, 3)
        d, i = self.tree.query(flat, distance_upper_bound=max_distance)
        far = ~np.isfinite(d)
        i = np.where(far, 0, i)
        side = np.einsum("ij,ij->i", flat - self.points[i], self.normals[i])
        out = np.where(far, max_distance, np.where(side < 0, -d, d))
        return out.reshape(pts.shape[:-1])


class ObjectField:
    """Signed distance from world points to an articulated object at a given state (the minimum
    over its parts)."""

    def __init__(self, obj: ObjectModel, spacing: float = 0.0006):
        self.obj = obj
        meshes = obj.visual_meshes()
        # one sample set per part; samples of a mesh buried inside another mesh of the same part
        # are dropped, so the nearest sample is always on the union's surface
        self.fields = []
        for k, p in enumerate(obj.parts):
            per_mesh = [SurfaceField.from_meshes([m], spacing, seed=j) for j, m in enumerate(meshes[p])]
            P, N = [], []
            for j, f in enumerate(per_mesh):
                keep = np.ones(len(f.points), dtype=bool)
                for jj, g in enumerate(per_mesh):
                    if jj != j:
                        keep &= g.signed_distance(f.points) > -1e-5
                P.append(f.points[keep])
                N.append(f.normals[keep])
            P, N = np.concatenate(P), np.concatenate(N)
            self.fields.append((k, SurfaceField(P, N, cKDTree(P))))

    def part_frames(self, pos, quat, joint=None) -> tuple[np.ndarray, np.ndarray]:
        pp, pq = self.obj.part_poses(pos, quat, joint)
        return pp, quat_to_mat(pq)                                   # (P, 3), (P, 3, 3)

    def signed_distance(self, pts: np.ndarray, pos, quat, joint=None, per_part: bool = False,
                        max_distance: float = 0.05) -> np.ndarray:
        """World points (N, 3) -> (N,) signed distance to the object (or (P, N) per part);
        distances beyond ``max_distance`` [m] are reported as ``max_distance``."""
        pp, R = self.part_frames(pos, quat, joint)
        pts = np.asarray(pts, dtype=np.float64)
        d = np.full((len(pp), len(pts)), np.inf)
        for k, f in self.fields:
            d[k] = np.minimum(d[k], f.signed_distance((pts - pp[k]) @ R[k], max_distance))
        return d if per_part else d.min(axis=0)


def _point_triangle_distance(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Exact distances (N, F) from points (N, 3) to triangles (F, 3, 3) (Ericson's closest-point
    regions, vectorised)."""
    a, b, c = tri[None, :, 0], tri[None, :, 1], tri[None, :, 2]
    p = p[:, None, :]
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.sum(ab * ap, -1), np.sum(ac * ap, -1)
    bp = p - b
    d3, d4 = np.sum(ab * bp, -1), np.sum(ac * bp, -1)
    cp = p - c
    d5, d6 = np.sum(ab * cp, -1), np.sum(ac * cp, -1)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = 1.0 / (va + vb + vc)
        v, w = vb * denom, vc * denom
        closest = a + ab * v[..., None] + ac * w[..., None]                     # interior
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    regions = [
        ((d1 <= 0) & (d2 <= 0), a),
        ((d3 >= 0) & (d4 <= d3), b),
        ((d6 >= 0) & (d5 <= d6), c),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + ab * t_ab[..., None]),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + ac * t_ac[..., None]),
        ((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), b + (c - b) * t_bc[..., None]),
    ]
    done = np.zeros(d1.shape, dtype=bool)
    out = closest.copy()
    for mask, q in regions:
        m = mask & ~done
        out = np.where(m[..., None], np.broadcast_to(q, out.shape), out)
        done |= m
    return np.linalg.norm(p - out, axis=-1)


def _winding_number(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Generalised winding number (N,) of points (N, 3) w.r.t. a closed triangle mesh (F, 3, 3):
    1 inside, 0 outside (van Oosterom-Strackee solid angles)."""
    a, b, c = (tri[None, :, k] - p[:, None, :] for k in range(3))
    la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
    det = np.einsum("nfi,nfi->nf", a, np.cross(b, c))
    den = la * lb * lc + np.sum(a * b, -1) * lc + np.sum(b * c, -1) * la + np.sum(c * a, -1) * lb
    return np.sum(np.arctan2(det, den), axis=1) / (2 * np.pi)


def mesh_signed_distance(mesh: trimesh.Trimesh, pts: np.ndarray, chunk: int = 256) -> np.ndarray:
    """Exact signed distance (positive outside) of points (N, 3) to a closed mesh (brute force)."""
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
    tri = np.asarray(mesh.triangles)
    out = np.empty(len(pts))
    for s in range(0, len(pts), chunk):
        q = pts[s:s + chunk]
        d = _point_triangle_distance(q, tri).min(axis=1)
        inside = _winding_number(q, tri) > 0.5
        out[s:s + chunk] = np.where(inside, -d, d)
    return out


def exact_signed_distance(obj: ObjectModel, pts: np.ndarray, pos, quat, joint=None) -> np.ndarray:
    """Exact signed distance (positive outside) of world points (N, 3) to the object's meshes
    (brute force over triangles; for checks)."""
    meshes = obj.visual_meshes()
    pp, pq = obj.part_poses(pos, quat, joint)
    R = quat_to_mat(pq)
    pts = np.asarray(pts, dtype=np.float64)
    best = np.full(len(pts), np.inf)
    for k, name in enumerate(obj.parts):
        local = (pts - pp[k]) @ R[k]
        for m in meshes[name]:
            best = np.minimum(best, mesh_signed_distance(m, local))
    return best
