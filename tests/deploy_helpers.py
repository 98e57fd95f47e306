"""Shared by the deploy and sysid tests: a tiny scissors pair (LEAP or WUJI), an untrained policy
bundle, and a hand part that echoes its targets."""

import numpy as np


def write_toy_policy(path, task="scissors", hand="leap", nu=22, hidden=(16, 16), seed=0, env_config=None,
                     gain=0.3):
    """A policy bundle with random actor weights (the untrained toy): its actions are small, smooth
    functions of the observation, which is all deploy needs to exercise the path (a larger ``gain``
    on the weights drives them to their +-1 bounds: targets that move as far as the limits let)."""
    from stages.common.artifacts import provenance, write_npz
    from stages.env.config import default_config

    cfg = env_config or default_config(task, hand).to_dict()
    obs = 3 + 6 + 1 + 3 * nu + 1
    rng = np.random.default_rng(seed)
    arrays = {"params/normalizer/mean/state": rng.normal(0, 0.1, obs).astype(np.float32),
              "params/normalizer/std/state": np.full(obs, 2.0, np.float32)}
    sizes = [obs, *hidden, 2 * nu]
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        arrays[f"params/policy/params/hidden_{i}/kernel"] = (rng.normal(0, gain / np.sqrt(a), (a, b))).astype(np.float32)
        arrays[f"params/policy/params/hidden_{i}/bias"] = np.zeros(b, np.float32)
    network = {"policy_hidden_layer_sizes": list(hidden), "value_hidden_layer_sizes": list(hidden),
               "activation": "swish", "distribution": "tanh_normal", "policy_obs_key": "state",
               "value_obs_key": "privileged_state", "observation_size": {"state": obs, "privileged_state": obs},
               "action_size": nu, "normalize_observations": True}
    meta = {"task": task, "hand": hand, "network": network, "env_config": cfg, "ppo_config": {}, "env_steps": 0,
            "complete": True}
    write_npz(path, "policy", arrays, provenance("test", {}, [], seed), meta)
    return path


def write_pair(d, T=90, hand="leap"):
    """scene.xml + reference.npz (the still reference lifted 0.1 m over T frames at 120 Hz) in d."""
    from reference_helpers import write_still_reference

    from stages.common.models.scene import build_scene

    scene = build_scene("scissors", hand, visual=False)
    scene.write(d / "scene.xml")
    write_still_reference(d / "reference.npz", scene, T=T)
    return d / "scene.xml", d / "reference.npz"


class EchoHand:
    """A hand part of a `Composite` robot that reads back what it was sent (for tests of the other parts)."""

    def __init__(self, clock, n):
        self.clock, self.q = clock, np.zeros(n)

    def start(self, q):
        self.q = np.asarray(q, float).copy()

    def read(self):
        return self.clock.now(), self.q.copy(), np.full(len(self.q), np.nan)

    def send(self, q):
        self.q = np.asarray(q, float).copy()

    def stop(self):
        pass

    def config(self):
        return {"hand": "echo"}
