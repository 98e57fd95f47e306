"""An open-loop feedforward for a reference: per-frame offsets of the actuators' targets that carry
the object along the demo in the tracking env's own physics, with no policy.

A kinematic reference puts the fingertips where the human's were, on the object's surface; PD
position control then presses with nothing (a MuJoCo contact pushes only inside its margin), and
the object slides out of the grip at the lift (README "Why the replayed reference drops the
object"). The feedforward is what the targets must be instead, found by searching in simulation:
a receding-horizon cross-entropy search over the offsets, within the residual's range (+-alpha per
actuator), in plain MuJoCo on the env's model at nominal physics (`stages.env.plain.PlainEnv`).

The offsets are piecewise linear in knots every ``knot`` policy steps, from ``lead_s`` before the
pickup (zero there and before). Each stage samples the next ``horizon`` knots from the state the
committed knots reached, scores a sample by its mean object keypoint error over their span (capped
at ``cap`` per step, no termination, so that a drop still has a slope) plus a small pull towards
zero, refits the sampling distribution to the best six (``iters`` times), commits the first knot's
span of the best mean and moves on. The env adds the result to its reference targets
(`stages.common.grip.reference_target_offsets`), the policy's residual on top.

Deterministic: one seeded generator, float64 physics; the same reference, scene, recipe and seed
give the same offsets on a machine.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from stages.env.plain import PlainEnv

ELITES = 6  # samples a stage refits its distribution to


@dataclass(frozen=True)
class FeedforwardConfig:
    knot: int = 4          # policy steps between knots
    horizon: int = 8       # knots each stage searches
    samples: int = 64      # sampled knot sequences per iteration (the first is the current mean)
    iters: int = 6         # refits per stage
    lead_s: float = 0.75   # [s] the search starts this long before the pickup (the approach needs none)
    seed: int = 0
    cap: float = 0.1       # [m] a step's keypoint error counts at most this much
    sd0: float = 0.5       # the sampling spread at a stage's start, in units of alpha
    reg: float = 0.002     # weight of the mean squared knot (units of alpha) against the error [m]
    lost: float = 0.3      # [m] the search stops once the object is this far off (nothing left to hold)

    @classmethod
    def from_env_config(cls, section, **overrides) -> FeedforwardConfig:
        """The env recipe's ``feedforward`` section, then ``overrides`` (those not None)."""
        fields = {k: section[k] for k in cls.__dataclass_fields__ if section is not None and k in section}
        fields.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**fields)


@dataclass
class Feedforward:
    offsets: np.ndarray        # (N, nu) committed per-step offsets from start_step [rad, m]
    start_step: int            # first policy step the offsets act on
    error: np.ndarray          # (N,) per-step keypoint error with the offsets [m] (nominal physics)
    zero_error: np.ndarray     # (steps,) the same without them (no termination) [m]


def start_step(env: PlainEnv, lead_s: float) -> int:
    """The policy step ``lead_s`` before the pickup (0 at the earliest)."""
    return max(0, env.pickup_step - int(round(lead_s / env.env.dt)))


def search(env: PlainEnv, cfg: FeedforwardConfig, progress: Callable[[int, int], None] | None = None) -> Feedforward:
    """The receding-horizon search (module docstring); ``progress(step, steps)`` after each stage."""
    rng = np.random.default_rng(cfg.seed)
    nu = env.m.nu
    start = start_step(env, cfg.lead_s)
    zero = env.rollout(env.reset(), 0, np.zeros((env.steps, nu)), terminate=False)
    snap = env.reset()
    if start > 0:
        env.rollout(snap, 0, np.zeros((start, nu)), terminate=False)
        snap = env.snapshot()
    knot, horizon = cfg.knot, cfg.horizon
    last, errs, segs, n = np.zeros(nu), [], [], start  # last: the last committed knot
    w = np.arange(1, horizon * knot + 1) / knot  # in knots from the last committed one
    idx = np.minimum(np.floor(w).astype(int), horizon)
    frac = (w - np.floor(w))[:, None]

    def offsets(last, P, span):
        kn = np.vstack([last[None], np.clip(P, -1, 1)])
        return ((1 - frac) * kn[idx] + frac * kn[np.minimum(idx + 1, horizon)])[:span] * env.alpha

    mu = np.zeros((horizon, nu))
    while n < env.steps:
        span = min(horizon * knot, env.steps - n)
        sd = np.full((horizon, nu), cfg.sd0)
        for _ in range(cfg.iters):
            P = mu[None] + sd[None] * rng.standard_normal((cfg.samples, horizon, nu))
            P[0] = mu
            cost = [np.minimum(env.rollout(snap, n, offsets(last, p, span), terminate=False), cfg.cap).mean()
                    + cfg.reg * np.mean(np.clip(p, -1, 1) ** 2) for p in P]
            elite = P[np.argsort(cost)[:ELITES]]
            mu, sd = 0.3 * mu + 0.7 * elite.mean(0), 0.3 * sd + 0.7 * elite.std(0) + 0.02
        seg = offsets(last, mu, span)[:knot]
        e = env.rollout(snap, n, seg, terminate=False)
        errs.extend(e.tolist())
        segs.append(seg)
        snap, n = env.snapshot(), n + len(seg)
        last = np.clip(mu[0], -1, 1)
        mu = np.vstack([mu[1:], mu[-1:]])
        if progress is not None:
            progress(n, env.steps)
        if e[-1] > cfg.lost:
            break
    return Feedforward(offsets=np.vstack(segs) if segs else np.zeros((0, nu)), start_step=start,
                       error=np.asarray(errs), zero_error=zero)


def per_frame(offsets: np.ndarray, start: int, decimation: int, frames: int) -> np.ndarray:
    """Per-step offsets (N, nu) from policy step ``start`` as per-frame target offsets (frames, nu):
    policy step p reads the reference at frame min((p + 1) * decimation, frames - 1), as the env
    does, so that frame holds step p's offset exactly; frames between are linear, zero up to
    ``start``'s frame, the last offset held after."""
    at = np.minimum((np.arange(start, start + len(offsets)) + 1) * decimation, frames - 1)
    t = np.arange(frames)
    return np.stack([np.interp(t, np.r_[start * decimation, at], np.r_[0.0, offsets[:, k]], left=0.0)
                     for k in range(offsets.shape[1])], axis=1)


def steps_within(error: np.ndarray, limit: float) -> int:
    """How many steps from the first a per-step error stays at or under ``limit``."""
    over = np.flatnonzero(error > limit)
    return int(over[0]) if len(over) else len(error)


def summary(env: PlainEnv, ff: Feedforward, cfg: FeedforwardConfig) -> dict:
    """The reference's ``meta.target_offset`` record: the settings and what the search reached."""
    kept = steps_within(ff.error, env.kp_term)
    return {"source": "regrind-retarget feedforward", **asdict(cfg), "start_step": ff.start_step,
            "pickup_step": env.pickup_step, "of_steps": env.steps,
            "within_termination_to_step": ff.start_step + kept,
            "refined_mean_error_mm": round(1e3 * float(ff.error[:kept].mean()), 1) if kept else None,
            "zero_offsets_within_termination_to_step": steps_within(ff.zero_error, env.kp_term),
            "error_mm": [round(1e3 * float(e), 2) for e in ff.error]}
