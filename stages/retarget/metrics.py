"""Quality metrics of a reference (from the artifact's arrays and meta alone), for `compare`."""

from __future__ import annotations

import numpy as np

METRICS = (
    ("penetration_max_mm", "max hand-object/table penetration [mm]"),
    ("penetration_mean_mm", "mean per-frame max penetration [mm]"),
    ("laplacian_energy_mean", "mean Laplacian energy [m^2]"),
    ("joint_limit_violation_max", "max joint/wrist limit violation [rad or m]"),
    ("velocity_violation_frames", "frames over a velocity bound"),
    ("keypoint_error_mean_mm", "mean robot-human keypoint distance [mm]"),
    ("object_distance_median_mm", "median closest hand-object distance [mm]"),
    ("contact_distance_median_mm", "median robot finger-object distance in contact [mm]"),
    ("jerk_rms", "RMS joint jerk [rad/s^3]"),
    ("flagged_frames", "flagged frames"),
    ("solve_time_mean_ms", "mean solve time per frame [ms]"),
)


def reference_metrics(arrays: dict, meta: dict, tol: float = 1e-6) -> dict[str, float]:
    pen = np.asarray(arrays["max_penetration"], float)
    q = np.concatenate([np.asarray(arrays["wrist_qpos"], float), np.asarray(arrays["joint_pos"], float)], 1)
    rate = float(meta["rate_hz"])
    out = {
        "penetration_max_mm": 1e3 * float(pen.max()) if len(pen) else 0.0,
        "penetration_mean_mm": 1e3 * float(pen.mean()) if len(pen) else 0.0,
        "laplacian_energy_mean": float(np.nanmean(arrays["laplacian_energy"])),
        "keypoint_error_mean_mm": 1e3 * float(np.mean(np.linalg.norm(
            np.asarray(arrays["robot_keypoints"]) - np.asarray(arrays["human_keypoints"]), axis=-1))),
        "flagged_frames": float(np.sum(arrays["flagged"])),
        "object_distance_median_mm": (1e3 * float(np.median(arrays["object_distance"]))
                                      if "object_distance" in arrays else float("nan")),
        "solve_time_mean_ms": 1e3 * float(np.mean(arrays["solve_time"])),
        "contact_distance_median_mm": float("nan"),
    }
    if "contact_mask" in arrays and np.any(arrays["contact_mask"]):
        cd = np.asarray(arrays["contact_distance"], float)[np.asarray(arrays["contact_mask"], bool)]
        out["contact_distance_median_mm"] = 1e3 * float(np.median(cd))
    rng = meta.get("variable_range")
    if rng is not None:
        r = np.asarray(rng, float)
        viol = np.maximum(r[:, 0] - q, 0) + np.maximum(q - r[:, 1], 0)
        out["joint_limit_violation_max"] = float(viol.max()) if viol.size else 0.0
    else:
        out["joint_limit_violation_max"] = float("nan")
    vl = meta.get("velocity_limit")
    if vl is not None and len(q) > 1:
        v = np.abs(np.diff(q, axis=0)) * rate
        out["velocity_violation_frames"] = float(np.sum(np.any(v > np.asarray(vl) * (1 + 1e-6) + tol, axis=1)))
    else:
        out["velocity_violation_frames"] = float("nan")
    hand_q = np.asarray(arrays["joint_pos"], float)
    if len(hand_q) > 3:
        jerk = np.diff(hand_q, n=3, axis=0) * rate ** 3
        out["jerk_rms"] = float(np.sqrt(np.mean(jerk ** 2)))
    else:
        out["jerk_rms"] = float("nan")
    return out


def format_table(names: list[str], rows: list[dict]) -> str:
    w0 = max(len(d) for _, d in METRICS)
    cols = [max(12, len(n)) for n in names]
    lines = [" " * w0 + "  " + "  ".join(n.rjust(c) for n, c in zip(names, cols, strict=False))]
    for key, desc in METRICS:
        vals = []
        for r, c in zip(rows, cols, strict=False):
            v = r.get(key, float("nan"))
            vals.append((f"{v:.4g}" if np.isfinite(v) else "-").rjust(c))
        lines.append(desc.ljust(w0) + "  " + "  ".join(vals))
    return "\n".join(lines)
