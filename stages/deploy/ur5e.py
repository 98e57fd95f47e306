"""The ``ur5e`` arm backend: a UR5e carrying the hand, through ``ur-rtde`` (RTDE Control/Receive
interfaces), with the policy's wrist targets turned into arm joint targets by differential IK.

Kinematics: a Pinocchio model built here from Universal Robots' published Denavit-Hartenberg
table of the UR5e (standard DH, link i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)):

    a     = 0, -0.425, -0.3922, 0, 0, 0            [m]
    d     = 0.1625, 0, 0, 0.1333, 0.0997, 0.0996   [m]
    alpha = pi/2, 0, 0, pi/2, -pi/2, 0             [rad]

Frame 0 is the DH base frame, frame 6 the tool flange. Limits from the UR5e technical
specification: every joint +-360 deg, 180 deg/s (``UR5E_Q_LIMIT``, ``UR5E_QD_LIMIT``); a lab may
narrow them (``q_lo``/``q_hi``, ``qd_max``), never widen them.

Frames: the simulator's 6 wrist coordinates (t, r) put the wrist frame (body ``wrist_link_rz``)
at p = R0 t, R = R0 Rx(rx) Ry(ry) Rz(rz) in the world (R0: the wrist chain's mount, body
``wrist_link_tx``'s rotation in the scene). The arm's base sits at ``base_pose`` in the world
and the wrist frame at ``flange_to_wrist`` in the flange frame (both position + quaternion wxyz,
from the lab's calibration). A wrist target becomes a flange target inv(W_T_B) W_T_P inv(F_T_P);
a reading is the forward kinematics of the measured joints mapped back the same way, its angles
unwrapped to be nearest the last target (so a wrist turned more than pi reads continuously).

Each tick ``send`` runs a few damped least-squares steps (error log6(T(q)^-1 T*) in the flange
frame) from the last commanded joints, clamps the change to ``qd_max`` x period and the result to
the joint limits, and sends it with ``servoJ(q, 0, 0, period, lookahead, gain)`` (speed and
acceleration are unused by servoJ; lookahead 0.03-0.2 s, gain 100-2000). ``start`` solves the
first target fully from the measured joints and moves there with ``moveJ`` at ``start_speed``;
``stop`` ends servo mode (``servoStop``), stops the control script and disconnects. A dry run
connects the receive interface only: nothing moves. Each tick's measured and commanded arm
joints go to the log (``log_rows``: ``/arm/ur5e``).
"""

from __future__ import annotations

import numpy as np

from stages.common.errors import InputError
from stages.common.models.scene import chain_pose, chain_qpos

# UR5e standard DH parameters (Universal Robots, "Parameters for calculations of kinematics and dynamics")
UR5E_DH_A = (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0)
UR5E_DH_D = (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996)
UR5E_DH_ALPHA = (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0)
UR5E_Q_LIMIT = 2 * np.pi  # +-360 deg, every joint
UR5E_QD_LIMIT = np.pi  # 180 deg/s, every joint
SERVOJ_LOOKAHEAD = (0.03, 0.2)  # s, ur-rtde's documented range
SERVOJ_GAIN = (100.0, 2000.0)


def _dh_link(a: float, d: float, alpha: float):
    """The fixed part of a DH link after its joint rotation: Tz(d) Tx(a) Rx(alpha)."""
    import pinocchio as pin

    ca, sa = np.cos(alpha), np.sin(alpha)
    R = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    return pin.SE3(R, np.array([a, 0.0, d]))


def ur5e_model(q_lo: np.ndarray, q_hi: np.ndarray, qd_max: np.ndarray):
    """(Pinocchio model, flange frame id): six revolute-z joints placed by the DH table."""
    import pinocchio as pin

    model = pin.Model()
    model.name = "ur5e"
    parent, placement = 0, pin.SE3.Identity()
    for i in range(6):
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i + 1}", np.array([1e3]),
                             np.array([qd_max[i]]), np.array([q_lo[i]]), np.array([q_hi[i]]))
        model.appendBodyToJoint(jid, pin.Inertia.FromSphere(1.0, 0.05), pin.SE3.Identity())
        parent, placement = jid, _dh_link(UR5E_DH_A[i], UR5E_DH_D[i], UR5E_DH_ALPHA[i])
    fid = model.addFrame(pin.Frame("flange", parent, placement, pin.FrameType.OP_FRAME))
    return model, fid


class UR5eKinematics:
    """Forward kinematics and differential IK of the flange in the base frame, within limits."""

    def __init__(self, q_lo=None, q_hi=None, qd_max=None, damping: float = 1e-4):
        import pinocchio as pin

        self.q_lo = np.full(6, -UR5E_Q_LIMIT) if q_lo is None else np.asarray(q_lo, np.float64)
        self.q_hi = np.full(6, UR5E_Q_LIMIT) if q_hi is None else np.asarray(q_hi, np.float64)
        self.qd_max = np.full(6, UR5E_QD_LIMIT) if qd_max is None else np.broadcast_to(
            np.asarray(qd_max, np.float64), (6,)).copy()
        if np.any(self.q_lo < -UR5E_Q_LIMIT - 1e-9) or np.any(self.q_hi > UR5E_Q_LIMIT + 1e-9) or np.any(
                self.q_lo >= self.q_hi):
            raise InputError(None, "ur5e joint limits", f"must lie within +-{UR5E_Q_LIMIT:.4f} rad with lo < hi")
        if np.any(self.qd_max <= 0) or np.any(self.qd_max > UR5E_QD_LIMIT + 1e-9):
            raise InputError(None, "ur5e speed limit", f"must be in (0, {UR5E_QD_LIMIT:.4f}] rad/s")
        self.pin = pin
        self.model, self.fid = ur5e_model(self.q_lo, self.q_hi, self.qd_max)
        self.data = self.model.createData()
        self.damping = float(damping)

    def fk(self, q: np.ndarray):
        """Flange pose (pin.SE3) in the base frame."""
        pin = self.pin
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, np.float64))
        return self.data.oMf[self.fid].copy()

    def _dls(self, q: np.ndarray, target) -> tuple[np.ndarray, float]:
        """One damped least-squares step towards ``target``: (dq, |error|)."""
        pin = self.pin
        pin.framesForwardKinematics(self.model, self.data, q)
        err = pin.log6(self.data.oMf[self.fid].actInv(target)).vector
        J = pin.computeFrameJacobian(self.model, self.data, q, self.fid, pin.ReferenceFrame.LOCAL)
        dq = J.T @ np.linalg.solve(J @ J.T + self.damping * np.eye(6), err)
        return dq, float(np.linalg.norm(err))

    def step(self, q: np.ndarray, target, dt: float, iters: int = 4) -> np.ndarray:
        """Joints moving from ``q`` towards the flange pose ``target`` in one control period
        ``dt``: at most ``qd_max`` dt per joint, within the joint limits."""
        q0 = np.asarray(q, np.float64)
        qn = q0.copy()
        budget = self.qd_max * dt
        for _ in range(iters):
            dq, e = self._dls(qn, target)
            if e < 1e-10:
                break
            qn = np.clip(q0 + np.clip(qn + dq - q0, -budget, budget), self.q_lo, self.q_hi)
        return qn

    def solve(self, q: np.ndarray, target, tol: float = 1e-7, max_iter: int = 200) -> tuple[np.ndarray, float]:
        """Joints reaching ``target`` from ``q`` without a speed limit (within the position
        limits, steps of at most 0.2 rad): (q, remaining |log6 error|)."""
        qn = np.asarray(q, np.float64).copy()
        e = np.inf
        for _ in range(max_iter):
            dq, e = self._dls(qn, target)
            if e < tol:
                break
            scale = min(1.0, 0.2 / max(np.abs(dq).max(), 1e-12))
            qn = np.clip(qn + scale * dq, self.q_lo, self.q_hi)
        return qn, e


def pose_se3(pose, what: str):
    """pin.SE3 of (x, y, z, qw, qx, qy, qz)."""
    import pinocchio as pin

    from stages.common.geometry import quat_to_mat

    p = np.asarray(pose, np.float64).reshape(-1)
    if p.shape != (7,) or not np.all(np.isfinite(p)) or abs(np.linalg.norm(p[3:]) - 1.0) > 1e-3:
        raise InputError(None, what, "must be 7 finite numbers: x y z [m] then a unit quaternion qw qx qy qz")
    if np.abs(p[:3]).max() > 5.0:
        raise InputError(None, what, f"position {p[:3].tolist()} is beyond 5 m (millimetres given as metres?)")
    return pin.SE3(quat_to_mat(p[3:] / np.linalg.norm(p[3:])), p[:3].copy())


class WristFrames:
    """The simulator's wrist coordinates <-> the flange pose in the arm's base frame."""

    def __init__(self, R0: np.ndarray, base_pose, flange_to_wrist):
        self.R0 = np.asarray(R0, np.float64)
        self.W_T_B = pose_se3(base_pose, "ur5e base pose")
        self.F_T_P = pose_se3(flange_to_wrist, "ur5e flange-to-wrist pose")

    def flange_target(self, wrist: np.ndarray):
        import pinocchio as pin

        p, R = chain_pose(wrist, self.R0)
        W_T_P = pin.SE3(R, p)
        return self.W_T_B.inverse() * W_T_P * self.F_T_P.inverse()

    def wrist(self, B_T_F, near: np.ndarray | None = None) -> np.ndarray:
        """Wrist coordinates of the flange pose; angles nearest ``near`` (either Euler solution,
        each angle modulo 2 pi)."""
        W_T_P = self.W_T_B * B_T_F * self.F_T_P
        w = chain_qpos(W_T_P.translation, W_T_P.rotation, self.R0)
        t, r = w[:3], w[3:]
        if near is None:
            return w
        near = np.asarray(near, np.float64)[3:6]
        alt = np.array([r[0] + np.pi, np.pi - r[1], r[2] + np.pi])  # the same rotation
        best = None
        for cand in (r, alt):
            c = near + (cand - near + np.pi) % (2 * np.pi) - np.pi
            if best is None or np.abs(c - near).sum() < np.abs(best - near).sum():
                best = c
        return np.r_[t, best]


class UR5eArm:
    """The arm part of a ``Composite`` robot: ``start/read/send/stop/config`` in wrist coordinates."""

    def __init__(self, host: str, clock, R0: np.ndarray, base_pose, flange_to_wrist, period: float,
                 q_lo=None, q_hi=None, qd_max=None, lookahead: float = 0.1, gain: float = 300.0,
                 start_speed: float = 0.3, start_accel: float = 0.5, frequency: float = 500.0,
                 dry_run: bool = False):
        if not SERVOJ_LOOKAHEAD[0] <= lookahead <= SERVOJ_LOOKAHEAD[1]:
            raise InputError(None, "ur5e lookahead", f"is {lookahead}; servoJ takes {SERVOJ_LOOKAHEAD} s")
        if not SERVOJ_GAIN[0] <= gain <= SERVOJ_GAIN[1]:
            raise InputError(None, "ur5e gain", f"is {gain}; servoJ takes {SERVOJ_GAIN}")
        self.host, self.clock, self.period = str(host), clock, float(period)
        self.kin = UR5eKinematics(q_lo, q_hi, qd_max)
        self.frames = WristFrames(R0, base_pose, flange_to_wrist)
        self.base_pose, self.flange_to_wrist = np.asarray(base_pose, float), np.asarray(flange_to_wrist, float)
        self.lookahead, self.gain = float(lookahead), float(gain)
        self.start_speed, self.start_accel = float(start_speed), float(start_accel)
        self.frequency, self.dry_run = float(frequency), bool(dry_run)
        self.control = self.receive = None
        self.q_cmd = None
        self.last_wrist = None
        self._measured = None  # (t, q) of the last read, for log_rows

    def config(self) -> dict:
        return {"arm": "ur5e", "host": self.host, "rtde_frequency_hz": self.frequency, "dh_a": list(UR5E_DH_A),
                "dh_d": list(UR5E_DH_D), "dh_alpha": list(UR5E_DH_ALPHA), "q_lo": self.kin.q_lo, "q_hi": self.kin.q_hi,
                "qd_max": self.kin.qd_max, "base_pose": self.base_pose, "flange_to_wrist": self.flange_to_wrist,
                "servoj_lookahead_s": self.lookahead, "servoj_gain": self.gain, "start_speed": self.start_speed,
                "dry_run": self.dry_run}

    def _connect(self) -> None:
        try:
            import rtde_receive
        except ImportError:
            raise InputError(None, "--arm ur5e", "needs ur-rtde (pip install 'regrind[hardware]')") from None
        try:
            self.receive = rtde_receive.RTDEReceiveInterface(self.host, self.frequency)
            if not self.dry_run:
                import rtde_control

                self.control = rtde_control.RTDEControlInterface(self.host, self.frequency)
        except RuntimeError as e:
            raise InputError(f"ur5e {self.host}", None, f"cannot connect over RTDE ({e}); is the arm on and in "
                             "remote control?") from None

    def _actual_q(self) -> np.ndarray:
        if not self.receive.isConnected():
            raise InputError(f"ur5e {self.host}", None, "lost the RTDE connection")
        q = np.asarray(self.receive.getActualQ(), np.float64)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise InputError(f"ur5e {self.host}", "actual_q", f"is {q.tolist()}; expected 6 joint angles")
        return q

    def start(self, wrist: np.ndarray) -> None:
        self._connect()
        q = self._actual_q()
        if np.any(q < self.kin.q_lo - 1e-6) or np.any(q > self.kin.q_hi + 1e-6):
            raise InputError(f"ur5e {self.host}", "actual_q", f"{np.round(q, 3).tolist()} is outside the joint "
                             f"limits {np.round(self.kin.q_lo, 3).tolist()}..{np.round(self.kin.q_hi, 3).tolist()}")
        q0, err = self.kin.solve(q, self.frames.flange_target(wrist))
        if err > 1e-5:
            raise InputError(f"ur5e {self.host}", "first wrist target", f"is not reachable within the joint limits "
                             f"(pose error {err:.3g}); check the base and flange-to-wrist calibration")
        if not self.dry_run and np.abs(q0 - q).max() > 1e-4:
            self.control.moveJ(list(map(float, q0)), self.start_speed, self.start_accel, False)
        self.q_cmd = q0 if not self.dry_run else q
        self.last_wrist = np.asarray(wrist, np.float64).copy()

    def read(self) -> tuple[float, np.ndarray]:
        q = self._actual_q()
        t = self.clock.now()
        self._measured = (t, q)
        return t, self.frames.wrist(self.kin.fk(q), near=self.last_wrist)

    def log_rows(self) -> list[tuple[str, dict]]:
        """``/arm/ur5e``: the joints read this tick (getActualQ) and the joints commanded (servoJ;
        a dry run's stay at the start)."""
        if self._measured is None:
            return []
        (t, q), self._measured = self._measured, None
        return [("/arm/ur5e", {"t": t, "q_measured": q, "q_command": self.q_cmd})]

    def joint_targets(self, wrist: np.ndarray) -> np.ndarray:
        """The next arm joint targets for a wrist target (speed- and position-limited)."""
        return self.kin.step(self.q_cmd, self.frames.flange_target(wrist), self.period)

    def send(self, wrist: np.ndarray) -> None:
        q = self.joint_targets(wrist)
        self.control.servoJ(list(map(float, q)), 0.0, 0.0, self.period, self.lookahead, self.gain)
        self.q_cmd = q
        self.last_wrist = np.asarray(wrist, np.float64).copy()

    def stop(self) -> None:
        for call in (lambda: self.control.servoStop(), lambda: self.control.stopScript(),
                     lambda: self.control.disconnect(), lambda: self.receive.disconnect()):
            try:
                call()
            except Exception:  # noqa: BLE001 - stopping must reach every step even on a dead link
                pass
        self.control = self.receive = None
