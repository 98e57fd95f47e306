"""Demo in (2D detections + calibration) -> demo out (3D hand keypoints), with checks and a plot."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from stages.common.artifacts import atomic_path
from stages.common.cameras import cameras_from_calibration
from stages.common.demo import Demo
from stages.common.errors import InputError
from stages.common.keypoints import NUM_KEYPOINTS

from .core import TriangulationConfig, TriangulationResult, triangulate


def check_inputs(demo: Demo, source=None):
    """The cameras of a demo that can be triangulated; InputError (one line) otherwise."""
    if demo.detections_uvc is None:
        raise InputError(source, "/views/detections", "channel is missing: triangulation needs the raw multi-view "
                         "2D detections (a demo ingested from a capture folder)")
    if demo.calibration is None:
        raise InputError(source, "meta.calibration", "is missing: triangulation needs the cameras' calibration")
    cams = cameras_from_calibration(demo.calibration, source)
    uvc = np.asarray(demo.detections_uvc)
    if uvc.ndim != 4 or uvc.shape[-1] != 3 or uvc.shape[2] != NUM_KEYPOINTS:
        raise InputError(source, "/views/detections.uvc", f"has shape {uvc.shape[1:]} per frame, expected (C, {NUM_KEYPOINTS}, 3)")
    if uvc.shape[1] != len(cams):
        raise InputError(source, "/views/detections.uvc", f"holds {uvc.shape[1]} cameras but meta.calibration has "
                         f"{len(cams)} ({', '.join(c.id for c in cams)})")
    ids = (demo.extra_meta.get("capture") or {}).get("cameras")
    if ids is not None and list(ids) != [c.id for c in cams]:
        raise InputError(source, "meta.capture.cameras", f"camera ids {list(ids)} differ from the calibration's "
                         f"{[c.id for c in cams]} (detections are stored in calibration order)")
    conf = uvc[..., 2]
    if np.any(np.isfinite(conf) & ((conf < 0) | (conf > 1))):
        raise InputError(source, "/views/detections.uvc", "confidences must lie in [0, 1]")
    if len(cams) < 2:
        raise InputError(source, "meta.calibration.cameras", f"has {len(cams)} camera; triangulation needs at least 2")
    return cams


def triangulate_demo(demo: Demo, config: TriangulationConfig, source=None) -> tuple[Demo, TriangulationResult]:
    """Triangulate a demo's detections; the returned demo keeps every other channel and meta."""
    cams = check_inputs(demo, source)
    res = triangulate(demo.detections_uvc, cams, config, rate_hz=demo.rate_hz)
    out = replace(
        demo,
        hand_keypoints=res.keypoints,
        hand_confidence=res.confidence,
        hand_flags=res.flags,
        source="triangulate",
        extra_meta=dict(demo.extra_meta, triangulation=res.report),
    )
    return out, res


def plot_report(report: dict, path: str | Path, force: bool = False) -> Path:
    """Bar plots: per-camera reprojection error (median, p95) and per-keypoint confidence."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cams = report["cameras"]
    kps = report["keypoints"]
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 3.6), gridspec_kw={"width_ratios": [1, 2.6]})
    x = np.arange(len(cams))
    med = [c["reprojection_px"]["median"] or 0.0 for c in cams]
    p95 = [c["reprojection_px"]["p95"] or 0.0 for c in cams]
    a.bar(x - 0.2, med, 0.4, label="median")
    a.bar(x + 0.2, p95, 0.4, label="p95")
    a.set_xticks(x, [c["id"] for c in cams])
    a.set_ylabel("reprojection error [px]")
    a.set_title("per camera (inliers)")
    a.set_ylim(0, 1.3 * max(p95 + [1.0]))
    a.legend(fontsize=7, ncol=2, loc="upper left")
    k = np.arange(len(kps))
    b.bar(k, [q["confidence_mean"] for q in kps], color="tab:green", label="mean confidence")
    b.plot(k, [q["inlier_fraction"] or 0.0 for q in kps], "k.", label="inlier fraction")
    b.set_xticks(k, [q["name"] for q in kps], rotation=70, fontsize=7)
    b.set_ylim(0, 1.2)
    b.set_title("per keypoint")
    b.legend(fontsize=7, ncol=2, loc="upper left")
    fig.tight_layout()
    # no Software stamp: the same report gives the same bytes
    with atomic_path(path, force) as tmp:
        fig.savefig(tmp, format="png", dpi=90, metadata={"Software": None})
    plt.close(fig)
    return Path(path)
