"""stages/train/ppo.py (our PPO loop, which checkpoints and resumes exactly) against brax's own
ppo.train as the independent reference: the same seed, config and env train the same parameters
and log the same training-episode means at the same steps. The settings are the toy run's
(tests/train_helpers.py) with the pair recipes' adaptive-KL learning rate and training-episode
metrics on (their code paths include the constant learning rate's); regrind-train runs in a
process of its own, brax's ppo.train here.
"""

import json

import jax
import numpy as np
import pytest
from train_helpers import HAND, TASK, TINY, make_pair, run_train

pytestmark = [pytest.mark.slow, pytest.mark.mjx]

@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    pair = make_pair(tmp_path_factory.mktemp("train_brax"))
    (pair / "tiny_adaptive.yaml").write_text(TINY + "learning_rate_schedule: ADAPTIVE_KL\nlog_training_metrics: true\n")
    res = run_train(pair, pair / "policy", ppo="tiny_adaptive.yaml")
    assert res.exit_code == 0, res.output
    return pair / "policy"


def _brax_reference(trained, **over):
    """brax's own ppo.train and the toy run's env, network and PPO settings (from its bundle):
    (brax's params, brax's progress rows, the env, the eval env, the settings, the bundle)."""
    from brax.training.agents.ppo import train as brax_ppo

    from stages.common import jax_compat
    from stages.common.config_overrides import ConfigDict
    from stages.common.policy import make_network_factory, read_policy
    from stages.common.ppo_config import eval_env_config
    from stages.env.factory import make_env
    from stages.env.wrappers import wrap_for_training

    b = read_policy(trained / "policy.npz")
    cfg, ppo = ConfigDict(b.meta["env_config"], type_safe=False), ConfigDict(b.meta["ppo_config"], type_safe=False)
    where = dict(scene_xml=trained.parent / "scene.xml", reference=trained.parent / "reference.npz")
    env, eval_env = make_env(TASK, HAND, cfg=cfg, **where), make_env(TASK, HAND, cfg=eval_env_config(cfg, ppo), **where)
    jax_compat.install()
    keys = ("num_timesteps", "num_envs", "unroll_length", "batch_size", "num_minibatches", "num_updates_per_batch",
            "learning_rate", "entropy_cost", "discounting", "gae_lambda", "clipping_epsilon", "max_grad_norm",
            "reward_scaling", "normalize_observations", "num_evals", "learning_rate_schedule", "desired_kl",
            "log_training_metrics")
    kw = dict({k: ppo[k] for k in keys}, wrap_env_fn=wrap_for_training, episode_length=env.episode_steps,
              network_factory=make_network_factory(b.network), seed=0, **over)
    rows = []
    _, params, _ = brax_ppo.train(environment=env, run_evals=False, progress_fn=lambda s, m: rows.append((s, m)), **kw)
    return jax.device_get(params), rows, env, eval_env, kw, b


def _assert_same_params(got, want):
    from stages.common.policy import flatten_params

    got, want = (p if isinstance(p, dict) else flatten_params(p) for p in (got, want))
    assert sorted(got) == sorted(want)
    for k, v in want.items():
        np.testing.assert_allclose(got[k], v, rtol=1e-5, atol=1e-7, err_msg=k)


def test_loop_matches_brax_ppo(trained):
    """regrind-train's toy run (its bundle and metrics.jsonl) against brax's ppo.train with the
    same seed, config and env (from the bundle; brax without its evaluations, which train
    nothing): the same parameters after the two iterations, and the same training-episode means
    (the adaptive learning rate's KL among them) at the same steps."""
    params, brax_rows, _, _, kw, b = _brax_reference(trained)
    assert kw["learning_rate_schedule"] == "ADAPTIVE_KL" and kw["log_training_metrics"] is True
    _assert_same_params(b.params, params)

    rows = [json.loads(line) for line in (trained / "metrics.jsonl").read_text().splitlines()]
    ours = [(r["env_steps"], {k: v for k, v in r.items() if k.startswith("episode/") and k != "episode/sps"})
            for r in rows if "episode/sps" in r]
    theirs = [(s, {k: float(v) for k, v in m.items() if k != "episode/sps"}) for s, m in brax_rows if "episode/sps" in m]
    assert [s for s, _ in ours] == [s for s, _ in theirs] == [32, 64]
    assert "episode/length" in ours[-1][1] and "episode/kl_mean" in ours[-1][1]
    for (_, a), (_, c) in zip(ours, theirs, strict=True):
        assert sorted(a) == sorted(c) and all(a[k] == pytest.approx(c[k], rel=1e-5, abs=1e-7) for k in a), (a, c)
