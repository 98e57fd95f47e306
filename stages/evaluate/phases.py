"""The demo's phases and the keypoint error per phase, in numpy (no JAX: `regrind-evaluate`'s
report and the benchmarks that read a saved rollouts file share them)."""

from __future__ import annotations

import numpy as np


def phase_frames(num_frames: int, pickup_index: int, use_index: int | None) -> dict[str, tuple[int, int]]:
    """The demo's phases as reference frame ranges [start, stop): the approach up to the pickup,
    the carry from the pickup to the use (where the reference has one), and the use to the end."""
    use = num_frames if use_index is None else min(max(int(use_index), int(pickup_index)), num_frames)
    return {"before_pickup": (0, int(pickup_index)), "pickup_to_use": (int(pickup_index), use),
            "use": (use, num_frames)}


def error_summary(err: np.ndarray) -> dict:
    """The finite values of ``err`` [m]: their count and their mean, median and p95 (None if none)."""
    v = err[np.isfinite(err)]
    if v.size == 0:
        return {"steps": 0, "mean_m": None, "median_m": None, "p95_m": None}
    return {"steps": int(v.size), "mean_m": float(v.mean()), "median_m": float(np.median(v)),
            "p95_m": float(np.percentile(v, 95))}


def keypoint_error_by_phase(keypoint_error: np.ndarray, ref_index: np.ndarray,
                            phases: dict[str, tuple[int, int]]) -> dict[str, dict]:
    """Per phase, `error_summary` of the steps that tracked a reference frame in its range
    (``ref_index`` -1 after an episode ended is in none), with the range itself."""
    return {k: {"frames": [int(a), int(b)], **error_summary(keypoint_error[(ref_index >= a) & (ref_index < b)])}
            for k, (a, b) in phases.items()}
