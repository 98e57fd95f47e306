"""Costs and constraints of one SQP step as small objects (residual + Jacobian, mink-style), and
the QP built from them separately from its solution.

Each QP is in the step dq (q_new = q + dq):
    min_dq  sum_tasks ||r + J dq||^2 + mu ||dq||^2
    s.t.    lb <= dq <= ub          (joint limits, velocity bounds, trust region: all boxes)
            G dq <= h               (linearised non-penetration)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import osqp
import qpsolvers
import scipy.sparse as sp

from .mesh import InteractionMesh
from .model import Contacts


@dataclass
class Linearization:
    """What a task needs at the current iterate: q and the robot keypoints with their Jacobians."""

    q: np.ndarray
    keypoints: np.ndarray          # (K, 3)
    keypoint_jac: np.ndarray       # (K, 3, n)
    contacts: Contacts | None = None       # hand/environment pairs at q (non-penetration, contact task)
    lower_bounds: np.ndarray | None = None  # (hand geoms, env geoms) broadphase bounds at q (lazy rows)
    residuals: dict = field(default_factory=dict, repr=False, compare=False)  # id(task) -> (task, residual)


def task_residual(task, lin: Linearization) -> np.ndarray:
    """task.residual(lin), computed once per (task, linearisation): the SQP's cost check and the
    next QP both need it at the same iterate."""
    hit = lin.residuals.get(id(task))
    if hit is None or hit[0] is not task:
        hit = (task, task.residual(lin))
        lin.residuals[id(task)] = hit
    return hit[1]


class LaplacianTask:
    """sum_i w_i ||L_i(source) - L_i(target(q))||^2 over all mesh vertices."""

    def __init__(self, mesh: InteractionMesh, vertex_weights: np.ndarray):
        self.mesh = mesh
        self.sqrt_w = np.sqrt(np.asarray(vertex_weights, float))

    def residual(self, lin: Linearization) -> np.ndarray:
        return (self.sqrt_w[:, None] * self.mesh.residual(lin.keypoints)).ravel()

    def jacobian(self, lin: Linearization) -> np.ndarray:
        J = self.mesh.residual_jacobian(lin.keypoint_jac)
        return (self.sqrt_w[:, None, None] * J).reshape(-1, J.shape[-1])

    def energy(self, keypoints: np.ndarray) -> float:
        """Unweighted Laplacian energy sum_i ||L_i(target) - L_i(source)||^2."""
        return float(np.sum(self.mesh.residual(keypoints) ** 2))


class KeypointTask:
    """sum_k w_k ||p_k(q) - target_k||^2 (used by the IK initialisation)."""

    def __init__(self, targets: np.ndarray, weights: np.ndarray):
        self.targets = np.asarray(targets, float)
        self.sqrt_w = np.sqrt(np.asarray(weights, float))

    def residual(self, lin: Linearization) -> np.ndarray:
        return (self.sqrt_w[:, None] * (lin.keypoints - self.targets)).ravel()

    def jacobian(self, lin: Linearization) -> np.ndarray:
        return (self.sqrt_w[:, None, None] * lin.keypoint_jac).reshape(-1, lin.keypoint_jac.shape[-1])


class DepthTask:
    """sum_k w_k (u_k . (p_k(q) - target_k))^2: each keypoint as far along its unit direction u_k as
    its target, free across it (a fingertip reaching as deep as the human finger's end, placed
    sideways by the rest of the cost)."""

    def __init__(self, targets: np.ndarray, directions: np.ndarray, weights: np.ndarray):
        self.targets = np.asarray(targets, float)
        self.u = np.asarray(directions, float)
        self.sqrt_w = np.sqrt(np.asarray(weights, float))

    def residual(self, lin: Linearization) -> np.ndarray:
        return self.sqrt_w * np.einsum("ki,ki->k", self.u, lin.keypoints - self.targets)

    def jacobian(self, lin: Linearization) -> np.ndarray:
        return self.sqrt_w[:, None] * np.einsum("ki,kin->kn", self.u, lin.keypoint_jac)


class SmoothnessTask:
    """lambda ||q - q_ref||^2 (q_ref = the previous frame's solution)."""

    def __init__(self, q_ref: np.ndarray, weight: float | np.ndarray):
        self.q_ref = np.asarray(q_ref, float)
        self.sqrt_w = np.sqrt(np.broadcast_to(np.asarray(weight, float), self.q_ref.shape))

    def residual(self, lin: Linearization) -> np.ndarray:
        return self.sqrt_w * (lin.q - self.q_ref)

    def jacobian(self, lin: Linearization) -> np.ndarray:
        return np.diag(self.sqrt_w)


class ContactTask:
    """Contact preservation: sum_k w (phi_k(q) - target)^2 over the keypoints in contact, phi_k =
    the soft minimum (length scale ``tau``) of the signed distances between the collision geoms of
    the robot body carrying keypoint k's site and the object's (pairs from ``lin.contacts``;
    capped at ``cap``: flat where no pair is that close). Linearised as phi + n^T (J_A - J_B) dq:
    the non-penetration rows, softmax-weighted."""

    def __init__(self, groups: list[np.ndarray], weight: float, target: float, cap: float, tau: float = 2.5e-4):
        self.groups = [np.asarray(g, int) for g in groups]   # hand-geom indices (into SceneModel.hand_geoms)
        self.sqrt_w = np.sqrt(np.broadcast_to(np.asarray(weight, float), (len(self.groups),)))  # per group
        self.target = np.broadcast_to(np.asarray(target, float), (len(self.groups),))  # per group
        self.cap = np.broadcast_to(np.asarray(cap, float), (len(self.groups),))  # per group
        self.tau = float(tau)

    def _rows(self, contacts: Contacts | None) -> list[np.ndarray]:
        if contacts is None or not len(contacts.phi):
            return [np.zeros(0, int)] * len(self.groups)
        if getattr(self, "_rows_of", None) is not contacts:  # cached per Contacts (residual, then jacobian)
            obj = np.nonzero(contacts.kind == 0)[0]
            h = contacts.index[obj, 0]
            self._rows_cache = [obj[np.isin(h, g) & (contacts.phi[obj] < c)] for g, c in zip(self.groups, self.cap, strict=True)]
            self._rows_of = contacts
        return self._rows_cache

    def softmin(self, contacts: Contacts | None) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
        """Per group the soft minimum -tau log(sum exp(-phi/tau) + exp(-cap/tau)) of its pairs'
        distances, the pairs' rows and their gradient weights (softmax): smooth where the closest
        pair changes (e.g. along the convex pieces of a ring), continuous as pairs enter the cap."""
        d, rows_all, ws = self.cap.copy(), self._rows(contacts), []
        for i, rows in enumerate(rows_all):
            if not len(rows):
                ws.append(np.zeros(0))
                continue
            x = np.append(-contacts.phi[rows], -self.cap[i]) / self.tau
            e = np.exp(x - x.max())
            d[i] = -self.tau * (x.max() + np.log(e.sum()))
            ws.append(e[:-1] / e.sum())
        return d, rows_all, ws

    def distances(self, contacts: Contacts | None) -> np.ndarray:
        """(groups,) the closest robot-geom/object distance per group (``cap`` when none is closer)."""
        return np.array([min(float(contacts.phi[r].min()), c) if len(r) else c
                         for r, c in zip(self._rows(contacts), self.cap, strict=True)])

    def residual(self, lin: Linearization) -> np.ndarray:
        return self.sqrt_w * (self.softmin(lin.contacts)[0] - self.target)

    def jacobian(self, lin: Linearization) -> np.ndarray:
        J = np.zeros((len(self.groups), len(lin.q)))
        _, rows, ws = self.softmin(lin.contacts)
        for i in range(len(self.groups)):
            if len(rows[i]):
                J[i] = ws[i] @ lin.contacts.jac[rows[i]]
        return self.sqrt_w[:, None] * J


class JointLimit:
    """lower <= q + dq <= upper."""

    def __init__(self, lower: np.ndarray, upper: np.ndarray):
        self.lower, self.upper = lower, upper

    def bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.lower - q, self.upper - q


class VelocityLimit:
    """v_min dt <= q + dq - q_prev <= v_max dt."""

    def __init__(self, q_prev: np.ndarray, v_max: np.ndarray, dt: float):
        self.q_prev, self.step = q_prev, np.asarray(v_max, float) * dt

    def bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = self.q_prev - q
        return d - self.step, d + self.step


class TrustRegion:
    """|dq_i| <= radius_i."""

    def __init__(self, radius: np.ndarray):
        self.radius = np.asarray(radius, float)

    def bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return -self.radius, self.radius.copy()


class NonPenetration:
    """phi_j + dphi_j/dq dq >= clearance for every close pair: -jac dq <= phi - clearance."""

    def __init__(self, contacts: Contacts, clearance: float = 0.0):
        self.contacts, self.clearance = contacts, clearance

    def inequalities(self) -> tuple[np.ndarray, np.ndarray]:
        return -self.contacts.jac, self.contacts.phi - self.clearance


@dataclass
class QP:
    P: np.ndarray                  # dense (n x n; tiny here: sparse containers cost more than they save)
    c: np.ndarray
    G: np.ndarray | None
    h: np.ndarray | None
    lb: np.ndarray
    ub: np.ndarray
    cost0: float                   # sum ||r||^2 at dq = 0 (P, c are scaled; cost0 is not)
    scale: float = 1.0             # P, c = scale * (the cost's Hessian and gradient)

    def predicted_decrease(self, dq: np.ndarray) -> float:
        """Decrease of the linearised cost for the step dq."""
        return -float(0.5 * dq @ (self.P @ dq) + self.c @ dq) / self.scale


def build_qp(lin: Linearization, tasks, boxes, inequalities, damping: float = 0.0) -> QP:
    """Stack task residuals/Jacobians into 0.5 dq^T P dq + c^T dq, intersect the box constraints
    and stack the inequality rows."""
    key = ("cost model", tuple(id(t) for t in tasks), damping)
    hit = lin.residuals.get(key)
    if hit is None or any(a is not b for a, b in zip(hit[0], tasks, strict=True)):
        # the tasks' Gauss-Newton model at lin, shared by every QP at this iterate (a rejected
        # step's retry, lazily extended rows): only the boxes and inequalities change there
        rs = [task_residual(t, lin) for t in tasks]
        Js = [t.jacobian(lin) for t in tasks]
        r, J = np.concatenate(rs), np.vstack(Js)
        H = 2.0 * (J.T @ J)
        H[np.diag_indices(J.shape[1])] += 2.0 * damping
        hit = (tuple(tasks), H, 2.0 * (J.T @ r), float(r @ r))
        lin.residuals[key] = hit
    _, H, c, rr = hit
    n = len(c)
    lb, ub = np.full(n, -np.inf), np.full(n, np.inf)
    for b in boxes:
        lo, hi = b.bounds(lin.q)
        lb, ub = np.maximum(lb, lo), np.minimum(ub, hi)
    Gs, hs = [], []
    for ineq in inequalities:
        G, h = ineq.inequalities()
        if len(h):
            Gs.append(G)
            hs.append(h)
    G = np.vstack(Gs) if Gs else None
    h = np.concatenate(hs) if hs else None
    if G is not None and np.all(np.isfinite(lb)) and np.all(np.isfinite(ub)):
        # rows that no dq in the box can violate are redundant: drop them (same solution)
        worst = np.maximum(G * lb, G * ub).sum(axis=1)
        active = worst > h
        G, h = G[active], h[active]
        if not len(h):
            G = h = None
    # the QP's objective is scaled to a unit largest curvature (same minimiser, better conditioned ADMM)
    scale = 1.0 / max(float(np.max(np.diag(H))), 1e-12)
    return QP(H * scale, c * scale, G, h, lb, ub, rr, scale)


OSQP_SETTINGS = dict(eps_abs=1e-5, eps_rel=1e-5, max_iter=20000, polishing=False, verbose=False, raise_error=False)


def _osqp(qp: QP, settings: dict) -> np.ndarray | None:
    """OSQP on the problem qpsolvers would hand it (A = [G; I], l = [-inf; lb], u = [h; ub]), built
    as one CSC matrix (qpsolvers' sparse stacking cost ~20x the solve at these sizes)."""
    n = len(qp.c)
    if qp.G is None:
        A, lo, hi = sp.identity(n, format="csc"), qp.lb, qp.ub
    else:
        G = qp.G.toarray() if sp.issparse(qp.G) else np.asarray(qp.G)
        A = sp.csc_matrix(np.vstack([G, np.eye(n)]))
        lo, hi = np.concatenate([np.full(len(qp.h), -np.inf), qp.lb]), np.concatenate([qp.h, qp.ub])
    settings = dict(settings)
    raise_error = settings.pop("raise_error", False)
    solver = osqp.OSQP(algebra="builtin")  # the default; naming it skips a per-call search of the algebras
    P = sp.csc_matrix(np.triu(qp.P.toarray() if sp.issparse(qp.P) else qp.P))  # OSQP reads the upper triangle
    solver.setup(P=P, q=qp.c, A=A, l=lo, u=hi, **settings)
    res = solver.solve(raise_error=raise_error)
    return res.x if res.info.status_val == osqp.SolverStatus.OSQP_SOLVED else None


def solve_qp(qp: QP, settings: dict | None = None, solver: str = "osqp") -> np.ndarray | None:
    """Solve with OSQP (default; or another qpsolvers backend, e.g. "daqp") through qpsolvers;
    None when the QP is infeasible or the solver fails. Crossed boxes (lb > ub: the previous
    iterate violates a bound) count as infeasible."""
    if np.any(qp.lb > qp.ub + 1e-12):
        return None
    kw = dict(OSQP_SETTINGS) if solver == "osqp" else {}
    kw.update(settings or {})
    try:
        if solver != "osqp":  # dense active-set backends take dense matrices
            x = qpsolvers.solve_qp(np.asarray(qp.P), qp.c, qp.G, qp.h,
                                   lb=qp.lb, ub=qp.ub, solver=solver, **kw)
        else:
            x = _osqp(qp, kw)
    except Exception:  # noqa: BLE001 - any solver failure is a failed QP, handled by the caller
        return None
    if x is None or not np.all(np.isfinite(x)):
        return None
    return np.clip(x, qp.lb, qp.ub)
