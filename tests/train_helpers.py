"""The toy training run shared by tests/test_train.py and tests/test_train_brax.py: the pair (the
skeleton test hand with the scissors, a still reference), its PPO and env override files, and
regrind-train run in a process of its own, as a user runs it.

One training per process, as users run it: the third in-process training of one test worker
crashed it three times out of three (a segmentation fault in XLA's executable (de)serialisation),
which no run in a process of its own has shown. A process that runs the same command as an earlier
one (a rerun of the tests on a machine) loads its programs from the persistent
compilation cache (tests/conftest.py), about 4 times faster than compiling them; the modules JAX
lowers depend on what the process traced before (the same training run again in one process, or
a resumed run, deduplicates its helper functions differently), so other runs compile again.
"""

import sys
from pathlib import Path
from types import SimpleNamespace

from interrupt_helpers import run_killed
from reference_helpers import write_still_reference

TASK = "scissors"
HAND = Path(__file__).parent / "assets" / "skeleton_hand" / "hand.yaml"  # name: skeleton, 45 joints
ACTIONS = 6 + 45  # the wrist's 6 + one per hand joint

# 4 evaluation envs, not the default 128: an evaluation of 128 takes about 100 s on 2 CPU cores,
# and which envs are evaluated changes neither training nor the evaluator's keys. (The default
# size once hung a CPU run in XLA's thread pool, README "Determinism": its regression is
# test_bad_input's test_batched_cholesky_side_by_side_does_not_deadlock_on_two_cpus, which hangs
# without the fix.)
TINY = """num_timesteps: 64
num_envs: 4
unroll_length: 4
batch_size: 4
num_minibatches: 2
num_updates_per_batch: 1
num_evals: 2
num_eval_envs: 4
policy_hidden_layer_sizes: [16, 16]
value_hidden_layer_sizes: [16, 16]
"""


def make_pair(d: Path) -> Path:
    """The scene, a 60-frame still reference and the override files in ``d``."""
    from stages.common.models.scene import build_scene

    scene = build_scene(TASK, HAND, visual=False)
    scene.write(d / "scene.xml")
    _, meta = write_still_reference(d / "reference.npz", scene, T=60)
    # recorded as retarget records a hand given by path, relative to the checkout
    assert (meta["hand"], meta["hand_yaml"]) == ("skeleton", "tests/assets/skeleton_hand/hand.yaml")
    (d / "tiny.yaml").write_text(TINY)
    # an env override file in place of the pair's training recipe: object support on (its code
    # path trains here), the default 0.15 m termination, so the evaluation runs every episode of
    # the lifted test reference to its end
    (d / "env.yaml").write_text("support:\n  enabled: true\ntermination:\n  keypoint_error: 0.15\n")
    return d


def train_args(pair: Path, out: Path, *extra, ppo: str = "tiny.yaml") -> list[str]:
    return [str(pair / "reference.npz"), "--out", str(out), "--ppo-config", str(pair / ppo),
            "--env-config", str(pair / "env.yaml"), "--seed", "0", *map(str, extra)]


def run_stage(module: str, args, timeout: float = 1200):
    """``python -m <module> args`` in a process of its own (`interrupt_helpers.run_killed`, not
    signalled): ``exit_code`` and ``output`` (stdout, then stderr), as click's CliRunner gives them."""
    res = run_killed([sys.executable, "-m", module, *args], timeout=timeout)
    return SimpleNamespace(exit_code=res.returncode, output=res.stdout + res.stderr)


def run_train(pair: Path, out: Path, *extra, ppo: str = "tiny.yaml"):
    """regrind-train in a process of its own (`run_stage`)."""
    return run_stage("stages.train.cli", train_args(pair, out, *extra, ppo=ppo))


def brax_reference(trained):
    """brax's own ppo.train (without its evaluations, which train nothing) with the env, network
    and PPO settings of the toy run whose output folder is ``trained`` (from its bundle), the pair
    files beside it: (brax's params, brax's progress rows, the settings, the bundle)."""
    import jax
    from brax.training.agents.ppo import train as brax_ppo

    from stages.common import jax_compat
    from stages.common.config_overrides import ConfigDict
    from stages.common.policy import make_network_factory, read_policy
    from stages.env.factory import make_env
    from stages.env.wrappers import wrap_for_training

    b = read_policy(trained / "policy.npz")
    cfg, ppo = ConfigDict(b.meta["env_config"], type_safe=False), ConfigDict(b.meta["ppo_config"], type_safe=False)
    where = dict(scene_xml=trained.parent / "scene.xml", reference=trained.parent / "reference.npz")
    env = make_env(TASK, HAND, cfg=cfg, **where)
    jax_compat.install()
    keys = ("num_timesteps", "num_envs", "unroll_length", "batch_size", "num_minibatches", "num_updates_per_batch",
            "learning_rate", "entropy_cost", "discounting", "gae_lambda", "clipping_epsilon", "max_grad_norm",
            "reward_scaling", "normalize_observations", "num_evals", "learning_rate_schedule", "desired_kl",
            "log_training_metrics")
    kw = dict({k: ppo[k] for k in keys}, wrap_env_fn=wrap_for_training, episode_length=env.episode_steps,
              network_factory=make_network_factory(b.network), seed=0)
    rows = []
    _, params, _ = brax_ppo.train(environment=env, run_evals=False, progress_fn=lambda s, m: rows.append((s, m)), **kw)
    return jax.device_get(params), rows, kw, b


def assert_same_params(got, want):
    """Two sets of policy parameters (flat dicts or brax's pytrees) equal to rtol 1e-5."""
    import numpy as np

    from stages.common.policy import flatten_params

    got, want = (p if isinstance(p, dict) else flatten_params(p) for p in (got, want))
    assert sorted(got) == sorted(want)
    for k, v in want.items():
        np.testing.assert_allclose(got[k], v, rtol=1e-5, atol=1e-7, err_msg=k)
