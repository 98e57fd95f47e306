"""Interaction-mesh retargeting: sequential SQP, frame by frame, warm-started from the previous
frame, with hard linearised non-penetration (see README "## Retargeting")."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from .mesh import InteractionMesh
from .model import SceneModel
from .problem import (
    JointLimit,
    KeypointTask,
    LaplacianTask,
    Linearization,
    NonPenetration,
    SmoothnessTask,
    TrustRegion,
    VelocityLimit,
    build_qp,
    solve_qp,
)

SOLVED, ITERATION_LIMIT, QP_FAILED, BASELINE = 0, 1, 2, 3


@dataclass
class RetargetConfig:
    rate_hz: float = 120.0
    first_iterations: int = 50
    iterations: int = 10
    smooth_weight: float = 1e-3          # lambda of lambda ||q_t - q_{t-1}||^2 [cost/(unit of q)^2]
    first_smooth_weight: float = 1e-7    # the first frame's pull towards its initial guess (null space only)
    object_weight: float = 1.0           # Laplacian weight of the object keypoint vertices
    damping: float = 1e-8                # Levenberg-Marquardt term on the step
    trust_linear: float = 0.02           # trust region on the wrist translation step [m]
    trust_angular: float = 0.25          # ... on rotation/hand joint steps [rad]
    v_linear: float = 2.0                # wrist translation velocity bound [m/s]
    v_angular: float = 8.0               # wrist rotation velocity bound [rad/s]
    v_joint: float = 10.0                # hand joint velocity bound [rad/s] (hand.velocity_limit wins)
    margin: float = 0.1                  # pairs closer than this enter the QP [m]
    clearance: float = 5e-4              # the linearised constraints ask phi >= clearance [m]
    accept_penetration: float = 1e-3     # a step may not end deeper than max(this, current depth) [m]
    penetration_tol: float = 2e-3        # frames deeper than this are flagged [m]
    ftol: float = 1e-4                   # stop when the relative cost decrease is below this
    atol: float = 1e-12                  # ... or the absolute decrease below this
    constraints: bool = True             # non-penetration on/off (off only for ablations)
    qp_solver: str = "osqp"              # qpsolvers backend ("daqp": dense active set, faster here)


@dataclass
class FrameResult:
    q: np.ndarray
    status: int
    objective: float
    energy: float
    penetration: float
    iterations: int
    object_distance: float
    time: float


@dataclass
class Timers:
    kinematics: float = 0.0
    distances: float = 0.0
    qp: float = 0.0
    delaunay: float = 0.0
    total: float = 0.0

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class RetargetResult:
    q: np.ndarray                        # (T, n) variables (wrist 6 + hand J)
    qpos: np.ndarray                     # (T, NQ) full scene qpos
    status: np.ndarray
    objective: np.ndarray
    energy: np.ndarray
    penetration: np.ndarray
    iterations: np.ndarray
    solve_time: np.ndarray
    robot_keypoints: np.ndarray
    wrist_pos: np.ndarray
    wrist_quat: np.ndarray
    flagged: np.ndarray
    object_distance: np.ndarray | None = None   # (T,) closest hand-object signed distance [m]
    timers: Timers = field(default_factory=Timers)


def velocity_bounds(model: SceneModel, cfg: RetargetConfig, hand=None) -> np.ndarray:
    v = np.full(model.n, cfg.v_joint)
    v[:3], v[3:6] = cfg.v_linear, cfg.v_angular
    vl = getattr(hand, "velocity_limit", None) if hand is not None else None
    if vl:
        for i, name in enumerate(model.var_names[6:]):
            if isinstance(vl, dict) and name in vl:
                v[6 + i] = float(vl[name])
            elif not isinstance(vl, dict):
                v[6 + i] = float(vl)
    return v


def trust_radius(model: SceneModel, cfg: RetargetConfig) -> np.ndarray:
    r = np.full(model.n, cfg.trust_angular)
    r[:3] = cfg.trust_linear
    return r


def wrist_qpos_from_pose(model: SceneModel, R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The 6 wrist joints that put the palm body at (R, p) (palm = T0 * trans(t) * Rx Ry Rz)."""
    q = model.default.copy()
    q[:6] = 0.0
    model.forward(q)
    p0 = model.d.xpos[model.palm].copy()
    R0 = model.d.xmat[model.palm].reshape(3, 3).copy()
    t = R0.T @ (p - p0)
    e = Rotation.from_matrix(R0.T @ R).as_euler("XYZ")
    return np.concatenate([t, e])


def wrist_to_palm(hand) -> tuple[np.ndarray, np.ndarray]:
    """(pos, quat wxyz) of the palm body frame in the human wrist frame (HandConfig fields
    wrist_to_palm_pos/quat, or a {pos, quat} mapping ``wrist_to_palm``)."""
    if hasattr(hand, "wrist_to_palm_pos"):
        return np.asarray(hand.wrist_to_palm_pos, float), np.asarray(hand.wrist_to_palm_quat, float)
    return np.asarray(hand.wrist_to_palm["pos"], float), np.asarray(hand.wrist_to_palm["quat"], float)


def palm_from_human(wrist_R: np.ndarray, wrist_p: np.ndarray, hand) -> tuple[np.ndarray, np.ndarray]:
    """World palm pose (R, p) from the human wrist frame (R, p)."""
    pos, quat = wrist_to_palm(hand)
    w, x, y, z = quat
    Rwp = Rotation.from_quat([x, y, z, w]).as_matrix()
    return wrist_R @ Rwp, wrist_p + wrist_R @ pos


def lift_out_of_penetration(model: SceneModel, q: np.ndarray, step: float = 0.005, max_lift: float = 0.5,
                            tol: float = 0.0) -> np.ndarray:
    q = q.copy()
    lifted = 0.0
    while lifted <= max_lift:
        model.forward(q)
        if model.contacts(margin=1e-3, jacobians=False).max_penetration <= tol:
            break
        q[2] += step
        lifted += step
    return q


class InteractionMeshRetargeter:
    """Holds the scene model, the per-frame bounds and the state carried between frames."""

    def __init__(self, model: SceneModel, cfg: RetargetConfig | None = None, hand=None):
        self.model = model
        self.cfg = cfg or RetargetConfig()
        self.dt = 1.0 / self.cfg.rate_hz
        self.vmax = velocity_bounds(model, self.cfg, hand)
        self.radius = trust_radius(model, self.cfg)
        self.joint_limit = JointLimit(model.lower, model.upper)
        self.timers = Timers()

    def linearize(self, q: np.ndarray) -> Linearization:
        self.model.forward(q)
        return Linearization(q=q, keypoints=self.model.keypoints(), keypoint_jac=self.model.keypoint_jacobians())

    @staticmethod
    def cost(tasks, lin: Linearization) -> float:
        return float(sum(np.sum(t.residual(lin) ** 2) for t in tasks))

    def solve_frame(self, object_points: np.ndarray, human_points: np.ndarray, q_init: np.ndarray,
                    q_prev: np.ndarray | None, max_iter: int) -> FrameResult:
        cfg, model = self.cfg, self.model
        t_start = time.perf_counter()
        t0 = time.perf_counter()
        mesh = InteractionMesh(object_points, human_points)
        self.timers.delaunay += time.perf_counter() - t0
        w = np.concatenate([np.full(mesh.num_object, cfg.object_weight), model.keypoint_weights])
        lap = LaplacianTask(mesh, w)
        tasks = [lap, SmoothnessTask(q_init, cfg.first_smooth_weight) if q_prev is None
                 else SmoothnessTask(q_prev, cfg.smooth_weight)]
        boxes = [self.joint_limit, TrustRegion(self.radius)]
        if q_prev is not None:
            boxes.append(VelocityLimit(q_prev, self.vmax, self.dt))
        q = np.clip(q_init, model.lower, model.upper)
        lin = self.linearize(q)
        cost = self.cost(tasks, lin)
        status, it = ITERATION_LIMIT, 0
        contacts = model.contacts() if cfg.constraints else None
        pen = contacts.max_penetration if contacts is not None else 0.0
        radius = self.radius.copy()
        for it in range(1, max_iter + 1):  # noqa: B007 (it is the iteration count reported)
            ineq = [NonPenetration(contacts, cfg.clearance)] if cfg.constraints else []
            boxes[1] = TrustRegion(radius)
            t0 = time.perf_counter()
            qp = build_qp(lin, tasks, boxes, ineq, cfg.damping)
            dq = solve_qp(qp, solver=cfg.qp_solver)
            if dq is None:  # retry without the trust region before giving up on this frame
                qp = build_qp(lin, tasks, [b for b in boxes if not isinstance(b, TrustRegion)], ineq, cfg.damping)
                dq = solve_qp(qp, solver=cfg.qp_solver)
            self.timers.qp += time.perf_counter() - t0
            if dq is None:
                status = QP_FAILED
                break
            if pen <= cfg.clearance and qp.predicted_decrease(dq) <= cfg.ftol * cost + cfg.atol:
                status = SOLVED  # even the linearised problem cannot improve: converged
                break
            q_try = q + dq
            lin_try = self.linearize(q_try)
            contacts_try = model.contacts() if cfg.constraints else None
            pen_try = contacts_try.max_penetration if contacts_try is not None else 0.0
            new_cost = self.cost(tasks, lin_try)
            deeper = pen_try > max(pen, cfg.accept_penetration)
            worse = new_cost > cost and not (pen > cfg.clearance and pen_try < pen)
            if deeper or worse:
                # the linearisation was too optimistic (constraints or cost): shrink the trust
                # region and retry from the same iterate
                radius = 0.25 * radius
                self.linearize(q)
                if radius.max() < 1e-6 and pen <= cfg.clearance:
                    status = SOLVED
                    break
                continue
            radius = np.minimum(2.0 * radius, self.radius)
            q, lin, contacts, pen = q_try, lin_try, contacts_try, pen_try
            improved = cost - new_cost > cfg.ftol * cost + cfg.atol
            cost = new_cost
            if not improved and pen <= cfg.clearance:
                status = SOLVED
                break
        self.model.forward(q)
        if contacts is None:
            contacts = model.contacts(jacobians=False)
        return FrameResult(q=q, status=status, objective=cost, energy=lap.energy(lin.keypoints),
                           penetration=contacts.max_penetration, iterations=it,
                           object_distance=contacts.object_distance(model.margin),
                           time=time.perf_counter() - t_start)


def initial_guess(model: SceneModel, hand, human_keypoints21: np.ndarray) -> np.ndarray:
    """Wrist from the human wrist frame and the hand config's wrist_to_palm, fingers at the default
    pose, lifted (+z) out of penetration."""
    from stages.common.keypoints import wrist_frame

    R, p = wrist_frame(human_keypoints21)
    Rp, pp = palm_from_human(R, p, hand)
    q = model.default.copy()
    q[:6] = wrist_qpos_from_pose(model, Rp, pp)
    return lift_out_of_penetration(model, q)


def retarget_interaction_mesh(model: SceneModel, hand, object_qpos: np.ndarray, object_joint: np.ndarray | None,
                              object_keypoints: np.ndarray, human_keypoints: np.ndarray,
                              human_keypoints21: np.ndarray, cfg: RetargetConfig | None = None,
                              progress=None) -> RetargetResult:
    """Retarget T frames. ``object_qpos`` (T, 7) pos + quat wxyz, ``object_joint`` (T,) or None,
    ``object_keypoints`` (T, 50, 3), ``human_keypoints`` (T, K, 3) in keypoint-map order, and
    ``human_keypoints21`` (T, 21, 3) (for the first frame's wrist frame); all already scaled."""
    cfg = cfg or RetargetConfig()
    solver = InteractionMeshRetargeter(model, cfg, hand)
    for k in model.timers:
        model.timers[k] = 0.0
    T = len(object_qpos)
    frames = range(T) if progress is None else progress(range(T))
    out: list[FrameResult] = []
    kps, wpos, wquat, qpos = [], [], [], []
    q_prev = None
    t_all = time.perf_counter()
    for t in frames:
        model.set_object(object_qpos[t, :3], object_qpos[t, 3:7], None if object_joint is None else object_joint[t])
        if q_prev is None:
            q_init = initial_guess(model, hand, human_keypoints21[0])
            r = solver.solve_frame(object_keypoints[t], human_keypoints[t], q_init, None, cfg.first_iterations)
        else:
            r = solver.solve_frame(object_keypoints[t], human_keypoints[t], q_prev, q_prev, cfg.iterations)
        out.append(r)
        q_prev = r.q
        model.forward(r.q)
        kps.append(model.keypoints())
        p, qt = model.palm_pose()
        wpos.append(p)
        wquat.append(qt)
        qpos.append(model.full_qpos(r.q))
    timers = solver.timers
    timers.kinematics = model.timers["kinematics"]
    timers.distances = model.timers["distances"]
    timers.total = time.perf_counter() - t_all
    status = np.array([r.status for r in out], int)
    pen = np.array([r.penetration for r in out])
    return RetargetResult(
        q=np.array([r.q for r in out]), qpos=np.array(qpos), status=status,
        objective=np.array([r.objective for r in out]), energy=np.array([r.energy for r in out]),
        penetration=pen, iterations=np.array([r.iterations for r in out], int),
        solve_time=np.array([r.time for r in out]), robot_keypoints=np.array(kps),
        wrist_pos=np.array(wpos), wrist_quat=np.array(wquat),
        flagged=(status == QP_FAILED) | (pen > cfg.penetration_tol), timers=timers,
        object_distance=np.array([r.object_distance for r in out]),
    )


def keypoint_ik_step(model: SceneModel, q: np.ndarray, targets: np.ndarray, weights: np.ndarray,
                     iters: int = 20) -> np.ndarray:
    """Unconstrained Gauss-Newton keypoint IK within joint limits (used by tests)."""
    task = KeypointTask(targets, weights)
    lim = JointLimit(model.lower, model.upper)
    for _ in range(iters):
        model.forward(q)
        lin = Linearization(q, model.keypoints(), model.keypoint_jacobians())
        dq = solve_qp(build_qp(lin, [task], [lim, TrustRegion(np.full(model.n, 0.2))], [], 1e-8))
        if dq is None:
            break
        q = q + dq
    return q
