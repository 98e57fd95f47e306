"""Where an object lying on the table comes to rest: the pose a tool tips into when it is put down
body z up, from its collision capsules and its parts' masses (hinge closed).

Why: an object's ``default_pose`` (body z up, origin at ``rest_height``) is not always a rest. The
scissors' halves are stacked, so lying flat only the bottom half touches and the scissors tip
about their long axis until the top half's ring meets the table (about 10 degrees): a synthetic
capture that shows them lying flat asks the simulator for a pose it cannot hold, and every
episode starts with the object ~8 mm of keypoint error off its reference.

The pose minimises the height of the centre of mass above the lowest point of the capsules (the
table then carries the object there) over tilts about body x and y, by a descent from the flat
pose that moves to the lowest of eight neighbouring tilts and halves its step when none is
lower: the nearest stable rest, as tipping from flat reaches it, not the lowest of all.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from stages.common.geometry import mat_to_quat


def _part_origins(obj) -> dict[str, np.ndarray]:
    """Each part's frame origin in the root frame with the hinge closed (the child's frame is then
    the parent's, moved to the hinge)."""
    offset = {obj.parts[0]: np.zeros(3)}
    if obj.hinge is not None:
        offset[obj.hinge.child] = offset[obj.hinge.parent] + obj.hinge.pos
    return offset


def _capsule_points(obj) -> tuple[np.ndarray, np.ndarray]:
    """The capsules' end points (N, 3) in the root frame with the hinge closed, and their radii (N,)."""
    offset = _part_origins(obj)
    pts, rad = [], []
    for p in obj.part_info:
        for c in p.capsules:
            pts += [c.p0 + offset[p.name], c.p1 + offset[p.name]]
            rad += [c.radius, c.radius]
    return np.asarray(pts), np.asarray(rad)


def _center_of_mass(obj) -> np.ndarray:
    offset = _part_origins(obj)
    m = np.array([p.mass for p in obj.part_info])
    c = np.array([p.com + offset[p.name] for p in obj.part_info])
    return (m[:, None] * c).sum(0) / m.sum()


def _tilt(a: float, b: float) -> np.ndarray:
    return Rotation.from_euler("xy", [a, b]).as_matrix()


def resting_pose(obj, x: float = 0.0, y: float = 0.0, tol: float = 1e-5) -> tuple[np.ndarray, np.ndarray]:
    """(pos (3,), quat (4,) wxyz) of ``obj`` (an ObjectModel) at rest on the table z = 0 with its
    body origin above (x, y): the tilt (about body x, then y) [rad] found to within ``tol``."""
    pts, rad = _capsule_points(obj)
    com = _center_of_mass(obj)

    def height(a, b):  # the centre of mass above the lowest point of the capsules
        R = _tilt(a, b)
        return float((R @ com)[2] - ((pts @ R.T)[:, 2] - rad).min())

    a = b = 0.0
    h = height(a, b)
    step = np.deg2rad(2.0)
    moves = [(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1) if i or j]
    while step > tol:
        cand = min(((height(a + i * step, b + j * step), a + i * step, b + j * step) for i, j in moves))
        if cand[0] < h - 1e-12:
            h, a, b = cand
        else:
            step *= 0.5
    R = _tilt(a, b)
    z = -((pts @ R.T)[:, 2] - rad).min()
    return np.array([x, y, z]), mat_to_quat(R)
