"""Resampling a freshly ingested demo to a requested rate (linear + slerp, `stages.common.demo.resample`)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..common.demo import Demo, resample
from ..common.errors import InputError

MAX_RATE_HZ = 2000.0


def retime(demo: Demo, rate_hz: float | None, drop_detections: bool = False, source: object = None) -> Demo:
    """``demo`` at ``rate_hz`` (None: unchanged). Raw 2D detections belong to the camera frames, so a
    demo that carries them is resampled only once it has hand keypoints (triangulated) and only
    with ``drop_detections`` (the 2D detections and their calibration are left out). ``source``: the
    input file that errors name."""
    if drop_detections:
        if demo.hand_keypoints is None:
            raise InputError(source, "--drop-detections", "the demo has no hand keypoints, only 2D detections: "
                                                        "triangulate it first (regrind-triangulate)")
        demo = replace(demo, detections_uvc=None, calibration=None)
    if rate_hz is None:
        return demo
    if not np.isfinite(rate_hz) or rate_hz <= 0:
        raise InputError(None, "--rate", f"must be a positive rate in Hz, got {rate_hz!r}")
    if abs(rate_hz - demo.rate_hz) < 1e-9:
        return demo
    # a demo is a motion of two frames or more, and above 2 kHz (past any mocap system's rate) a
    # mistyped rate would allocate gigabytes before anything else failed
    if not 2 <= int(np.floor((demo.t[-1] - demo.t[0]) * rate_hz + 1e-9)) + 1 or rate_hz > MAX_RATE_HZ:
        raise InputError(source, "--rate", f"{rate_hz:g} Hz over the demo's {demo.t[-1] - demo.t[0]:.3f} s: "
                         f"expected at most {MAX_RATE_HZ:g} Hz and at least two frames")
    if demo.detections_uvc is not None:
        if demo.hand_keypoints is not None:  # a triangulated demo
            route = (f"resample its triangulated keypoints with regrind-ingest demo {source or 'DEMO3D.mcap'} "
                     f"--rate {rate_hz:g} --drop-detections")
        else:
            route = (f"triangulate it (regrind-triangulate), then regrind-ingest demo DEMO3D.mcap --rate {rate_hz:g} "
                     "--drop-detections")
        raise InputError(source, "--rate", f"{rate_hz:g} Hz would drop the 2D detections recorded at the camera rate "
                                         f"({demo.rate_hz:g} Hz); {route}")
    return resample(demo, rate_hz)
