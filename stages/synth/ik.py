"""Small inverse-kinematics problems for the synthetic hand (scipy least_squares within the joint
limits): fingertips to grasp targets, skin gaps to the object surface, no penetration of the
object or the table, a posture prior.

Residual weights are per metre for positions and gaps and per radian / unit vector otherwise,
so 1 mm of target error weighs like 0.1 unit of direction error at weight 0.01.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from . import hand as H
from .contact import ObjectField

PALM_RADIUS = 0.012      # [m] palm half-thickness about the wrist/MCP keypoint plane
PEN_MARGIN = 0.0005      # [m] skin gap the solver keeps from any surface


def palm_points(kp: np.ndarray) -> np.ndarray:
    """Points spread over the palm quad (wrist, index MCP, little MCP, thumb CMC): (..., 9, 3)."""
    w, i, l, c = kp[..., 0, :], kp[..., 5, :], kp[..., 17, :], kp[..., 1, :]
    pts = []
    for a in (0.35, 0.65, 0.95):
        for b in (0.1, 0.5, 0.9):
            pts.append(w + a * ((1 - b) * i + b * l - w) + 0.3 * (1 - a) * (c - w))
    return np.stack(pts, axis=-2)


@dataclass
class Scene:
    """What the hand must not enter: an object (field + state) and the table top z = 0."""

    field: ObjectField | None = None
    pos: np.ndarray | None = None
    quat: np.ndarray | None = None
    joint: float | None = None
    table: bool = True

    def finger_gaps(self, kp: np.ndarray, fingers: tuple[str, ...] = H.FINGERS, palm: bool = True) -> np.ndarray:
        """Skin gaps [m] of the finger centre-line points (bone_points) and palm points:
        (..., 21, 3) -> (..., n)."""
        kp = np.asarray(kp)
        pts = H.bone_points(kp, fingers=fingers)
        if palm:
            pts_palm = palm_points(kp)
        else:
            pts_palm = np.zeros(kp.shape[:-2] + (0, 3))
        npt = pts.shape[-2]
        gaps = []
        if self.field is not None:
            allp = np.concatenate([pts, pts_palm], axis=-2)
            d = self.field.signed_distance(allp.reshape(-1, 3), self.pos, self.quat, self.joint).reshape(allp.shape[:-1])
            gaps.append(d[..., :npt] - H.FINGER_RADIUS)
            gaps.append(d[..., npt:] - PALM_RADIUS)
        if self.table:
            gaps.append(pts[..., 2] - H.FINGER_RADIUS)
            gaps.append(pts_palm[..., 2] - PALM_RADIUS)
        return np.concatenate(gaps, axis=-1) if gaps else np.zeros(kp.shape[:-2] + (0,))

    def keypoint_gaps(self, kp: np.ndarray, idx: Sequence[int]) -> np.ndarray:
        """Skin gaps [m] of keypoints ``idx``: (..., 21, 3) -> (..., len(idx))."""
        sel = np.asarray(kp)[..., list(idx), :]
        d = self.field.signed_distance(sel.reshape(-1, 3), self.pos, self.quat, self.joint).reshape(sel.shape[:-1])
        return d - H.FINGER_RADIUS


@dataclass
class Targets:
    points: list[tuple[int, np.ndarray, float]] = field(default_factory=list)        # (kp, world xyz, w)
    directions: list[tuple[int, int, np.ndarray, float]] = field(default_factory=list)  # (kp a, kp b, unit, w)
    gaps: list[tuple[int, float, float]] = field(default_factory=list)              # (kp, skin gap [m], w)
    heights: list[tuple[int, float, float]] = field(default_factory=list)           # (kp, z [m], w)


@dataclass
class Solution:
    R: np.ndarray
    p: np.ndarray
    q: np.ndarray
    keypoints: np.ndarray
    cost: float
    max_point_error: float      # [m] over point targets
    min_gap: float              # [m] over finger/palm points


def solve(
    targets: Targets,
    scene: Scene,
    R0: np.ndarray,
    p0: np.ndarray,
    q0: np.ndarray,
    free_joints: Sequence[int] | None = None,
    free_wrist: bool = False,
    q_ref: np.ndarray | None = None,
    w_ref: float = 0.003,
    R_ref: np.ndarray | None = None,
    w_rot: float = 0.02,
    w_pen: float = 5.0,
    model: H.HandModel | None = None,
    max_nfev: int = 200,
) -> Solution:
    """Least-squares over (wrist rotation-vector increment and position when ``free_wrist``)
    and the ``free_joints`` (default all), within the joint limits."""
    model = model or H.default_hand()
    q0 = H.clip_to_limits(np.asarray(q0, dtype=np.float64), model)
    free = np.arange(H.NUM_JOINTS) if free_joints is None else np.asarray(free_joints, dtype=int)
    q_ref = q0 if q_ref is None else np.asarray(q_ref, dtype=np.float64)
    nw = 6 if free_wrist else 0
    lo = np.concatenate([np.full(nw, -np.inf), model.limits[free, 0]])
    hi = np.concatenate([np.full(nw, np.inf), model.limits[free, 1]])

    # only the fingers (and palm) that can move can newly penetrate
    moving = tuple(f for i, f in enumerate(H.FINGERS) if free_wrist or np.any((free >= 4 * i) & (free < 4 * i + 4)))

    def unpack(X):
        """(B, n) -> R (B, 3, 3), p (B, 3), q (B, 20)."""
        B = len(X)
        q = np.repeat(q0[None], B, 0)
        q[:, free] = X[:, nw:]
        if free_wrist:
            R = Rotation.from_rotvec(X[:, :3]).as_matrix() @ R0
            p = p0 + X[:, 3:6]
        else:
            R, p = np.repeat(R0[None], B, 0), np.repeat(p0[None], B, 0)
        return R, p, q

    def residuals_batch(X):
        R, p, q = unpack(X)
        kp = H.forward(R, p, q, model)                       # (B, 21, 3)
        r = []
        for k, tgt, w in targets.points:
            r.append(w * (kp[:, k] - tgt))
        for a, b, d, w in targets.directions:
            v = kp[:, b] - kp[:, a]
            r.append(w * (v / np.linalg.norm(v, axis=-1, keepdims=True) - d))
        if targets.gaps:
            g = scene.keypoint_gaps(kp, [k for k, _, _ in targets.gaps])
            g0 = np.array([g0 for _, g0, _ in targets.gaps])
            wg = np.array([w for _, _, w in targets.gaps])
            r.append(wg * (g - g0))
        for k, z, w in targets.heights:
            r.append(w * (kp[:, k, 2:3] - z))
        gaps = scene.finger_gaps(kp, moving, palm=free_wrist)
        r.append(w_pen * np.maximum(0.0, PEN_MARGIN - gaps))
        r.append(w_ref * (q[:, free] - q_ref[free]))
        if free_wrist and R_ref is not None:
            r.append(w_rot * Rotation.from_matrix(R @ R_ref.T).as_rotvec())
        return np.concatenate(r, axis=-1)

    h = 1e-6

    def fun(x):
        return residuals_batch(x[None])[0]

    def jac(x):
        # forward differences, every column in one batched evaluation (away from the bounds)
        X = np.repeat(x[None], len(x) + 1, 0)
        step = np.where(x + h <= hi, h, -h)
        X[1 + np.arange(len(x)), np.arange(len(x))] += step
        F = residuals_batch(X)
        return ((F[1:] - F[0]) / step[:, None]).T

    x0 = np.concatenate([np.zeros(nw), q0[free]])
    x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
    res = least_squares(fun, x0, jac=jac, bounds=(lo, hi), method="trf", x_scale="jac", max_nfev=max_nfev,
                        xtol=1e-10, ftol=1e-10, gtol=1e-10)
    R, p, q = (a[0] for a in unpack(res.x[None]))
    kp = H.forward(R, p, q, model)
    err = max((float(np.linalg.norm(kp[k] - t)) for k, t, _ in targets.points), default=0.0)
    gaps = scene.finger_gaps(kp)
    return Solution(R, p, q, kp, float(res.cost), err, float(gaps.min()) if gaps.size else np.inf)
