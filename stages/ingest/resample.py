"""Resampling a freshly ingested demo to a requested rate (linear + slerp, `stages.common.demo.resample`)."""

from __future__ import annotations

import numpy as np

from ..common.demo import Demo, resample
from ..common.errors import InputError


def retime(demo: Demo, rate_hz: float | None) -> Demo:
    """``demo`` at ``rate_hz`` (None: unchanged). Raw 2D detections belong to the camera frames, so a
    demo that carries them is only resampled after triangulation."""
    if rate_hz is None:
        return demo
    if not np.isfinite(rate_hz) or rate_hz <= 0:
        raise InputError(None, "--rate", f"must be a positive rate in Hz, got {rate_hz!r}")
    if abs(rate_hz - demo.rate_hz) < 1e-9:
        return demo
    if demo.detections_uvc is not None:
        raise InputError(None, "--rate", f"{rate_hz:g} Hz would drop the 2D detections recorded at the camera rate "
                                         f"({demo.rate_hz:g} Hz); resample after regrind-triangulate")
    return resample(demo, rate_hz)
