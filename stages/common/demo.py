"""The demo artifact (schema `demo`): one human demonstration on one time base."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .artifacts import read_mcap, write_mcap
from .errors import InputError
from .geometry import normalize, quat_canonical, slerp_quats

KIND = "demo"


@dataclass
class Demo:
    """Arrays share one time base ``t`` [s] (T,). Quaternions wxyz. NaN = not observed."""

    t: np.ndarray                                # (T,) s
    object_pos: np.ndarray                       # (T, 3) m
    object_quat: np.ndarray                      # (T, 4) wxyz
    rate_hz: float
    source: str
    hand_keypoints: np.ndarray | None = None     # (T, 21, 3) m, OpenPose order
    object_joint: np.ndarray | None = None       # (T,) rad
    hand_confidence: np.ndarray | None = None    # (T, 21) in [0, 1]
    hand_flags: np.ndarray | None = None         # (T, 21) 0 observed, 1 filled, 2 missing
    detections_uvc: np.ndarray | None = None     # (T, C, 21, 3) u, v [px], confidence
    calibration: dict | None = None              # {"cameras": [...]} (schema demo, meta.calibration)
    task: str | None = None
    handedness: str = "right"
    object_scale: float = 1.0
    extra_meta: dict[str, Any] = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return len(self.t)

    def meta(self) -> dict:
        m = {"rate_hz": float(self.rate_hz), "source": self.source, "task": self.task,
             "handedness": self.handedness, "object_scale": float(self.object_scale)}
        if self.calibration is not None:
            m["calibration"] = self.calibration
        m.update(self.extra_meta)
        return m

    def channels(self) -> dict[str, dict[str, np.ndarray]]:
        ch: dict[str, dict[str, np.ndarray]] = {
            "/object/pose": {"t": self.t, "position": self.object_pos, "quaternion": self.object_quat},
        }
        if self.hand_keypoints is not None:
            hk: dict[str, np.ndarray] = {"t": self.t, "keypoints": self.hand_keypoints}
            if self.hand_confidence is not None:
                hk["confidence"] = self.hand_confidence
            if self.hand_flags is not None:
                hk["flags"] = self.hand_flags.astype(np.int64)
            ch["/hand/keypoints"] = hk
        if self.object_joint is not None:
            ch["/object/joint"] = {"t": self.t, "angle": self.object_joint}
        if self.detections_uvc is not None:
            ch["/views/detections"] = {"t": self.t, "uvc": self.detections_uvc}
        return ch


_META_KEYS = {"rate_hz", "source", "task", "handedness", "object_scale", "calibration"}


def write_demo(path: str | Path, demo: Demo, prov: dict, force: bool = False) -> Path:
    return write_mcap(path, KIND, demo.channels(), prov, demo.meta(), force=force)


def read_demo(path: str | Path) -> Demo:
    art = read_mcap(path, KIND)
    ch, meta = art.data, art.meta
    t = ch["/object/pose"]["t"]
    for topic, fields in ch.items():
        if len(fields["t"]) != len(t) or not np.allclose(fields["t"], t, atol=1e-9):
            raise InputError(path, f"{topic}.t", "does not share the time base of /object/pose")
    hk = ch.get("/hand/keypoints", {})
    flags = hk.get("flags")
    return Demo(
        t=t,
        object_pos=ch["/object/pose"]["position"],
        object_quat=ch["/object/pose"]["quaternion"],
        rate_hz=float(meta["rate_hz"]),
        source=meta["source"],
        hand_keypoints=hk.get("keypoints"),
        hand_confidence=hk.get("confidence"),
        hand_flags=None if flags is None else flags.astype(np.int8),
        object_joint=ch.get("/object/joint", {}).get("angle"),
        detections_uvc=ch.get("/views/detections", {}).get("uvc"),
        calibration=meta.get("calibration"),
        task=meta.get("task"),
        handedness=meta.get("handedness", "right"),
        object_scale=float(meta.get("object_scale", 1.0)),
        extra_meta={k: v for k, v in meta.items() if k not in _META_KEYS},
    )


def resample(demo: Demo, rate_hz: float) -> Demo:
    """Resample every channel onto a uniform grid at ``rate_hz`` spanning the demo: linear for
    positions and angles, slerp for rotations. Raw 2D detections are dropped (they belong to
    the camera frames)."""
    if rate_hz <= 0:
        raise InputError(None, "rate_hz", f"must be positive, got {rate_hz}")
    t0, t1 = float(demo.t[0]), float(demo.t[-1])
    n = int(np.floor((t1 - t0) * rate_hz + 1e-9)) + 1
    nt = t0 + np.arange(n) / rate_hz

    def lin(x: np.ndarray | None) -> np.ndarray | None:
        if x is None:
            return None
        flat = x.reshape(len(demo.t), -1)
        out = np.stack([np.interp(nt, demo.t, flat[:, j]) for j in range(flat.shape[1])], axis=-1)
        return out.reshape((n,) + x.shape[1:])

    quat = slerp_quats(demo.t, quat_canonical(normalize(demo.object_quat)), nt)
    flags = None
    if demo.hand_flags is not None:
        idx = np.searchsorted(demo.t, nt, side="left").clip(0, len(demo.t) - 1)
        flags = demo.hand_flags[idx]
    return replace(
        demo,
        t=nt,
        object_pos=lin(demo.object_pos),
        object_quat=quat,
        object_joint=lin(demo.object_joint),
        hand_keypoints=lin(demo.hand_keypoints),
        hand_confidence=lin(demo.hand_confidence),
        hand_flags=flags,
        detections_uvc=None,
        rate_hz=float(rate_hz),
    )
