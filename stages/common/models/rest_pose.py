"""Where an object lying on the table comes to rest: the pose a tool tips into when it is put down
body z up, from its collision capsules and its parts' masses (hinge closed).

Why: an object's ``default_pose`` (body z up, origin at ``rest_height``) is not always a rest. The
scissors' halves are stacked, so lying flat only the bottom half touches and the scissors tip
about their long axis until the top half's ring meets the table (about 10 degrees): a synthetic
capture that shows them lying flat asks the simulator for a pose it cannot hold, and every
episode starts with the object ~8 mm of keypoint error off its reference.

The pose minimises the height of the centre of mass above the lowest point of the capsules (the
table then carries the object there) over tilts about the body's x and y from a starting
orientation (flat, or a captured one), by a descent that moves to the lowest of sixteen
neighbouring tilts and halves its step when none is lower: the nearest stable rest, as tipping from the start reaches
it, not the lowest of all. A direction in which the height does not change (a round handle
rolling about its axis) is never moved along, so such a start keeps its roll.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from stages.common.geometry import mat_to_quat, quat_to_mat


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


def _lowest(pts: np.ndarray, rad: np.ndarray, R: np.ndarray) -> float:
    """Height [m] of the capsules' lowest point above their root origin, rotated by R."""
    return float(((pts @ R.T)[:, 2] - rad).min())


# a tilt is taken only where it lowers the centre of mass by at least this much per radian: tipping
# lowers it by centimetres per radian (the lever of the centre of mass over the support), while a
# nearly neutral direction (a round handle's roll, a few micrometres over degrees) is left alone
SLOPE_TOL = 3e-5  # [m/rad]


def lowest_point(obj, pos, quat) -> float:
    """Height [m] of the lowest point of ``obj``'s capsules at the root pose (pos, quat wxyz), hinge closed."""
    pts, rad = _capsule_points(obj)
    R = quat_to_mat(np.asarray(quat, float))
    return float(np.asarray(pos, float)[2]) + _lowest(pts, rad, R)


def resting_pose(obj, quat0=(1.0, 0.0, 0.0, 0.0), x: float = 0.0, y: float = 0.0,
                 tol: float = 1e-5) -> tuple[np.ndarray, np.ndarray]:
    """(pos (3,), quat (4,) wxyz) of ``obj`` (an ObjectModel) at rest on the table z = 0 with its
    body origin above (x, y), tipped from the orientation ``quat0`` (wxyz; default flat, body z up)
    about its body x and y, the tilts [rad] found to within ``tol``."""
    pts, rad = _capsule_points(obj)
    com = _center_of_mass(obj)
    R0 = quat_to_mat(np.asarray(quat0, float))

    def tilt(a, b):  # about the body's own x and y: a lying tool rests on lines along its body axes
        return R0 @ Rotation.from_euler("xy", [a, b]).as_matrix()

    def height(a, b):  # the centre of mass above the lowest point of the capsules
        R = tilt(a, b)
        return float((R @ com)[2]) - _lowest(pts, rad, R)

    a = b = 0.0
    h = height(a, b)
    # small steps: a large one reaches a nearby lower tilt more cheaply through a neutral direction
    # (a round handle's roll) than straight, and would turn a captured roll by degrees
    step = np.deg2rad(0.1)
    # sixteen directions: where the object lies on a line, only a tilt about that line lowers it
    # at first, and a descent along fewer directions can stall on the kink beside it
    moves = [(np.cos(k * np.pi / 8), np.sin(k * np.pi / 8)) for k in range(16)]
    while step > tol:
        cand = min((height(a + i * step, b + j * step), a + i * step, b + j * step) for i, j in moves)
        if cand[0] < h - SLOPE_TOL * step:
            h, a, b = cand
        else:
            step *= 0.5
    R = tilt(a, b)
    return np.array([x, y, -_lowest(pts, rad, R)]), mat_to_quat(R)
