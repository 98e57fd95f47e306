"""PPO whose whole state is an argument: brax's algorithm, built from brax's public components.

The algorithm is brax's PPO (brax.training.agents.ppo.train, brax 0.14), unchanged: its loss
(``ppo.losses.compute_ppo_loss``: GAE, the clipped surrogate, the value and entropy terms), the
rollouts (``acting.generate_unroll``), the minibatch shuffling and SGD passes, gradient clipping
and Adam (optax), brax's adaptive-KL learning rate (``ppo.optimizer``), the observation
normaliser (``running_statistics``, updated before the SGD passes, or after them with the
adaptive-KL schedule), the evaluator (``acting.Evaluator``), the training-episode metrics of
brax's ``EpisodeMetricsLogger`` and the pmap over the local devices. The PRNG keys are derived
and split as brax derives and splits them, so from the same seed this trains the same parameters
as brax's ``ppo.train`` (tests/test_train.py checks it).

What differs is what a run starts from and hands back. Everything the loop carries is in a
`TrainingState` (optimiser state, parameters, normaliser, step count, the loop's and the
evaluator's PRNG keys), the training envs' brax ``State`` and the episode logger's windows
(`EpisodeMetrics.state`), and ``checkpoint_fn`` receives all three at every evaluation; ``resume``
puts them back, so a run continued from a checkpoint takes the steps the uninterrupted run takes.
Each iteration evaluates after training (the checkpoint holds the evaluator's key after that
evaluation), so a resumed run goes straight to training.
"""

from __future__ import annotations

import collections
import functools
import time
from typing import Any, Callable

import flax
import jax
import jax.numpy as jnp
import numpy as np
import optax
from brax.training import acting, gradients, pmap, types
from brax.training.acme import running_statistics, specs
from brax.training.agents.ppo import losses as ppo_losses
from brax.training.agents.ppo import networks as ppo_networks
from brax.training.agents.ppo import optimizer as ppo_optimizer

AXIS = "i"  # the pmap axis (brax's name: its gradient and normaliser reductions use it)


@flax.struct.dataclass
class TrainingState:
    """The learner's state and the loop's keys (replicated over the local devices in the loop)."""

    optimizer_state: Any
    params: ppo_losses.PPONetworkParams
    normalizer_params: running_statistics.RunningStatisticsState
    env_steps: types.UInt64
    key: jax.Array  # split once per epoch: the epoch's key (per device) and the next one
    eval_key: jax.Array  # the evaluator's: split once per evaluation


def uint64(n: int) -> types.UInt64:
    return types.UInt64(hi=int(n) >> 32, lo=int(n) & 0xFFFFFFFF)


class EpisodeMetrics:
    """brax's ``EpisodeMetricsLogger``: means over the last ``buffer_size`` finished training
    episodes' metrics (``*_per_step`` ones per step) and over the SGD steps' loss metrics, passed to
    ``progress_fn(env_steps, {"episode/<name>": mean})`` every ``steps_between_logging`` env steps,
    with its counts and windows as arrays (`state`), so a resumed run continues them. ``env_steps``
    counts from the run's first step (``state['num_steps']``)."""

    def __init__(self, steps_between_logging: int, progress_fn: Callable, buffer_size: int = 100,
                 state: dict | None = None, env_steps: int = 0):
        self._every, self._progress_fn, self._size = int(steps_between_logging), progress_fn, buffer_size
        self._episodes: dict = collections.defaultdict(lambda: collections.deque(maxlen=buffer_size))
        self._losses: dict = collections.defaultdict(lambda: collections.deque(maxlen=buffer_size))
        self._num_steps = self._last_log = int(env_steps)
        self._last_time = time.time()
        if state:
            self._num_steps, self._last_log = int(state["num_steps"]), int(state["last_log_steps"])
            for name, v in state.items():
                group, _, metric = name.partition("/")
                if group in ("episode", "train"):
                    (self._episodes if group == "episode" else self._losses)[metric].extend(np.asarray(v).tolist())

    def update(self, episode_metrics, dones, train_metrics) -> None:
        self._num_steps += int(np.prod(dones.shape))
        done = np.asarray(dones).astype(bool)
        if done.any():
            lengths = np.asarray(episode_metrics["length"])[done].flatten()
            for name, metric in episode_metrics.items():
                values = np.asarray(metric)[done].flatten()
                if name.endswith("_per_step"):
                    values = values / (lengths + 1e-8)
                self._episodes[name].extend(values.tolist())
        for name, metric in train_metrics.items():
            self._losses[name].extend(np.asarray(metric).flatten().tolist())
        if self._num_steps - self._last_log >= self._every:
            now = time.time()
            means = {"sps": (self._num_steps - self._last_log) / (now - self._last_time + 1e-8)}
            self._last_time = now
            means.update({k: np.mean(v) for k, v in self._episodes.items()})
            means.update({k: np.mean(v) for k, v in self._losses.items()})
            self._last_log = self._num_steps
            self._progress_fn(self._num_steps, {f"episode/{k}": v for k, v in means.items()})

    def state(self) -> dict[str, np.ndarray]:
        out = {"num_steps": np.asarray(self._num_steps, np.int64), "last_log_steps": np.asarray(self._last_log, np.int64)}
        out.update({f"episode/{k}": np.asarray(v, np.float64) for k, v in self._episodes.items()})
        out.update({f"train/{k}": np.asarray(v, np.float64) for k, v in self._losses.items()})
        return out


def _strip_weak_type(tree):
    """Every leaf as a strongly typed array (fresh, restored and returned states compile alike)."""
    return jax.tree_util.tree_map(lambda x: jnp.astype(jnp.asarray(x), jnp.asarray(x).dtype), tree)


def _unpmap(tree):
    """The first device's slice of every leaf, as a plain array: a slice of a pmapped array keeps
    the mesh axis of what made it in its type (the replicated state's 'replica', a training epoch's
    'i'), which jit's caches compare, so the evaluator compiled twice in every run."""
    return jax.tree_util.tree_map(lambda x: jnp.asarray(np.asarray(x.addressable_shards[0].data.squeeze(0))), tree)


def _shard(tree, devices):
    """Arrays with a leading device axis onto the devices, one slice each (as pmap lays them out)."""
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    sharding = NamedSharding(Mesh(np.array(devices), (AXIS,)), PartitionSpec(AXIS))
    return jax.tree_util.tree_map(lambda x: jax.device_put(x, sharding), tree)


def train(environment, eval_env, *, num_timesteps: int, episode_length: int, wrap_env_fn: Callable,
          network_factory: Callable, num_envs: int, unroll_length: int, batch_size: int, num_minibatches: int,
          num_updates_per_batch: int, learning_rate: float, entropy_cost: float, discounting: float,
          gae_lambda: float, clipping_epsilon: float, max_grad_norm: float | None, reward_scaling: float,
          normalize_observations: bool, num_evals: int, num_eval_envs: int, deterministic_eval: bool,
          learning_rate_schedule: str | None = None, desired_kl: float = 0.01,
          learning_rate_schedule_min_lr: float = 1e-5, learning_rate_schedule_max_lr: float = 1e-2,
          log_training_metrics: bool = False, training_metrics_steps: int | None = None, seed: int = 0,
          max_devices_per_host: int | None = None, restore_params: tuple | None = None, env_steps: int = 0,
          resume: Callable | None = None,
          progress_fn: Callable[[int, dict], None] = lambda *a: None,
          checkpoint_fn: Callable[..., None] = lambda *a: None):
    """Train ``num_timesteps`` env steps (brax's ``ppo.train`` arguments of the same names, and its
    defaults for the rest: no action repeat, no resets between evaluations, advantages normalised,
    value loss weight 0.5). ``num_evals`` - 1 epochs, each followed by an evaluation (process 0) and
    ``checkpoint_fn(env_steps, params, training_state, env_state, logger_state)``; with
    ``num_evals`` > 1 a fresh run also evaluates and checkpoints before training.

    Starting points: fresh from ``seed``, with ``restore_params`` (normalizer, policy, value) in
    place of the initial networks and ``env_steps`` as the step count (a params-only resume:
    optimiser, keys and envs start afresh); or ``resume(training_state, env_state) ->
    (training_state, env_state, logger_state)``, given the fresh state and the envs' State with
    ``num_envs`` on its leading axis (``jax.ShapeDtypeStruct`` leaves: the envs are not reset), which
    returns a checkpoint's (`checkpoint_fn`'s arguments; the env state laid out as given).
    ``progress_fn(env_steps, metrics)``: brax's evaluation metrics, and the training-episode means
    (``episode/*``) with ``log_training_metrics``; ``env_steps`` counts from the run's start.

    Returns (params, metrics): the (normalizer, policy, value) trained and the last evaluation's."""
    from stages.common import jax_compat

    jax_compat.install()  # (jax.device_put_replicated on JAX >= 0.10)
    process_count, process_id = jax.process_count(), jax.process_index()
    n_dev = jax.local_device_count()
    if max_devices_per_host:
        n_dev = min(n_dev, int(max_devices_per_host))
    devices = jax.local_devices()[:n_dev]
    device_count = n_dev * process_count
    if (batch_size * num_minibatches) % num_envs or num_envs % device_count:
        raise ValueError(f"num_envs {num_envs} must divide batch_size x num_minibatches and split over {device_count} devices")
    steps_per_update = batch_size * unroll_length * num_minibatches  # env steps of one training step
    epochs = max(num_evals - 1, 1)
    updates_per_epoch = int(np.ceil(num_timesteps / (epochs * steps_per_update)))

    # the keys as brax derives them: the networks' from the seed alone, the rest per process
    global_key, local_key = jax.random.split(jax.random.PRNGKey(seed))
    local_key = jax.random.fold_in(local_key, process_id)
    local_key, key_env, eval_key = jax.random.split(local_key, 3)
    key_policy, key_value = jax.random.split(global_key)

    env = wrap_env_fn(environment, episode_length=episode_length, action_repeat=1, randomization_fn=None)
    key_envs = jax.random.split(key_env, num_envs // process_count)
    key_envs = jnp.reshape(key_envs, (n_dev, -1) + key_envs.shape[1:])
    reset = jax.pmap(env.reset, axis_name=AXIS)
    env_state = jax.eval_shape(reset, key_envs) if resume is not None else reset(key_envs)
    obs_shape = jax.tree_util.tree_map(lambda x: x.shape[2:], env_state.obs)

    normalize = running_statistics.normalize if normalize_observations else (lambda x, y: x)
    ppo_network = network_factory(obs_shape, env.action_size, preprocess_observations_fn=normalize)
    make_policy = ppo_networks.make_inference_fn(ppo_network)

    adaptive_kl = (ppo_optimizer.LRSchedule(learning_rate_schedule or ppo_optimizer.LRSchedule.NONE)
                   == ppo_optimizer.LRSchedule.ADAPTIVE_KL)
    optimizer = (optax.inject_hyperparams(optax.adam)(learning_rate=learning_rate) if adaptive_kl
                 else optax.adam(learning_rate=learning_rate))
    if max_grad_norm is not None:
        optimizer = optax.chain(optax.clip_by_global_norm(max_grad_norm), optimizer)
    loss_fn = functools.partial(ppo_losses.compute_ppo_loss, ppo_network=ppo_network, entropy_cost=entropy_cost,
                                discounting=discounting, reward_scaling=reward_scaling, gae_lambda=gae_lambda,
                                clipping_epsilon=clipping_epsilon, normalize_advantage=True)
    loss_and_grad = gradients.loss_and_pgrad(loss_fn, pmap_axis_name=AXIS, has_aux=True)

    def minibatch_step(carry, data, normalizer_params):
        opt_state, params, key = carry
        key, key_loss = jax.random.split(key)
        (_, metrics), grads = loss_and_grad(params, normalizer_params, data, key_loss)
        if adaptive_kl:
            kl = jax.lax.pmean(metrics["kl_mean"], axis_name=AXIS)
            opt_state, lr = ppo_optimizer.adaptive_kl_learning_rate(
                opt_state, kl, desired_kl, min_learning_rate=learning_rate_schedule_min_lr,
                max_learning_rate=learning_rate_schedule_max_lr)
        else:
            lr = jnp.array(learning_rate)
        metrics["learning_rate"] = lr
        updates, opt_state = optimizer.update(grads, opt_state)
        return (opt_state, optax.apply_updates(params, updates), key), metrics

    def sgd_step(carry, _, data, normalizer_params):
        opt_state, params, key = carry
        key, key_perm, key_grad = jax.random.split(key, 3)

        def minibatches(x):
            return jnp.reshape(jax.random.permutation(key_perm, x), (num_minibatches, -1) + x.shape[1:])

        (opt_state, params, _), metrics = jax.lax.scan(
            functools.partial(minibatch_step, normalizer_params=normalizer_params), (opt_state, params, key_grad),
            jax.tree_util.tree_map(minibatches, data), length=num_minibatches)
        return (opt_state, params, key), metrics

    def training_step(carry, _):
        ts, state, key = carry
        key_sgd, key_unroll, next_key = jax.random.split(key, 3)
        policy = make_policy((ts.normalizer_params, ts.params.policy, ts.params.value))

        def unroll(c, _):
            s, k = c
            k, k_next = jax.random.split(k)
            s, data = acting.generate_unroll(env, s, policy, k, unroll_length,
                                             extra_fields=("truncation", "episode_metrics", "episode_done"))
            return (s, k_next), data

        (state, _), data = jax.lax.scan(unroll, (state, key_unroll), (),
                                        length=batch_size * num_minibatches // num_envs)
        # (batch_size * num_minibatches, unroll_length, ...)
        data = jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 1, 2), data)
        data = jax.tree_util.tree_map(lambda x: jnp.reshape(x, (-1,) + x.shape[2:]), data)
        norm = ts.normalizer_params
        if not adaptive_kl:
            norm = running_statistics.update(norm, data.observation, pmap_axis_name=AXIS)
        (opt_state, params, _), metrics = jax.lax.scan(
            functools.partial(sgd_step, data=data, normalizer_params=norm), (ts.optimizer_state, ts.params, key_sgd),
            (), length=num_updates_per_batch)
        if adaptive_kl:  # after the SGD passes: the KL compares with the rollouts' own normalisation
            norm = running_statistics.update(norm, data.observation, pmap_axis_name=AXIS)
        ts = ts.replace(optimizer_state=opt_state, params=params, normalizer_params=norm,
                        env_steps=ts.env_steps + steps_per_update)
        if log_training_metrics:
            jax.debug.callback(logger.update, data.extras["state_extras"]["episode_metrics"],
                               data.extras["state_extras"]["episode_done"], metrics)
        return (ts, state, next_key), metrics

    def training_epoch(ts, state):
        # brax's host-side split of its loop key, done here: the epoch's key, one per device
        epoch_key, key = jax.random.split(ts.key)
        device_key = jax.random.split(epoch_key, n_dev)[jax.lax.axis_index(AXIS)]
        (ts, state, _), metrics = jax.lax.scan(training_step, (ts, state, device_key), (), length=updates_per_epoch)
        return ts.replace(key=key), state, jax.tree_util.tree_map(jnp.mean, metrics)

    training_epoch = jax.pmap(training_epoch, axis_name=AXIS, donate_argnums=(0, 1))

    init_params = ppo_losses.PPONetworkParams(policy=ppo_network.policy_network.init(key_policy),
                                              value=ppo_network.value_network.init(key_value))
    obs_spec = jax.tree_util.tree_map(lambda x: specs.Array(x.shape[-1:], jnp.dtype("float32")), env_state.obs)
    ts = TrainingState(optimizer_state=optimizer.init(init_params), params=init_params,
                       normalizer_params=running_statistics.init_state(obs_spec, std_eps=0.0, mode="welford"),
                       env_steps=uint64(env_steps), key=local_key, eval_key=eval_key)
    if restore_params is not None:
        ts = ts.replace(normalizer_params=restore_params[0],
                        params=ts.params.replace(policy=restore_params[1], value=restore_params[2]))
    logger_state = None
    if resume is not None:
        flat = jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct((x.shape[0] * x.shape[1],) + x.shape[2:], x.dtype),
                                      env_state)
        ts, env_state, logger_state = resume(ts, flat)
        env_state = jax.tree_util.tree_map(lambda x: np.reshape(x, (n_dev, x.shape[0] // n_dev) + x.shape[1:]), env_state)
        env_state = _shard(_strip_weak_type(env_state), devices)
    start = int(ts.env_steps.to_numpy())
    logger = EpisodeMetrics(training_metrics_steps or steps_per_update, progress_fn, state=logger_state,
                            env_steps=start)

    def params_of(t):
        return t.normalizer_params, t.params.policy, t.params.value

    if num_timesteps == 0:
        return jax.device_get(params_of(ts)), {}
    ts = jax.device_put_replicated(_strip_weak_type(ts), devices)

    eval_wrapped = wrap_env_fn(eval_env, episode_length=episode_length, action_repeat=1, randomization_fn=None)
    evaluator = acting.Evaluator(eval_wrapped, functools.partial(make_policy, deterministic=deterministic_eval),
                                 num_eval_envs=num_eval_envs, episode_length=episode_length, action_repeat=1,
                                 key=_unpmap(ts.eval_key))
    metrics: dict = {}

    def evaluate_and_checkpoint(ts, state, training_metrics):
        nonlocal metrics
        params = _unpmap(params_of(ts))
        metrics = evaluator.run_evaluation(params, training_metrics)
        # the evaluator's key after this evaluation goes with the checkpoint
        ts = ts.replace(eval_key=jax.device_put_replicated(evaluator._key, devices))
        step = int(_unpmap(ts.env_steps).to_numpy())
        progress_fn(step, metrics)
        checkpoint_fn(step, params, _unpmap(ts), state, logger.state())
        return ts

    if resume is None and process_id == 0 and num_evals > 1:
        ts = evaluate_and_checkpoint(ts, env_state, {})
    elif process_id == 0:
        # compile the evaluator before the training epoch is traced, as a fresh run's first
        # evaluation does (compiled, not run: the keys and results are unchanged). Traced after the
        # epoch, it finds JAX's bounded tracing caches (vmap's batched jaxprs, jit's traces: 2048
        # entries each) full, evicts entries it made itself, so identical sub-functions come out
        # as separate functions and the persistent compilation cache misses the fresh run's entry
        evaluator._generate_eval_unroll.lower(evaluator._eval_state_to_donate, _unpmap(params_of(ts)),
                                              jax.random.split(evaluator._key)[1]).compile()
    walltime = 0.0
    for _ in range(epochs):
        t = time.time()
        ts, env_state = _strip_weak_type((ts, env_state))
        ts, env_state, epoch_metrics = _strip_weak_type(training_epoch(ts, env_state))
        epoch_metrics = jax.tree_util.tree_map(jnp.mean, epoch_metrics)
        jax.tree_util.tree_map(lambda x: x.block_until_ready(), epoch_metrics)
        dt = time.time() - t
        walltime += dt
        training_metrics = {"training/sps": updates_per_epoch * steps_per_update / dt, "training/walltime": walltime,
                            **{f"training/{k}": v for k, v in epoch_metrics.items()}}
        if process_id == 0:
            ts = evaluate_and_checkpoint(ts, env_state, training_metrics)
    steps = int(_unpmap(ts.env_steps).to_numpy())
    if steps - start < num_timesteps:
        raise AssertionError(f"trained {steps - start} env steps, fewer than num_timesteps {num_timesteps}")
    pmap.assert_is_replicated(ts)
    params = jax.device_get(_unpmap(params_of(ts)))
    pmap.synchronize_hosts()
    return params, metrics
