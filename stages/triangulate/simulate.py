"""Synthetic multi-view detections for testing and benchmarking triangulation.

A small kinematic hand (21 OpenPose keypoints, adult proportions) moving and flexing its fingers
in front of a camera rig, projected with `stages.common.cameras` and corrupted like a 2D
detector's output: Gaussian pixel noise, dropped detections, outliers anywhere in the image and
low-confidence detections with extra noise. Deterministic for a given numpy Generator.
"""

from __future__ import annotations

import numpy as np

from stages.common.cameras import cameras_from_calibration
from stages.common.geometry import axis_angle_to_quat, quat_to_mat

# per finger: base joint in the hand frame (x towards the middle finger, y towards the thumb, z the
# palmar normal; thumb CMC, finger MCPs), initial bone direction, flexion axis, bone lengths [m]
_FINGERS = (
    ("thumb", (0.025, 0.022, -0.010), (0.60, 0.78, -0.15), (0.0, 0.3, 1.0), (0.040, 0.032, 0.028)),
    ("index", (0.090, 0.025, 0.0), (1.0, 0.12, 0.0), (0.0, -1.0, 0.0), (0.045, 0.026, 0.022)),
    ("middle", (0.092, 0.003, 0.0), (1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.050, 0.030, 0.024)),
    ("ring", (0.085, -0.017, 0.0), (1.0, -0.10, 0.0), (0.0, -1.0, 0.0), (0.046, 0.028, 0.023)),
    ("little", (0.075, -0.035, 0.0), (1.0, -0.22, 0.0), (0.0, -1.0, 0.0), (0.036, 0.022, 0.020)),
)


def _rot(aa: np.ndarray) -> np.ndarray:
    return quat_to_mat(axis_angle_to_quat(np.asarray(aa, dtype=np.float64)))


def toy_hand_trajectory(num_frames: int = 100, rate_hz: float = 30.0, center=(0.0, 0.0, 0.12),
                        phase: float = 0.0) -> np.ndarray:
    """(T, 21, 3) world keypoints [m], OpenPose order, of a hand that translates (~10 cm), rotates
    and opens/closes its fingers smoothly (rigid bones: constant bone lengths)."""
    out = np.zeros((num_frames, 21, 3))
    for i in range(num_frames):
        s = i / rate_hz + phase
        kp = [np.zeros(3)]
        for f, (_, base, direction, axis, lengths) in enumerate(_FINGERS):
            flex = 0.5 + 0.45 * np.sin(2 * np.pi * 0.4 * s + 0.3 * f)        # per-joint flexion [rad]
            bend = _rot(np.asarray(axis) / np.linalg.norm(axis) * (0.5 * flex if f == 0 else flex))
            p = np.asarray(base, dtype=np.float64)
            d = np.asarray(direction) / np.linalg.norm(direction)
            kp.append(p)
            for k, L in enumerate(lengths):
                if k > 0 or f > 0:
                    d = bend @ d
                p = p + L * d
                kp.append(p)
        rot = _rot([0.3 * np.sin(0.7 * s), 0.4 * np.sin(0.5 * s + 1.0), 1.0 * np.sin(0.3 * s)])
        pos = np.asarray(center) + [0.08 * np.sin(0.9 * s), 0.06 * np.sin(0.6 * s + 0.4), 0.04 * np.sin(1.1 * s)]
        out[i] = (np.array(kp) - [0.05, 0.0, 0.0]) @ rot.T + pos
    return out


def simulate_detections(
    points: np.ndarray,
    calibration: dict,
    rng: np.random.Generator,
    sigma_px: float = 2.0,
    outlier_frac: float = 0.10,
    drop_frac: float = 0.05,
    low_conf_frac: float = 0.10,
) -> np.ndarray:
    """World keypoints (T, K, 3) -> detections uvc (T, C, K, 3) of every camera of ``calibration``.

    Inliers: projection + N(0, sigma_px^2) per axis, confidence U(0.6, 1). ``low_conf_frac`` of them
    get confidence U(0.1, 0.4) and 2x the noise. ``outlier_frac`` of the detections are replaced by a
    point uniform in the image with confidence U(0.3, 0.9); ``drop_frac`` (and any point outside
    the image or behind the camera) are NaN.
    """
    cams = cameras_from_calibration(calibration)
    T, K, _ = points.shape
    C = len(cams)
    uvc = np.full((T, C, K, 3), np.nan)
    for c, cam in enumerate(cams):
        uv = cam.project(points)
        low = rng.random((T, K)) < low_conf_frac
        noise = rng.normal(0.0, sigma_px, (T, K, 2)) * np.where(low, 2.0, 1.0)[..., None]
        conf = np.where(low, rng.uniform(0.1, 0.4, (T, K)), rng.uniform(0.6, 1.0, (T, K)))
        obs = uv + noise
        out = rng.random((T, K)) < outlier_frac
        w, h = cam.image_size
        rand_uv = rng.uniform([0, 0], [w - 1, h - 1], (T, K, 2))
        obs = np.where(out[..., None], rand_uv, obs)
        conf = np.where(out, rng.uniform(0.3, 0.9, (T, K)), conf)
        drop = (rng.random((T, K)) < drop_frac) | ~cam.in_image(uv)
        uvc[:, c, :, :2] = obs
        uvc[:, c, :, 2] = conf
        uvc[:, c][drop] = np.nan
    return uvc
