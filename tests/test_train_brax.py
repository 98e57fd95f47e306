"""stages/train/ppo.py (our PPO loop, which checkpoints and resumes exactly) against brax's own
ppo.train as the independent reference: the same seed, config and env train the same parameters
and log the same training-episode means at the same steps. The settings are the toy run's
(tests/train_helpers.py) with the pair recipes' adaptive-KL learning rate and training-episode
metrics on (the constant learning rate of the toy run in tests/test_train.py is compared there);
regrind-train runs in a process of its own, brax's ppo.train here.
"""

import json

import pytest
from train_helpers import TINY, assert_same_params, brax_reference, make_pair, run_train

pytestmark = [pytest.mark.slow, pytest.mark.mjx]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    pair = make_pair(tmp_path_factory.mktemp("train_brax"))
    (pair / "tiny_adaptive.yaml").write_text(TINY + "learning_rate_schedule: ADAPTIVE_KL\nlog_training_metrics: true\n")
    res = run_train(pair, pair / "policy", ppo="tiny_adaptive.yaml")
    assert res.exit_code == 0, res.output
    return pair / "policy"


def test_loop_matches_brax_ppo(trained):
    """regrind-train's toy run (its bundle and metrics.jsonl) against brax's ppo.train with the
    same seed, config and env (from the bundle; brax without its evaluations, which train
    nothing): the same parameters after the two iterations, and the same training-episode means
    (the adaptive learning rate's KL among them) at the same steps."""
    params, brax_rows, kw, b = brax_reference(trained)
    assert kw["learning_rate_schedule"] == "ADAPTIVE_KL" and kw["log_training_metrics"] is True
    assert_same_params(b.params, params)

    rows = [json.loads(line) for line in (trained / "metrics.jsonl").read_text().splitlines()]
    ours = [(r["env_steps"], {k: v for k, v in r.items() if k.startswith("episode/") and k != "episode/sps"})
            for r in rows if "episode/sps" in r]
    theirs = [(s, {k: float(v) for k, v in m.items() if k != "episode/sps"}) for s, m in brax_rows if "episode/sps" in m]
    assert [s for s, _ in ours] == [s for s, _ in theirs] == [32, 64]
    assert "episode/length" in ours[-1][1] and "episode/kl_mean" in ours[-1][1]
    for (_, a), (_, c) in zip(ours, theirs, strict=True):
        assert sorted(a) == sorted(c) and all(a[k] == pytest.approx(c[k], rel=1e-5, abs=1e-7) for k in a), (a, c)
