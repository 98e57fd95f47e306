"""Interaction-mesh retargeting: sequential SQP, frame by frame, warm-started from the previous
frame, with hard linearised non-penetration (see README "## Retargeting")."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from stages.common.rates import REFERENCE_RATE_HZ

from .carry import WristPoseTask, carried, extrapolated, object_pose, toward
from .mesh import InteractionMesh
from .model import SceneModel
from .problem import (
    ContactTask,
    DepthTask,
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
    task_residual,
)

SOLVED, ITERATION_LIMIT, QP_FAILED, BASELINE = 0, 1, 2, 3


@dataclass
class RetargetConfig:
    rate_hz: float = REFERENCE_RATE_HZ
    first_iterations: int = 50
    iterations: int = 10
    smooth_weight: float = 1e-3          # lambda of lambda ||q_t - q_{t-1}||^2 [cost/(unit of q)^2]
    first_smooth_weight: float = 1e-7    # the first frame's pull towards its initial guess (null space only)
    wrist_accel_weight: float = 1.0      # mu of mu ||q_t - 2 q_{t-1} + q_{t-2}||^2 over the wrist's 6 variables
    joint_accel_weight: float = 0.01     # ... over the hand joints [cost/(unit of q)^2]
    carry_wrist: bool = True             # the wrist's acceleration term in the object's frame (carry.py): a
                                         # held object carries the wrist instead of the term holding it back
    object_weight: float = 1.0           # Laplacian weight of the object keypoint vertices
    topology_window: int = 13            # mesh edge weights = Delaunay adjacency averaged over this many
                                         # frames (mesh.smoothed_adjacency: no zigzag where an edge flickers)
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
    xtol: float = 5e-3                   # ... or every |dq_i| is below this fraction of its trust radius
                                         # (100 um, 1.25 mrad: distances between polytopes are only
                                         # piecewise smooth, so the contact term can stall there)
    constraints: bool = True             # non-penetration on/off (off only for ablations)
    eager_margin: float | None = 0.01    # pairs whose broadphase bound is below this get Coal distances up
                                         # front; the rest of the margin only when a step could reach them
                                         # (exact lazy rows, same QP solution); None: every pair up front
    contact: bool = True                 # contact preservation on/off
    contact_weight: float = 100.0        # weight of (phi - target)^2 per contacting keypoint [cost/m^2]
    contact_target: float = 7.5e-4       # robot finger geom / object distance asked for [m]
    contact_softmin: float = 1e-3        # length scale of the soft minimum over the finger's geom pairs [m]
    contact_on: float = 0.01             # human gap (keypoint-surface distance - finger radius) that
    contact_off: float = 0.015           # starts / ends a contact, x object scale [m] (hysteresis)
    contact_tol: float = 2e-4            # improvements worth less than w * this^2 per contact count as converged [m]
    contact_lead: int = 36               # a contact's approach starts this many frames before its onset
    contact_ramp: int = 12               # ... and ends this many frames after it (smoothstep)
    contact_release: int = 36            # after a contact ends its weight falls by 1e5 over this many frames
    contact_min_frames: int = 6          # contact/no-contact runs shorter than this are merged away
    human_finger_radius: float = 0.008   # human finger radius at 1x (synth ground truth convention) [m]
    contact_keypoints: tuple[str, ...] | None = None  # human keypoints eligible (None: every finger keypoint)
    contact_margin: float = 0.05         # robot pairs of a contacting keypoint's geoms computed within this [m]
    approach_search: float = 0.3         # how far a finger's distance is looked for when its approach starts [m]
    depth_weight: float = 0.0            # a contacting fingertip site as deep along the human distal bone as
                                         # the human finger's end (anchors.py) [cost/m^2], on the contact
                                         # schedule; 0: off (a pair turns it on: hand.yaml retarget.<task>)
    wall_weight: float = 0.0             # a contacting fingertip site one robot tip radius off the wall the
                                         # human pad touches from the side, along its normal (anchors.
                                         # wall_anchors) [cost/m^2]; 0: off (hand.yaml retarget.<task>)
    wall_ramp_from_on: bool = False      # the wall term approached from where the tip is when its weight
                                         # turns on (smoothstep over contact_lead + contact_ramp frames),
                                         # not from where it was when the contact's window opened, which
                                         # makes the palm jump at the switch (README "Fingertip walls");
                                         # off: the shipped scissors-leap policy trained on the jump
    hang_every: int = 0                  # after the lift, the hand moved to hold the object at the demo's
                                         # pose where it physically hangs (hang.py), key frames every this
                                         # many frames; 0: off (hand.yaml retarget.<task>)
    depth_smooth: float = 8.0            # the anchors smoothed in their object part's frame (Gaussian sigma
                                         # [frames]): the demo's keypoint noise, not the object's motion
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
    contact_distance: np.ndarray | None = None   # (K,) robot geom-object distance of contacting keypoints (NaN else)


@dataclass
class Timers:
    kinematics: float = 0.0
    distances: float = 0.0
    qp: float = 0.0
    delaunay: float = 0.0
    total: float = 0.0
    rejected: int = 0          # SQP steps rejected (cost rose or deeper penetration)
    lazy_resolves: int = 0     # QPs solved again with lazily generated rows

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
    contact_mask: np.ndarray | None = None      # (T, K) keypoints held in contact
    contact_distance: np.ndarray | None = None  # (T, K) their robot geom-object distance [m] (NaN else)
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
    up = model.wrist_mount.T @ np.array([0.0, 0.0, step])  # world +z in the slides' (mount) frame
    while lifted <= max_lift:
        model.forward(q)
        if model.contacts(margin=1e-3, jacobians=False).max_penetration <= tol:
            break
        q[:3] += up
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

    def linearize(self, q: np.ndarray, extra: np.ndarray | None = None,
                  extra_margin: float | None = None) -> Linearization:
        """Kinematics, keypoint Jacobians and (with the constraints or a contact task) the pairs at q;
        ``extra``: (hand, env) pairs computed whatever their bound (the contact task's), kept
        within ``extra_margin`` (default: the model's margin)."""
        model, cfg = self.model, self.cfg
        model.forward(q)
        lin = Linearization(q=q, keypoints=model.keypoints(), keypoint_jac=model.keypoint_jacobians())
        if cfg.constraints or extra is not None:
            lin.lower_bounds = model.lower_bounds()
            lin.contacts = model.contacts(eager=cfg.eager_margin, extra=extra, lb=lin.lower_bounds,
                                          extra_margin=extra_margin)
        return lin

    def object_pairs(self, groups: list[np.ndarray]) -> np.ndarray:
        """(hand geoms, env geoms) mask of the pairs between the groups' hand geoms and the object."""
        model = self.model
        mask = np.zeros((len(model.hand_geoms), len(model.env_geoms)), bool)
        mask[np.ix_(np.concatenate(groups), np.nonzero(model.env_kind == 0)[0])] = True
        return mask

    def contact_distances(self, q: np.ndarray, groups: list[np.ndarray]) -> np.ndarray:
        """(len(groups),) the closest robot-geom/object distance of each group of hand geoms at q
        (``cfg.approach_search`` where none is closer)."""
        lin = self.linearize(q, self.object_pairs(groups), self.cfg.approach_search)
        return ContactTask(groups, 0.0, 0.0, self.cfg.approach_search).distances(lin.contacts)

    @staticmethod
    def cost(tasks, lin: Linearization) -> float:
        return float(sum(np.sum(task_residual(t, lin) ** 2) for t in tasks))

    def solve_step(self, lin: Linearization, tasks, boxes) -> tuple[object, np.ndarray | None]:
        """One QP (model state at lin.q). With ``eager_margin`` the non-penetration rows of the pairs
        left out of ``lin.contacts`` are generated lazily: after each solve, every skipped pair that
        the step could move within the clearance (broadphase bound <= motion bound of its hand
        geom under dq + clearance) gets its Coal distance and row; if any such row is violated,
        they join the QP and it is solved again. The result is the full QP's solution."""
        cfg, model = self.cfg, self.model
        contacts = lin.contacts
        computed = None
        for _ in range(8):
            ineq = [NonPenetration(contacts, cfg.clearance)] if cfg.constraints else []
            t0 = time.perf_counter()
            qp = build_qp(lin, tasks, boxes, ineq, cfg.damping)
            dq = solve_qp(qp, solver=cfg.qp_solver)
            self.timers.qp += time.perf_counter() - t0
            if dq is None or not cfg.constraints or cfg.eager_margin is None or lin.lower_bounds is None:
                return qp, dq
            if computed is None:
                computed = np.zeros(lin.lower_bounds.shape, bool)
                computed[contacts.index[:, 0], contacts.index[:, 1]] = True
            motion = model.geom_motion_bounds(dq)
            reach = (lin.lower_bounds < model.margin) & ~computed \
                & (lin.lower_bounds <= motion[:, None] + cfg.clearance + 1e-9)
            hi, ei = np.nonzero(reach)
            if not len(hi):
                return qp, dq
            extra = model.pair_contacts(hi, ei, jacobians=True)
            computed[hi, ei] = True
            if len(extra.phi):
                contacts = contacts.extend(extra)
            if not np.any(extra.phi + extra.jac @ dq < cfg.clearance - 1e-6):
                return qp, dq
            self.timers.lazy_resolves += 1
        return qp, dq

    def object_distance(self, lin: Linearization) -> float:
        """Exact closest hand-object distance at lin.q (capped at the margin): the computed pairs,
        then every skipped object pair whose bound is below the best so far."""
        model = self.model
        c = lin.contacts
        if c is None:
            return model.contacts(jacobians=False).object_distance(model.margin)
        best = c.object_distance(model.margin)
        if lin.lower_bounds is None:
            return best
        lb = lin.lower_bounds.copy()
        lb[c.index[:, 0], c.index[:, 1]] = np.inf
        lb[:, model.env_kind != 0] = np.inf
        hi, ei = np.nonzero(lb < best)
        if len(hi):
            best = min(best, model.pair_contacts(hi, ei, jacobians=False).object_distance(model.margin))
        return best

    def solve_frame(self, object_points: np.ndarray, human_points: np.ndarray, q_init: np.ndarray,
                    q_prev: np.ndarray | None, max_iter: int, contact_groups: list | None = None,
                    contact_scale: np.ndarray | None = None, mesh_weights: np.ndarray | None = None,
                    contact_targets: np.ndarray | None = None, contact_caps: np.ndarray | None = None,
                    depth: DepthTask | list[DepthTask] | None = None, q_prev2: np.ndarray | None = None,
                    wrist_target: tuple | None = None) -> FrameResult:
        """``contact_groups``: per keypoint its robot hand-geom indices when the keypoint is in
        contact this frame, else None (no contact term when None or all None); ``contact_scale``
        (K,) multiplies each keypoint's contact weight; ``contact_targets`` (K,) the distance asked of
        each (None: ``cfg.contact_target``; the onset ramp) and ``contact_caps`` (K,) the distance
        beyond which each term is flat (None: ``cfg.contact_margin``); ``mesh_weights`` (N, N) the mesh's edge
        weights (None: this frame's Delaunay graph); ``depth`` the fingertip depth term (None: none);
        ``wrist_target`` a wrist link pose (R, p) that the acceleration term asks of the wrist in
        place of the constant-velocity joints (carry.py: constant velocity in the object's frame)."""
        cfg, model = self.cfg, self.model
        t_start = time.perf_counter()
        t0 = time.perf_counter()
        mesh = InteractionMesh(object_points, human_points, mesh_weights)
        self.timers.delaunay += time.perf_counter() - t0
        w = np.concatenate([np.full(mesh.num_object, cfg.object_weight), model.keypoint_weights])
        lap = LaplacianTask(mesh, w)
        tasks = [lap, SmoothnessTask(q_init, cfg.first_smooth_weight) if q_prev is None
                 else SmoothnessTask(q_prev, cfg.smooth_weight)]
        if wrist_target is not None:
            mu = np.full(len(q_prev), cfg.joint_accel_weight)
            mu[:6] = 0.0  # the wrist's is the pose task's (on its joints too, 0.02-0.1 of it slid the tool 21-45 mm at the spin)
            tasks.append(SmoothnessTask(2.0 * q_prev - q_prev2, mu))
            if cfg.wrist_accel_weight > 0:
                tasks.append(WristPoseTask(wrist_target, np.full(6, cfg.wrist_accel_weight), len(q_prev), model.wrist_mount))
        elif q_prev is not None and q_prev2 is not None and (cfg.wrist_accel_weight > 0 or cfg.joint_accel_weight > 0):
            mu = np.full(len(q_prev), cfg.joint_accel_weight)
            mu[:6] = cfg.wrist_accel_weight
            tasks.append(SmoothnessTask(2.0 * q_prev - q_prev2, mu))
        inc = [i for i, g in enumerate(contact_groups or []) if g is not None and len(g)]
        extra, contact = None, None
        q = np.clip(q_init, model.lower, model.upper)
        if inc:
            extra = self.object_pairs([contact_groups[i] for i in inc])
        caps = np.full(len(inc), cfg.contact_margin) if contact_caps is None else np.asarray(contact_caps)[inc]
        far = float(caps.max()) if inc else None
        lin = self.linearize(q, extra, far)
        if inc:
            reported = ContactTask([contact_groups[i] for i in inc], 0.0, 0.0, cfg.contact_margin)
            wk = cfg.contact_weight * (np.ones(len(inc)) if contact_scale is None else np.asarray(contact_scale)[inc])
            target = cfg.contact_target if contact_targets is None else np.asarray(contact_targets)[inc]
            contact = ContactTask([contact_groups[i] for i in inc], wk, target, caps, cfg.contact_softmin)
            tasks.append(contact)
        if depth is not None:  # one task or a list (the depth and wall terms)
            tasks.extend(depth if isinstance(depth, list) else [depth])
        boxes = [self.joint_limit, TrustRegion(self.radius)]
        if q_prev is not None:
            boxes.append(VelocityLimit(q_prev, self.vmax, self.dt))
        # polytope distances are only piecewise smooth (face-face contacts), so the contact term's
        # model is poor within ~0.1 mm: decreases below that scale count as converged
        atol = cfg.atol + (float(np.sum(contact.sqrt_w ** 2)) * cfg.contact_tol ** 2 if contact is not None else 0.0)
        cost = self.cost(tasks, lin)
        status, it = ITERATION_LIMIT, 0
        pen = lin.contacts.max_penetration if lin.contacts is not None else 0.0
        radius = self.radius.copy()
        for it in range(1, max_iter + 1):  # noqa: B007 (it is the iteration count reported)
            boxes[1] = TrustRegion(radius)
            qp, dq = self.solve_step(lin, tasks, boxes)
            if dq is None:  # retry without the trust region before giving up on this frame
                qp, dq = self.solve_step(lin, tasks, [b for b in boxes if not isinstance(b, TrustRegion)])
            if dq is None:
                status = QP_FAILED
                break
            converged = pen <= cfg.clearance and (qp.predicted_decrease(dq) <= cfg.ftol * cost + atol
                                                  or np.all(np.abs(dq) <= cfg.xtol * self.radius))
            q_try = q + dq
            lin_try = self.linearize(q_try, extra, far)
            pen_try = lin_try.contacts.max_penetration if lin_try.contacts is not None else 0.0
            new_cost = self.cost(tasks, lin_try)
            deeper = pen_try > max(pen, cfg.accept_penetration)
            worse = new_cost > cost and not (pen > cfg.clearance and pen_try < pen)
            if converged:
                # even the linearised problem cannot improve (or only by a tiny step): converged, but
                # the small step is still taken where it is safe. Stopping short of it left the
                # solution at the previous frame's until the error had built up, then moved twice as
                # far (the screwdriver's palm alternated 0 and 8 rad/s while the hand turned at 2)
                if not (deeper or worse):
                    q, lin, pen, cost = q_try, lin_try, pen_try, new_cost
                else:
                    model.forward(q)
                status = SOLVED
                break
            if deeper or worse:
                self.timers.rejected += 1
                # the linearisation was too optimistic (constraints or cost): shrink the trust
                # region and retry from the same iterate
                # (a rejected step that the smaller region still contains would be the same QP
                # solution, rejected again: skip those repeats, shrinking until the step is cut)
                radius = 0.25 * radius
                while np.all(np.abs(dq) < radius) and not np.all(radius <= cfg.xtol * self.radius):
                    radius = 0.25 * radius
                model.forward(q)
                if np.all(radius <= cfg.xtol * self.radius) and pen <= cfg.clearance:
                    status = SOLVED
                    break
                continue
            radius = np.minimum(2.0 * radius, self.radius)
            q, lin, pen = q_try, lin_try, pen_try
            improved = cost - new_cost > cfg.ftol * cost + atol
            cost = new_cost
            if not improved and pen <= cfg.clearance:
                status = SOLVED
                break
        model.forward(q)
        if lin.contacts is None:
            penetration = model.contacts(jacobians=False).max_penetration
        else:
            penetration = lin.contacts.max_penetration
        cdist = None
        if contact_groups is not None:
            cdist = np.full(len(contact_groups), np.nan)
            if inc:
                cdist[inc] = reported.distances(lin.contacts)
        return FrameResult(q=q, status=status, objective=cost, energy=lap.energy(lin.keypoints),
                           penetration=penetration, iterations=it, object_distance=self.object_distance(lin),
                           time=time.perf_counter() - t_start, contact_distance=cdist)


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
                              progress=None, scale: float = 1.0) -> RetargetResult:
    """Retarget T frames. ``object_qpos`` (T, 7) pos + quat wxyz, ``object_joint`` (T,) or None,
    ``object_keypoints`` (T, 50, 3), ``human_keypoints`` (T, K, 3) in keypoint-map order, and
    ``human_keypoints21`` (T, 21, 3) (for the first frame's wrist frame); all already scaled by
    the object scale ``scale`` (which scales the human finger radius and the contact thresholds)."""
    from .anchors import depth_anchors, ends_beyond, tip_radii, wall_anchors
    from .contact import approach_progress, contact_flags, contact_groups, human_gaps, release_weights, smoothstep
    from .mesh import smoothed_adjacency

    cfg = cfg or RetargetConfig()
    solver = InteractionMeshRetargeter(model, cfg, hand)
    t0 = time.perf_counter()
    mesh_weights = smoothed_adjacency(object_keypoints, human_keypoints, cfg.topology_window)
    solver.timers.delaunay += time.perf_counter() - t0
    for k in model.timers:
        model.timers[k] = 0.0
    T = len(object_qpos)
    K = human_keypoints.shape[1]
    groups = contact_groups(model)
    if cfg.contact_keypoints is not None:
        groups = [g if n in cfg.contact_keypoints else np.zeros(0, int) for g, n in zip(groups, model.keypoint_names, strict=True)]
    if cfg.contact:
        eligible = np.array([len(g) > 0 for g in groups])
        gaps = np.full((T, K), np.inf)
        if eligible.any():
            gaps[:, eligible] = human_gaps(model, object_qpos, object_joint, human_keypoints[:, eligible],
                                           cfg.human_finger_radius * scale, 2.0 * cfg.contact_off * scale)
        cmask = contact_flags(gaps, cfg.contact_on * scale, cfg.contact_off * scale, cfg.contact_min_frames)
    else:
        cmask = np.zeros((T, K), bool)
    # the demo is known ahead: a contact is approached before its onset (contact.approach_progress gives
    # the progress 0 -> 1 from contact_lead frames before the onset to contact_ramp after it). Over
    # that window the distance asked of the finger falls smoothly from what it was when the window
    # opened to contact_target, at full weight: the fingers close at a steady pace instead of being
    # pulled at the velocity bounds. The reported contact_mask stays the human's.
    progress_k = approach_progress(cmask, cfg.contact_lead, cfg.contact_ramp)
    release = release_weights(cmask, cfg.contact_release) if cfg.contact else np.zeros((T, K))
    active = (progress_k > 0) | (release > 0)
    scale_k = np.where(progress_k > 0, 1.0, release)
    # fingertip depth (anchors.py): each contacting tip as deep along the human distal bone as the
    # human finger's end, on the contact schedule; approached as the contact is, from where the tip
    # was when the window opened
    if cfg.depth_weight > 0 or cfg.wall_weight > 0:
        anchors, anchor_dirs, tips = depth_anchors(model, human_keypoints, human_keypoints21, object_qpos, object_joint,
                                                   ends_beyond(hand, cfg.human_finger_radius * scale), cfg.depth_smooth,
                                                   active)
    else:  # (off: no anchors to compute, every frame's depth term is absent)
        anchors = anchor_dirs = None
        tips = np.zeros(K, bool)
    depth_w = cfg.depth_weight * np.where(active & tips[None], scale_k, 0.0)
    # fingertip walls (anchors.wall_anchors): a tip the human pad touches from the side kept one
    # robot tip radius off that wall; on while a majority of the 17 frames around say side contact
    walls = wall_dirs = None
    wall_w = np.zeros((T, K))
    if cfg.wall_weight > 0:
        from scipy.ndimage import uniform_filter1d

        walls, wall_dirs, side = wall_anchors(model, anchors, object_qpos, object_joint, anchor_dirs, tips,
                                              tip_radii(model, groups), active, cfg.depth_smooth)
        side = uniform_filter1d(side.astype(float), 17, axis=0, mode="nearest") > 0.5
        wall_w = cfg.wall_weight * np.where(active & side & tips[None], scale_k, 0.0)
    # a contact held from the first frame has no onset to approach, but its anchor is approached all
    # the same, from the first frame's solution (else the palm jumped at 11 rad/s over the first
    # frames to reach it: WUJI's scissors slice)
    held = active[0] & (progress_k[0] >= 1.0)
    depth_progress = progress_k.copy()
    ramp = smoothstep(np.arange(1, T) / float(cfg.contact_lead + cfg.contact_ramp))
    depth_progress[1:, held] = np.minimum(progress_k[1:, held], ramp[:, None])
    depth_w[0, held] = 0.0
    wall_w[0, held] = 0.0
    # cfg.wall_ramp_from_on: the wall term's own approach, 0 -> 1 over the frames since its weight
    # last turned on (its offset taken then, from the tip's place the frame before)
    wall_progress = None
    if cfg.wall_ramp_from_on and cfg.wall_weight > 0:
        on = wall_w > 0
        run = np.zeros((T, K))
        for t in range(1, T):
            run[t] = np.where(on[t] & on[t - 1], run[t - 1] + 1, 0.0)
        wall_progress = np.where(on, smoothstep(run / float(cfg.contact_lead + cfg.contact_ramp)), 1.0)
    anchor_from = np.zeros((K, 3))
    wall_from = np.zeros((K, 3))
    start_gap = np.full(K, np.nan)
    has_geoms = np.array([len(g) > 0 for g in groups])
    frames = range(T) if progress is None else progress(range(T))
    out: list[FrameResult] = []
    kps, wpos, wquat, qpos = [], [], [], []
    q_prev = q_prev2 = None
    t_all = time.perf_counter()
    for t in frames:
        model.set_object(object_qpos[t, :3], object_qpos[t, 3:7], None if object_joint is None else object_joint[t])
        opens = active[t] & (progress_k[t] < 1.0) & (~active[t - 1] if t else False) & has_geoms
        if q_prev is not None and opens.any():
            start_gap[opens] = solver.contact_distances(q_prev, [groups[k] for k in np.nonzero(opens)[0]])
            if anchors is not None:
                anchor_from[opens] = kps[-1][opens] - anchors[t, opens]
            if walls is not None and wall_progress is None:
                wall_from[opens] = kps[-1][opens] - walls[t, opens]
        if t == 1 and held.any() and anchors is not None:
            anchor_from[held] = kps[-1][held] - anchors[t, held]
            if walls is not None and wall_progress is None:
                wall_from[held] = kps[-1][held] - walls[t, held]
        if wall_progress is not None and t > 0:
            turns_on = (wall_w[t] > 0) & (wall_w[t - 1] == 0)
            wall_from[turns_on] = kps[-1][turns_on] - walls[t, turns_on]
        start_gap[~active[t] | (progress_k[t] >= 1.0)] = np.nan
        anchor_from[~active[t] | (depth_progress[t] >= 1.0)] = 0.0
        wall_done = depth_progress[t] if wall_progress is None else wall_progress[t]
        wall_from[~active[t] | (wall_done >= 1.0)] = 0.0
        depth = []
        lead = (1.0 - np.minimum(depth_progress[t], 1.0))[:, None]
        if depth_w[t].any():
            depth.append(DepthTask(anchors[t] + lead * anchor_from, anchor_dirs[t], depth_w[t]))
        if wall_w[t].any():
            wall_lead = (1.0 - np.minimum(wall_done, 1.0))[:, None]
            depth.append(DepthTask(walls[t] + wall_lead * wall_from, wall_dirs[t], wall_w[t]))
        targets = np.where(np.isnan(start_gap), cfg.contact_target,
                           cfg.contact_target + (start_gap - cfg.contact_target) * (1.0 - progress_k[t]))
        # while approaching, the term reaches out to where the finger started (else a finger beyond
        # contact_margin would feel nothing until it crossed it, then be pulled in at once)
        caps = np.where(np.isnan(start_gap), cfg.contact_margin,
                        np.maximum(cfg.contact_margin, np.nan_to_num(start_gap) + cfg.contact_margin))
        term = [g if c else None for g, c in zip(groups, active[t], strict=True)]
        if q_prev is None:
            q_init = initial_guess(model, hand, human_keypoints21[0])
            r = solver.solve_frame(object_keypoints[t], human_keypoints[t], q_init, None, cfg.first_iterations,
                                   term, scale_k[t], mesh_weights[t], targets, caps, depth)
        else:
            wrist_to, q_init = None, q_prev
            if cfg.carry_wrist:
                # (carry.py) the solve starts from the wrist carried along by the object's motion (the
                # SQP stops once a step gains little, so where it starts is where a held object's turn
                # leaves the wrist), and the acceleration term asks for the wrist's last step again,
                # in the object's frame
                obj = [object_pose(object_qpos[i]) for i in (t, t - 1, max(t - 2, 0))]
                q_init = q_prev.copy()
                q_init[:6] = toward(q_prev[:6], carried(q_prev[:6], obj[1], obj[0], model.wrist_mount), model.wrist_mount)
                step = solver.vmax * solver.dt   # within the velocity bounds (an object that jumps is not followed)
                q_init = np.clip(q_init, q_prev - step, q_prev + step)
                if q_prev2 is not None:
                    wrist_to = extrapolated(q_prev[:6], q_prev2[:6], obj[1], obj[2], obj[0], model.wrist_mount)
            r = solver.solve_frame(object_keypoints[t], human_keypoints[t], q_init, q_prev, cfg.iterations,
                                   term, scale_k[t], mesh_weights[t], targets, caps, depth, q_prev2,
                                   wrist_to)
        out.append(r)
        q_prev2, q_prev = q_prev, r.q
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
        object_distance=np.array([r.object_distance for r in out]), contact_mask=cmask,
        contact_distance=np.where(cmask, np.array([r.contact_distance for r in out]), np.nan),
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
