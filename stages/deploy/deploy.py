"""regrind-deploy's library: set up a policy on a robot, run it or replay targets, and judge the log.

``run_policy`` and ``replay`` are what the CLI calls (and the tests); ``make_robot`` builds a
backend by name; ``excitation`` makes identification targets; ``summarize`` counts overruns,
holds and clamps and judges success with the evaluation's criterion on the logged object poses.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import mujoco
import numpy as np

from stages.common.artifacts import check_output, provenance, read_mcap, read_npz
from stages.common.errors import InputError
from stages.common.grip import reference_target_offsets
from stages.common.hand_sim import ControlSim, hand_actuators, load_model
from stages.common.policy import read_policy
from stages.common.policy_obs import TrackingIO, actuated_qpos_addresses, ctrl_limits
from stages.common.scene_check import check_policy_pair, check_reference_scene
from stages.common.task_success import judge

from . import hands
from .log import LogWriter
from .loop import control_loop
from .safety import Safety, default_max_step
from .sim import SimGaps, SimRobot

BACKENDS = ("sim", *hands.drivers())  # the simulator, then the hand drivers of stages/deploy/hands/
ARMS = ("none", "ur5e")
MOCAPS = ("natnet", "replay", "none")


@dataclass
class Setup:
    m: mujoco.MjModel
    scene: Path
    task: str
    hand: str
    dt: float
    decimation: int
    object_scale: float
    z0: float
    qpos0: np.ndarray
    env_config: dict | None = None
    io: TrackingIO | None = None
    actor: Any = None

    @property
    def period(self) -> float:
        return self.dt * self.decimation

    @property
    def actuator_names(self) -> list[str]:
        return [self.m.actuator(i).name for i in range(self.m.nu)]


def load_scene(scene: str | Path) -> mujoco.MjModel:
    scene = Path(scene)
    if not scene.is_file():
        raise InputError(scene, None, "does not exist or is not a file (a scene MJCF .xml)")
    return load_model(scene)


def policy_setup(policy: str | Path, reference: str | Path, scene: str | Path) -> Setup:
    """The bundle's actor and env config, the reference and the scene, checked against each other."""
    bundle = read_policy(policy)
    ref = read_npz(reference, "reference")
    # the pair's names (what the log records); deploy loads no hand.yaml: the scene file is the hand
    task, hand = ref.meta["task"], ref.meta["hand"]
    check_policy_pair(policy, bundle.meta, task, hand, f"the reference {reference}")
    m = load_scene(scene)
    check_reference_scene(reference, ref.meta, int(ref.data["qpos"].shape[1]), m, scene)
    cfg = bundle.meta["env_config"]
    io = TrackingIO.from_config(m, ref.data["qpos"], cfg, reference_target_offsets(m, ref.data, ref.meta, cfg["action"]))
    net = bundle.network
    if int(net["observation_size"][net["policy_obs_key"]]) != io.observation_size or int(net["action_size"]) != m.nu:
        raise InputError(policy, "meta.network.observation_size", f"is {net['observation_size']} with "
                         f"{net['action_size']} actions; the scene gives {io.observation_size} and {m.nu}")
    dt, dec = float(cfg["sim"]["dt"]), int(cfg["sim"]["decimation"])
    rate = float(ref.meta["rate_hz"])
    if abs(rate * dt - 1.0) > 1e-6:
        raise InputError(reference, "meta.rate_hz", f"is {rate}; the policy's env steps physics at {1 / dt:g} Hz, "
                         "one reference frame per physics step")
    return Setup(m, Path(scene), task, hand, dt, dec, float(cfg.get("object_scale", ref.meta["object_scale"])),
                 float(ref.data["object_pos"][0, 2]), ref.data["qpos"][0].copy(), cfg, io, bundle.actor())


def make_safety(s: Setup, stale_after: float = 0.1, safe_after: float = 0.5, need_object: bool = True,
                max_step: np.ndarray | None = None) -> Safety:
    lo, hi = ctrl_limits(s.m, bool((s.env_config or {}).get("sim", {}).get("unclamp_unlimited_hinges", True)))
    lo = np.where(np.isfinite(lo), lo, -1e3)
    hi = np.where(np.isfinite(hi), hi, 1e3)
    safe = s.qpos0[actuated_qpos_addresses(s.m)]
    return Safety(lo, hi, default_max_step(s.m.nu, s.period) if max_step is None else max_step, safe, stale_after,
                  safe_after, need_object)


def make_robot(s: Setup, backend: str, gaps: SimGaps | None = None, seed: int = 0, realtime: bool = False,
               free_air: bool = False, hardware: Mapping[str, Any] | None = None):
    """A robot by name: ``sim`` (with ``gaps``) or a hand driver's backend (`stages.deploy.hands`) with the arm
    and mocap named in ``hardware`` (``arm``: none|ur5e, ``mocap``: natnet|replay|none, and their settings)."""
    if backend == "sim":
        return SimRobot(s.scene, s.qpos0, s.dt, s.decimation, gaps, seed=seed, realtime=realtime,
                        free_air_mode=free_air)
    from .hardware import make_hardware_robot

    return make_hardware_robot(s, backend, dict(hardware or {}))


def _meta(s: Setup, command: str, backend: str, robot, safety: Safety, dry_run: bool, **extra) -> dict:
    return {"command": command, "task": s.task, "hand": s.hand, "backend": backend, "backend_config": robot.config(),
            "period_s": s.period, "dt_s": s.dt, "decimation": s.decimation, "dry_run": bool(dry_run),
            "actuator_names": s.actuator_names, "scene": str(s.scene), "object_scale": s.object_scale,
            "safety": safety.config(), **extra}


def run_policy(policy: str | Path, reference: str | Path, scene: str | Path, out: str | Path, backend: str = "sim",
               gaps: SimGaps | None = None, seed: int = 0, realtime: bool = False, dry_run: bool = False,
               steps: int | None = None, force: bool = False, hardware: Mapping[str, Any] | None = None,
               stale_after: float = 0.1, on_tick=None) -> tuple[Path, dict]:
    """One episode of the policy from the reference's first frame; returns (log path, summary)."""
    check_output(out, force, ".mcap", inputs=[policy, reference, scene], kind="deploy_log")
    s = policy_setup(policy, reference, scene)
    robot = make_robot(s, backend, gaps, seed, realtime,
                       hardware={**(hardware or {}), "dry_run": dry_run})
    arm = (hardware or {}).get("arm", "none") not in (None, "none")
    safety = make_safety(s, stale_after=stale_after, max_step=default_max_step(s.m.nu, s.period, arm))
    prov = provenance("deploy", {"command": "run", "backend": backend, "steps": steps, "dry_run": dry_run,
                                 "realtime": realtime}, [policy, reference, scene], seed)
    log = LogWriter(out, prov, _meta(s, "run", backend, robot, safety, dry_run, policy=str(policy),
                                     reference=str(reference)), force=force)
    return _finish(log, s, lambda: control_loop(robot, safety, log, s.period, io=s.io, actor=s.actor, steps=steps,
                                                dry_run=dry_run, on_tick=on_tick))


def _finish(log: LogWriter, s: Setup, loop) -> tuple[Path, dict]:
    try:
        res = loop()
    except BaseException:
        log.finish({"stop_reason": "error"})
        raise
    summary = summarize_rows(log.rows, s, res.stop_reason)
    path = log.finish({"stop_reason": res.stop_reason, "summary": summary})
    return path, summary


def summarize_rows(rows: Mapping[str, list[dict]], s: Setup, stop_reason: str) -> dict:
    ticks = rows.get("/deploy/tick", [])
    n = len(ticks)
    over = sum(bool(r["overrun"]) for r in ticks)
    compute = np.array([r["compute_s"] for r in ticks]) if n else np.zeros(1)
    out = {"ticks": n, "overruns": over, "overrun_rate": over / max(n, 1),
           "hold_ticks": sum(r["mode"] in ("hold", "safe") for r in ticks),
           "clamped_ticks": sum(int(r["clamped"]) > 0 for r in ticks),
           "compute_s_mean": float(compute.mean()), "compute_s_max": float(compute.max()), "stop_reason": stop_reason}
    pos = np.array([r["object_pos"] for r in ticks], dtype=np.float64) if n else np.zeros((0, 3))
    ok = np.all(np.isfinite(pos), axis=1) if n else np.zeros(0, bool)
    if ok.sum() >= 2 and s.io is not None:  # a policy run: judge it with the evaluation's criterion
        quat = np.array([r["object_quat"] for r in ticks], dtype=np.float64)[ok]
        th = np.array([r["object_joint"] for r in ticks], dtype=np.float64)[ok]
        success_cfg = (s.env_config or {}).get("success")
        out["success"] = judge(s.task, pos[ok], quat, th, s.object_scale, success_cfg, z0=s.z0)
        truth = rows.get("/sim/truth")
        if truth:
            out["success_true"] = judge(s.task, np.array([r["object_pos"] for r in truth]),
                                        np.array([r["object_quat"] for r in truth]),
                                        np.array([r["object_joint"] for r in truth]), s.object_scale, success_cfg,
                                        z0=s.z0)
    return out


# ------------------------------------------------------------------------------------ replay


def excitation(q_center: np.ndarray, lo: np.ndarray, hi: np.ndarray, period: float, duration: float = 6.0,
               amplitude: float = 0.25, settle: float = 0.5, seed: int = 0, freqs=(0.4, 0.9, 1.7, 2.9, 4.3),
               m: mujoco.MjModel | None = None, qpos0: np.ndarray | None = None, clearance: float = 0.002,
               force_fraction: float = 0.5) -> np.ndarray:
    """Identification targets (K, nu): the wrist held, each hand joint a multisine of ``freqs`` [Hz]
    with random phases around ``q_center`` (peak ``amplitude`` rad), inside the joint range, after
    ``settle`` s at rest. Given the model ``m`` (the free-air model, and the full ``qpos0``), the
    amplitude of a joint is reduced until (1) its links come within ``clearance`` of no other link
    of the hand (identification is of the joints alone, not of fingers pushing each other) and (2)
    its servo, simulated with the model's own dynamics, stays below ``force_fraction`` of its force
    limit at every physics step. (2) keeps the response a smooth function of the dynamics: a
    servo at its limit drops out of MuJoCo's implicit integration (``mjd_actuator_vel`` skips
    clamped actuators), so crossing the limit makes the simulated response jump, and a fit of
    gains that pass the limit finds cliffs and false minima."""
    rng = np.random.default_rng(seed)
    q_center = np.asarray(q_center, np.float64)
    nu = len(q_center)
    K = int(round((settle + duration) / period))
    t = np.arange(K) * period - settle
    freqs = np.asarray(freqs, np.float64)
    phase = rng.uniform(0, 2 * np.pi, (nu - 6, len(freqs)))
    wave = np.sin(2 * np.pi * freqs[None, None, :] * np.maximum(t, 0)[:, None, None] + phase[None]) - np.sin(phase)[None]
    wave = wave.sum(-1) / len(freqs)
    margin = 0.05
    c = np.clip(q_center[6:], lo[6:] + amplitude + margin, hi[6:] - amplitude - margin)
    c = np.where(hi[6:] - lo[6:] > 2 * (amplitude + margin), c, 0.5 * (lo[6:] + hi[6:]))
    amp = np.full(nu - 6, float(amplitude))

    def build():
        u = np.repeat(q_center[None], K, axis=0)
        u[:, 6:] = c + amp * wave
        return np.clip(u, lo, hi)

    u = build()
    for _ in range(20 if m is not None else 0):
        touching = _self_contacts(m, qpos0, u, clearance)
        ratio = _peak_force_ratio(m, qpos0, u, period) / force_fraction
        if not touching and np.all(ratio <= 1.0):
            break
        shrink = np.where(ratio > 1.0, np.clip(0.95 / np.maximum(ratio, 1e-9), 0.5, 0.9), 1.0)
        shrink[sorted(touching)] = np.minimum(shrink[sorted(touching)], 0.7)
        amp *= shrink
        u = build()
    return u


def _peak_force_ratio(m: mujoco.MjModel, qpos0: np.ndarray, u: np.ndarray, period: float) -> np.ndarray:
    """Per hand joint, the largest |servo force| / force limit over every physics step when the
    targets ``u`` are sent at ``period`` to the model's own dynamics (0 where not force-limited)."""
    m = copy.deepcopy(m)
    sim = ControlSim(m, m.opt.timestep, max(1, int(round(period / m.opt.timestep))))
    acts = hand_actuators(m)
    limit = np.where(m.actuator_forcelimited[acts] > 0, np.abs(m.actuator_forcerange[acts]).max(1), np.inf)
    peak = np.zeros(len(acts))

    def track():
        np.maximum(peak, np.abs(sim.d.actuator_force[acts]), out=peak)

    sim.reset(qpos0, u[0])
    for k in range(len(u)):
        sim.command(u[k])
        sim.advance(track)
    return peak / limit


def _self_contacts(m: mujoco.MjModel, qpos0: np.ndarray, u: np.ndarray, clearance: float) -> set[int]:
    """Hand joints (index among the hand actuators) whose links come within ``clearance`` of another
    robot link when the joints sit at the targets ``u`` (kinematics only, margins inflated)."""
    d = mujoco.MjData(m)
    qadr = actuated_qpos_addresses(m)
    margin = m.geom_margin.copy()
    m.geom_margin[:] = margin + clearance
    hand_joint_of_body = {}
    for a in range(6, m.nu):
        b = m.jnt_bodyid[m.actuator_trnid[a, 0]]
        hand_joint_of_body.setdefault(int(b), []).append(a - 6)
    touching: set[int] = set()
    try:
        for k in range(0, len(u), 2):
            d.qpos[:] = qpos0
            d.qpos[qadr] = u[k]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
            for c in d.contact[:d.ncon]:
                for g in (c.geom1, c.geom2):
                    b = int(m.geom_bodyid[g])
                    while b > 0:  # the joints of this link and of every link above it
                        touching.update(hand_joint_of_body.get(b, []))
                        b = int(m.body_parentid[b])
    finally:
        m.geom_margin[:] = margin
    return touching


def replay_setup(source: str | Path, scene: str | Path) -> tuple[Setup, np.ndarray | None]:
    """A scene set-up for replaying: from a deploy log (its sent targets) or a reference (excitation)."""
    source = Path(source)
    m = load_scene(scene)
    if source.suffix.lower() == ".mcap":
        art = read_mcap(source, "deploy_log")
        meta = art.meta
        targets = np.asarray(art.data["/deploy/tick"]["target"], np.float64)
        if targets.shape[1] != m.nu:
            raise InputError(source, "/deploy/tick.target", f"has {targets.shape[1]} joints; the scene has {m.nu}")
        qpos0 = m.qpos0.copy()
        qpos0[actuated_qpos_addresses(m)] = targets[0]
        s = Setup(m, Path(scene), meta["task"], meta["hand"], float(meta.get("dt_s", m.opt.timestep)),
                  int(meta.get("decimation", 4)), float(meta.get("object_scale", 1.0)), 0.0, qpos0)
        return s, targets
    ref = read_npz(source, "reference")
    dt = 1.0 / float(ref.meta["rate_hz"])
    s = Setup(m, Path(scene), ref.meta["task"], ref.meta["hand"], dt, max(1, int(round((1 / 30) / dt))),
              float(ref.meta["object_scale"]), float(ref.data["object_pos"][0, 2]), ref.data["qpos"][0].copy())
    return s, None


def replay(source: str | Path, scene: str | Path, out: str | Path, backend: str = "sim", gaps: SimGaps | None = None,
           seed: int = 0, realtime: bool = False, dry_run: bool = False, force: bool = False,
           duration: float = 6.0, amplitude: float = 0.25, force_fraction: float = 0.5,
           hardware: Mapping[str, Any] | None = None) -> tuple[Path, dict]:
    """Send targets open loop with the hand in free air and log the responses (for regrind-sysid):
    a deploy log's sent targets, or an excitation around a reference's first pose."""
    check_output(out, force, ".mcap", inputs=[source, scene], kind="deploy_log")
    s, targets = replay_setup(source, scene)
    lo, hi = ctrl_limits(s.m)
    lo, hi = np.where(np.isfinite(lo), lo, -1e3), np.where(np.isfinite(hi), hi, 1e3)
    if targets is None:
        free = load_model(scene, free_air=True)
        targets = excitation(s.qpos0[actuated_qpos_addresses(s.m)], lo, hi, s.period, duration, amplitude, seed=seed,
                             m=free, qpos0=s.qpos0, force_fraction=force_fraction)
    robot = make_robot(s, backend, gaps, seed, realtime, free_air=True,
                       hardware={**(hardware or {}), "dry_run": dry_run})
    # replay is open loop: no mocap needed; the rate limit must let the recorded targets through
    safety = make_safety(s, need_object=False, max_step=np.full(s.m.nu, 1e3))
    prov = provenance("deploy", {"command": "replay", "backend": backend, "duration": duration,
                                 "amplitude": amplitude, "force_fraction": force_fraction, "dry_run": dry_run},
                      [source, scene], seed)
    log = LogWriter(out, prov, _meta(s, "replay", backend, robot, safety, dry_run, source=str(source)), force=force)
    return _finish(log, s, lambda: control_loop(robot, safety, log, s.period, targets=targets, dry_run=dry_run))
