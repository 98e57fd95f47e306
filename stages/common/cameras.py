"""The shared pinhole camera model (OpenCV conventions), used by synth (to project) and
triangulate (to undistort and triangulate).

A calibration is ``{"cameras": [{"id", "K", "dist", "R", "t", "image_size"}, ...]}``:

- ``K`` 3x3 intrinsics; pixel (u, v) with u to the right, v down, the centre of the top-left
  pixel at (0, 0) (OpenCV).
- ``dist`` OpenCV coefficients ``k1 k2 p1 p2 [k3 [k4 k5 k6]]`` (radial-tangential, optionally
  rational) acting on normalised camera coordinates.
- ``R``, ``t`` world -> camera: ``x_cam = R x_world + t`` [m]; camera frame x right, y down,
  z forward (optical axis).
- ``image_size`` [width, height] px.

Projection: ``x = X_c[:2] / X_c[2]``; ``r2 = |x|^2``;
``radial = (1 + k1 r2 + k2 r2^2 + k3 r2^3) / (1 + k4 r2 + k5 r2^2 + k6 r2^3)``;
``x_d = x radial + 2 p1 x y + p2 (r2 + 2 x^2)``, ``y_d = y radial + p1 (r2 + 2 y^2) + 2 p2 x y``;
``[u, v, 1] = K [x_d, y_d, 1]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from .errors import InputError


@dataclass(frozen=True, eq=False)
class Camera:
    id: str
    K: np.ndarray            # (3, 3)
    dist: np.ndarray         # (8,) k1 k2 p1 p2 k3 k4 k5 k6 (zero-padded)
    R: np.ndarray            # (3, 3) world -> camera
    t: np.ndarray            # (3,) world -> camera [m]
    image_size: tuple[int, int]  # (width, height) px

    # ---------------------------------------------------------------- construction

    @classmethod
    def from_dict(cls, d: dict, source: Any = None, index: int | None = None) -> "Camera":
        """One camera of a calibration dict; a malformed entry raises InputError naming it."""
        where = "calibration.cameras" + (f"[{index}]" if index is not None else "")
        try:
            cam_id = str(d["id"])
            K = np.asarray(d["K"], dtype=np.float64)
            dist = np.asarray(d.get("dist", []), dtype=np.float64).ravel()
            R = np.asarray(d["R"], dtype=np.float64)
            t = np.asarray(d["t"], dtype=np.float64).ravel()
            size = tuple(int(s) for s in d["image_size"])
        except (KeyError, TypeError, ValueError) as e:
            raise InputError(source, where, f"is not a camera {{id, K, dist, R, t, image_size}} ({type(e).__name__}: {e})") from None
        if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise InputError(source, f"{where}.K", f"must be a finite 3x3 matrix with positive focal lengths, got {K.tolist()}")
        if dist.size not in (0, 4, 5, 8) or not np.all(np.isfinite(dist)):
            raise InputError(source, f"{where}.dist", f"must hold 4, 5 or 8 finite OpenCV coefficients, got {dist.size}")
        if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise InputError(source, f"{where}.R", "must be a 3x3 rotation matrix (orthonormal, det +1)")
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise InputError(source, f"{where}.t", f"must be 3 finite numbers [m], got {t.tolist()}")
        if np.linalg.norm(t) > 50:
            raise InputError(source, f"{where}.t", f"|t| = {np.linalg.norm(t):.4g} m is implausible (millimetres labelled as metres?)")
        if len(size) != 2 or min(size) <= 0:
            raise InputError(source, f"{where}.image_size", f"must be [width, height] > 0, got {list(size)}")
        return cls(cam_id, K, np.pad(dist, (0, 8 - dist.size)), R, t, (size[0], size[1]))

    def to_dict(self) -> dict:
        n = 8 if np.any(self.dist[5:]) else 5
        return {"id": self.id, "K": self.K.tolist(), "dist": self.dist[:n].tolist(), "R": self.R.tolist(),
                "t": self.t.tolist(), "image_size": [int(self.image_size[0]), int(self.image_size[1])]}

    # ---------------------------------------------------------------- geometry

    @property
    def center(self) -> np.ndarray:
        """Camera centre in world coordinates [m]."""
        return -self.R.T @ self.t

    @property
    def P(self) -> np.ndarray:
        """3x4 projection matrix K [R | t] of the undistorted image."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    @property
    def Rt(self) -> np.ndarray:
        """3x4 normalised projection matrix [R | t] (maps to undistorted normalised coordinates)."""
        return np.hstack([self.R, self.t[:, None]])

    def world_to_camera(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) world -> (..., 3) camera frame."""
        return np.asarray(points, dtype=np.float64) @ self.R.T + self.t

    def distort(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) undistorted normalised coordinates -> distorted normalised coordinates."""
        return distort_normalized(xy, self.dist)

    def normalized_to_pixels(self, xy_d: np.ndarray) -> np.ndarray:
        K = self.K
        x, y = xy_d[..., 0], xy_d[..., 1]
        return np.stack([K[0, 0] * x + K[0, 1] * y + K[0, 2], K[1, 1] * y + K[1, 2]], axis=-1)

    def pixels_to_normalized(self, uv: np.ndarray) -> np.ndarray:
        K = self.K
        uv = np.asarray(uv, dtype=np.float64)
        y = (uv[..., 1] - K[1, 2]) / K[1, 1]
        x = (uv[..., 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
        return np.stack([x, y], axis=-1)

    def project(self, points_world: np.ndarray, return_depth: bool = False):
        """(..., 3) world points -> (..., 2) pixels of the distorted image (OpenCV).

        Points at or behind the camera plane (depth <= 0) give NaN. With ``return_depth``
        also returns the depth z_cam (..., ) [m].
        """
        pc = self.world_to_camera(points_world)
        z = pc[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = pc[..., :2] / np.where(z > 0, z, np.nan)[..., None]
        uv = self.normalized_to_pixels(self.distort(xy))
        return (uv, z) if return_depth else uv

    def undistort_points(self, uv: np.ndarray, iterations: int = 20, tol: float = 1e-14) -> np.ndarray:
        """(..., 2) distorted pixels -> (..., 2) undistorted normalised coordinates (x/z, y/z).

        Inverts the distortion by Newton's method on the analytic Jacobian (a few fixed-point steps
        first, as OpenCV does), vectorised over points; converges to ~1e-15 for lens distortions
        of ordinary cameras inside the image.
        """
        return undistort_normalized(self.pixels_to_normalized(uv), self.dist, iterations, tol)

    def in_image(self, uv: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(..., 2) -> (...) bool: inside the image (with ``margin`` px inside each border)."""
        w, h = self.image_size
        u, v = uv[..., 0], uv[..., 1]
        with np.errstate(invalid="ignore"):
            return (u >= -0.5 + margin) & (u <= w - 0.5 - margin) & (v >= -0.5 + margin) & (v <= h - 0.5 - margin)


# -------------------------------------------------------------------- distortion


def _coeffs(dist: np.ndarray) -> np.ndarray:
    d = np.asarray(dist, dtype=np.float64).ravel()
    return np.pad(d, (0, 8 - d.size))


def distort_normalized(xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """OpenCV radial-tangential (+ rational) distortion of normalised coordinates (..., 2)."""
    k1, k2, p1, p2, k3, k4, k5, k6 = _coeffs(dist)
    xy = np.asarray(xy, dtype=np.float64)
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([xd, yd], axis=-1)


def distortion_jacobian(xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """(..., 2) -> (..., 2, 2): d(x_d, y_d) / d(x, y)."""
    k1, k2, p1, p2, k3, k4, k5, k6 = _coeffs(dist)
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
    dnum = k1 + r2 * (2 * k2 + 3 * k3 * r2)       # d num / d r2
    dden = k4 + r2 * (2 * k5 + 3 * k6 * r2)
    radial = num / den
    drad = (dnum * den - num * dden) / (den * den)  # d radial / d r2
    # d r2/dx = 2x, d r2/dy = 2y
    j00 = radial + x * drad * 2 * x + 2 * p1 * y + p2 * 6 * x
    j01 = x * drad * 2 * y + 2 * p1 * x + p2 * 2 * y
    j10 = y * drad * 2 * x + p1 * 2 * x + 2 * p2 * y
    j11 = radial + y * drad * 2 * y + p1 * 6 * y + 2 * p2 * x
    return np.stack([np.stack([j00, j01], -1), np.stack([j10, j11], -1)], -2)


def undistort_normalized(xy_d: np.ndarray, dist: np.ndarray, iterations: int = 20, tol: float = 1e-14) -> np.ndarray:
    """Invert `distort_normalized`: distorted normalised (..., 2) -> undistorted (..., 2)."""
    d = _coeffs(dist)
    xy_d = np.asarray(xy_d, dtype=np.float64)
    if not np.any(d):
        return xy_d.copy()
    k1, k2, p1, p2, k3, k4, k5, k6 = d
    xy = xy_d.copy()
    # fixed-point start (OpenCV's scheme): x = (x_d - tangential(x)) / radial(x)
    for _ in range(3):
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        xy = np.stack([(xy_d[..., 0] - dx) / radial, (xy_d[..., 1] - dy) / radial], -1)
    for _ in range(iterations):
        res = distort_normalized(xy, d) - xy_d
        J = distortion_jacobian(xy, d)
        det = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            sx = (J[..., 1, 1] * res[..., 0] - J[..., 0, 1] * res[..., 1]) / det
            sy = (-J[..., 1, 0] * res[..., 0] + J[..., 0, 0] * res[..., 1]) / det
        step = np.stack([sx, sy], -1)
        xy = xy - step
        finite = np.isfinite(step)
        if not np.any(finite) or np.max(np.abs(step[finite])) < tol:
            break
    return xy


# -------------------------------------------------------------------- calibrations and rigs


def cameras_from_calibration(calibration: dict | None, source: Any = None) -> list[Camera]:
    """A calibration dict ``{"cameras": [...]}`` -> list of Camera (InputError if malformed)."""
    if not isinstance(calibration, dict) or not isinstance(calibration.get("cameras"), list) or not calibration["cameras"]:
        raise InputError(source, "calibration.cameras", "must be a non-empty list of cameras")
    cams = [Camera.from_dict(c, source, i) for i, c in enumerate(calibration["cameras"])]
    ids = [c.id for c in cams]
    if len(set(ids)) != len(ids):
        raise InputError(source, "calibration.cameras", f"camera ids must be unique, got {ids}")
    return cams


def calibration_from_cameras(cameras: Sequence[Camera]) -> dict:
    return {"cameras": [c.to_dict() for c in cameras]}


def look_at(eye: Sequence[float], target: Sequence[float], up: Sequence[float] = (0.0, 0.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """World -> camera extrinsics (R, t) of a camera at ``eye`` looking at ``target``.

    OpenCV camera axes: z along the view direction, x to the image right, y down the image, with
    world ``up`` appearing up in the image. Falls back to another up vector when looking along it.
    """
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    n = np.linalg.norm(z)
    if n < 1e-12:
        raise ValueError("look_at: eye and target coincide")
    z = z / n
    up = np.asarray(up, dtype=np.float64)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:  # looking straight along up: pick world y (or x) as "up"
        alt = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
        x = np.cross(z, alt)
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ eye


def make_rig(
    n: int = 4,
    distance: float = 0.8,
    image_size: tuple[int, int] = (1280, 720),
    target: Sequence[float] = (0.0, 0.0, 0.1),
    elevation_deg: float = 35.0,
    azimuth0_deg: float = 45.0,
    hfov_deg: float = 60.0,
    dist: Sequence[float] | None = (-0.08, 0.02, 0.0005, -0.0003, 0.0),
    vary: bool = True,
    prefix: str = "cam",
) -> dict:
    """A calibration dict of ``n`` cameras on a ring around ``target``, ``distance`` m away, each
    looking at it from ``elevation_deg`` above the horizontal, evenly spaced in azimuth from
    ``azimuth0_deg``. Focal length from the horizontal field of view ``hfov_deg``; principal
    point at the image centre; OpenCV distortion ``dist`` (None = no distortion). With ``vary``
    the cameras differ deterministically (focal +-1.5 %, principal point a few px, distortion
    scaled, elevation alternating +-5 deg) as a real rig would; no randomness.
    """
    w, h = int(image_size[0]), int(image_size[1])
    f0 = 0.5 * w / np.tan(np.radians(hfov_deg) / 2)
    target = np.asarray(target, dtype=np.float64)
    cams = []
    for i in range(n):
        s = np.sin(1.7 * i + 0.3) if vary else 0.0   # deterministic per-camera variation in [-1, 1]
        c = np.cos(2.3 * i + 0.1) if vary else 0.0
        az = np.radians(azimuth0_deg + 360.0 * i / n)
        el = np.radians(elevation_deg + (5.0 * (-1) ** i if vary else 0.0))
        eye = target + distance * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        R, t = look_at(eye, target)
        f = f0 * (1 + 0.015 * s)
        K = [[f, 0.0, (w - 1) / 2 + 4.0 * c], [0.0, f * (1 + 0.002 * c), (h - 1) / 2 - 3.0 * s], [0.0, 0.0, 1.0]]
        d = [0.0] * 5 if dist is None else [float(x) * (1 + 0.2 * s) for x in dist]
        cams.append({"id": f"{prefix}{i}", "K": K, "dist": d, "R": R.tolist(), "t": t.tolist(), "image_size": [w, h]})
    return {"cameras": cams}
