"""Contact preservation: which human keypoints touch the object (per frame, with hysteresis), and
which robot collision geoms stand for each keypoint (see README "## Retargeting")."""

from __future__ import annotations

import numpy as np

from .model import SceneModel


def contact_groups(model: SceneModel) -> list[np.ndarray]:
    """Per keypoint the hand-geom indices (into ``model.hand_geoms``) of the robot body carrying its
    site; empty for keypoints on the palm body (only finger geometry is pulled into contact) and
    for bodies without collision geoms."""
    bodies = model.m.geom_bodyid[model.hand_geoms]
    out = []
    for s in model.sites:
        b = int(model.m.site_bodyid[s])
        out.append(np.zeros(0, int) if b == model.palm else np.nonzero(bodies == b)[0])
    return out


def human_gaps(model: SceneModel, object_qpos: np.ndarray, object_joint: np.ndarray | None,
               human_keypoints: np.ndarray, radius: float, cap: float) -> np.ndarray:
    """(T, K) human finger gap: keypoint distance to the object's collision geometry minus the
    finger ``radius`` (Coal, sphere vs geom), ``cap`` where farther."""
    import mujoco

    T, K = human_keypoints.shape[:2]
    out = np.full((T, K), float(cap))
    for t in range(T):
        model.set_object(object_qpos[t, :3], object_qpos[t, 3:7], None if object_joint is None else object_joint[t])
        mujoco.mj_kinematics(model.m, model.d)
        out[t] = model.point_object_distances(np.asarray(human_keypoints[t], float), radius, cap)
    return out


def _runs(x: np.ndarray) -> list[tuple[int, int, bool]]:
    """(start, end, value) of the constant runs of a bool vector."""
    out, i = [], 0
    for j in range(1, len(x) + 1):
        if j == len(x) or x[j] != x[i]:
            out.append((i, j, bool(x[i])))
            i = j
    return out


def contact_flags(gaps: np.ndarray, on: float, off: float, min_frames: int = 1) -> np.ndarray:
    """(T, K) bool contact flags from the human gaps with hysteresis (a contact starts below ``on``
    and lasts while the gap stays below ``off``), then interior gaps and contacts shorter than
    ``min_frames`` removed (a short break inside a contact is filled, then a short contact dropped)."""
    T, K = gaps.shape
    flags = np.zeros((T, K), bool)
    for k in range(K):
        state = False
        for t in range(T):
            g = gaps[t, k]
            state = bool(g <= off) if state else bool(g < on)
            flags[t, k] = state
        if min_frames > 1 and T:
            f = flags[:, k]
            for a, b, v in _runs(f):
                if not v and b - a < min_frames and a > 0 and b < T:
                    f[a:b] = True
            for a, b, v in _runs(f):
                if v and b - a < min_frames:
                    f[a:b] = False
    return flags
