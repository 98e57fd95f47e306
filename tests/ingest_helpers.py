"""Test-only writers of the source formats regrind-ingest reads, with analytic ground truth.

A capture folder (schema `capture`): calibration.json, detections/<cam>.jsonl, a Motive-style
mocap.csv and the manifest capture.json. The object follows an analytic trajectory in camera-clock
time, so tests can compare the ingested demo against exact values.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from stages.common.artifacts import provenance, write_json
from stages.common.cameras import make_rig
from stages.common.geometry import axis_angle_to_quat

CAMERA_RATE = 30.0
MOCAP_RATE = 120.0
CAMERA_T0 = 10.0        # camera clock at frame 0 [s]
MOCAP_OFFSET = 9.5      # camera clock = mocap clock + offset


def object_position(t):
    t = np.asarray(t, dtype=np.float64)
    return np.stack([0.10 + 0.05 * (t - CAMERA_T0), 0.02 * np.sin(2.0 * t), 0.03 + 0.01 * (t - CAMERA_T0)], -1)


def object_quaternion(t):
    """Constant-rate spin, 0.8 rad/s about a fixed tilted axis (wxyz)."""
    t = np.asarray(t, dtype=np.float64)
    axis = np.array([0.3, -0.2, 0.93])
    axis = axis / np.linalg.norm(axis)
    return axis_angle_to_quat(axis[None] * (0.8 * (t - CAMERA_T0) + 0.4)[:, None])


def object_joint(t):
    return 0.3 + 0.2 * np.sin(np.asarray(t, dtype=np.float64))


def write_motive_csv(path: Path, time_s: np.ndarray, pos_m: np.ndarray, quat_wxyz: np.ndarray,
                     joint_rad: np.ndarray | None, units: str = "Millimeters", body: str = "scissors",
                     rotation_type: str = "Quaternion", untracked: tuple[int, ...] = ()) -> Path:
    """A Motive 'Export Tracking Data' CSV: metadata row, blank row, Type/Name/ID/kind rows, Frame row."""
    scale = {"Millimeters": 1000.0, "Meters": 1.0, "Centimeters": 100.0}[units]
    rate = 1.0 / np.median(np.diff(time_s))
    meta = ["Format Version", "1.23", "Take Name", "take_001", "Capture Frame Rate", f"{rate:.6f}",
            "Export Frame Rate", f"{rate:.6f}", "Capture Start Time", "2026-12-14 01.00.00.000 AM",
            "Total Frames in Take", str(len(time_s)), "Total Exported Frames", str(len(time_s)),
            "Rotation Type", rotation_type, "Length Units", units, "Coordinate Space", "Global"]
    cols = [("Rigid Body", body, "1", "Rotation", a) for a in "XYZW"]
    cols += [("Rigid Body", body, "1", "Position", a) for a in "XYZ"]
    cols += [("Rigid Body", body, "1", "Mean Marker Error", "")]
    cols += [("Rigid Body Marker", f"{body}:Marker1", "2", "Position", a) for a in "XYZ"]
    if joint_rad is not None:
        cols += [("Joint", body, "1", "Joint Angle", "Degrees")]
    lines = [",".join(meta), ""]
    for r, label in enumerate(["Type", "Name", "ID"]):
        lines.append("," + label + "," + ",".join(c[r] for c in cols))
    lines.append(",," + ",".join(c[3] for c in cols))
    lines.append("Frame,Time (Seconds)," + ",".join(c[4] for c in cols))
    for i, t in enumerate(time_s):
        q = quat_wxyz[i]
        vals = [q[1], q[2], q[3], q[0], *(pos_m[i] * scale), 0.0002 * scale, *(pos_m[i] * scale + 1.0)]
        cells = [f"{v:.9f}" for v in vals]
        if joint_rad is not None:
            cells.append(f"{np.degrees(joint_rad[i]):.9f}")
        if i in untracked:
            cells = [""] * len(cells)
        lines.append(f"{i},{t:.9f}," + ",".join(cells))
    path.write_text("\n".join(lines) + "\n")
    return path


def write_capture(folder: Path, frames: int = 31, cameras: int = 3, units: str = "Millimeters",
                  joint: bool = True, seed: int = 0, det_ids: list[str] | None = None,
                  mocap_offset: float = MOCAP_OFFSET, task: str = "scissors") -> dict:
    """Write a small capture folder; returns the ground truth (camera times t, uvc, calibration)."""
    folder = Path(folder)
    (folder / "detections").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    calib = make_rig(n=cameras, image_size=(640, 480))
    (folder / "calibration.json").write_text(json.dumps(calib, indent=1))
    t = CAMERA_T0 + np.arange(frames) / CAMERA_RATE
    ids = [c["id"] for c in calib["cameras"]]
    det_ids = ids if det_ids is None else det_ids
    uvc = np.empty((frames, len(det_ids), 21, 3))
    uvc[..., 0] = rng.uniform(0, 640, (frames, len(det_ids), 21))
    uvc[..., 1] = rng.uniform(0, 480, (frames, len(det_ids), 21))
    uvc[..., 2] = rng.uniform(0.2, 1.0, (frames, len(det_ids), 21))
    dropped = rng.random((frames, len(det_ids))) < 0.1
    uvc[dropped] = np.nan
    for j, cid in enumerate(det_ids):
        with open(folder / "detections" / f"{cid}.jsonl", "w") as f:
            for i in range(frames):
                # cameras are hardware-synchronised, timestamps jitter by well under half a frame
                kp = None if dropped[i, j] else np.round(uvc[i, j], 6).tolist()
                if kp is not None:
                    uvc[i, j] = kp
                f.write(json.dumps({"frame": i, "timestamp": float(t[i]) + 1e-4 * j, "keypoints": kp}) + "\n")
    # mocap on its own clock, starting before and ending after the cameras
    tm = np.arange(int((t[-1] - t[0] + 1.0) * MOCAP_RATE)) / MOCAP_RATE
    tc = tm + mocap_offset
    write_motive_csv(folder / "mocap.csv", tm, object_position(tc), object_quaternion(tc),
                     object_joint(tc) if joint else None, units=units)
    data = {"calibration": "calibration.json", "detections": {c: f"detections/{c}.jsonl" for c in det_ids},
            "mocap": "mocap.csv", "mocap_rigid_body": "scissors", "mocap_time_offset_s": mocap_offset,
            "camera_rate_hz": CAMERA_RATE, "ground_truth": None}
    write_json(folder / "capture.json", "capture", data, provenance("test-capture"),
               {"task": task, "handedness": "right", "synthetic": True, "object_scale": 1.0}, force=True)
    return {"t": t, "uvc": uvc, "calibration": calib, "ids": ids}


def arctic_sequence(T: int = 31, seed: int = 0) -> tuple[dict, dict]:
    """An ARCTIC processed-sequence dict (MANO order, obj_trans in mm) and its expected demo values."""
    from stages.common.keypoints import MANO_TO_OPENPOSE

    rng = np.random.default_rng(seed)
    t = np.arange(T) / 30.0
    kp_op = 0.3 + 0.05 * rng.standard_normal((T, 21, 3))
    joints_mano = np.empty_like(kp_op)
    joints_mano[:, MANO_TO_OPENPOSE] = kp_op
    aa = np.stack([0.2 * np.ones(T), np.zeros(T), 1.2 * t], -1)
    trans_m = np.stack([0.1 + 0.2 * t, -0.05 * t, 0.8 + 0 * t], -1)
    arti = 0.1 + 0.5 * t
    seq = {
        "world_coord": {"joints.right": joints_mano.astype(np.float32), "joints.left": joints_mano + 0.2},
        "params": {"obj_arti": arti.astype(np.float32), "obj_rot": aa.astype(np.float32),
                   "obj_trans": (trans_m * 1000).astype(np.float32), "rot_r": np.zeros((T, 3))},
        "cam_coord": {"joints.right": np.zeros((T, 9, 21, 3))},
    }
    expected = {"t": t, "kp": joints_mano.astype(np.float32)[:, MANO_TO_OPENPOSE].astype(np.float64),
                "pos": (trans_m * 1000).astype(np.float32).astype(np.float64) / 1000,
                "quat": axis_angle_to_quat(aa.astype(np.float32).astype(np.float64)),
                "joint": arti.astype(np.float32).astype(np.float64)}
    return seq, expected


def save_arctic_npy(path: Path, seq: dict) -> Path:
    np.save(path, np.array(seq, dtype=object), allow_pickle=True)
    return path
