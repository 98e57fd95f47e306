"""PPO settings per task-hand pair and the evaluation settings of the env: shared by training
(which trains and evaluates with them) and evaluation (which evaluates a policy, or the bare
reference, the way training's evaluations ran), so neither stage imports the other.

Sizes follow brax's PPO: one iteration collects ``batch_size * num_minibatches`` trajectories of
``unroll_length`` steps, i.e. ``batch_size * num_minibatches * unroll_length / num_envs`` env
steps per env (24 with the defaults: the env curricula count those steps). ``num_timesteps``
counts transitions summed over envs. Per-pair overrides: stages/train/configs (``load_ppo_config``).
"""

from __future__ import annotations

from pathlib import Path

from stages.common import pairs
from stages.common.config_overrides import ConfigDict, apply_overrides


def default_ppo_config(task: str, hand: str | Path) -> ConfigDict:
    pairs.check_pair(task, hand)
    return ConfigDict(dict(
        num_timesteps=200_000_000,
        num_envs=4096,
        unroll_length=24,
        batch_size=256,
        num_minibatches=16,
        num_updates_per_batch=4,
        learning_rate=3e-4,
        entropy_cost=1e-3,
        discounting=0.99,
        gae_lambda=0.95,
        clipping_epsilon=0.2,
        max_grad_norm=1.0,
        reward_scaling=1.0,
        normalize_observations=True,
        num_evals=21,  # evaluations (and checkpoints), the first before any training
        num_eval_envs=128,
        deterministic_eval=True,
        policy_hidden_layer_sizes=[512, 256, 128],
        value_hidden_layer_sizes=[512, 256, 128],
        activation="swish",
        # evaluation episodes run the end of the curricula (full gravity) with pushes off
        eval_full_gravity=True, eval_pushes=False,
        # None (constant learning_rate) or 'ADAPTIVE_KL' (brax: scaled to keep the KL near desired_kl)
        learning_rate_schedule=None, desired_kl=0.01,
        # the actor's last layer starts at zero on the action means: the first policy replays the reference
        zero_init_actor_mean=False,
        # the actor's initial exploration std (before the tanh) on every action, state-independent at
        # first; None keeps brax's softplus of the last layer's random outputs (~0.7, i.e. +-0.14 rad
        # of finger and +-2 cm of wrist noise per policy step at the default residual scales)
        init_action_std=None,
        # training-episode metrics (success, keypoint error, support level) every N env steps (None: every iteration)
        log_training_metrics=False, training_metrics_steps=None,
    ), type_safe=False)


def check_ppo_config(c: ConfigDict, source: str = "ppo config") -> None:
    """The divisibility brax's PPO needs, as one clear error instead of an assertion deep inside."""
    from stages.common.errors import InputError

    for key in ("num_timesteps", "num_envs", "unroll_length", "batch_size", "num_minibatches",
                "num_updates_per_batch", "num_evals", "num_eval_envs"):
        if not isinstance(c[key], int) or c[key] < (0 if key == "num_timesteps" else 1):
            raise InputError(source, key, f"is {c[key]!r}; expected a positive integer")
    if (c.batch_size * c.num_minibatches) % c.num_envs:
        raise InputError(source, "num_envs", f"is {c.num_envs}; batch_size x num_minibatches = "
                         f"{c.batch_size * c.num_minibatches} must be a multiple of it")
    std = c.get("init_action_std")
    if std is not None and not (isinstance(std, (int, float)) and not isinstance(std, bool) and std > 0.001):
        raise InputError(source, "init_action_std", f"is {std!r}; expected a number > 0.001 (brax's minimum std) or null")
    from stages.common.policy import ACTIVATIONS

    if c.get("activation") not in ACTIVATIONS:
        raise InputError(source, "activation", f"is {c.get('activation')!r}; expected one of {', '.join(ACTIVATIONS)}")
    # brax's LRSchedule names (None: a constant learning rate)
    if c.get("learning_rate_schedule") not in (None, "NONE", "ADAPTIVE_KL"):
        raise InputError(source, "learning_rate_schedule", f"is {c.get('learning_rate_schedule')!r}; expected null, "
                         "NONE or ADAPTIVE_KL")
    if c.num_evals < 2 and c.num_timesteps > 0:
        raise InputError(source, "num_evals", f"is {c.num_evals}; expected >= 2 (one before training, one after)")


def eval_env_config(env_cfg: ConfigDict, ppo_cfg: ConfigDict) -> ConfigDict:
    """Evaluation episodes: from the demo's start (no RSI), the curricula's end state for gravity
    (``eval_full_gravity``) and pushes only if ``eval_pushes``; randomisation as in training."""
    over: dict = {"rsi": {"enabled": False}}
    if "support" in env_cfg:  # the object is never carried in an evaluation
        over["support"] = {"enabled": False}
    if ppo_cfg.eval_full_gravity:
        over["curriculum"] = {"time_scale": 0.0}
    if not ppo_cfg.eval_pushes:
        over.setdefault("curriculum", {}).update(push_lin_vel=0.0, push_ang_vel=0.0)
    return apply_overrides(env_cfg, over)
