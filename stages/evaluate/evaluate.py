"""Roll out N episodes of the tracking env with a policy (or zero residual: the reference replayed
by the PD controllers) and summarise them: success rate, object keypoint error, how episodes end.

Episodes use the evaluation settings of training (``stages.common.ppo_config.eval_env_config``: from
the demo's start, full gravity, no pushes) unless told otherwise; per-episode randomisation and
augmentation stay on, so N episodes sample N physics and offsets. Each env runs until its first
episode ends; what follows in that env slot is ignored.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stages.env.tracking import TERMINATIONS

from .phases import keypoint_error_by_phase, phase_frames


@dataclass
class Rollouts:
    keypoint_error: np.ndarray  # (N, S) per step [m], NaN after the episode ended
    length: np.ndarray  # (N,) policy steps
    success: np.ndarray  # (N,) bool: the episode's verdict at its last step
    termination: np.ndarray  # (N,) str: which termination ended it ('' = demo end or time limit)
    reward: np.ndarray  # (N,) summed reward
    dt: float  # policy step [s]
    qpos: np.ndarray | None = None  # (N, S, nq): the state each policy step ended in (NaN after the episode)
    ref_index: np.ndarray | None = None  # (N, S) reference frame each step tracked (-1 after the episode)
    # (N,) [m] the object's highest point over the episode above the reference's first object height:
    # a policy that starts to grip lifts the tool before it tracks it, which success and length miss
    object_lift: np.ndarray | None = None
    # term -> (N, S) the reward's weighted terms per step (0 after the episode ended): what the
    # policy earns where, e.g. its fingertips' term before the pickup, which success and error miss
    reward_terms: dict[str, np.ndarray] | None = None
    pickup_index: int | None = None  # the reference frame of the pickup (ref_index >= it: after)
    use_index: int | None = None  # the reference frame where the use (cut, turn) begins
    num_frames: int | None = None  # the reference's frames

    def trajectories(self, layout) -> dict[str, np.ndarray]:
        """Per episode and policy step: object_pos (N, S, 3), object_quat (N, S, 4, wxyz),
        object_joint (N, S; zeros for a rigid object), qpos, ref_index, length (N,)."""
        oa = layout.object_qadr
        q = self.qpos
        joint = q[..., layout.hinge_qadr] if layout.hinge_qadr >= 0 else np.where(np.isnan(q[..., 0]), np.nan, 0.0)
        return {"object_pos": q[..., oa:oa + 3], "object_quat": q[..., oa + 3:oa + 7], "object_joint": joint,
                "qpos": q, "ref_index": self.ref_index, "length": self.length}


def rollout(env, num_episodes: int, seed: int = 0, policy=None, prepare=None) -> Rollouts:
    """``policy(obs, key) -> (action, extras)`` (brax's inference signature) or None for zero
    residual. All episodes run in one vmapped, jitted scan of ``env.episode_steps`` steps;
    ``prepare(state) -> state`` (traced), where given, edits the episodes' reset state (e.g. each
    env's support level, `benchmarks/policy_support_levels.py`)."""
    import jax
    import jax.numpy as jnp

    S = env.episode_steps
    nu = env.action_size

    def act(obs, key):
        if policy is None:
            return jnp.zeros((num_episodes, nu))
        return policy(obs, key)[0]

    def run(key):
        k_reset, k_act = jax.random.split(key)
        state = jax.vmap(env.reset)(jax.random.split(k_reset, num_episodes))
        if prepare is not None:
            state = prepare(state)

        def body(carry, k):
            s, alive = carry
            s = jax.vmap(env.step)(s, act(s.obs, k))
            m = s.metrics
            rec = {"alive": alive, "done": s.done * alive, "keypoint_error": m["keypoint_error"],
                   "success": m["success"], "reward": s.reward, "qpos": s.info["step_qpos"],
                   "ref_index": s.info["step_ref_index"], **{f"term/{t}": m[f"term/{t}"] for t in TERMINATIONS},
                   **{k: v for k, v in m.items() if k.startswith("reward/")}}
            return (s, alive * (1.0 - s.done)), rec

        _, recs = jax.lax.scan(body, (state, jnp.ones(num_episodes)), jax.random.split(k_act, S))
        return recs

    recs = {k: np.asarray(v) for k, v in jax.jit(run)(jax.random.PRNGKey(seed)).items()}  # (S, N)
    alive = recs["alive"] > 0.5
    done = recs["done"] > 0.5
    length = alive.sum(axis=0).astype(int)
    last = np.clip(length - 1, 0, S - 1)
    cols = np.arange(num_episodes)
    err = np.where(alive, recs["keypoint_error"], np.nan).T
    term = np.full(num_episodes, "", dtype=object)
    for t in TERMINATIONS:
        hit = (recs[f"term/{t}"][last, cols] > 0.5) & done[last, cols] & (term == "")
        term[hit] = t
    qpos = np.where(alive[..., None], recs["qpos"], np.nan).transpose(1, 0, 2)
    ref_index = np.where(alive, recs["ref_index"], -1).T.astype(np.int32)
    z0 = float(np.asarray(env.ref.frames["object_pos"])[0, 2])
    lift = np.nanmax(qpos[..., env.layout.object_qadr + 2], axis=1) - z0  # every episode runs >= 1 step
    terms = {k.removeprefix("reward/"): np.where(alive, v, 0.0).T for k, v in recs.items() if k.startswith("reward/")}
    t_ref = np.asarray(env.ref.t)
    pickup = int(np.searchsorted(t_ref, float(env.ref.t_pickup) - 1e-6))  # the first frame at or after it
    use = int(np.searchsorted(t_ref, float(env.ref.t_use) - 1e-6))
    return Rollouts(keypoint_error=err, length=length, success=recs["success"][last, cols] > 0.5,
                    termination=term.astype(str), reward=np.where(alive, recs["reward"], 0.0).sum(axis=0),
                    dt=float(env.dt), qpos=qpos, ref_index=ref_index, object_lift=lift, reward_terms=terms,
                    pickup_index=pickup, use_index=use, num_frames=len(t_ref))


def summarize(r: Rollouts) -> dict:
    finite = r.keypoint_error[np.isfinite(r.keypoint_error)]
    per_ep = np.nanmean(r.keypoint_error, axis=1)
    ends = {t: int((r.termination == t).sum()) for t in TERMINATIONS}
    ends["demo_end_or_time_limit"] = int((r.termination == "").sum())
    out = {
        "num_episodes": int(len(r.length)),
        "success_rate": float(r.success.mean()),
        # (None, written as null, where every episode diverged at once: the schema refuses NaN there)
        "keypoint_error_mean_m": float(finite.mean()) if finite.size else None,
        "keypoint_error_median_m": float(np.median(finite)) if finite.size else None,
        "keypoint_error_p95_m": float(np.percentile(finite, 95)) if finite.size else None,
        "episode_keypoint_error_mean_m": [float(x) for x in per_ep],
        "episode_length_steps": [int(x) for x in r.length],
        "episode_length_mean_s": float(r.length.mean() * r.dt),
        "episode_success": [bool(x) for x in r.success],
        "episode_termination": [str(x) for x in r.termination],
        "episode_reward": [float(x) for x in r.reward],
        "ends": ends,
    }
    if r.object_lift is not None:
        out["episode_object_lift_max_m"] = [float(x) for x in r.object_lift]
        out["object_lift_max_mean_m"] = float(np.mean(r.object_lift))
    if r.reward_terms:
        out["reward_terms_per_step"] = reward_terms_per_step(r)
    if r.pickup_index is not None and r.num_frames is not None:
        out["keypoint_error_by_phase"] = keypoint_error_by_phase(r.keypoint_error, r.ref_index, phase_frames(
            r.num_frames, r.pickup_index, r.use_index))
    return out


def reward_terms_per_step(r: Rollouts) -> dict[str, dict[str, float]]:
    """term -> the mean of its weighted value over the episodes' steps: ``all`` of them, and those
    that tracked a reference frame before / at or after the pickup (``before_pickup`` /
    ``after_pickup``; None where no episode had such a step). Sum over the terms of ``all`` times
    the steps, plus the early-termination penalties, is the episodes' summed reward."""
    alive = r.ref_index >= 0
    phases = {"all": alive}
    if r.pickup_index is not None:
        phases.update(before_pickup=alive & (r.ref_index < r.pickup_index),
                      after_pickup=alive & (r.ref_index >= r.pickup_index))
    out = {}
    for k, v in r.reward_terms.items():
        out[k] = {ph: float(v[mask].mean()) if mask.any() else None for ph, mask in phases.items()}
    return out


def plot_rollouts(r: Rollouts, title: str, path: str | Path) -> Path:
    """Keypoint error vs time for every episode (median and the 10-90 % band) and how they end."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from stages.common.artifacts import atomic_path

    t = np.arange(r.keypoint_error.shape[1]) * r.dt
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 3.8), gridspec_kw={"width_ratios": [2.2, 1]})
    for row in r.keypoint_error[:64]:
        a1.plot(t, 1000 * row, color="0.75", lw=0.6)
    with warnings.catch_warnings():  # steps after every episode ended are all NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        med = np.nanmedian(r.keypoint_error, axis=0)
    a1.plot(t, 1000 * med, color="C0", lw=2, label="median")
    a1.set_xlabel("time [s]")
    a1.set_ylabel("object keypoint error [mm]")
    a1.set_title(title)
    a1.grid(alpha=0.3)
    a1.legend()
    names, counts = np.unique(np.where(r.termination == "", "demo end / limit", r.termination), return_counts=True)
    a2.barh(names, counts, color="C1")
    a2.set_title(f"how episodes end (success {100 * r.success.mean():.0f} %)")
    fig.tight_layout()
    with atomic_path(path, force=True) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return Path(path)
