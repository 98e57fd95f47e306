"""The policy bundle: a trained residual policy as one NPZ artifact (schema ``policy``).

What training writes, evaluation reads and deployment runs. Every parameter of brax's PPO state
is stored under ``params/<path>`` (``normalizer/...``, ``policy/...``, ``value/...``; the path is
the pytree key path, so names say what they are), which is enough to resume training. The
header's ``meta.network`` says how to run the actor without brax or JAX:

    a = tanh(MLP((obs - mean) / std)[:nu])     # deterministic action in (-1, 1)

with the MLP's hidden layers followed by ``activation`` (swish = x * sigmoid(x)) and a linear
output layer of 2 nu values (the tanh-normal's loc and pre-softplus scale). ``obs`` is the actor
observation ``obs[meta.network.policy_obs_key]`` in the env's order (see stages/env/tracking.py).
The residual becomes a joint target through the env config's alpha: q_target = q_ref + alpha a.

brax is imported lazily: reading a bundle and `actor_action` need only numpy.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from .errors import SchemaError

PARAM_PREFIX = "params/"
ACTIVATIONS = ("swish", "relu", "tanh", "elu")


# --------------------------------------------------------------------------------------------
# pytrees <-> flat named arrays


def _key_name(entry) -> str:
    for attr in ("key", "name", "idx"):
        if hasattr(entry, attr):
            return str(getattr(entry, attr))
    return str(entry)


def flatten_tree(prefix: str, tree) -> dict[str, np.ndarray]:
    """A pytree -> {``<prefix>/<key path>``: array} (dict keys, attribute names and indices joined by '/')."""
    import jax

    return {f"{prefix}/" + "/".join(_key_name(p) for p in path): np.asarray(leaf)
            for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]}


def unflatten_tree(arrays: Mapping[str, np.ndarray], prefix: str, template, source: str | Path,
                   missing: str = "is missing: the bundle was written for another network",
                   expects: str = "the network expects", fill: Callable[[str], float | None] | None = None):
    """Fill a ``template`` pytree (arrays or ``jax.ShapeDtypeStruct`` leaves) with the arrays
    `flatten_tree` named, each cast to its leaf's dtype; a missing name or another shape is a
    `SchemaError` naming ``source`` and the array, except that a missing name for which
    ``fill(name)`` gives a value is filled with it."""
    import jax
    import jax.numpy as jnp

    leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
    filled = []
    for path, leaf in leaves:
        name = f"{prefix}/" + "/".join(_key_name(p) for p in path)
        value = fill(name) if name not in arrays and fill is not None else None
        if value is not None:
            filled.append(jnp.full(np.shape(leaf), value, leaf.dtype))
            continue
        if name not in arrays:
            raise SchemaError(source, name, missing)
        arr = np.asarray(arrays[name])
        if arr.shape != np.shape(leaf):
            raise SchemaError(source, name, f"has shape {arr.shape}, {expects} {np.shape(leaf)}")
        filled.append(jnp.asarray(arr, dtype=leaf.dtype if hasattr(leaf, "dtype") else jnp.asarray(leaf).dtype))
    return jax.tree_util.tree_unflatten(treedef, filled)


def flatten_params(params: tuple) -> dict[str, np.ndarray]:
    """(normalizer, policy, value) pytrees -> {``params/<group>/<path>``: array}."""
    out = {}
    for group, tree in zip(("normalizer", "policy", "value"), params, strict=True):
        out.update(flatten_tree(f"{PARAM_PREFIX}{group}", tree))
    return out


def unflatten_params(arrays: Mapping[str, np.ndarray], template: tuple, source: str | Path = "policy") -> tuple:
    """Fill a (normalizer, policy, value) template pytree with the named arrays of a bundle."""
    return tuple(unflatten_tree(arrays, f"{PARAM_PREFIX}{group}", tree, source)
                 for group, tree in zip(("normalizer", "policy", "value"), template, strict=True))


# --------------------------------------------------------------------------------------------
# the actor without brax


@dataclass(frozen=True)
class ActorMLP:
    """The deterministic actor as numpy arrays."""

    obs_mean: np.ndarray
    obs_std: np.ndarray
    kernels: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    activation: str
    action_size: int

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = (np.asarray(obs, np.float64) - self.obs_mean) / self.obs_std
        n = len(self.kernels)
        for i, (w, b) in enumerate(zip(self.kernels, self.biases, strict=True)):
            x = x @ w + b
            if i < n - 1:
                x = _activate(x, self.activation)
        return np.tanh(x[..., : self.action_size])


def _activate(x: np.ndarray, name: str) -> np.ndarray:
    if name == "swish":
        return x / (1.0 + np.exp(-x))
    if name == "relu":
        return np.maximum(x, 0.0)
    if name == "tanh":
        return np.tanh(x)
    if name == "elu":
        return np.where(x > 0, x, np.expm1(np.minimum(x, 0.0)))
    raise ValueError(f"activation '{name}': expected one of {ACTIVATIONS}")


def actor_from_arrays(arrays: Mapping[str, np.ndarray], network: Mapping[str, Any],
                      source: str | Path = "policy") -> ActorMLP:
    """The numpy actor of a bundle (``arrays`` = its ``params/...`` arrays, ``network`` = meta.network)."""
    key = network["policy_obs_key"]
    mean_name = f"{PARAM_PREFIX}normalizer/mean/{key}"
    std_name = f"{PARAM_PREFIX}normalizer/std/{key}"
    for name in (mean_name, std_name):
        if name not in arrays:
            raise SchemaError(source, name, "is missing (the actor's observation normaliser)")
    layer_re = re.compile(rf"^{re.escape(PARAM_PREFIX)}policy/params/hidden_(\d+)/(kernel|bias)$")
    layers: dict[int, dict[str, np.ndarray]] = {}
    for name, arr in arrays.items():
        m = layer_re.match(name)
        if m:
            layers.setdefault(int(m.group(1)), {})[m.group(2)] = np.asarray(arr, np.float64)
    n = len(layers)
    if n == 0 or sorted(layers) != list(range(n)) or any(set(v) != {"kernel", "bias"} for v in layers.values()):
        raise SchemaError(source, f"{PARAM_PREFIX}policy/params/hidden_*", "the actor's layers are missing or incomplete")
    kernels = tuple(layers[i]["kernel"] for i in range(n))
    biases = tuple(layers[i]["bias"] for i in range(n))
    nu = int(network["action_size"])
    if kernels[-1].shape[1] != 2 * nu:
        raise SchemaError(source, f"{PARAM_PREFIX}policy/params/hidden_{n - 1}/kernel",
                          f"has {kernels[-1].shape[1]} outputs, expected 2 x action_size = {2 * nu}")
    return ActorMLP(np.asarray(arrays[mean_name], np.float64), np.asarray(arrays[std_name], np.float64), kernels,
                    biases, str(network.get("activation", "swish")), nu)


# --------------------------------------------------------------------------------------------
# brax networks from a bundle's network description


def network_meta(observation_size: Mapping[str, tuple], action_size: int, cfg) -> dict:
    """``meta.network`` of a bundle: what builds the brax networks and the numpy actor."""
    return {
        "policy_hidden_layer_sizes": [int(n) for n in cfg.policy_hidden_layer_sizes],
        "value_hidden_layer_sizes": [int(n) for n in cfg.value_hidden_layer_sizes],
        "activation": str(cfg.activation),
        "distribution": "tanh_normal",
        "policy_obs_key": "state",
        "value_obs_key": "privileged_state",
        "observation_size": {k: int(v[0]) for k, v in observation_size.items()},
        "action_size": int(action_size),
        "normalize_observations": bool(cfg.normalize_observations),
    }


def make_network_factory(network: Mapping[str, Any]):
    """brax PPO ``network_factory`` for a network description (``network_meta``)."""
    import functools

    from brax.training.agents.ppo import networks as ppo_networks
    from flax import linen

    act = {"swish": linen.swish, "relu": linen.relu, "tanh": linen.tanh, "elu": linen.elu}[network["activation"]]
    return functools.partial(
        ppo_networks.make_ppo_networks,
        policy_hidden_layer_sizes=tuple(network["policy_hidden_layer_sizes"]),
        value_hidden_layer_sizes=tuple(network["value_hidden_layer_sizes"]),
        activation=act, policy_obs_key=network["policy_obs_key"], value_obs_key=network["value_obs_key"],
        distribution_type=network["distribution"])


def _brax_networks(network: Mapping[str, Any]):
    """brax's PPONetworks for a network description, with its observation normaliser."""
    from brax.training import types as btypes
    from brax.training.acme import running_statistics

    sizes = {k: (int(v),) for k, v in network["observation_size"].items()}
    normalize = running_statistics.normalize if network.get("normalize_observations", True) else \
        btypes.identity_observation_preprocessor
    return make_network_factory(network)(sizes, int(network["action_size"]), preprocess_observations_fn=normalize)


def params_template(network: Mapping[str, Any], seed: int = 0) -> tuple:
    """A freshly initialised (normalizer, policy, value) with the structure brax's PPO uses."""
    import jax
    import jax.numpy as jnp
    from brax.training.acme import running_statistics, specs

    sizes = {k: (int(v),) for k, v in network["observation_size"].items()}
    nets = _brax_networks(network)
    k1, k2 = jax.random.split(jax.random.PRNGKey(seed))
    norm = running_statistics.init_state({k: specs.Array(v, jnp.dtype("float32")) for k, v in sizes.items()})
    return norm, nets.policy_network.init(k1), nets.value_network.init(k2)


def make_brax_policy(network: Mapping[str, Any], params: tuple, deterministic: bool = True):
    """brax's inference function for restored params: ``policy(obs, key) -> (action, extras)``."""
    from brax.training.agents.ppo import networks as ppo_networks

    return ppo_networks.make_inference_fn(_brax_networks(network))(params, deterministic=deterministic)


# --------------------------------------------------------------------------------------------
# reading a bundle


@dataclass
class PolicyBundle:
    path: Path
    meta: dict
    provenance: dict
    params: dict[str, np.ndarray]  # the ``params/...`` arrays

    @property
    def network(self) -> dict:
        return self.meta["network"]

    def actor(self) -> ActorMLP:
        return actor_from_arrays(self.params, self.network, self.path)

    def brax_params(self) -> tuple:
        return unflatten_params(self.params, params_template(self.network), self.path)


def read_policy(path: str | Path) -> PolicyBundle:
    from .artifacts import read_npz

    art = read_npz(path, "policy")
    params = {k: v for k, v in art.data.items() if k.startswith(PARAM_PREFIX)}
    return PolicyBundle(Path(path), art.meta, art.provenance, params)
