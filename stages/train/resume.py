"""The training state file beside a checkpoint (schema ``train_state``): what a resumed run needs
to take the steps the uninterrupted run takes.

The policy bundle holds the parameters only (what evaluation and deployment read, and what is
shipped); `state_path` names the file written with it at every checkpoint, holding the rest of
the loop: the PPO `TrainingState` (Adam's moments, the adaptive-KL learning rate, the normaliser,
the step count, the loop's and the evaluator's PRNG keys), the training envs' brax ``State`` and
the training-episode logger's windows.

Of each env's mjx ``Data`` only MuJoCo's integration state is stored (`DATA_FIELDS`,
mjSTATE_INTEGRATION: what ``mj_step`` reads; every other field it recomputes before reading it,
and the env reads no other field of the state it is given before stepping); the rest of the
State is stored whole: the observation, the brax episode wrapper's counters and each env's
``info`` (support level, failure histogram, curriculum counter, augmentation and randomisation
draws, observation lag and history, its PRNG key).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stages.common.errors import InputError
from stages.common.policy import flatten_tree, unflatten_tree

SCHEMA = "train_state"
# mjSTATE_INTEGRATION, as far as mjx's Data has the field
DATA_FIELDS = ("time", "qpos", "qvel", "act", "qacc_warmstart", "ctrl", "qfrc_applied", "xfrc_applied", "eq_active",
               "mocap_pos", "mocap_quat", "userdata", "plugin_state")


# where a resumed run may meet metrics the stored envs lack (zeros; see read_state)
NEW_METRICS = ("env/metrics/", "env/info/episode_metrics/")
# optional domain-randomisation draws a resumed run's config may add (its nominal factor 1 until
# the env's next reset draws it; stages/env/randomize.py)
NEW_DRAWS = ("env/info/dr/friction_all",)


def missing_env_leaf(name: str) -> float | None:
    """What a stored env lacking the leaf ``name`` continues with: 0 for a metric, 1 for an optional
    randomisation factor, None (refused) for anything else."""
    if name.startswith(NEW_METRICS):
        return 0.0
    return 1.0 if name in NEW_DRAWS else None


def state_path(bundle: str | Path) -> Path:
    """The state file of a bundle: ``train_state.npz`` beside ``policy.npz``, else
    ``<stem>.train_state.npz``."""
    bundle = Path(bundle)
    return bundle.with_name("train_state.npz" if bundle.name == "policy.npz" else f"{bundle.stem}.train_state.npz")


def _stored(env_state):
    """The env State with its pipeline_state cut to the integration state (a dict of `DATA_FIELDS`)."""
    ps = env_state.pipeline_state
    return env_state.replace(pipeline_state={f: getattr(ps, f) for f in DATA_FIELDS if hasattr(ps, f)})


def state_arrays(training_state, env_state, logger_state: dict) -> dict[str, np.ndarray]:
    """The state file's arrays; ``env_state`` laid out over devices (devices, envs per device, ...)
    as the loop has it, stored with the envs on one axis."""
    import jax

    env = jax.device_get(_stored(env_state))
    env = jax.tree_util.tree_map(lambda x: np.reshape(x, (x.shape[0] * x.shape[1],) + x.shape[2:]), env)
    out = flatten_tree("training", jax.device_get(training_state))
    out.update(flatten_tree("env", env))
    out.update({f"logger/{k}": np.asarray(v) for k, v in logger_state.items()})
    return out


def state_meta(env_steps: int, network: dict, num_envs: int, devices: int) -> dict:
    return {"env_steps": int(env_steps), "network": network, "num_envs": int(num_envs), "devices": int(devices),
            "data_fields": list(DATA_FIELDS)}


def read_state(bundle, network: dict, num_envs: int):
    """The state file beside ``bundle`` (a `PolicyBundle`) as ``(resume, meta)``, ``resume`` being
    `stages.train.ppo.train`'s callback; None where there is none. The file must be the bundle's
    pair (its step count, network and parameters) and fit this run (its network and num_envs):
    else an `InputError` naming the file and the field."""
    from stages.common.artifacts import read_npz

    path = state_path(bundle.path)
    if not path.exists():
        return None
    art = read_npz(path, SCHEMA)
    meta, arrays = art.meta, art.data
    if meta["env_steps"] != int(bundle.meta.get("env_steps", 0)):
        raise InputError(path, "meta.env_steps", f"is {meta['env_steps']:,d}; its bundle {bundle.path} is at "
                         f"{int(bundle.meta.get('env_steps', 0)):,d} (not the pair written together)")
    if meta["network"] != bundle.network:
        raise InputError(path, "meta.network", f"is {meta['network']}; its bundle {bundle.path} has {bundle.network}")
    if meta["network"] != network:
        raise InputError(path, "meta.network", f"is {meta['network']}; this run's network is {network}")
    if meta["num_envs"] != num_envs:
        raise InputError(path, "meta.num_envs", f"is {meta['num_envs']}; this run trains {num_envs} envs "
                         "(resume with the same num_envs)")
    for group, sub in (("normalizer", "normalizer_params"), ("policy", "params/policy"), ("value", "params/value")):
        for name, want in bundle.params.items():
            if name.startswith(f"params/{group}/"):
                got = arrays.get(f"training/{sub}/" + name.removeprefix(f"params/{group}/"))
                if got is None or got.shape != want.shape or not np.array_equal(got, want):
                    raise InputError(path, f"training/{sub}/" + name.removeprefix(f"params/{group}/"),
                                     f"differs from {name} of its bundle {bundle.path} (not the pair written together)")

    def resume(training_state, env_template):
        ts = unflatten_tree(arrays, "training", training_state, path, missing="is missing (another PPO setup)",
                            expects="this run's training state has")
        # a metric the stored envs did not have (a reward term added between links) starts at 0:
        # metrics are each step's outputs and their episode sums, which nothing the envs or the
        # policy compute reads; an optional randomisation factor added by a fine-tune's config
        # (randomize.friction_all) is 1 until the env's next reset
        stored = unflatten_tree(arrays, "env", _stored(env_template), path,
                                missing="is missing (another env)", expects="this run's envs have",
                                fill=missing_env_leaf)
        import jax

        full = jax.tree_util.tree_map(lambda s: np.zeros(s.shape, s.dtype), env_template.pipeline_state)
        env = stored.replace(pipeline_state=full.replace(**stored.pipeline_state))
        logger = {k.removeprefix("logger/"): v for k, v in arrays.items() if k.startswith("logger/")}
        return ts, env, logger

    return resume, meta
