"""Residual PPO in the MJX tracking env: one function, explicit arguments (brax's PPO algorithm,
`stages.train.ppo`, underneath).

``train_policy`` builds the training env (the pair's env config) and an evaluation env (same
config, episodes from the demo's start, full gravity, no pushes), runs PPO with the env's own
wrappers, and after every evaluation appends the metrics to ``metrics.jsonl.partial`` and
rewrites the bundle ``policy.npz`` (``complete: false`` until the last one) together with the
training state ``train_state.npz`` (`stages.train.resume`), so a run cut short leaves a
checkpoint that ``resume`` continues from exactly.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from stages.common.artifacts import atomic_path, check_output, provenance, write_npz, written_together
from stages.common.errors import InputError
from stages.common.policy import (
    PolicyBundle,
    flatten_params,
    make_network_factory,
    network_meta,
    params_template,
    unflatten_params,
)
from stages.common.ppo_config import eval_env_config

from .config import ConfigDict, check_ppo_config
from .resume import state_path


@dataclass
class TrainResult:
    policy_path: Path
    metrics_path: Path
    env_steps: int
    history: list[dict] = field(default_factory=list)
    params: tuple | None = None
    complete: bool = True  # False: stopped at max_walltime_s before num_timesteps


class _WalltimeReached(Exception):
    pass


def summarize(metrics: dict) -> dict:
    """brax's eval (``eval/``) or training-episode (``episode/``) metrics -> the numbers a person
    reads (per-step means from episode sums)."""
    out = {k: float(np.asarray(v)) for k, v in metrics.items() if np.ndim(v) == 0}
    length = out.get("eval/avg_episode_length")
    if length:
        if "eval/episode_keypoint_error" in out:
            out["eval/keypoint_error_m"] = out["eval/episode_keypoint_error"] / length
        if "eval/episode_success_at_end" in out:
            out["eval/success_rate"] = out["eval/episode_success_at_end"]
    length = out.get("episode/length")
    if length:  # training episodes (brax's episode logger: means over recently finished episodes)
        for k in ("keypoint_error", "support", "reward/contacts"):
            if f"episode/{k}" in out:
                out[f"train/{k}"] = out[f"episode/{k}"] / length
        if "episode/success_at_end" in out:
            out["train/success_rate"] = out["episode/success_at_end"]
        out["train/episode_length"] = length
    return out


def is_eval_row(row: dict) -> bool:
    """A metrics.jsonl row of an evaluation (``eval/*``), not of training episodes (``train/*``)."""
    return any(k.startswith("eval/") for k in row)


def _chain_rows(metrics_path: Path, env_steps: int) -> str:
    """The metrics rows a chain continues from: those of its last link that a killed command left
    in ``metrics.jsonl.partial`` (the bundle was checkpointed at each of its evaluations) or else
    ``metrics.jsonl``, up to the bundle's step count."""
    partial = metrics_path.with_name(metrics_path.name + ".partial")
    src = partial if partial.exists() else metrics_path
    if not src.exists():
        return ""
    text = src.read_text()
    lines = text.splitlines()
    keep = []
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            if i == len(lines) - 1 and not text.endswith("\n"):
                break  # the row a kill cut short while it was appended (rows are appended in place)
            raise InputError(src, f"line {i + 1}", "is not a JSON metrics row") from None
        if row["env_steps"] <= env_steps:
            keep.append(line)
    return "".join(line + "\n" for line in keep)


def _device_count(devices: int | None, num_envs: int) -> int:
    """How many local devices the run uses, checked against what is there and against num_envs."""
    import jax

    have = jax.local_device_count()
    n = have if devices is None else int(devices)
    if not 1 <= n <= have:
        raise InputError(None, "--devices", f"is {n}; this machine has {have} local device(s)")
    if num_envs % n:
        raise InputError(None, "--devices", f"is {n}; num_envs {num_envs} must split evenly over the devices")
    return n


def initial_actor(params: tuple, action_size: int, zero_mean: bool = True, std: float | None = None,
                  min_std: float = 0.001) -> tuple:
    """(normalizer, policy, value) with the policy's last layer set for a residual's start: zero on
    the action-mean outputs (``zero_mean``: the untrained residual is exactly zero, the reference
    replayed) and, with ``std``, zero weights and the bias softplus^-1(std - min_std) on the scale
    outputs (brax's tanh-normal: scale = softplus(x) + min_std), so every action starts with that
    exploration std in every state."""
    norm, policy, value = params
    layers = policy["params"]
    last = max(layers, key=lambda k: int(k.rsplit("_", 1)[-1]))
    k, b = np.array(layers[last]["kernel"]), np.array(layers[last]["bias"])  # copies
    if zero_mean:
        k[:, :action_size], b[:action_size] = 0.0, 0.0
    if std is not None:
        x = float(std) - min_std
        if not x > 0:
            raise ValueError(f"init_action_std is {std}; expected > {min_std}")
        k[:, action_size:] = 0.0
        b[action_size:] = x + np.log(-np.expm1(-x))  # softplus^-1(x) = log(exp(x) - 1), stable
    policy = {**policy, "params": {**layers, last: {**layers[last], "kernel": k, "bias": b}}}
    return norm, policy, value


def _bundle_meta(task, hand, network, env_cfg, ppo_cfg, env_steps, complete, metrics, reference, scene,
                 support_level=None, links=None):
    meta = {"task": task, "hand": hand, "network": network, "env_config": env_cfg.to_dict(),
            "ppo_config": ppo_cfg.to_dict(), "env_steps": int(env_steps), "complete": bool(complete),
            "metrics": metrics, "reference": str(reference), "scene": str(scene) if scene else "built-in"}
    if support_level is not None:  # the training envs' mean object-support level (a resume starts there)
        meta["support_level"] = float(support_level)
    if links:  # one entry per command of a training chain: steps, wall time (compile included), device
        meta["links"] = links
    return meta


def check_training_reference(reference: str | Path, env_cfg: ConfigDict, pair: str) -> None:
    """A recipe that trains on the reference with its feedforward (``feedforward.train_on``) is
    given one with the ``target_offset`` array the env adds to its targets: on the bare reference
    the recipe's chain would spend its GPU minutes learning the grip the feedforward gives (chain
    4 of scissors-leap: 0 % evaluation success for 51 M env steps), so it is refused before
    anything compiles."""
    if not env_cfg.get("feedforward", {}).get("train_on", False):
        return
    from stages.common.artifacts import read_npz

    if "target_offset" not in read_npz(reference, "reference").data:
        raise InputError(reference, "target_offset", f"missing; the {pair} recipe trains on the reference with "
                         "its feedforward (feedforward.train_on): make feedforward, or regrind-retarget "
                         "feedforward REFERENCE --out reference_ff.npz")


def train_policy(task: str, hand: str, reference: str | Path, out_dir: str | Path, env_cfg: ConfigDict,
                 ppo_cfg: ConfigDict, scene_xml: str | Path | None = None, seed: int = 0,
                 resume: PolicyBundle | None = None, force: bool = False,
                 log: Callable[[str], None] = print, max_walltime_s: float | None = None,
                 chain: bool = False, devices: int | None = None) -> TrainResult:
    """Train a residual policy; writes ``out_dir/policy.npz``, ``metrics.jsonl`` and ``training.png``.

    ``max_walltime_s``: stop at the first evaluation after this many seconds (a cluster's time
    limit); the bundle then holds that evaluation's parameters with ``complete: false``.
    ``chain``: one link of a chain in ``out_dir``: continue ``out_dir/policy.npz`` where it exists
    (else ``resume``, else from scratch) and update that folder in place (its metrics are kept and
    extended; the bundle's ``meta.links`` lists every link). A complete bundle is left as it is.
    ``devices``: local accelerators to spread the envs over (brax's pmap; None: all of them);
    ``num_envs`` is the total over devices and must divide evenly.

    A resumed bundle with its training state file beside it (`stages.train.resume.state_path`,
    written with every checkpoint) continues exactly: optimiser, normaliser, PRNG keys, every
    env's state and curricula, the step count. Without one (a shipped policy) the network, the
    normaliser and the value function continue at the bundle's step count, the curricula's
    counter and the envs' mean support level from its meta, and the rest restarts."""
    import jax

    from stages.common import jax_compat
    from stages.env.factory import make_env
    from stages.env.wrappers import wrap_for_training

    jax_compat.install()
    t_start = time.perf_counter()  # a link's wall time counts the env build and the compile too
    n_dev = _device_count(devices, int(ppo_cfg.num_envs))
    writer = jax.process_index() == 0
    check_ppo_config(ppo_cfg)
    out_dir = Path(out_dir)
    policy_path, metrics_path = out_dir / "policy.npz", out_dir / "metrics.jsonl"
    earlier_rows = ""
    if chain and policy_path.exists():
        from stages.common.policy import read_policy

        resume = read_policy(policy_path)
        if resume.meta.get("complete", False):
            log(f"{policy_path}: the chain is complete ({int(resume.meta.get('env_steps', 0)):,d} env steps); nothing to do")
            return TrainResult(policy_path, metrics_path, int(resume.meta.get("env_steps", 0)), [], None, True)
        earlier_rows = _chain_rows(metrics_path, int(resume.meta.get("env_steps", 0)))
    else:
        # an existing bundle is kept unless force; a resumed bundle is never the output
        check_output(policy_path, force, ".npz", inputs=[reference] + ([resume.path] if resume is not None else []))
        check_output(out_dir / "training.png", force)
    check_training_reference(reference, env_cfg, f"{task}-{hand}")
    force = force or chain
    log(f"training {task}-{hand}: {ppo_cfg.num_timesteps:,d} steps, {ppo_cfg.num_envs} envs, "
        f"{ppo_cfg.num_evals} evaluations -> {out_dir}")
    out_dir.mkdir(parents=True, exist_ok=True)
    offset = 0
    exact = resume is not None and state_path(resume.path).exists() and jax.process_count() == 1
    if resume is not None:
        offset = int(resume.meta.get("env_steps", 0))
        env_cfg = ConfigDict(env_cfg.to_dict(), type_safe=False)
        if exact:  # the envs' states continue; their fresh-start settings stay the resumed run's
            was = resume.meta.get("env_config", {})
            env_cfg.curriculum.start_counter = int(was.get("curriculum", {}).get("start_counter", 0))
            if "support" in env_cfg and "start" in was.get("support", {}):
                env_cfg.support.start = float(was["support"]["start"])
        else:
            # the curricula continue where the resumed run stopped (their counter is per env; the
            # object support restarts at the mean level the envs had reached)
            env_cfg.curriculum.start_counter = int(offset // ppo_cfg.num_envs)
            level = resume.meta.get("support_level")
            if level is not None and "support" in env_cfg:
                env_cfg.support.start = float(level)
    env = make_env(task, hand, scene_xml=scene_xml, reference=reference, cfg=env_cfg)
    eval_env = make_env(task, hand, scene_xml=scene_xml, reference=reference, cfg=eval_env_config(env_cfg, ppo_cfg))
    network = network_meta(env.observation_size, env.action_size, ppo_cfg)
    restore, resume_fn = None, None
    if resume is not None:
        if resume.network != network:
            raise InputError(resume.path, "meta.network", f"is {resume.network}; this run's network is {network}")
        if exact:
            from .resume import read_state

            resume_fn, _ = read_state(resume, network, int(ppo_cfg.num_envs))
            log(f"{state_path(resume.path)}: continuing exactly at step {offset:,d} (optimiser, normaliser, PRNG keys, "
                "every env's state and curricula)")
        else:
            restore = unflatten_params(resume.params, params_template(network), resume.path)
            why = "several processes" if state_path(resume.path).exists() else f"no {state_path(resume.path).name} beside it"
            log(f"{resume.path}: {why}: resuming the network, normaliser and value function at step {offset:,d}, the "
                "curricula's counter and the mean support level; the optimiser's moments, the PRNG keys and each env's "
                "state, support level and failure histogram restart")
    elif ppo_cfg.get("zero_init_actor_mean", False) or ppo_cfg.get("init_action_std") is not None:
        restore = initial_actor(params_template(network, seed), env.action_size,
                                zero_mean=bool(ppo_cfg.get("zero_init_actor_mean", False)),
                                std=ppo_cfg.get("init_action_std"))
    inputs = [reference] + ([scene_xml] if scene_xml else []) + ([resume.path] if resume is not None else []) + \
        ([state_path(resume.path)] if exact else [])
    prov = provenance("train", {"env": env_cfg.to_dict(), "ppo": ppo_cfg.to_dict()}, inputs, seed)

    history: list[dict] = []
    train_history: list[dict] = []
    for line in earlier_rows.splitlines():  # a chain's earlier links: their curves stay in the plot
        row = json.loads(line)
        (history if is_eval_row(row) else train_history).append(row)
    metrics_tmp = metrics_path.with_name(metrics_path.name + ".partial")
    # a link that continues out_dir's bundle goes on in its folder; any other run's rows wait for
    # its first checkpoint, which replaces the previous run's files all at once (write_checkpoint)
    continues = chain and policy_path.exists()
    pending: list[str] | None = None if continues else []
    if continues and writer:
        with atomic_path(metrics_tmp, force=True) as tmp:
            tmp.write_text(earlier_rows)
    # a resumed run trains what is left of num_timesteps, evaluating at the same interval
    interval = max(int(ppo_cfg.num_timesteps) // max(int(ppo_cfg.num_evals) - 1, 1), 1)
    remaining = max(int(ppo_cfg.num_timesteps) - offset, 0)
    num_evals = int(ppo_cfg.num_evals) if offset == 0 else max(-(-remaining // interval) + 1, 2)
    links = list(resume.meta.get("links", [])) if resume is not None else []
    t0 = time.perf_counter()
    state = {"steps": offset, "last": {}, "params": None, "support": env_cfg.get("support", {}).get("start")}
    state_file = jax.process_count() == 1  # (with several processes each holds its own envs: not written)

    def progress(num_steps: int, metrics: dict) -> None:
        row = {"env_steps": int(num_steps), "walltime_s": time.perf_counter() - t0, **summarize(metrics)}
        line = json.dumps(row, sort_keys=True) + "\n"
        if pending is not None:  # (before this run's first checkpoint)
            pending.append(line)
        else:
            with metrics_tmp.open("a") as f:
                f.write(line)
        if not is_eval_row(row):  # training episodes (brax's episode logger)
            if "train/support" in row:
                state["support"] = row["train/support"]
            train_history.append(row)
            log(f"step {row['env_steps']:>12,d}  training episodes: success {row.get('train/success_rate', float('nan')):5.2f}"
                f"  keypoint error {1000 * row.get('train/keypoint_error', float('nan')):6.1f} mm"
                f"  support {row.get('train/support', float('nan')):5.3f}"
                f"  contact reward {row.get('train/reward/contacts', float('nan')):5.2f}"
                f"  episode {row.get('train/episode_length', float('nan')):5.0f} steps")
            return
        history.append(row)
        state["steps"], state["last"] = row["env_steps"], row
        log(f"step {row['env_steps']:>12,d}  reward {row.get('eval/episode_reward', float('nan')):9.2f}  "
            f"keypoint error {1000 * row.get('eval/keypoint_error_m', float('nan')):6.1f} mm  "
            f"success {row.get('eval/success_rate', float('nan')):5.2f}  "
            f"episode {row.get('eval/avg_episode_length', float('nan')):5.0f} steps  "
            f"({row['walltime_s']:.0f} s)")

    def this_link(steps: int) -> dict:
        return {"env_steps_start": offset, "env_steps_end": int(steps), "device": jax.devices()[0].device_kind,
                "devices": n_dev,
                "wall_s": round(time.perf_counter() - t_start, 1)}

    def checkpoint(steps: int, params, training_state, env_state, logger_state) -> None:
        """After each evaluation: the bundle and the training state, together; then the wall-time
        limit (once this run has trained)."""
        nonlocal pending
        meta = _bundle_meta(task, hand, network, env_cfg, ppo_cfg, steps, False, state["last"], reference, scene_xml,
                            state["support"], links + [this_link(steps)])
        state["params"] = params
        if writer:
            from .resume import state_arrays, state_meta

            train_state = (state_arrays(training_state, env_state, logger_state),
                           state_meta(steps, network, int(ppo_cfg.num_envs), n_dev)) if state_file else None
            write_checkpoint(out_dir, flatten_params(params), prov, meta,
                             None if pending is None else "".join(pending), train_state)
            pending = None
        if max_walltime_s is not None and time.perf_counter() - t0 > max_walltime_s and steps > offset:
            raise _WalltimeReached

    complete = True
    from . import ppo

    try:
        params, _ = ppo.train(
            env, eval_env, wrap_env_fn=wrap_for_training, episode_length=env.episode_steps,
            num_timesteps=remaining, num_envs=int(ppo_cfg.num_envs),
            unroll_length=int(ppo_cfg.unroll_length), batch_size=int(ppo_cfg.batch_size),
            num_minibatches=int(ppo_cfg.num_minibatches), num_updates_per_batch=int(ppo_cfg.num_updates_per_batch),
            learning_rate=float(ppo_cfg.learning_rate), entropy_cost=float(ppo_cfg.entropy_cost),
            discounting=float(ppo_cfg.discounting), gae_lambda=float(ppo_cfg.gae_lambda),
            clipping_epsilon=float(ppo_cfg.clipping_epsilon), max_grad_norm=ppo_cfg.max_grad_norm,
            reward_scaling=float(ppo_cfg.reward_scaling), normalize_observations=bool(ppo_cfg.normalize_observations),
            num_evals=num_evals, num_eval_envs=int(ppo_cfg.num_eval_envs),
            deterministic_eval=bool(ppo_cfg.deterministic_eval), network_factory=make_network_factory(network),
            learning_rate_schedule=ppo_cfg.get("learning_rate_schedule"), desired_kl=float(ppo_cfg.get("desired_kl", 0.01)),
            log_training_metrics=bool(ppo_cfg.get("log_training_metrics", False)),
            training_metrics_steps=ppo_cfg.get("training_metrics_steps"),
            seed=int(seed), restore_params=restore, env_steps=offset, resume=resume_fn, progress_fn=progress,
            checkpoint_fn=checkpoint, max_devices_per_host=n_dev)
    except _WalltimeReached:
        complete, params = False, state["params"]
        log(f"stopped at the {max_walltime_s:.0f} s wall-time limit after {state['steps']:,d} env steps")
    params = jax.device_get(params)
    complete = complete and state["steps"] >= int(ppo_cfg.num_timesteps)
    final = _bundle_meta(task, hand, network, env_cfg, ppo_cfg, state["steps"], complete, state["last"], reference,
                         scene_xml, state["support"], links + [this_link(state["steps"])])
    if writer:  # with several processes (hosts), process 0 writes the outputs
        # (a run that made no checkpoint, as PPO with nothing left to train, has its rows here)
        write_outputs(out_dir, flatten_params(params), prov, final, history, train_history,
                      None if pending is None else "".join(pending))
    metrics_tmp.unlink(missing_ok=True)
    return TrainResult(policy_path, metrics_path, state["steps"], history, params, complete)


def write_checkpoint(out_dir: str | Path, arrays: dict, prov: dict, meta: dict, first_rows: str | None = None,
                     train_state: tuple[dict, dict] | None = None) -> None:
    """A checkpoint: ``out_dir``/policy.npz replaced by the bundle so far (the flattened ``arrays``
    and ``meta``, ``complete: false``) and train_state.npz by ``train_state`` (its arrays and meta,
    `stages.train.resume`), the two together (`written_together`: a kill leaves both previous or
    both new; without ``train_state`` an earlier one goes). ``first_rows``: this is the first checkpoint of a run that
    does not continue ``out_dir``'s bundle (a fresh run, ``--resume`` of another bundle, ``--force``
    over a previous run), and these are its metrics rows so far: they become metrics.jsonl.partial,
    put in place with the bundle, and the previous run's metrics.jsonl and training.png are removed
    with them (`written_together`). So a Ctrl-C or a kill at any point of a run leaves the folder
    all of the previous run (until the first checkpoint) or the new run's checkpoint and its rows,
    never the new checkpoint beside the previous run's metrics and plot."""
    out_dir = Path(out_dir)
    policy_path = out_dir / "policy.npz"
    remove = [] if first_rows is None else [out_dir / "metrics.jsonl", out_dir / "training.png"]
    if train_state is None and state_path(policy_path).exists():
        remove.append(state_path(policy_path))
    with written_together(remove=remove):
        write_npz(policy_path, "policy", arrays, prov, meta, force=True)
        if train_state is not None:
            write_npz(state_path(policy_path), "train_state", train_state[0], prov, train_state[1], force=True)
        if first_rows is not None:
            with atomic_path(out_dir / "metrics.jsonl.partial", force=True) as tmp:
                tmp.write_text(first_rows)


def write_outputs(out_dir: str | Path, arrays: dict, prov: dict, meta: dict, history: list[dict],
                  train_history: list[dict], rows: str | None = None) -> None:
    """The end of a run: ``out_dir``'s policy.npz (the flattened ``arrays`` and ``meta``),
    metrics.jsonl (the rows of the run's ``metrics.jsonl.partial``, or ``rows`` where the run wrote
    no checkpoint and so no partial rows, and which removes an earlier run's train_state.npz) and
    training.png (`plot_history`
    of ``history`` and ``train_history``) put in place together, and metrics.jsonl.partial removed
    with them (`written_together`): a Ctrl-C or a kill at any point leaves the three all previous
    (the last checkpoint beside the previous metrics and plot, and the partial rows a chain's next
    link continues from) or all new, without the partial rows."""
    out_dir = Path(out_dir)
    policy_path, metrics_path = out_dir / "policy.npz", out_dir / "metrics.jsonl"
    partial = metrics_path.with_name(metrics_path.name + ".partial")
    remove = [partial]
    if rows is not None and state_path(policy_path).exists():  # (no checkpoint: an earlier run's state goes)
        remove.append(state_path(policy_path))
    with written_together(remove=remove):  # the policy, its metrics and plot: all previous or all new
        write_npz(policy_path, "policy", arrays, prov, meta, force=True)
        with atomic_path(metrics_path, force=True) as tmp:
            tmp.write_text(partial.read_text() if rows is None else rows)
        plot_history(history, out_dir / "training.png", train_history)


def plot_history(history: list[dict], path: str | Path, train_history: list[dict] | None = None) -> Path:
    """Evaluation curves (reward, keypoint error, success rate, episode length) vs env steps, and,
    where training episodes were logged, their success rate and object-support level."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    train_history = train_history or []
    steps = np.array([r["env_steps"] for r in history], float)
    panels = [("eval/episode_reward", "episode reward", 1.0), ("eval/keypoint_error_m", "keypoint error [mm]", 1000.0),
              ("eval/success_rate", "success rate", 1.0), ("eval/avg_episode_length", "episode length [steps]", 1.0)]
    n = len(panels) + (1 if train_history else 0)
    fig, axes = plt.subplots(1, n, figsize=(4 * n, 3.4))
    for ax, (key, label, scale) in zip(axes, panels, strict=False):
        y = np.array([r.get(key, np.nan) for r in history], float) * scale
        ax.plot(steps, y, "o-", ms=3, label="evaluation")
        ax.set_xlabel("env steps")
        ax.set_title(label)
        ax.grid(alpha=0.3)
    if train_history:
        ts = np.array([r["env_steps"] for r in train_history], float)
        axes[2].plot(ts, [r.get("train/success_rate", np.nan) for r in train_history], "-", lw=1, label="training")
        axes[2].legend(fontsize=8)
        ax = axes[-1]
        ax.plot(ts, [r.get("train/support", np.nan) for r in train_history], "-", color="C2")
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("env steps")
        ax.set_title("object support level (training envs)")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_path(path, force=True) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return Path(path)
