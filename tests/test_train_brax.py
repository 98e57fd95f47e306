"""stages/train/ppo.py (our PPO loop, which checkpoints and resumes exactly) against brax's own
ppo.train as the independent reference: the same seed, config and env train the same parameters,
with the toy run's settings (tests/train_helpers.py) and with the pair recipes' adaptive-KL learning
rate and training-episode metrics. The toy run's bundle, trained by regrind-train in a process of
its own, gives the settings (and its parameters, the plain case's result); brax's ppo.train and
the adaptive case's loop run here.
"""

import jax
import numpy as np
import pytest
from train_helpers import HAND, TASK, make_pair, run_train

pytestmark = [pytest.mark.slow, pytest.mark.mjx]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    pair = make_pair(tmp_path_factory.mktemp("train_brax"))
    # (evaluating 4 envs: which envs are evaluated changes neither training nor its keys)
    res = run_train(pair, pair / "policy", ppo="tiny_eval4.yaml")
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
            "reward_scaling", "normalize_observations", "num_evals", "learning_rate_schedule", "desired_kl")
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
    """stages/train/ppo.py against brax's own ppo.train as an independent reference: the same
    seed, config and env (the toy run's, from its bundle) train the same parameters in its two
    iterations (brax without its evaluations, which train nothing)."""
    params, _, _, _, _, b = _brax_reference(trained)
    _assert_same_params(b.params, params)


def test_loop_matches_brax_ppo_adaptive_kl_and_episode_metrics(trained):
    """The same with the pair recipes' adaptive-KL learning rate and training-episode metrics on:
    the same parameters and the same training-episode means at the same steps as brax's."""
    from stages.train import ppo

    over = dict(learning_rate_schedule="ADAPTIVE_KL", log_training_metrics=True)
    want, brax_rows, env, eval_env, kw, _ = _brax_reference(trained, **over)
    rows = []
    got, _ = ppo.train(env, eval_env, num_eval_envs=4, deterministic_eval=True,
                       progress_fn=lambda s, m: rows.append((s, m)), **kw)
    _assert_same_params(got, want)

    def episodes(rs):
        return [(s, {k: float(v) for k, v in m.items() if k != "episode/sps"}) for s, m in rs if "episode/sps" in m]

    ours, theirs = episodes(rows), episodes(brax_rows)
    assert [s for s, _ in ours] == [s for s, _ in theirs] == [32, 64]
    assert "episode/length" in ours[-1][1] and "episode/kl_mean" in ours[-1][1]
    for (_, a), (_, b) in zip(ours, theirs, strict=True):
        assert sorted(a) == sorted(b) and all(a[k] == pytest.approx(b[k], rel=1e-5, abs=1e-7) for k in a), (a, b)
