"""The shared camera model against hand-derived projections and OpenCV (test-only reference)."""

import numpy as np
import pytest

from stages.common.cameras import (
    Camera,
    calibration_from_cameras,
    cameras_from_calibration,
    distort_normalized,
    distortion_jacobian,
    look_at,
    make_rig,
)
from stages.common.errors import InputError

DIST = [-0.12, 0.05, 0.001, -0.0015, -0.01]


def _cam(dist=DIST, R=None, t=(0.0, 0.0, 0.0)):
    return Camera.from_dict({"id": "c", "K": [[1000.0, 0.5, 640.0], [0.0, 990.0, 360.0], [0, 0, 1]], "dist": list(dist),
                             "R": np.eye(3).tolist() if R is None else R, "t": list(t), "image_size": [1280, 720]})


def test_project_hand_derived_no_distortion():
    cam = _cam(dist=[0, 0, 0, 0, 0])
    uv = cam.project(np.array([0.1, -0.2, 2.0]))
    # x = 0.05, y = -0.1: u = 1000*0.05 + 0.5*(-0.1) + 640, v = 990*(-0.1) + 360
    np.testing.assert_allclose(uv, [690.0 - 0.05, 261.0], atol=1e-12)


def test_project_hand_derived_with_distortion():
    k1, k2, p1, p2, k3 = DIST
    cam = _cam()
    x, y = 0.3, -0.2
    r2 = x * x + y * y  # 0.13
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    want = [1000 * xd + 0.5 * yd + 640, 990 * yd + 360]
    np.testing.assert_allclose(cam.project(np.array([0.6, -0.4, 2.0])), want, atol=1e-10)
    # behind the camera: NaN
    assert np.all(np.isnan(cam.project(np.array([0.0, 0.0, -1.0]))))


def test_extrinsics_convention():
    # x_cam = R x_world + t: a camera at (0, -1, 0) looking at the origin along +y
    R, t = look_at([0, -1, 0], [0, 0, 0])
    np.testing.assert_allclose(R @ np.zeros(3) + t, [0, 0, 1], atol=1e-12)  # origin 1 m in front
    np.testing.assert_allclose(R @ [0, 0, 1.0] + t, [0, -1, 1], atol=1e-12)  # world up = image up (-y)
    np.testing.assert_allclose(R @ [1.0, 0, 0] + t, [1, 0, 1], atol=1e-12)  # world +x = image right
    cam = _cam(R=R.tolist(), t=t.tolist())
    np.testing.assert_allclose(cam.center, [0, -1, 0], atol=1e-12)
    # straight down still gives a valid rotation
    R2, _ = look_at([0, 0, 1], [0, 0, 0])
    np.testing.assert_allclose(R2 @ R2.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R2) == pytest.approx(1.0)


def test_undistort_round_trip():
    rng = np.random.default_rng(0)
    for cal in make_rig(n=4)["cameras"]:
        cam = Camera.from_dict(cal)
        uv = rng.uniform([0, 0], [1279, 719], size=(2000, 2))
        xy = cam.undistort_points(uv)
        # project the undistorted normalised point back: distort + K
        back = cam.normalized_to_pixels(cam.distort(xy))
        np.testing.assert_allclose(back, uv, atol=1e-9)
    # strong distortion too
    cam = _cam(dist=[-0.3, 0.1, 0.002, 0.001, -0.02])
    X = np.concatenate([rng.uniform(-0.3, 0.3, (500, 2)), np.ones((500, 1))], 1)
    xy = cam.undistort_points(cam.project(X))
    np.testing.assert_allclose(xy, X[:, :2], atol=1e-9)


def test_distortion_jacobian_finite_difference():
    xy = np.array([[0.2, -0.3], [0.01, 0.02], [-0.4, 0.25]])
    J = distortion_jacobian(xy, DIST + [0.01, -0.002, 0.001])
    eps = 1e-7
    for k in range(2):
        d = np.zeros(2)
        d[k] = eps
        num = (distort_normalized(xy + d, DIST + [0.01, -0.002, 0.001]) - distort_normalized(xy - d, DIST + [0.01, -0.002, 0.001])) / (2 * eps)
        np.testing.assert_allclose(J[..., :, k], num, atol=1e-7)


@pytest.mark.parametrize("dist", [DIST, DIST + [0.02, -0.01, 0.003]])
def test_against_opencv(dist):
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(1)
    rvec = np.array([0.1, -0.2, 0.05])
    R, _ = cv2.Rodrigues(rvec)
    t = np.array([0.02, -0.01, 0.9])
    cam = _cam(dist=dist, R=R.tolist(), t=t.tolist())
    cam = Camera.from_dict(dict(cam.to_dict(), K=[[1000.0, 0, 640.0], [0, 990.0, 360.0], [0, 0, 1]]))  # OpenCV ignores skew
    X = rng.uniform(-0.25, 0.25, (300, 3))
    ref, _ = cv2.projectPoints(X, rvec, t, cam.K, np.asarray(dist))
    np.testing.assert_allclose(cam.project(X), ref[:, 0], atol=1e-8)
    # undistortion: OpenCV iterates a fixed point (less exact); compare at its accuracy
    uv = cam.project(X)
    ref_xy = cv2.undistortPoints(uv[:, None], cam.K, np.asarray(dist), None, None, None,
                                     (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12))[:, 0]
    np.testing.assert_allclose(cam.undistort_points(uv), ref_xy, atol=1e-7)


def test_make_rig_sees_workspace():
    cal = make_rig(n=4, distance=0.8, image_size=(1280, 720))
    cams = cameras_from_calibration(cal)
    assert [c.id for c in cams] == ["cam0", "cam1", "cam2", "cam3"]
    target = np.array([0.0, 0.0, 0.1])
    for c in cams:
        assert np.linalg.norm(c.center - target) == pytest.approx(0.8)
        uv = c.project(target)
        assert abs(uv[0] - 640) < 10 and abs(uv[1] - 360) < 10
        # a 30 x 30 x 20 cm box around the target is in view
        corners = target + [0.15, 0.15, 0.1] * np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        assert np.all(c.in_image(c.project(corners)))
    # serialisation round trip
    again = cameras_from_calibration(calibration_from_cameras(cams))
    for a, b in zip(cams, again, strict=True):
        np.testing.assert_allclose(a.P, b.P)
        np.testing.assert_allclose(a.dist, b.dist)


def test_bad_calibration_messages():
    good = make_rig(n=2)
    with pytest.raises(InputError, match="calibration.cameras"):
        cameras_from_calibration({"cameras": []})
    bad = {"cameras": [dict(good["cameras"][0], R=[[1, 0, 0], [0, 1, 0], [0, 0, 2]])]}
    with pytest.raises(InputError, match=r"cameras\[0\]\.R"):
        cameras_from_calibration(bad)
    bad = {"cameras": [dict(good["cameras"][0], t=[0, 0, 800.0])]}
    with pytest.raises(InputError, match="millimetres"):
        cameras_from_calibration(bad)
    bad = {"cameras": [good["cameras"][0], good["cameras"][0]]}
    with pytest.raises(InputError, match="unique"):
        cameras_from_calibration(bad)
