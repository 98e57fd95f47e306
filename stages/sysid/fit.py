"""System identification from deploy logs: replay the logged targets through MuJoCo
(`stages.common.hand_sim.ControlSim`, the same step the sim backend runs) and fit, per hand joint,
the kp and kv scales, damping, armature and friction loss, and one delay in control steps, by
least squares on the response error (scipy ``least_squares``, trust region reflective, within
bounds).

Residuals per joint, tick and log: (q_sim - q_meas) / sigma_q and (effort_sim - effort_meas) /
sigma_effort. The servo's torque (current) separates the gains from the joint's own dynamics: it
is kp (u - q) - kv qdot, while damping, armature and friction act only through the motion.
Each joint's parameters move mostly its own residuals, so the Jacobian is estimated with grouped
finite differences on that block sparsity (5 extra replays per iteration, whatever the number of
joints); the residuals themselves come from full replays of the coupled model.

The delay is an integer: every candidate 0..max_delay is scored by a replay with the nominal
dynamics, the best is fitted, and its neighbours are refitted from that solution; the lowest
final cost wins.

Wrong minima: a servo that reaches its force limit drops out of MuJoCo's implicit integration
(``mjd_actuator_vel`` skips clamped actuators), so where a trial's gains push a servo across its
limit the simulated response, and the cost, jump: a cliff the local solver cannot cross (it
stopped th_mcp at kp x1.22 for hidden x0.8 on a saturating excitation). The excitation of
``regrind-deploy replay`` keeps the servos below half their limit; for logs that do reach it, a
joint whose cost stays above ``OUTLIER`` times the median joint's (the joints share the sensors,
so a right fit leaves them alike) is refitted from each of the ``RESTARTS`` kp/kv starts (all such
joints at once: each joint's parameters move mostly its own residuals), each joint keeps its best
start, and the whole set is refined together; the result replaces the first only if its cost is
lower. Uncertainty: the standard error sqrt(diag((J^T J)^-1) s^2) at the solution, with
s^2 the residual variance. Everything is deterministic: the same logs give the same numbers.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from stages.common.artifacts import read_mcap
from stages.common.errors import InputError
from stages.common.hand_sim import PARAMS, ControlSim, HandDynamics, load_model, nominal_dynamics
from stages.common.policy_obs import actuated_qpos_addresses
from stages.common.scene_check import scene_pair

NP = len(PARAMS)
# bounds on each parameter relative to its nominal value (kp, kv scale; damping, armature, friction factor)
LOWER = np.array([0.2, 0.1, 0.05, 0.05, 0.0])
UPPER = np.array([5.0, 10.0, 20.0, 20.0, 20.0])
# refits of a joint left in a wrong minimum: (kp, kv) scale starts, damping/armature/friction nominal
RESTARTS = ((0.5, 0.5), (2.0, 2.0), (0.5, 2.0), (2.0, 0.5))
OUTLIER = 3.0


@dataclass
class Log:
    path: Path
    targets: np.ndarray  # (K, nu) sent
    q: np.ndarray  # (K, nu) measured
    effort: np.ndarray  # (K, J) measured
    dt: float
    decimation: int
    qpos0: np.ndarray


@dataclass
class Fit:
    dynamics: HandDynamics
    nominal: HandDynamics
    std: dict  # parameter -> (J,) standard errors (same units as the parameter)
    cost: float
    cost_nominal: float
    delay_costs: dict  # delay -> final (or screening) cost
    nfev: int
    rms: dict  # q/effort rms errors before (nominal, delay 0) and after
    restarted: list  # joints (hand actuator index) refitted from RESTARTS


def read_logs(paths: Sequence[str | Path], scene: str | Path) -> tuple[list[Log], object]:
    """The logs' sent targets and measured responses (replays or runs), on the scene's model."""
    m = load_model(scene, free_air=True)
    scene_hand = (scene_pair(scene) or (None, None))[1]
    logs, hands = [], {}
    for p in paths:
        art = read_mcap(p, "deploy_log")
        # two hands can have the same joint count (LEAP's and Allegro's 16): the log's hand names it
        hand = art.meta.get("hand")
        if scene_hand is not None and hand is not None and hand != scene_hand:
            raise InputError(p, "meta.hand", f"is {hand!r}; the scene {scene} is the {scene_hand!r} hand's")
        hands.setdefault(hand, p)
        if len(hands) > 1:
            h0, p0 = next(iter(hands.items()))
            raise InputError(p, "meta.hand", f"is {hand!r}, where {p0} is {h0!r}: fit one hand's logs at a time")
        tick = art.data["/deploy/tick"]
        targets, q, e = (np.asarray(tick[k], np.float64) for k in ("target", "q", "effort"))
        if art.meta.get("dry_run"):
            raise InputError(p, "meta.dry_run", "is true: nothing was sent, there is no response to fit")
        if targets.shape[1] != m.nu:
            raise InputError(p, "/deploy/tick.target", f"has {targets.shape[1]} joints; the scene {scene} has {m.nu}")
        if not np.all(np.isfinite(e)):
            raise InputError(p, "/deploy/tick.effort", "has NaN: sysid needs the servos' measured torque (current)")
        if len(targets) < 10:
            raise InputError(p, "/deploy/tick", f"has {len(targets)} ticks; expected >= 10")
        qpos0 = m.qpos0.copy()
        qpos0[actuated_qpos_addresses(m)] = q[0]
        logs.append(Log(Path(p), targets, q, e, float(art.meta.get("dt_s", m.opt.timestep)),
                        int(art.meta.get("decimation", 4)), qpos0))
    periods = {round(lg.dt * lg.decimation, 9) for lg in logs}
    if len(periods) != 1:
        raise InputError(paths[0], "meta.period_s", f"differs between the logs ({sorted(periods)}); fit one rate at a time")
    return logs, m


class Problem:
    def __init__(self, logs: list[Log], m, sigma_q: float = 0.005, sigma_effort: float = 0.005):
        self.logs = logs
        self.sim = ControlSim(copy.deepcopy(m), logs[0].dt, logs[0].decimation)  # the caller's model stays as it is
        self.nominal = nominal_dynamics(m)
        self.J = self.nominal.num_joints
        self.sigma_q, self.sigma_effort = sigma_q, sigma_effort
        self.nfev = 0

    def dynamics(self, x: np.ndarray, delay: int) -> HandDynamics:
        x = x.reshape(self.J, NP)
        n = self.nominal
        return HandDynamics(x[:, 0] * n.kp_scale, x[:, 1] * n.kd_scale, x[:, 2] * n.damping, x[:, 3] * n.armature,
                            x[:, 4] * n.frictionloss, delay)

    def simulate(self, dyn: HandDynamics, log: Log) -> tuple[np.ndarray, np.ndarray]:
        self.sim.set_dynamics(dyn)
        return self.sim.replay(log.qpos0, log.targets)

    def residuals(self, x: np.ndarray, delay: int) -> np.ndarray:
        """Joint-major: for joint j, every log's position then effort residuals."""
        self.nfev += 1
        dyn = self.dynamics(x, delay)
        per_joint = [[] for _ in range(self.J)]
        for log in self.logs:
            q, e = self.simulate(dyn, log)
            dq = (q[:, 6:] - log.q[:, 6:]) / self.sigma_q
            de = (e - log.effort) / self.sigma_effort
            for j in range(self.J):
                per_joint[j] += [dq[:, j], de[:, j]]
        return np.concatenate([np.concatenate(r) for r in per_joint])

    def sparsity(self):
        rows_per_joint = sum(2 * len(lg.targets) for lg in self.logs)
        S = lil_matrix((rows_per_joint * self.J, NP * self.J), dtype=int)
        for j in range(self.J):
            S[j * rows_per_joint:(j + 1) * rows_per_joint, j * NP:(j + 1) * NP] = 1
        return S

    def joint_costs(self, fun: np.ndarray) -> np.ndarray:
        """Per joint, half the sum of its squared residuals (``fun`` from ``residuals``)."""
        return 0.5 * np.sum(fun.reshape(self.J, -1) ** 2, axis=1)

    def solve(self, delay: int, x0: np.ndarray, max_nfev: int | None = None):
        lo, hi = np.tile(LOWER, self.J), np.tile(UPPER, self.J)
        return least_squares(self.residuals, np.clip(x0, lo + 1e-9, hi - 1e-9), args=(delay,), bounds=(lo, hi),
                             jac_sparsity=self.sparsity(), x_scale="jac", method="trf", diff_step=1e-3,
                             max_nfev=max_nfev, xtol=1e-8, ftol=1e-10, gtol=1e-10)


def _rms(p: Problem, dyn: HandDynamics) -> tuple[float, float]:
    dq, de = [], []
    for log in p.logs:
        q, e = p.simulate(dyn, log)
        dq.append((q[:, 6:] - log.q[:, 6:]).ravel())
        de.append((e - log.effort).ravel())
    return float(np.sqrt(np.mean(np.concatenate(dq) ** 2))), float(np.sqrt(np.mean(np.concatenate(de) ** 2)))


def restart_outliers(p: Problem, delay: int, r, max_nfev: int | None):
    """``r`` with the joints left far above the median joint's cost refitted from ``RESTARTS``, and
    those joints."""
    cost = p.joint_costs(r.fun)
    rows = len(r.fun) // p.J
    bad = np.flatnonzero(cost > OUTLIER * np.median(cost) + 1e-6 * rows)
    if not len(bad):
        return r, []
    x = r.x.reshape(p.J, NP).copy()
    best = cost.copy()
    for kp, kv in RESTARTS:
        x0 = r.x.reshape(p.J, NP).copy()
        x0[bad] = (kp, kv, 1.0, 1.0, 1.0)
        t = p.solve(delay, x0.ravel(), None if max_nfev is None else max(max_nfev // 2, 5))
        c = p.joint_costs(t.fun)
        better = bad[c[bad] < best[bad]]
        x[better], best[better] = t.x.reshape(p.J, NP)[better], c[better]
    refined = p.solve(delay, x.ravel(), max_nfev)
    return (refined if refined.cost < r.cost else r), [int(j) for j in bad]


def fit(logs: list[Log], m, max_delay: int = 4, sigma_q: float = 0.005, sigma_effort: float = 0.005,
        max_nfev: int = 60) -> Fit:
    p = Problem(logs, m, sigma_q, sigma_effort)
    x_nom = np.ones(p.J * NP)
    screen = {d: 0.5 * float(np.sum(p.residuals(x_nom, d) ** 2)) for d in range(max_delay + 1)}
    best = min(screen, key=screen.get)
    first, restarted = restart_outliers(p, best, p.solve(best, x_nom, max_nfev), max_nfev)
    res = {best: first}
    for d in (best - 1, best + 1):
        if 0 <= d <= max_delay:
            res[d] = p.solve(d, res[best].x, max_nfev // 2)
    delay = min(res, key=lambda d: res[d].cost)
    r = res[delay]
    dyn = p.dynamics(r.x, delay)
    jac = r.jac.toarray() if hasattr(r.jac, "toarray") else np.asarray(r.jac)
    dof = max(len(r.fun) - len(r.x), 1)
    s2 = 2.0 * r.cost / dof
    cov = np.linalg.pinv(jac.T @ jac) * s2
    std_x = np.sqrt(np.clip(np.diag(cov), 0.0, None)).reshape(p.J, NP)
    n = p.nominal
    nominal_values = np.stack([n.kp_scale, n.kd_scale, n.damping, n.armature, n.frictionloss], 1)
    std = {name: std_x[:, i] * nominal_values[:, i] for i, name in enumerate(PARAMS)}
    before = _rms(p, n)
    after = _rms(p, dyn)
    delay_costs = {int(d): float(res[d].cost) if d in res else float(c) for d, c in screen.items()}
    return Fit(dyn, n, std, float(r.cost), screen[0], delay_costs, p.nfev,
               {"q_before_rad": before[0], "q_after_rad": after[0], "effort_before_nm": before[1],
                "effort_after_nm": after[1]}, restarted)


def simulate_both(logs: list[Log], m, result: Fit, which: int = 0):
    """(q nominal, q fitted) of log ``which``, for the plot."""
    p = Problem(logs, m)
    return p.simulate(result.nominal, logs[which])[0], p.simulate(result.dynamics, logs[which])[0]
