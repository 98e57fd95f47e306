"""Multi-view triangulation of 2D hand keypoints (pure numpy, vectorised over frames x keypoints).

Pipeline for every (frame, keypoint) at once:

1. undistort each detection to normalised camera coordinates (`Camera.undistort_points`);
   detections that are NaN or below ``min_confidence`` are ignored;
2. RANSAC over views: hypotheses = confidence-weighted DLT from every pair of views (all pairs
   when there are few cameras, a seeded random sample otherwise) plus all views together; each is
   scored by the number of views whose reprojection error is below ``inlier_px`` (ties: the lower
   mean inlier error);
3. refit the best hypothesis' inliers with the confidence-weighted DLT, then refine the
   reprojection error by vectorised Levenberg-Marquardt (Huber loss optional), re-select the
   inliers against the refined point and refine again;
4. a keypoint seen by fewer than ``min_views`` inlier views in a frame is a gap: runs of at most
   ``max_gap`` frames between observed frames are filled by linear interpolation (flag 1),
   short runs at either end hold the nearest observation (flag 1); longer runs stay NaN (flag 2);
5. optional temporal smoothing (Savitzky-Golay or one-euro) of each finite run;
6. a report: per-camera reprojection error, per-keypoint confidence, bone-length consistency.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from itertools import combinations
from typing import Sequence

import numpy as np

from stages.common.cameras import Camera
from stages.common.keypoints import BONES, OPENPOSE_NAMES

OBSERVED, FILLED, MISSING = 0, 1, 2
SMOOTHERS = ("none", "savgol", "oneeuro")


@dataclass
class TriangulationConfig:
    inlier_px: float = 12.0          # RANSAC inlier threshold on the reprojection error [px]
    min_views: int = 2               # inlier views needed to call a keypoint observed
    min_confidence: float = 0.05     # detections below this confidence are ignored
    max_hypotheses: int = 32         # view pairs tried per point (all pairs when fewer)
    lm_iterations: int = 6           # Levenberg-Marquardt iterations per refinement round
    robust: str = "huber"            # loss of the refinement: "huber" or "none" (least squares)
    huber_px: float = 5.0            # Huber threshold [px]
    max_gap: int = 5                 # longest gap [frames] filled by interpolation
    smooth: str = "none"             # "none" | "savgol" | "oneeuro"
    smooth_window: int = 7           # Savitzky-Golay window [frames] (odd), polynomial order 2
    oneeuro_min_cutoff: float = 1.0  # one-euro filter: minimum cutoff [Hz]
    oneeuro_beta: float = 5.0        # one-euro filter: speed coefficient [1/m]
    confidence_px: float = 6.0       # reprojection error at which the keypoint confidence halves
    temporal_check: bool = True      # re-check points seen by only two views against their neighbours
    prior_window: int = 5            # reliable frames (>= 3 views) at most this far predict a point
    prior_radius_m: float = 0.03     # a point farther than this from the prior is re-selected / dropped
    seed: int = 0

    def __post_init__(self):
        if self.smooth not in SMOOTHERS:
            raise ValueError(f"smooth must be one of {SMOOTHERS}, got {self.smooth!r}")
        if self.robust not in ("huber", "none"):
            raise ValueError(f"robust must be 'huber' or 'none', got {self.robust!r}")
        if self.min_views < 2:
            raise ValueError("min_views must be >= 2")


@dataclass
class TriangulationResult:
    keypoints: np.ndarray        # (T, K, 3) m; NaN where flags == 2
    confidence: np.ndarray       # (T, K) in [0, 1]
    flags: np.ndarray            # (T, K) int8: 0 observed, 1 filled, 2 missing
    inliers: np.ndarray          # (T, C, K) bool: detection used
    reprojection_px: np.ndarray  # (T, C, K) px, NaN where no usable detection
    report: dict = field(default_factory=dict)


# ------------------------------------------------------------------------------------------
# linear triangulation
#
# Each view contributes the two DLT rows r1 = x P3 - P1, r2 = y P3 - P2 (P = [R | t], x, y
# undistorted normalised coordinates), scaled by the detection's confidence. With X = (X, 1) the
# stacked rows give the linear least-squares problem A[:, :3] X = -A[:, 3], solved through its 3x3
# normal equations; the per-view normal matrices are computed once, so any subset of views (a
# RANSAC hypothesis) costs one sum and one closed-form 3x3 solve, vectorised over all points.

_IJ = np.array([(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2), (0, 3), (1, 3), (2, 3)]).T


def _view_normals(xy: np.ndarray, Rts: np.ndarray) -> np.ndarray:
    """(N, C, 2) observations, (C, 3, 4) [R | t] -> (N, C, 9) entries of each view's A_c^T A_c:
    the symmetric 3x3 block [00 01 02 11 12 22] and the last column [03 13 23]."""
    r1 = xy[..., 0, None] * Rts[:, 2] - Rts[:, 0]       # (N, C, 4)
    r2 = xy[..., 1, None] * Rts[:, 2] - Rts[:, 1]
    i, j = _IJ
    return r1[..., i] * r1[..., j] + r2[..., i] * r2[..., j]


def _solve_sym3(m: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve symmetric 3x3 systems given as (..., 6) [00 01 02 11 12 22] with (..., 3) right-hand
    sides, by the adjugate (closed form, vectorised). Singular systems give inf/NaN."""
    a, b, c, d, e, f = np.moveaxis(m, -1, 0)
    A00, A01, A02 = d * f - e * e, c * e - b * f, b * e - c * d
    A11, A12, A22 = a * f - c * c, b * c - a * e, a * d - b * b
    r0, r1, r2 = np.moveaxis(rhs, -1, 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_det = 1.0 / (a * A00 + b * A01 + c * A02)
        return np.stack([(A00 * r0 + A01 * r1 + A02 * r2) * inv_det,
                         (A01 * r0 + A11 * r1 + A12 * r2) * inv_det,
                         (A02 * r0 + A12 * r1 + A22 * r2) * inv_det], -1)


def _solve_dlt(M: np.ndarray) -> np.ndarray:
    """(..., 9) summed normal entries -> (..., 3) points."""
    return _solve_sym3(M[..., :6], -M[..., 6:])


def dlt(xy: np.ndarray, weights: np.ndarray, Rts: np.ndarray) -> np.ndarray:
    """Confidence-weighted DLT. xy (N, C, 2) normalised undistorted coordinates, weights (N, C)
    (0 = view unused; each view's two rows are scaled by its weight), Rts (C, 3, 4) [R | t].
    Returns (N, 3); NaN where fewer than two views have weight."""
    use = np.isfinite(xy).all(-1) & (weights > 0)
    xy0 = np.where(use[..., None], xy, 0.0)
    M = (_view_normals(xy0, Rts) * np.where(use, weights, 0.0)[..., None] ** 2).sum(1)
    X = _solve_dlt(M)
    X[use.sum(-1) < 2] = np.nan
    return X


# ------------------------------------------------------------------------------------------
# projection in normalised coordinates (errors scaled to pixels by each camera's focal length)


def _project_normalized(X: np.ndarray, R: np.ndarray, t: np.ndarray):
    """X (..., 3) -> camera coordinates (..., C, 3) and normalised projections (..., C, 2)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        pc = np.tensordot(X, R, axes=([-1], [2])) + t
        xy = pc[..., :2] / pc[..., 2, None]
    return pc, xy


def _errors_px(X: np.ndarray, xy_obs: np.ndarray, valid: np.ndarray, R, t, focal) -> np.ndarray:
    """Reprojection error [px] of points X (..., 3) in every view (..., C); inf where invalid or
    behind the camera."""
    pc, xy = _project_normalized(X, R, t)
    d = xy - xy_obs
    e = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2) * focal
    return np.where(valid & (pc[..., 2] > 1e-6) & np.isfinite(e), e, np.inf)


_UPPER = np.array([(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]).T


def refine_lm(X: np.ndarray, xy_obs: np.ndarray, weights: np.ndarray, R: np.ndarray, t: np.ndarray,
              focal: np.ndarray, iterations: int = 6, huber_px: float | None = 5.0,
              tol_m: float = 1e-6) -> np.ndarray:
    """Minimise sum_c w_c rho(|f_c (pi_c(X) - x_c)|) over X for every point, vectorised.

    X (N, 3) start; xy_obs (N, C, 2) normalised observations; weights (N, C) (0 = unused);
    R (C, 3, 3), t (C, 3), focal (C,) px per normalised unit. rho = Huber(huber_px) via IRLS, or
    least squares when huber_px is None. Levenberg-Marquardt with a per-point damping; a step is
    kept only where it lowers that point's cost; a point stops when its step is below ``tol_m``."""
    X = X.copy()
    active = np.flatnonzero(np.isfinite(X).all(-1) & ((weights > 0).sum(-1) >= 2))
    if not active.size:
        return X
    Xo = X[active]
    obs = np.where(np.isfinite(xy_obs[active]), xy_obs[active], 0.0)
    w = np.where(weights[active] > 0, weights[active], 0.0) * focal**2     # (n, C)
    lam = np.full(len(Xo), 1e-3)
    I, J = _UPPER

    def evaluate(P, o, ww):
        pc, xy = _project_normalized(P, R, t)
        r = xy - o
        e2 = r[..., 0] ** 2 + r[..., 1] ** 2
        if huber_px is None:
            iw = ww
        else:
            e = np.sqrt(e2) * focal
            iw = ww * np.where(e <= huber_px, 1.0, huber_px / np.maximum(e, 1e-12))
        return pc, xy, r, iw, np.sum(iw * e2, -1)

    pc, xy, r, iw, cost = evaluate(Xo, obs, w)
    idx = np.arange(len(Xo))              # positions (into Xo) still iterating
    for _ in range(iterations):
        if not idx.size:
            break
        P, o, ww, lm = Xo[idx], obs[idx], w[idx], lam[idx]
        z = pc[..., 2]
        z = np.where(np.abs(z) > 1e-9, z, 1e-9)[..., None]
        jx = (R[:, 0] - xy[..., 0, None] * R[:, 2]) / z        # (n, C, 3) d x / d X
        jy = (R[:, 1] - xy[..., 1, None] * R[:, 2]) / z
        H = np.sum(iw[..., None] * (jx[..., I] * jx[..., J] + jy[..., I] * jy[..., J]), axis=1)   # (n, 6)
        g = np.sum(iw[..., None] * (jx * r[..., 0, None] + jy * r[..., 1, None]), axis=1)       # (n, 3)
        H[:, [0, 3, 5]] *= (1.0 + lm)[:, None]
        H[:, [0, 3, 5]] += 1e-12
        step = -_solve_sym3(H, g)
        Pn = P + step
        pcn, xyn, rn, iwn, costn = evaluate(Pn, o, ww)
        # compare with the IRLS weights of the current point (a true decrease of the robust cost
        # to first order)
        costn_old_w = np.sum(iw * (rn[..., 0] ** 2 + rn[..., 1] ** 2), -1)
        better = np.isfinite(costn_old_w) & (costn_old_w <= cost)
        Xo[idx] = np.where(better[:, None], Pn, P)
        lam[idx] = np.where(better, np.maximum(lm / 10, 1e-9), lm * 10)
        pc = np.where(better[:, None, None], pcn, pc)
        xy = np.where(better[:, None, None], xyn, xy)
        r = np.where(better[:, None, None], rn, r)
        iw = np.where(better[:, None], iwn, iw)
        cost = np.where(better, costn, cost)
        small = np.max(np.abs(step), -1) < tol_m
        keep = ~((better & small) | (lam[idx] > 1e8) | ~np.isfinite(step).all(-1))
        idx, pc, xy, r, iw, cost = idx[keep], pc[keep], xy[keep], r[keep], iw[keep], cost[keep]
    X[active] = Xo
    return X


# ------------------------------------------------------------------------------------------
# robust multi-view triangulation


def view_pairs(num_views: int, max_hypotheses: int, rng: np.random.Generator) -> np.ndarray:
    """(H, 2) view pairs: all of them, or a seeded sample of ``max_hypotheses``."""
    pairs = np.array(list(combinations(range(num_views), 2)), dtype=np.int64).reshape(-1, 2)
    if len(pairs) > max_hypotheses:
        pairs = pairs[np.sort(rng.choice(len(pairs), size=max_hypotheses, replace=False))]
    return pairs


def triangulate_points(
    xy: np.ndarray,
    conf: np.ndarray,
    cameras: Sequence[Camera],
    config: TriangulationConfig,
    rng: np.random.Generator,
    prior: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Robust triangulation of N independent points.

    xy (N, C, 2) undistorted normalised observations (NaN = none), conf (N, C) confidences
    (<= 0 or NaN = none). Returns X (N, 3) (NaN where fewer than ``min_views`` inliers), the inlier
    mask (N, C) and the reprojection error (N, C) [px, normalised-plane approximation; inf where
    no observation].

    Hypotheses: all usable views together, and (where that one leaves a view out) every view pair.
    With ``prior`` (N, 3) (e.g. a temporal prediction; NaN = none) the prior is one more
    hypothesis (inliers within 2 x ``inlier_px``) and hypotheses farther than ``prior_radius_m``
    from it lose to any that is near it."""
    N, C, _ = xy.shape
    R = np.stack([c.R for c in cameras])
    t = np.stack([c.t for c in cameras])
    Rts = np.concatenate([R, t[..., None]], -1)
    focal = np.array([0.5 * (c.K[0, 0] + c.K[1, 1]) for c in cameras])
    valid = np.isfinite(xy).all(-1) & np.isfinite(conf) & (conf >= config.min_confidence)
    w = np.where(valid, conf, 0.0)
    xy0 = np.where(valid[..., None], xy, 0.0)
    huber = config.huber_px if config.robust == "huber" else None
    thr = config.inlier_px

    Mc = _view_normals(xy0, Rts) * (w**2)[..., None]               # (N, C, 9)
    n_valid = valid.sum(-1)
    X_all = _solve_dlt(Mc.sum(1))
    inliers = _errors_px(X_all, xy0, valid, R, t, focal) < thr    # (N, C)
    hard = (inliers.sum(-1) < n_valid) & (n_valid >= 2)
    if prior is not None:
        hard = n_valid >= 2
    h = np.flatnonzero(hard)
    if h.size:
        pairs = view_pairs(C, config.max_hypotheses, rng)          # (H, 2)
        Mh = Mc[h][:, pairs[:, 0]] + Mc[h][:, pairs[:, 1]]         # (n, H, 9)
        Xh = np.concatenate([_solve_dlt(Mh), X_all[h, None]], 1)   # (n, H + 1, 3)
        vh = valid[h]
        usable = np.concatenate([vh[:, pairs[:, 0]] & vh[:, pairs[:, 1]], (n_valid[h] >= 2)[:, None]], 1)
        eh = _errors_px(Xh, xy0[h, None], vh[:, None], R, t, focal)   # (n, H + 1, C)
        inl = eh < thr
        n_in = inl.sum(-1)
        mean_in = np.where(inl, eh, 0.0).sum(-1) / np.maximum(n_in, 1)
        score = np.where(usable, n_in - mean_in / (thr * (C + 1)), -np.inf)
        if prior is not None:
            ph = prior[h]
            has = np.isfinite(ph).all(-1)
            near = np.linalg.norm(Xh - ph[:, None], axis=-1) <= config.prior_radius_m  # NaN -> not near
            score = score - np.where(has[:, None] & ~near, C + 1.0, 0.0)
            inl_p = _errors_px(ph, xy0[h], vh, R, t, focal) < 2 * thr            # (n, C)
            n_p = inl_p.sum(-1)
            score_p = np.where(has & (n_p >= 2), n_p - 0.5, -np.inf)   # a real hypothesis wins ties
            inl = np.concatenate([inl, inl_p[:, None]], 1)
            score = np.concatenate([score, score_p[:, None]], 1)
        best = np.argmax(score, axis=1)
        inliers[h] = np.take_along_axis(inl, best[:, None, None], 1)[:, 0]

    # refit on the inliers and refine; re-select the inliers against the refined point and
    # refine again where they changed
    X = np.full((N, 3), np.nan)
    todo = np.arange(N)
    for _ in range(2):
        inl_t = inliers[todo]
        good = inl_t.sum(-1) >= config.min_views
        wi = np.where(inl_t, w[todo], 0.0)
        X0 = np.where(good[:, None], _solve_dlt((Mc[todo] * inl_t[..., None]).sum(1)), np.nan)
        X[todo] = refine_lm(X0, xy0[todo], wi, R, t, focal, config.lm_iterations, huber)
        err_t = _errors_px(X[todo], xy0[todo], valid[todo], R, t, focal)
        new = err_t < thr
        changed = np.any(new != inl_t, -1)
        inliers[todo] = new
        todo = todo[changed]
        if not todo.size:
            break
    err = _errors_px(X, xy0, valid, R, t, focal)
    good = inliers.sum(-1) >= config.min_views
    if prior is not None:  # still far from the prior: not trusted
        good &= np.linalg.norm(X - prior, axis=-1) <= config.prior_radius_m
    X[~good] = np.nan
    return X, inliers & good[:, None], err


def triangulate_chunked(xy, conf, cameras, config, rng, prior=None, chunk: int = 2048):
    """`triangulate_points` over blocks of ``chunk`` points (the working set stays in cache)."""
    N, C = conf.shape
    X, inl = np.full((N, 3), np.nan), np.zeros((N, C), bool)
    for a in range(0, N, chunk):
        b = min(a + chunk, N)
        X[a:b], inl[a:b], _ = triangulate_points(xy[a:b], conf[a:b], cameras, config, rng,
                                                 None if prior is None else prior[a:b])
    return X, inl


def temporal_prior(X: np.ndarray, reliable: np.ndarray, max_frames: int) -> np.ndarray:
    """(T, K, 3) points, (T, K) reliable mask -> (T, K, 3) prediction of every point from the
    nearest reliable frames at or before and at or after it (within ``max_frames``): linear
    interpolation between the two, or the one that exists; NaN where neither."""
    T = X.shape[0]
    idx = np.arange(T)[:, None]
    prev = np.maximum.accumulate(np.where(reliable, idx, -1), axis=0)
    nxt = np.minimum.accumulate(np.where(reliable, idx, T)[::-1], axis=0)[::-1]
    has_p = (prev >= 0) & (idx - prev <= max_frames)
    has_n = (nxt < T) & (nxt - idx <= max_frames)
    k = np.arange(X.shape[1])[None, :]
    Xp = X[prev.clip(0, T - 1), k]
    Xn = X[nxt.clip(0, T - 1), k]
    span = np.maximum(nxt - prev, 1)
    s = np.where(has_p & has_n, (idx - prev) / span, np.where(has_n, 1.0, 0.0))[..., None]
    out = (1 - s) * Xp + s * Xn
    return np.where((has_p | has_n)[..., None], out, np.nan)


# ------------------------------------------------------------------------------------------
# time: gaps and smoothing


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open [start, end) runs of True in a 1-D bool array."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def fill_gaps(keypoints: np.ndarray, observed: np.ndarray, max_gap: int) -> tuple[np.ndarray, np.ndarray]:
    """Fill runs of at most ``max_gap`` unobserved frames: between observed frames by linear
    interpolation, at either end of the take by holding the nearest observation (a demo that
    starts or stops a few frames early would otherwise fail every later stage); both flag 1.
    Longer runs are NaN (flag 2). (T, K, 3), (T, K)."""
    out = np.where(observed[..., None], keypoints, np.nan)
    flags = np.where(observed, OBSERVED, MISSING).astype(np.int8)
    T, K = observed.shape
    for k in range(K):
        for a, b in _runs(~observed[:, k]):
            if b - a > max_gap or (a == 0 and b == T):
                continue
            if a == 0:
                out[a:b, k] = out[b, k]
            elif b == T:
                out[a:b, k] = out[a - 1, k]
            else:
                s = (np.arange(a, b) - (a - 1)) / (b - (a - 1))
                out[a:b, k] = (1 - s)[:, None] * out[a - 1, k] + s[:, None] * out[b, k]
            flags[a:b, k] = FILLED
    return out, flags


def smooth_savgol(x: np.ndarray, window: int) -> np.ndarray:
    """Savitzky-Golay (order 2) along time of every finite run of (T, K, 3); runs shorter than the
    window are left as they are."""
    from scipy.signal import savgol_filter

    window = int(window) | 1
    out = x.copy()
    finite = np.isfinite(x).all(-1)
    for k in range(x.shape[1]):
        for a, b in _runs(finite[:, k]):
            if b - a >= window:
                out[a:b, k] = savgol_filter(x[a:b, k], window, 2, axis=0, mode="interp")
    return out


def _oneeuro_pass(x: np.ndarray, rate_hz: float, min_cutoff: float, beta: float, d_cutoff: float) -> np.ndarray:
    def alpha(cutoff):
        return 1.0 / (1.0 + rate_hz / (2 * np.pi * cutoff))

    out = x.copy()
    prev = np.full(x.shape[1:], np.nan)
    dprev = np.zeros(x.shape[1:])
    a_d = alpha(d_cutoff)
    for i in range(x.shape[0]):
        xi = x[i]
        fresh = ~np.isfinite(prev).all(-1) | ~np.isfinite(xi).all(-1)
        dx = np.where(fresh[:, None], 0.0, (xi - prev) * rate_hz)
        dprev = np.where(fresh[:, None], 0.0, a_d * dx + (1 - a_d) * dprev)
        a = alpha(min_cutoff + beta * np.linalg.norm(dprev, axis=-1, keepdims=True))
        out[i] = prev = np.where(fresh[:, None], xi, a * xi + (1 - a) * prev)
    return out


def smooth_oneeuro(x: np.ndarray, rate_hz: float, min_cutoff: float = 1.0, beta: float = 5.0,
                   d_cutoff: float = 1.0) -> np.ndarray:
    """One-euro filter (Casiez et al. 2012) along time of (T, K, 3), per keypoint, restarted after
    every gap: an exponential smoother whose cutoff [Hz] grows with the keypoint's speed [m/s],
    ``min_cutoff + beta * speed``. Offline, it runs forward and then backward over the result, so
    the two lags cancel (zero phase)."""
    fwd = _oneeuro_pass(x, rate_hz, min_cutoff, beta, d_cutoff)
    return _oneeuro_pass(fwd[::-1], rate_hz, min_cutoff, beta, d_cutoff)[::-1].copy()


# ------------------------------------------------------------------------------------------
# the whole thing


def undistort_detections(uvc: np.ndarray, cameras: Sequence[Camera]) -> np.ndarray:
    """(T, C, K, 3) detections -> (T, C, K, 2) undistorted normalised coordinates (NaN kept)."""
    xy = np.empty(uvc.shape[:-1] + (2,))
    for c, cam in enumerate(cameras):
        xy[:, c] = cam.undistort_points(uvc[:, c, :, :2])
    return xy


def triangulate(uvc: np.ndarray, cameras: Sequence[Camera], config: TriangulationConfig | None = None,
                rate_hz: float = 30.0) -> TriangulationResult:
    """Detections uvc (T, C, K, 3) (pixels of the distorted image + confidence, NaN = none) seen by
    ``cameras`` (calibration order) -> 3D keypoints with confidence, flags and a report."""
    config = config or TriangulationConfig()
    rng = np.random.default_rng(config.seed)
    uvc = np.asarray(uvc, dtype=np.float64)
    T, C, K, _ = uvc.shape
    xy = undistort_detections(uvc, cameras)
    conf = uvc[..., 2]
    X, inl = triangulate_chunked(xy.transpose(0, 2, 1, 3).reshape(T * K, C, 2),
                                 conf.transpose(0, 2, 1).reshape(T * K, C), cameras, config, rng)
    X = X.reshape(T, K, 3)
    inl = inl.reshape(T, K, C)
    if config.temporal_check:
        # two consistent views can both be outliers (a wrong detection near the epipolar line of
        # another wrong one); re-select those points against a prediction from the nearest frames
        # that three or more views agree on, and drop what stays far from it
        n_in = inl.sum(-1)
        prior = temporal_prior(X, n_in >= 3, config.prior_window)
        redo = np.isfinite(prior).all(-1) & (n_in == 2)
        if redo.any():
            sel = np.flatnonzero(redo.ravel())
            xs = xy.transpose(0, 2, 1, 3).reshape(T * K, C, 2)[sel]
            cs = conf.transpose(0, 2, 1).reshape(T * K, C)[sel]
            Xr, inr = triangulate_chunked(xs, cs, cameras, config, rng, prior=prior.reshape(-1, 3)[sel])
            X.reshape(-1, 3)[sel] = Xr
            inl.reshape(-1, C)[sel] = inr
    inliers = inl.transpose(0, 2, 1)                              # (T, C, K)
    observed = np.isfinite(X).all(-1)
    kp, flags = fill_gaps(X, observed, config.max_gap)
    if config.smooth == "savgol":
        kp = smooth_savgol(kp, config.smooth_window)
    elif config.smooth == "oneeuro":
        kp = smooth_oneeuro(kp, rate_hz, config.oneeuro_min_cutoff, config.oneeuro_beta)

    # reprojection error of the output points in true (distorted) pixels
    reproj = np.full((T, C, K), np.nan)
    for c, cam in enumerate(cameras):
        reproj[:, c] = np.linalg.norm(cam.project(kp) - uvc[:, c, :, :2], axis=-1)
    usable = np.isfinite(uvc).all(-1) & (conf >= config.min_confidence)
    reproj[~usable] = np.nan

    confidence = keypoint_confidence(inliers, usable, conf, reproj, flags, config.confidence_px)
    result = TriangulationResult(kp, confidence, flags, inliers, reproj)
    result.report = make_report(result, cameras, usable, config)
    return result


def keypoint_confidence(inliers, usable, conf, reproj, flags, confidence_px: float) -> np.ndarray:
    """(T, K) in [0, 1] = (inlier views / usable views) x (mean detector confidence of the inliers)
    x 1 / (1 + (rms inlier reprojection error / confidence_px)^2), times min(1, inliers / 3) so two
    views count less than three. Filled frames get half the lower confidence of the two observed
    frames around the gap; missing frames 0."""
    n_in = inliers.sum(1)
    n_use = np.maximum(usable.sum(1), 1)
    c_in = np.where(inliers, np.nan_to_num(conf), 0.0).sum(1) / np.maximum(n_in, 1)
    rms = np.sqrt(np.where(inliers, np.nan_to_num(reproj) ** 2, 0.0).sum(1) / np.maximum(n_in, 1))
    score = (n_in / n_use) * c_in / (1 + (rms / confidence_px) ** 2) * np.minimum(1.0, n_in / 3)
    score = np.where(flags == OBSERVED, score, 0.0)
    T, K = flags.shape
    for k in range(K):
        for a, b in _runs(flags[:, k] == FILLED):
            ends = [score[i, k] for i in (a - 1, b) if 0 <= i < T]  # a run at either end has one neighbour
            score[a:b, k] = 0.5 * min(ends)
    return np.clip(score, 0.0, 1.0)


def _stats(x: np.ndarray) -> dict:
    x = x[np.isfinite(x)]
    if not x.size:
        return {"median": None, "p95": None, "mean": None, "n": 0}
    return {"median": float(np.median(x)), "p95": float(np.percentile(x, 95)), "mean": float(x.mean()), "n": int(x.size)}


def make_report(res: TriangulationResult, cameras: Sequence[Camera], usable: np.ndarray,
                config: TriangulationConfig) -> dict:
    T, C, K = res.inliers.shape
    observed = res.flags == OBSERVED
    cams = []
    for c, cam in enumerate(cameras):
        used = res.inliers[:, c] & observed
        n_use = int(usable[:, c].sum())
        cams.append({
            "id": cam.id,
            "reprojection_px": _stats(res.reprojection_px[:, c][used]),
            "detections": n_use,
            "inliers": int(used.sum()),
            "inlier_fraction": float(used.sum() / n_use) if n_use else None,
        })
    kps = []
    for k in range(K):
        n_use = int(usable[:, :, k].sum())
        n_in = int((res.inliers[:, :, k] & observed[:, None, k]).sum())
        e = res.reprojection_px[:, :, k][res.inliers[:, :, k] & observed[:, None, k]]
        kps.append({
            "name": OPENPOSE_NAMES[k] if K == len(OPENPOSE_NAMES) else str(k),
            "confidence_mean": float(res.confidence[:, k].mean()),
            "inlier_fraction": float(n_in / n_use) if n_use else None,
            "reprojection_px_median": float(np.median(e)) if e.size else None,
            "observed_fraction": float(observed[:, k].mean()),
            "filled_fraction": float((res.flags[:, k] == FILLED).mean()),
            "missing_fraction": float((res.flags[:, k] == MISSING).mean()),
        })
    bones = []
    if K == len(OPENPOSE_NAMES):
        for p, ch in BONES:
            L = np.linalg.norm(res.keypoints[:, ch] - res.keypoints[:, p], axis=-1)
            L = L[np.isfinite(L) & observed[:, p] & observed[:, ch]]
            mean = float(L.mean()) if L.size else None
            std = float(L.std()) if L.size else None
            bones.append({"bone": f"{OPENPOSE_NAMES[p]}-{OPENPOSE_NAMES[ch]}", "mean_m": mean, "std_m": std,
                          "cv": (std / mean) if L.size and mean > 0 else None, "frames": int(L.size)})
    cvs = [b["cv"] for b in bones if b["cv"] is not None]
    all_used = res.inliers & observed[:, None, :]
    return {
        "num_frames": int(T),
        "num_cameras": int(C),
        "config": asdict(config),
        "summary": {
            "observed_fraction": float(observed.mean()),
            "filled_fraction": float((res.flags == FILLED).mean()),
            "missing_fraction": float((res.flags == MISSING).mean()),
            "outlier_fraction": float(1 - all_used.sum() / max(int((usable & observed[:, None, :]).sum()), 1)),
            "reprojection_px": _stats(res.reprojection_px[all_used]),
            "confidence_mean": float(res.confidence.mean()),
            "bone_cv_median": float(np.median(cvs)) if cvs else None,
            "bone_cv_max": float(np.max(cvs)) if cvs else None,
        },
        "cameras": cams,
        "keypoints": kps,
        "bones": bones,
    }
