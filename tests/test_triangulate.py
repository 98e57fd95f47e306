"""Triangulation against synthetic ground truth: a moving 21-point hand seen by a 4-camera rig."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from stages.common.artifacts import provenance, read_json
from stages.common.cameras import cameras_from_calibration, make_rig
from stages.common.demo import Demo, read_demo, write_demo
from stages.common.keypoints import bone_lengths
from stages.triangulate.cli import main
from stages.triangulate.core import (
    FILLED,
    MISSING,
    OBSERVED,
    TriangulationConfig,
    dlt,
    fill_gaps,
    smooth_oneeuro,
    smooth_savgol,
    triangulate,
)
from stages.triangulate.simulate import simulate_detections, toy_hand_trajectory

T = 100


@pytest.fixture(scope="module")
def rig():
    cal = make_rig(n=4, distance=0.8, image_size=(1280, 720))
    return cal, cameras_from_calibration(cal)


@pytest.fixture(scope="module")
def truth():
    return toy_hand_trajectory(T)


def _errors_mm(res, gt):
    return np.linalg.norm(res.keypoints - gt, axis=-1) * 1e3


@pytest.mark.parametrize("seed", [0, 1])
def test_accuracy_noisy_capture_with_outliers(rig, truth, seed):
    """Issue 2 target: 4 cameras 1280x720 ~0.8 m away, sigma 2 px, 10 % outliers, 5 % dropped,
    some low confidences -> median <= 3 mm, p95 <= 8 mm."""
    cal, cams = rig
    uvc = simulate_detections(truth, cal, np.random.default_rng(seed), sigma_px=2.0, outlier_frac=0.10,
                              drop_frac=0.05, low_conf_frac=0.10)
    # the corruption is as specified
    assert 0.04 < np.isnan(uvc[..., 0]).mean() < 0.07
    res = triangulate(uvc, cams, TriangulationConfig(seed=0))
    e = _errors_mm(res, truth)
    assert np.isfinite(e).mean() > 0.99            # nothing hidden by dropping points
    assert np.nanmedian(e) <= 3.0
    assert np.nanpercentile(e, 95) <= 8.0
    # no gross error survives (an outlier that lands within a few px of the truth is an inlier
    # for every method; the temporal check removes the consistent-pair failures)
    assert np.nanmax(e) < 50.0 and np.mean(e > 15.0) < 2e-3
    rep = res.report
    # rejected ~ the injected 10 % outliers (a few outliers land near the truth and are kept)
    assert 0.07 < rep["summary"]["outlier_fraction"] < 0.12
    for c in rep["cameras"]:
        assert 1.0 < c["reprojection_px"]["median"] < 3.0     # ~ sigma * sqrt(2 ln 2) = 2.35 px, less the fit
        assert c["reprojection_px"]["p95"] < 8.0
        assert 0.85 < c["inlier_fraction"] < 0.95
    # rigid bones: their length varies only by the noise
    assert rep["summary"]["bone_cv_max"] < 0.12
    true_len = bone_lengths(truth).mean(0)
    est_len = np.array([b["mean_m"] for b in rep["bones"]])
    np.testing.assert_allclose(est_len, true_len, atol=2e-3)
    assert np.all((res.confidence >= 0) & (res.confidence <= 1))
    assert len(rep["keypoints"]) == 21 and all(0 < k["confidence_mean"] < 1 for k in rep["keypoints"])


def test_noiseless_is_exact(rig, truth):
    cal, cams = rig
    uvc = simulate_detections(truth, cal, np.random.default_rng(0), sigma_px=0.0, outlier_frac=0.0,
                              drop_frac=0.0, low_conf_frac=0.0)
    res = triangulate(uvc, cams)
    assert np.all(res.flags == OBSERVED)
    assert np.max(_errors_mm(res, truth)) < 1e-3     # < 1e-6 m
    assert res.report["summary"]["reprojection_px"]["p95"] < 1e-6


def test_dlt_two_views_analytic():
    # cameras at (1, 0, 0) looking along -x and at (0, 1, 0) looking along -y; point X:
    # view 1 sees (y, -z) / (1 - x) ... derived by hand from x_cam = R x_world + t
    R1 = np.array([[0, 1.0, 0], [0, 0, -1.0], [-1.0, 0, 0]])
    t1 = np.array([0, 0, 1.0])
    R2 = np.array([[-1.0, 0, 0], [0, 0, -1.0], [0, -1.0, 0]])
    t2 = np.array([0, 0, 1.0])
    X = np.array([0.1, -0.2, 0.05])
    xy = np.array([[[X[1] / (1 - X[0]), -X[2] / (1 - X[0])], [-X[0] / (1 - X[1]), -X[2] / (1 - X[1])]]])
    Rts = np.stack([np.hstack([R1, t1[:, None]]), np.hstack([R2, t2[:, None]])])
    np.testing.assert_allclose(dlt(xy, np.ones((1, 2)), Rts)[0], X, atol=1e-12)
    assert np.all(np.isnan(dlt(xy, np.array([[1.0, 0.0]]), Rts)))   # one view: undetermined


def test_ransac_rejects_a_confident_outlier(rig, truth):
    cal, cams = rig
    uvc = simulate_detections(truth[:5], cal, np.random.default_rng(3), sigma_px=0.5, outlier_frac=0.0,
                              drop_frac=0.0, low_conf_frac=0.0)
    uvc[:, 2, :, :2] += [150.0, -90.0]   # camera 2 is wrong everywhere, with full confidence
    uvc[:, 2, :, 2] = 1.0
    res = triangulate(uvc, cams, TriangulationConfig(temporal_check=False))
    assert not res.inliers[:, 2].any() and res.inliers[:, [0, 1, 3]].all()
    assert np.max(_errors_mm(res, truth[:5])) < 2.0
    assert res.report["cameras"][2]["inlier_fraction"] == 0.0


def test_gap_filling_and_flags(rig, truth):
    cal, cams = rig
    uvc = simulate_detections(truth, cal, np.random.default_rng(4), sigma_px=0.5, outlier_frac=0.0,
                              drop_frac=0.0, low_conf_frac=0.0)
    k = 8  # index tip
    uvc[10:13, 1:, k] = np.nan      # 3 frames seen by one view only: short gap
    uvc[30:46, :, k] = np.nan       # 16 frames unseen: long gap
    uvc[0:2, :, 4] = np.nan         # thumb tip unseen at the start: held from frame 2
    uvc[-9:, :, 12] = np.nan        # middle tip unseen for the last 9 frames: too long to hold
    res = triangulate(uvc, cams, TriangulationConfig(max_gap=5))
    f = res.flags
    assert np.all(f[10:13, k] == FILLED) and np.all(np.isfinite(res.keypoints[10:13, k]))
    assert np.all(f[30:46, k] == MISSING) and np.all(np.isnan(res.keypoints[30:46, k]))
    assert np.all(f[0:2, 4] == FILLED)
    np.testing.assert_allclose(res.keypoints[0:2, 4], res.keypoints[[2, 2], 4])
    assert 0 < res.confidence[0, 4] <= 0.5 * res.confidence[2, 4] + 1e-12
    assert np.all(f[-9:, 12] == MISSING) and np.all(np.isnan(res.keypoints[-9:, 12]))
    assert np.sum(f != OBSERVED) == 3 + 16 + 2 + 9
    # linear interpolation of a smooth trajectory over 3 frames: within a few mm of the truth
    assert np.max(_errors_mm(res, truth)[10:13, k]) < 5.0
    assert np.all(res.confidence[30:46, k] == 0)
    assert np.all((res.confidence[10:13, k] > 0) & (res.confidence[10:13, k] <= 0.5 * res.confidence[9, k] + 1e-12))
    kp = res.report["keypoints"][k]
    assert kp["filled_fraction"] == pytest.approx(0.03) and kp["missing_fraction"] == pytest.approx(0.16)


def test_fill_gaps_exact_linear():
    x = np.arange(20, dtype=float)[:, None, None] * np.array([1.0, 2.0, -1.0])
    obs = np.ones((20, 1), bool)
    obs[5:9] = False    # 4 <= max_gap
    obs[12:19] = False  # 7 > max_gap
    out, flags = fill_gaps(np.where(obs[..., None], x, 123.0), obs, max_gap=4)
    np.testing.assert_allclose(out[:12], x[:12], atol=1e-12)
    assert np.all(flags[5:9] == FILLED) and np.all(flags[12:19] == MISSING) and flags[19, 0] == OBSERVED
    assert np.all(np.isnan(out[12:19]))


def test_smoothing():
    t = np.linspace(0, 1, 40)
    quad = 0.1 * np.stack([t**2, 1 - t, 0.5 * t**2 - t], -1)[:, None]   # (T, 1, 3) m, hand-like speeds
    np.testing.assert_allclose(smooth_savgol(quad, 7), quad, atol=1e-12)   # order 2 keeps quadratics
    const = np.ones((30, 2, 3))
    np.testing.assert_allclose(smooth_oneeuro(const, 30.0), const)
    noisy = quad + np.random.default_rng(0).normal(0, 0.002, quad.shape)
    for sm in (smooth_savgol(noisy, 9), smooth_oneeuro(noisy, 30.0)):
        assert np.sqrt(np.mean((sm - quad) ** 2)) < np.sqrt(np.mean((noisy - quad) ** 2))


def test_smoothing_option_on_capture(rig, truth):
    cal, cams = rig
    uvc = simulate_detections(truth, cal, np.random.default_rng(5))
    raw = triangulate(uvc, cams)
    sm = triangulate(uvc, cams, TriangulationConfig(smooth="savgol", smooth_window=5))
    assert np.nanmedian(_errors_mm(sm, truth)) < np.nanmedian(_errors_mm(raw, truth))


def test_deterministic_with_seed():
    # 8 cameras: 28 view pairs, more than max_hypotheses, so the seed picks the hypotheses
    cal = make_rig(n=8, distance=0.8)
    cams = cameras_from_calibration(cal)
    gt = toy_hand_trajectory(20)
    uvc = simulate_detections(gt, cal, np.random.default_rng(6), outlier_frac=0.2)
    cfg = TriangulationConfig(max_hypotheses=6, seed=7)
    a, b = triangulate(uvc, cams, cfg), triangulate(uvc, cams, cfg)
    np.testing.assert_array_equal(a.keypoints, b.keypoints)
    np.testing.assert_array_equal(a.confidence, b.confidence)
    assert json.dumps(a.report, sort_keys=True) == json.dumps(b.report, sort_keys=True)
    assert np.nanmedian(_errors_mm(a, gt)) < 3.0


# ------------------------------------------------------------------------------------------ CLI


def _demo(cal, uvc, with_det=True, with_cal=True):
    n = uvc.shape[0]
    return Demo(t=np.arange(n) / 30.0, object_pos=np.tile([0.1, 0.0, 0.02], (n, 1)),
                object_quat=np.tile([1.0, 0, 0, 0], (n, 1)), object_joint=np.linspace(0, 0.5, n),
                rate_hz=30.0, source="capture", task="scissors",
                detections_uvc=uvc if with_det else None, calibration=cal if with_cal else None)


def test_cli_end_to_end(tmp_path, rig, truth):
    cal, _ = rig
    uvc = simulate_detections(truth[:40], cal, np.random.default_rng(8))
    src = tmp_path / "demo.mcap"
    write_demo(src, _demo(cal, uvc), provenance("test"))
    out = tmp_path / "demo3d.mcap"
    runner = CliRunner()
    r = runner.invoke(main, [str(src), "--out", str(out), "--seed", "0", "--force", "--max-gap", "5"])
    assert r.exit_code == 0, r.output
    d = read_demo(out)
    assert d.source == "triangulate" and d.hand_keypoints.shape == (40, 21, 3)
    e = np.linalg.norm(d.hand_keypoints - truth[:40], axis=-1)
    assert np.nanmedian(e) < 3e-3
    assert d.hand_flags.shape == (40, 21) and d.hand_confidence.shape == (40, 21)
    np.testing.assert_array_equal(d.detections_uvc, uvc)
    assert d.calibration == cal
    np.testing.assert_allclose(d.object_joint, np.linspace(0, 0.5, 40))
    assert "triangulation" in d.extra_meta
    rep = read_json(tmp_path / "demo3d_report.json", "triangulation")
    assert rep.data["summary"] == d.extra_meta["triangulation"]["summary"]
    assert (tmp_path / "demo3d_report.png").stat().st_size > 1000
    # same inputs + seed: byte-identical outputs
    first = out.read_bytes(), (tmp_path / "demo3d_report.json").read_bytes()
    r = runner.invoke(main, [str(src), "--out", str(out), "--seed", "0", "--force"])
    assert r.exit_code == 0
    assert (out.read_bytes(), (tmp_path / "demo3d_report.json").read_bytes()) == first
    # no --force: refuses
    r = runner.invoke(main, [str(src), "--out", str(out)])
    assert r.exit_code == 2 and "exists" in r.output


@pytest.mark.parametrize("case,match", [
    ("no_detections", "/views/detections"),
    ("no_calibration", "meta.calibration"),
    ("camera_count", "holds 4 cameras but meta.calibration has 3"),
])
def test_cli_bad_input_one_line_nothing_written(tmp_path, rig, truth, case, match):
    cal, _ = rig
    uvc = simulate_detections(truth[:5], cal, np.random.default_rng(9))
    demo = _demo(cal, uvc, with_det=case != "no_detections", with_cal=case != "no_calibration")
    if case == "camera_count":
        demo.calibration = {"cameras": cal["cameras"][:3]}
    src = tmp_path / "demo.mcap"
    write_demo(src, demo, provenance("test"))
    out = tmp_path / "demo3d.mcap"
    r = CliRunner().invoke(main, [str(src), "--out", str(out), "--force"])
    assert r.exit_code == 2
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and match in lines[0], r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo.mcap"]


def test_on_a_synth_capture(tmp_path):
    """The whole front end: regrind-synth capture -> regrind-ingest -> triangulation, against the
    capture's ground truth (the issue's target, on the project's own synthetic hand)."""
    synth = pytest.importorskip("stages.synth.cli")
    ingest = pytest.importorskip("stages.ingest.cli")
    cap, demo = tmp_path / "capture", tmp_path / "demo.mcap"
    runner = CliRunner()
    r = runner.invoke(synth.main, ["--task", "scissors", "--seed", "3", "--out", str(cap), "--duration", "3",
                                   "--no-preview", "--quiet"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(ingest.main, ["capture", str(cap), "--out", str(demo)])
    assert r.exit_code == 0, r.output
    out = tmp_path / "demo3d.mcap"
    r = runner.invoke(main, [str(demo), "--out", str(out), "--no-plot"])
    assert r.exit_code == 0, r.output
    gt = read_demo(cap / "ground_truth.mcap")
    d = read_demo(out)
    assert np.allclose(gt.t, d.t, atol=1e-5)
    e = np.linalg.norm(d.hand_keypoints - gt.hand_keypoints, axis=-1) * 1e3
    assert np.isfinite(e).mean() > 0.98
    assert np.nanmedian(e) <= 3.0 and np.nanpercentile(e, 95) <= 8.0


def test_cli_output_suffixes_checked_before_reading(tmp_path):
    """--out must be .mcap and --report .json; refused in one line before the demo is even read."""
    src = tmp_path / "missing.mcap"
    for args, match in ((["--out", str(tmp_path / "x.npz")], "output must end in .mcap"),
                        (["--out", str(tmp_path / "x.mcap"), "--report", str(tmp_path / "r.txt")], "output must end in .json")):
        r = CliRunner().invoke(main, [str(src)] + args)
        lines = [ln for ln in r.output.splitlines() if ln.strip()]
        assert r.exit_code == 2 and len(lines) == 1 and match in lines[0], r.output
    assert list(tmp_path.iterdir()) == []
    for opt, v in (("--oneeuro-min-cutoff", "-1"), ("--oneeuro-beta", "-0.5")):
        r = CliRunner().invoke(main, [str(src), "--out", str(tmp_path / "x.mcap"), "--smooth", "oneeuro", opt, v])
        assert r.exit_code == 2 and opt in r.output, r.output
    assert list(tmp_path.iterdir()) == []
