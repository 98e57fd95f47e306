"""regrind-train at toy size on CPU (PPO over the MJX tracking env, real physics and solver):
the bundle's header, metrics and plot; the numpy actor against brax's own inference; the params
round trip; a chain link continuing exactly (the same parameters, optimiser state, env states and
metrics as one uninterrupted run); the params-only resume of a bundle without its training state;
bad input as one line; regrind-evaluate of the toy policy; the PPO loop against brax's own
ppo.train at the default constant learning rate (with the recipes' adaptive one:
tests/test_train_brax.py).

One training run (4 envs, 2 iterations of 32 transitions, 16-unit networks; tests/train_helpers.py)
is shared by the module; it, the resumed link and the uninterrupted run of both links each run in
a process of their own, as does the evaluation.
Learning itself is measured on a GPU (README, Training).

The hand is the skeleton test hand, given by the path to its hand.yaml (it lives outside
assets/hands, so no registry list names it): this run is the training smoke run of a hand added
as a folder only, beside test_hand_by_folder's scene, retargeting and zero-residual evaluation of
the same hand. It costs no MJX compile of its own: the toy run trains some hand anyway.
"""

import json

import jax
import numpy as np
import pytest
from click.testing import CliRunner
from train_helpers import (
    ACTIONS,
    HAND,
    TASK,
    assert_same_params,
    brax_reference,
    make_pair,
    run_stage,
    run_train,
    train_args,
)

pytestmark = [pytest.mark.slow, pytest.mark.mjx]


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    return make_pair(tmp_path_factory.mktemp("train"))


def _train_here(pair, out, *extra):
    """A run that stops before it compiles anything (an error, nothing left to train): here."""
    from stages.train.cli import main

    return CliRunner().invoke(main, train_args(pair, out, *extra))


@pytest.fixture(scope="module")
def trained(pair):
    res = run_train(pair, pair / "policy")
    assert res.exit_code == 0, res.output
    return pair / "policy"


def test_bundle_header_metrics_and_plot(pair, trained):
    from stages.common.artifacts import input_record
    from stages.common.policy import read_policy

    b = read_policy(trained / "policy.npz")
    assert b.meta["complete"] is True and b.meta["task"] == TASK and b.meta["hand"] == "skeleton"
    assert b.provenance["stage"] == "train" and b.provenance["seed"] == 0
    assert b.provenance["inputs"][0]["sha256"] == input_record(pair / "reference.npz")["sha256"]
    net = b.network
    assert net["action_size"] == ACTIONS and net["policy_hidden_layer_sizes"] == [16, 16]
    assert net["observation_size"]["state"] == 3 + 6 + 1 + 3 * ACTIONS + 1
    # the env config is the hand.yaml's (no env section: the env's defaults) at its object scale
    assert b.meta["env_config"]["hand"] == "skeleton" and b.meta["env_config"]["object_scale"] == 1.0
    rows = [json.loads(line) for line in (trained / "metrics.jsonl").read_text().splitlines()]
    assert [r["env_steps"] for r in rows] == [0, 64] and b.meta["env_steps"] == 64
    for r in rows:
        assert np.isfinite(r["eval/episode_reward"]) and 0.0 <= r["eval/success_rate"] <= 1.0
        # keypoint error per step = the episode's sum over its length
        assert r["eval/keypoint_error_m"] == pytest.approx(r["eval/episode_keypoint_error"] / r["eval/avg_episode_length"])
    assert (trained / "training.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (trained / "metrics.jsonl.partial").exists()


def test_loop_matches_brax_ppo_constant_learning_rate(trained):
    """The toy run (constant learning rate, the PPO default) against brax's own ppo.train with the
    same seed, config and env: the same parameters after its two iterations (the recipes'
    adaptive-KL schedule: tests/test_train_brax.py)."""
    params, _, kw, b = brax_reference(trained)
    assert kw["learning_rate_schedule"] is None
    assert_same_params(b.params, params)


@pytest.fixture(scope="module")
def chain(pair, trained):
    """The toy run's second link (the toy run is the first): --continue into a new folder from the
    toy run's bundle (--resume) with twice the budget, so one more iteration, evaluated on 4 envs."""
    out = pair / "chain"
    res = run_train(pair, out, "--continue", "--resume", str(trained / "policy.npz"), "--num-timesteps", "128")
    assert res.exit_code == 0, res.output
    assert "continuing exactly at step 64" in res.output
    return out


def test_numpy_actor_matches_brax_inference(pair, trained):
    """The deploy-side actor (numpy only, from the bundle's description) gives brax's deterministic
    actions on observations of the real env, normaliser included."""
    from stages.common.policy import make_brax_policy, read_policy
    from stages.env.config import default_config
    from stages.env.factory import make_env

    b = read_policy(trained / "policy.npz")
    env = make_env(TASK, HAND, scene_xml=pair / "scene.xml", reference=pair / "reference.npz",
                   cfg=default_config(TASK, HAND))
    obs = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(3), 3)).obs
    params = b.brax_params()
    # the normaliser has seen data: the check would pass vacuously with mean 0, std 1
    assert np.abs(np.asarray(params[0].mean["state"])).max() > 1e-3
    want, _ = make_brax_policy(b.network, params)(obs, jax.random.PRNGKey(0))
    got = b.actor()(np.asarray(obs["state"]))
    assert got.shape == (3, ACTIONS) and np.all(np.abs(got) < 1)
    np.testing.assert_allclose(got, np.asarray(want), atol=2e-5)


def test_params_round_trip_and_mismatch(trained):
    from stages.common.errors import SchemaError
    from stages.common.policy import flatten_params, params_template, read_policy, unflatten_params

    b = read_policy(trained / "policy.npz")
    again = flatten_params(unflatten_params(b.params, params_template(b.network)))
    assert sorted(again) == sorted(b.params)
    for k, v in b.params.items():
        np.testing.assert_array_equal(again[k], v)
    wider = dict(b.network, policy_hidden_layer_sizes=[32, 16])
    with pytest.raises(SchemaError, match="hidden_0/(bias|kernel).*has shape"):
        unflatten_params(b.params, params_template(wider), "policy.npz")


def test_chain_link_resumes_steps_and_curricula(pair, trained, chain):
    """One link of a chain (--continue) seeded from a finished run (--resume) with a larger budget:
    it trains what is left of num_timesteps at the same evaluation interval, continues the step
    count and every env's curricula (the envs' own counters: 16 control steps each after the
    first link, 32 after this one), keeps the earlier rows and records its link; a second
    --continue on the now complete chain changes nothing."""
    from stages.common.artifacts import read_npz
    from stages.common.policy import read_policy

    out = chain
    b = read_policy(out / "policy.npz")
    assert b.meta["env_steps"] == 128 and b.meta["complete"] is True
    assert b.meta["env_config"]["curriculum"]["start_counter"] == 0  # (fresh envs' start: the first link's)
    st = read_npz(trained / "train_state.npz", "train_state")
    assert st.meta["env_steps"] == 64 and st.meta["num_envs"] == 4
    assert st.data["env/info/counter"].tolist() == [16] * 4
    assert read_npz(out / "train_state.npz", "train_state").data["env/info/counter"].tolist() == [32] * 4
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["env_steps"] for r in rows if "eval/episode_reward" in r] == [128]  # (the link's own evaluation)
    assert any(i["path"].endswith("policy.npz") for i in b.provenance["inputs"])
    # the seed run's link, then this one
    assert [(k["env_steps_start"], k["env_steps_end"]) for k in b.meta["links"]] == [(0, 64), (64, 128)]
    assert all(k["wall_s"] > 0 and k["device"] for k in b.meta["links"])
    before = (out / "policy.npz").read_bytes()
    res = _train_here(pair, out, "--continue", "--num-timesteps", "128")
    assert res.exit_code == 0 and "complete" in res.output
    assert (out / "policy.npz").read_bytes() == before


def test_chain_continues_exactly(pair, trained, chain):
    """Two links (the toy run, then the chain's link resumed from its checkpoint) against one
    uninterrupted run of both iterations: the same parameters, optimiser state, PRNG keys, env
    states and evaluation metrics at the end (both evaluating 4 envs there)."""
    from stages.common.artifacts import read_npz
    from stages.common.policy import read_policy

    whole = pair / "whole"
    res = run_train(pair, whole, "--num-timesteps", "128", "--num-evals", "3")
    assert res.exit_code == 0, res.output
    a, b = read_policy(whole / "policy.npz"), read_policy(chain / "policy.npz")
    assert a.meta["env_steps"] == b.meta["env_steps"] == 128
    for k, v in a.params.items():
        np.testing.assert_allclose(b.params[k], v, rtol=1e-5, atol=1e-7, err_msg=k)
    sa, sb = (read_npz(d / "train_state.npz", "train_state").data for d in (whole, chain))
    assert sorted(sa) == sorted(sb) and any(k.startswith("training/optimizer_state/") for k in sa)
    for k, v in sa.items():
        if v.dtype.kind in "fc":
            np.testing.assert_allclose(sb[k], v, rtol=1e-5, atol=1e-7, err_msg=k)
        else:  # keys, counters, indices
            np.testing.assert_array_equal(sb[k], v, err_msg=k)
    rows = [[json.loads(line) for line in (d / "metrics.jsonl").read_text().splitlines()] for d in (whole, chain)]
    last = [next(r for r in rs if r["env_steps"] == 128 and "eval/episode_reward" in r) for rs in rows]
    timing = ("walltime", "sps", "epoch_eval_time")
    keys = [k for k in last[0] if k.startswith(("eval/", "training/")) and not k.endswith(timing)]
    assert "eval/episode_reward" in keys and "training/total_loss" in keys
    assert sorted(keys) == sorted(k for k in last[1] if k.startswith(("eval/", "training/")) and not k.endswith(timing))
    for k in keys:
        assert last[1][k] == pytest.approx(last[0][k], rel=1e-5, abs=1e-7), k


def test_resume_without_training_state(pair, trained, chain, tmp_path):
    """A bundle without its train_state.npz (a shipped policy) resumes its parameters only, with
    a line saying what restarts, the curricula's counter from its step count; a state file that
    is not its bundle's pair, or does not fit the run, is one error line naming it and the field."""
    import shutil

    from stages.common.policy import read_policy

    seed = tmp_path / "shipped"
    seed.mkdir()
    shutil.copy(trained / "policy.npz", seed / "policy.npz")
    res = _train_here(pair, tmp_path / "out", "--resume", str(seed / "policy.npz"))  # nothing left to train: no compile
    assert res.exit_code == 0, res.output
    assert "no train_state.npz beside it" in res.output and "restart" in res.output
    b = read_policy(tmp_path / "out" / "policy.npz")
    assert b.meta["env_steps"] == 64 and b.meta["env_config"]["curriculum"]["start_counter"] == 64 // 4
    assert not (tmp_path / "out" / "train_state.npz").exists()
    shutil.copy(chain / "train_state.npz", seed / "train_state.npz")  # the next link's state
    res = _train_here(pair, tmp_path / "o2", "--resume", str(seed / "policy.npz"), "--num-timesteps", "128")
    assert res.exit_code == 2 and "Traceback" not in res.output, res.output
    assert "train_state.npz" in res.output.splitlines()[-1] and "meta.env_steps" in res.output
    shutil.copy(trained / "train_state.npz", seed / "train_state.npz")
    res = _train_here(pair, tmp_path / "o3", "--resume", str(seed / "policy.npz"), "--num-envs", "2")
    assert res.exit_code == 2 and "train_state.npz" in res.output and "meta.num_envs" in res.output, res.output
    assert not (tmp_path / "o2" / "policy.npz").exists() and not (tmp_path / "o3" / "policy.npz").exists()


def test_bad_input_is_one_line(pair, trained, tmp_path):
    res = _train_here(pair, trained)  # the output exists: kept without --force
    assert res.exit_code == 2 and "policy.npz" in res.output and "exists" in res.output
    assert len(res.output.strip().splitlines()) == 1
    bad = tmp_path / "bad.yaml"
    bad.write_text("num_envs: 3\n")
    from stages.train.cli import main

    res = CliRunner().invoke(main, [str(pair / "reference.npz"), "--out", str(tmp_path / "o"), "--ppo-config", str(bad)])
    assert res.exit_code == 2 and "num_envs" in res.output and "multiple" in res.output
    bad.write_text("num_env: 4\n")
    res = CliRunner().invoke(main, [str(pair / "reference.npz"), "--out", str(tmp_path / "o"), "--ppo-config", str(bad)])
    assert res.exit_code == 2 and "bad.yaml" in res.output and "num_env" in res.output
    res = CliRunner().invoke(main, [str(tmp_path / "missing.npz"), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "missing.npz" in res.output
    assert not (tmp_path / "o").exists()


def test_evaluate_policy_report(pair, trained, tmp_path):
    """regrind-evaluate with the toy policy on the test reference (60 frames at 120 Hz, the object
    lifted along a line): every episode runs to the demo's end, which the env reaches after
    ceil(59 / 4) = 15 policy steps; the hand lifts nothing, so no scissors success. In a process
    of its own, as the trainings (tests/train_helpers.py)."""
    from stages.common.artifacts import read_json
    from stages.common.policy import read_policy

    out = tmp_path / "evaluation.json"
    res = run_stage("stages.evaluate.cli", [pair / "reference.npz", "--policy", trained / "policy.npz",
                                            "--num-episodes", "3", "--out", out, "--seed", "1"])
    assert res.exit_code == 0, res.output
    rep = read_json(out, "evaluation")
    d = rep.data
    assert d["num_episodes"] == 3 and d["episode_length_steps"] == [15, 15, 15]
    assert d["ends"]["demo_end_or_time_limit"] == 3 and d["episode_termination"] == ["", "", ""]
    assert d["success_rate"] == 0.0 and d["episode_success"] == [False] * 3
    # the reference lifts the object 0.1 m over its 60 frames (reference_helpers) while the object
    # rests on the table: at policy step k the error is about 0.1 min(4k, 59) / 59, mean 0.054 m
    lift = np.mean([0.1 * min(4 * k, 59) / 59 for k in range(1, 16)])
    assert d["keypoint_error_mean_m"] == pytest.approx(lift, abs=0.01)
    assert d["keypoint_error_p95_m"] >= d["keypoint_error_median_m"]
    assert d["episode_length_mean_s"] == pytest.approx(15 * 4 / 120)
    # the object rests on the table while the reference lifts it: its highest point stays at the
    # reference's first height, where a lift would show as a gain of centimetres
    assert np.allclose(d["episode_object_lift_max_m"], 0.0, atol=0.002)
    assert d["object_lift_max_mean_m"] == pytest.approx(np.mean(d["episode_object_lift_max_m"]))
    # the per-step reward terms add up to the episodes' summed reward (none ended early here), each
    # within [0, its weight] (every shaped term is w exp(-e / s))
    per_step = d["reward_terms_per_step"]
    steps = sum(d["episode_length_steps"])
    assert sum(v["all"] for v in per_step.values()) * steps == pytest.approx(sum(d["episode_reward"]), rel=1e-4)
    weights = read_policy(trained / "policy.npz").meta["env_config"]["reward"]["terms"]
    assert set(per_step) == set(weights)
    for k, v in per_step.items():
        assert 0.0 <= v["all"] <= weights[k]["weight"] + 1e-6
        # before / after the pickup split the steps: "all" lies between them (or is the one present)
        parts = [x for x in (v["before_pickup"], v["after_pickup"]) if x is not None]
        assert min(parts) - 1e-6 <= v["all"] <= max(parts) + 1e-6
    # the phases split the steps too: their counts add up, and the steps' mean is their weighted mean
    by_phase = d["keypoint_error_by_phase"]
    assert [by_phase[k]["frames"] for k in ("before_pickup", "pickup_to_use", "use")][0][0] == 0
    assert sum(v["steps"] for v in by_phase.values()) == steps
    assert sum(v["steps"] * v["mean_m"] for v in by_phase.values() if v["steps"]) / steps == pytest.approx(
        d["keypoint_error_mean_m"], rel=1e-6)
    assert rep.meta["policy"].endswith("policy.npz") and rep.meta["settings"] == "evaluation"
    assert out.with_suffix(".png").read_bytes()[:4] == b"\x89PNG"
    # one of --policy / --zero-residual
    from stages.evaluate.cli import main

    res = CliRunner().invoke(main, [str(pair / "reference.npz"), "--out", str(tmp_path / "e2.json")])
    assert res.exit_code == 2 and "--zero-residual" in res.output


def test_chain_rows_recover_a_killed_link(tmp_path):
    """A link killed mid-run leaves metrics.jsonl.partial (the bundle is checkpointed at each of
    its evaluations): the next link continues from those rows, up to the bundle's step count."""
    from stages.train.train import _chain_rows

    m = tmp_path / "metrics.jsonl"
    m.write_text('{"env_steps": 0}\n')
    assert _chain_rows(m, 0) == '{"env_steps": 0}\n'
    (tmp_path / "metrics.jsonl.partial").write_text('{"env_steps": 0}\n{"env_steps": 10}\n{"env_steps": 20}\n')
    assert _chain_rows(m, 10) == '{"env_steps": 0}\n{"env_steps": 10}\n'
    assert _chain_rows(tmp_path / "none.jsonl", 10) == ""
    # killed while a row was appended: the torn last row is dropped, the rest continue
    (tmp_path / "metrics.jsonl.partial").write_text('{"env_steps": 0}\n{"env_steps": 10}\n{"env_st')
    assert _chain_rows(m, 20) == '{"env_steps": 0}\n{"env_steps": 10}\n'
    # a broken row that is not the last one is not a torn append: one error line naming it
    from stages.common.errors import InputError

    (tmp_path / "metrics.jsonl.partial").write_text('{"env_steps": 0}\nnot json\n{"env_steps": 10}\n')
    with pytest.raises(InputError, match="line 2"):
        _chain_rows(m, 20)


def test_summarize_turns_episode_sums_into_per_step_means():
    from stages.train.train import is_eval_row, summarize

    row = summarize({"episode/length": 100.0, "episode/keypoint_error": 2.0, "episode/support": 50.0,
                     "episode/reward/contacts": 80.0, "episode/success_at_end": 0.75})
    assert row["train/keypoint_error"] == pytest.approx(0.02) and row["train/support"] == pytest.approx(0.5)
    assert row["train/reward/contacts"] == pytest.approx(0.8) and row["train/success_rate"] == 0.75
    assert not is_eval_row(row)
    ev = summarize({"eval/avg_episode_length": 50.0, "eval/episode_keypoint_error": 0.5,
                    "eval/episode_success_at_end": 0.25})
    assert ev["eval/keypoint_error_m"] == pytest.approx(0.01) and ev["eval/success_rate"] == 0.25 and is_eval_row(ev)


def test_initial_actor_zero_mean_and_set_std_through_brax_networks():
    """The residual's first policy as brax's own networks and distribution read it: zero action
    means and the configured exploration std on every action, in any state."""
    from stages.common.policy import _brax_networks, network_meta, params_template
    from stages.common.ppo_config import default_ppo_config
    from stages.train.train import initial_actor

    cfg = default_ppo_config("scissors", "leap")
    cfg.policy_hidden_layer_sizes, cfg.value_hidden_layer_sizes = [8, 8], [8]
    net = network_meta({"state": (5,), "privileged_state": (7,)}, 3, cfg)
    norm, policy, value = initial_actor(params_template(net, seed=1), 3, zero_mean=True, std=0.2)
    nets = _brax_networks(net)
    obs = {"state": jax.random.normal(jax.random.PRNGKey(0), (16, 5)) * 3.0, "privileged_state": jax.numpy.zeros((16, 7))}
    params = nets.policy_network.apply(norm, policy, obs)
    dist = nets.parametric_action_distribution.create_dist(params)
    np.testing.assert_allclose(np.asarray(dist.loc), 0.0, atol=1e-7)
    np.testing.assert_allclose(np.asarray(dist.scale), 0.2, rtol=1e-5)
    with pytest.raises(ValueError, match="init_action_std"):
        initial_actor(params_template(net, seed=1), 3, std=0.0)
    from stages.common.errors import InputError
    from stages.common.ppo_config import check_ppo_config

    cfg.init_action_std = "wide"
    with pytest.raises(InputError, match="init_action_std"):
        check_ppo_config(cfg)


def test_episode_logger_continues_from_its_state():
    """The training-episode logger (brax's EpisodeMetricsLogger's means) handed its state, as a
    resumed run is, logs what the logger that ran on logs; and the adaptive-KL learning rate, in
    optax's injected hyperparameters, survives the state file's flattening."""
    import optax

    from stages.common.policy import flatten_tree, unflatten_tree
    from stages.train.ppo import EpisodeMetrics

    rng = np.random.default_rng(0)
    batches = [({"length": rng.integers(1, 15, (4, 3)).astype(np.float32), "reward": rng.normal(size=(4, 3)),
                 "err_per_step": rng.normal(size=(4, 3))}, rng.random((4, 3)) < 0.3, {"loss": rng.normal(size=(2,))})
               for _ in range(40)]
    rows, resumed = [], []
    one = EpisodeMetrics(24, lambda s, m: rows.append((s, m)), buffer_size=10)
    for b in batches[:20]:
        one.update(*b)
    two = EpisodeMetrics(24, lambda s, m: resumed.append((s, m)), buffer_size=10, state=one.state())
    n = len(rows)
    for b in batches[20:]:
        one.update(*b)
        two.update(*b)
    assert len(rows) - n == len(resumed) > 3
    for (s1, m1), (s2, m2) in zip(rows[n:], resumed, strict=True):
        assert s1 == s2 and sorted(m1) == sorted(m2)
        assert all(m1[k] == m2[k] for k in m1 if k != "episode/sps")
    opt = optax.chain(optax.clip_by_global_norm(1.0), optax.inject_hyperparams(optax.adam)(learning_rate=1e-3))
    state = opt.init({"w": jax.numpy.ones(3)})
    state[-1].hyperparams["learning_rate"] = jax.numpy.asarray(3e-4)
    back = unflatten_tree(flatten_tree("o", state), "o", opt.init({"w": jax.numpy.ones(3)}), "train_state.npz")
    assert float(back[-1].hyperparams["learning_rate"]) == pytest.approx(3e-4)


def test_a_resumed_state_gives_a_new_metric_zeros_and_refuses_anything_else_missing():
    """A reward term added between links adds a metric the stored envs lack: it starts at 0 (each
    step's output and its episode sum); an optional randomisation factor starts at 1; any other
    missing leaf is still refused by name."""
    from stages.common.errors import SchemaError
    from stages.common.policy import flatten_tree, unflatten_tree
    from stages.train.resume import missing_env_leaf

    old = {"metrics": {"reward/contacts": np.full(4, 0.5, np.float32)},
           "info": {"support": np.full(4, 0.04, np.float32), "dr": {"kp": np.full((4, 3), 1.05, np.float32)}},
           "obs": np.ones((4, 2), np.float32)}
    arrays = flatten_tree("env", old)
    new = {**old, "metrics": {**old["metrics"], "reward/fingertips": np.ones(4, np.float32)},
           "info": {**old["info"], "dr": {**old["info"]["dr"], "friction_all": np.full(4, 0.7, np.float32)}}}
    back = unflatten_tree(arrays, "env", new, "train_state.npz", fill=missing_env_leaf)
    np.testing.assert_array_equal(np.asarray(back["metrics"]["reward/fingertips"]), np.zeros(4))
    np.testing.assert_array_equal(np.asarray(back["metrics"]["reward/contacts"]), np.full(4, 0.5))
    np.testing.assert_array_equal(np.asarray(back["info"]["support"]), np.full(4, 0.04, np.float32))
    # a fine-tune's shared friction factor: nominal (1) until the env's next reset draws it
    np.testing.assert_array_equal(np.asarray(back["info"]["dr"]["friction_all"]), np.ones(4))
    np.testing.assert_array_equal(np.asarray(back["info"]["dr"]["kp"]), np.full((4, 3), 1.05, np.float32))
    other = {**old, "info": {**old["info"], "lag": np.zeros(4)}}
    with pytest.raises(SchemaError, match="env/info/lag"):
        unflatten_tree(arrays, "env", other, "train_state.npz", fill=missing_env_leaf)
