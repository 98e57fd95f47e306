"""Fingertip depth anchors: how deep a contacting robot fingertip reaches, from where the human
finger's end is (see README "## Retargeting", "Fingertip depth").

The synthetic hand's tip keypoints (and a detector that marks the finger's centre) are the centre of
the fingertip's pad, a finger radius short of the finger's end, while the robots' tip sites are at
their fingers' ends. Matched as they are, a robot fingertip stops a finger radius short of where the
human's reaches: on a scissors ring's top face instead of through its hole."""

from __future__ import annotations

import mujoco
import numpy as np
from scipy.ndimage import gaussian_filter1d

from stages.common.keypoints import OPENPOSE_NAMES

from .model import SceneModel


def ends_beyond(hand, radius: float) -> float:
    """How far past the human tip keypoint a robot tip site belongs: the human finger ``radius`` for
    a hand whose tip sites are at its fingers' ends (hand.yaml ``tip_sites: end``, the default), 0
    for one whose sites are at its pads' centres, as the human keypoints are (``pad``)."""
    return float(radius) if getattr(hand, "tip_sites", "end") == "end" else 0.0


def finger_ends(keypoint_names: list[str], human_keypoints: np.ndarray, human_keypoints21: np.ndarray,
                radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """((T, K, 3) points, (T, K, 3) unit directions, (K,) bool): each human fingertip keypoint moved
    ``radius`` along its distal bone (from the joint before it in OpenPose order), that bone's
    direction, and which of the K keypoints are fingertips (``*_tip``; the others are returned as
    they are, direction +z)."""
    pts = np.array(human_keypoints, float)
    dirs = np.zeros_like(pts)
    dirs[..., 2] = 1.0
    tips = np.zeros(len(keypoint_names), bool)
    for k, name in enumerate(keypoint_names):
        if not name.endswith("_tip"):
            continue
        i = OPENPOSE_NAMES.index(name)
        u = human_keypoints21[:, i] - human_keypoints21[:, i - 1]
        dirs[:, k] = u / np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-12)
        pts[:, k] += radius * dirs[:, k]
        tips[k] = True
    return pts, dirs, tips


def smooth_in_object_frame(model: SceneModel, points: np.ndarray, object_qpos: np.ndarray,
                           object_joint: np.ndarray | None, sigma: float, frames: np.ndarray | None = None) -> np.ndarray:
    """(T, P, 3) ``points`` smoothed over time (Gaussian, ``sigma`` frames), each in the frame of the
    object part (body) it is nearest to most often over ``frames`` (T, P) bool (all frames when None;
    nearness by the closest collision-geom centre), so the smoothing takes out the demo's keypoint
    noise, not the object's motion: points fixed in a moving part come back unchanged."""
    m, d = model.m, model.d
    geoms = model.env_geoms[model.env_kind == 0]
    parts = np.unique(m.geom_bodyid[geoms])
    part_of_geom = np.searchsorted(parts, m.geom_bodyid[geoms])
    T, P = points.shape[:2]
    R, p = np.zeros((T, len(parts), 3, 3)), np.zeros((T, len(parts), 3))
    near = np.zeros((T, P), int)
    for t in range(T):
        model.set_object(object_qpos[t, :3], object_qpos[t, 3:7], None if object_joint is None else object_joint[t])
        mujoco.mj_kinematics(m, d)
        R[t], p[t] = d.xmat[parts].reshape(-1, 3, 3), d.xpos[parts]
        dist = np.linalg.norm(points[t][:, None] - d.geom_xpos[geoms][None], axis=2)
        near[t] = part_of_geom[np.argmin(dist, axis=1)]
    out = points.copy()
    for k in range(P):
        sel = near[:, k] if frames is None or not frames[:, k].any() else near[frames[:, k], k]
        j = int(np.bincount(sel, minlength=len(parts)).argmax())
        local = np.einsum("tji,tj->ti", R[:, j], points[:, k] - p[:, j])
        local = gaussian_filter1d(local, sigma, axis=0, mode="nearest")
        out[:, k] = p[:, j] + np.einsum("tij,tj->ti", R[:, j], local)
    return out


def depth_anchors(model: SceneModel, human_keypoints: np.ndarray, human_keypoints21: np.ndarray,
                  object_qpos: np.ndarray, object_joint: np.ndarray | None, radius: float, sigma: float,
                  active: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(T, K, 3) anchor points, (T, K, 3) their unit directions and (K,) bool fingertips: the human
    finger ends (`finger_ends`) and distal directions, smoothed in the frame of the object part they
    are near while ``active`` (T, K) (the contact schedule), and an end inside the object moved back
    along its bone to the surface (a pad pressed on a handle: its end is inside, and the tip belongs
    on the surface; in a scissors ring's hole the end is in free space and stays)."""
    ends, dirs, tips = finger_ends(model.keypoint_names, human_keypoints, human_keypoints21, radius)
    if sigma > 0 and tips.any():
        k = np.nonzero(tips)[0]
        both = np.concatenate([ends[:, k], ends[:, k] + dirs[:, k]], axis=1)
        act = np.concatenate([active[:, k], active[:, k]], axis=1)
        sm = smooth_in_object_frame(model, both, object_qpos, object_joint, sigma, act)
        ends[:, k] = sm[:, :len(k)]
        u = sm[:, len(k):] - sm[:, :len(k)]
        dirs[:, k] = u / np.maximum(np.linalg.norm(u, axis=2, keepdims=True), 1e-12)
    k = np.nonzero(tips)[0]
    for t in np.nonzero(active[:, k].any(1))[0] if len(k) else []:
        model.set_object(object_qpos[t, :3], object_qpos[t, 3:7], None if object_joint is None else object_joint[t])
        mujoco.mj_kinematics(model.m, model.d)
        sd = model.point_object_distances(ends[t, k], 0.0, 0.0)  # < 0 inside, 0 (the cap) outside
        ends[t, k] += np.minimum(sd, 0.0)[:, None] * dirs[t, k]
    return ends, dirs, tips


def tip_radii(model: SceneModel, groups: list[np.ndarray]) -> np.ndarray:
    """(K,) radius [m] of the collision geom nearest each keypoint's site on its body (a robot
    fingertip's capsule), 0 where the keypoint's body has none; at the model's default pose."""
    m, d = model.m, model.d
    model.forward(model.default)
    out = np.zeros(len(model.sites))
    for k, (s, g) in enumerate(zip(model.sites, groups, strict=True)):
        if len(g):
            geoms = model.hand_geoms[g]
            near = geoms[np.argmin(np.linalg.norm(d.geom_xpos[geoms] - d.site_xpos[s], axis=1))]
            out[k] = float(m.geom_size[near, 0])
    return out


def surface_normals(model: SceneModel, points: np.ndarray, cap: float, h: float = 5e-4) -> tuple[np.ndarray, np.ndarray]:
    """((P,) signed distance, (P, 3) unit outward normal) of ``points`` to the object's collision
    geometry at the last kinematics: the distance's central-difference gradient (step ``h``)."""
    sd = model.point_object_distances(points, 0.0, cap)
    grad = np.zeros((len(points), 3))
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        grad[:, i] = (model.point_object_distances(points + e, 0.0, cap)
                      - model.point_object_distances(points - e, 0.0, cap)) / (2 * h)
    return sd, grad / np.maximum(np.linalg.norm(grad, axis=1, keepdims=True), 1e-12)


def wall_anchors(model: SceneModel, ends: np.ndarray, object_qpos: np.ndarray, object_joint: np.ndarray | None,
                 dirs: np.ndarray, tips: np.ndarray, robot_radius: np.ndarray, active: np.ndarray, sigma: float,
                 max_cos: float = 0.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(T, K, 3) anchor points, (T, K, 3) unit normals and (T, K) bool: where a contacting robot
    fingertip, its end at the depth anchor ``ends`` (`depth_anchors`, distal direction ``dirs``),
    would meet the object from the side (the surface normal nearest its end sphere, of radius
    ``robot_radius``, within ``max_cos`` of perpendicular to the bone: a ring's wall, a handle's
    side), the site's place when that sphere touches the surface: contact point + radius along the
    normal + radius along the bone (the site is at the finger's end). The DepthTask on it asks for
    the tip one radius off that wall along the normal and leaves it free across. Why: scaled up,
    the human finger is wider than the robot's (16 mm at 2x against LEAP's 9.5 mm capsule), so a
    tip placed where the scaled human finger is stands that much off the wall the human touches:
    in a scissors ring, mid-hole or on the band instead of against the wall a pinch presses.
    Anchors and normals are smoothed like `depth_anchors`'s."""
    T, K = ends.shape[:2]
    pts = np.zeros((T, K, 3))
    nrm = np.zeros((T, K, 3))
    side = np.zeros((T, K), bool)
    k = np.nonzero(tips)[0]
    r = robot_radius[k][:, None]
    # every frame, not only the contacts': the smoothing below must not see gaps
    for t in range(T) if len(k) else []:
        model.set_object(object_qpos[t, :3], object_qpos[t, 3:7], None if object_joint is None else object_joint[t])
        mujoco.mj_kinematics(model.m, model.d)
        centre = ends[t, k] - r * dirs[t, k]
        sd, n = surface_normals(model, centre, 0.1)
        pts[t, k] = centre - sd[:, None] * n + r * n + r * dirs[t, k]
        nrm[t, k] = n
        side[t, k] = active[t, k] & (np.abs(np.einsum("ki,ki->k", n, dirs[t, k])) < max_cos) & (sd < 0.1)
    if sigma > 0 and len(k) and side.any():
        both = np.concatenate([pts[:, k], pts[:, k] + nrm[:, k]], axis=1)
        sm = smooth_in_object_frame(model, both, object_qpos, object_joint, sigma,
                                    np.concatenate([side[:, k], side[:, k]], axis=1))
        pts[:, k] = sm[:, :len(k)]
        u = sm[:, len(k):] - sm[:, :len(k)]
        nrm[:, k] = u / np.maximum(np.linalg.norm(u, axis=2, keepdims=True), 1e-12)
    return pts, nrm, side
