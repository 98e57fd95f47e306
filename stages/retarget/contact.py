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


def smoothstep(x: np.ndarray) -> np.ndarray:
    """3x^2 - 2x^3 on [0, 1] (0 below, 1 above): a ramp with zero slope at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def approach_progress(flags: np.ndarray, lead: int, ramp: int) -> np.ndarray:
    """(T, K) progress of each keypoint's approach to its contact, 0 where none is under way. The
    demo is known ahead, so a contact that starts at frame t0 > 0 is approached ahead of time: the
    progress rises as a smoothstep from 0 at t0 - ``lead`` to 1 at t0 + ``ramp`` (and stays 1 while
    the contact lasts); the solver moves the distance asked of the finger along it, so the fingers
    close on the surface over lead + ramp frames instead of jumping there at the onset (a 12-frame
    ramp after the onset moved the LEAP wrist at the 8 rad/s velocity bound on the scissors'
    onsets). A contact held from frame 0 has no onset: 1 throughout. Overlaps (a lead running into
    an earlier contact of the same keypoint) take the larger value."""
    T, K = flags.shape
    out = flags.astype(float)
    span = lead + ramp + 1
    for k in range(K):
        for a, b, v in _runs(flags[:, k]):
            if not v or a == 0:
                continue
            t = np.arange(max(a - lead, 0), min(a + ramp, b))
            x = (t - (a - lead) + 1) / span
            s = smoothstep(x)
            before = t < a
            out[t[before], k] = np.maximum(out[t[before], k], s[before])
            out[t[~before], k] = s[~before]
    return out


def release_weights(flags: np.ndarray, frames: int, decades: float = 5.0) -> np.ndarray:
    """(T, K) weight of each keypoint's contact term after its contact ends: it falls geometrically
    from 1 at the release by ``decades`` powers of ten over ``frames`` frames (0 elsewhere), so the
    finger leaves the surface over many frames. The finger moves where the weight passes the
    stiffness of the rest of the cost, wherever that lies in the decades; dropping the term at once,
    or a linear or smoothstep fall (whose last decades pass in one frame), jumped the LEAP wrist by
    0.07 rad in one frame on the scissors."""
    T, K = flags.shape
    out = np.zeros((T, K))
    for k in range(K):
        for _, b, v in _runs(flags[:, k]):
            if not v or b >= T:
                continue
            t = np.arange(b, min(b + frames, T))
            out[t, k] = np.maximum(out[t, k], 10.0 ** (-decades * (t - b + 1) / frames))
    return out
