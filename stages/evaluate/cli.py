"""regrind-evaluate reference.npz (--policy policy.npz | --zero-residual) --out evaluation.json
[--num-episodes N] [--starts demo|augmented] [--rollouts rollouts.npz] [--training-settings] [--scene scene.xml]
[--env-config F] [--seed 0] [--force]"""

from __future__ import annotations

from pathlib import Path

import click

from stages.common.artifacts import check_output, provenance, write_json, write_npz, written_together
from stages.common.cli import Command, force_option, run_cli, seed_option
from stages.common.errors import InputError


@click.command(cls=Command)
@click.argument("reference", type=click.Path(path_type=Path))
@click.option("--policy", type=click.Path(path_type=Path), default=None, help="policy.npz from regrind-train")
@click.option("--zero-residual", is_flag=True, help="no policy: the reference replayed by the PD controllers")
@click.option("--out", type=click.Path(path_type=Path), required=True, help="evaluation.json (and a .png beside it)")
@click.option("--num-episodes", type=int, default=16, show_default=True)
@click.option("--training-settings", is_flag=True,
              help="episodes as in training (random start phase, curricula at their start) instead of the "
                   "evaluation settings (demo start, full gravity, no pushes)")
@click.option("--scene", type=click.Path(path_type=Path), default=None,
              help="scene MJCF (default: scene.xml beside the reference, else built from task/hand)")
@click.option("--env-config", type=click.Path(path_type=Path), default=None,
              help="YAML env overrides (only with --zero-residual: a policy brings the env config it trained in)")
@click.option("--starts", type=click.Choice(["demo", "augmented"]), default="demo", show_default=True,
              help="episodes from the demo's own start, or from augmented starts (the env's planar offset and yaw)")
@click.option("--rollouts", type=click.Path(path_type=Path), default=None,
              help="also save every episode's states per policy step (schema 'rollouts', .npz; regrind-render draws it)")
@seed_option
@force_option
@run_cli
def main(reference: Path, policy: Path | None, zero_residual: bool, out: Path, num_episodes: int,
         training_settings: bool, scene: Path | None, env_config: Path | None, starts: str, rollouts: Path | None,
         seed: int, force: bool):
    """Roll out NUM_EPISODES episodes in the tracking env and report success and tracking error."""
    from stages.common.jax_compat import prepare_jax

    prepare_jax()
    from stages.common.pairs import meta_hand
    from stages.common.policy import make_brax_policy, read_policy
    from stages.common.ppo_config import default_ppo_config, eval_env_config
    from stages.common.scene_check import check_policy_pair, checked_reference
    from stages.env.config import ConfigDict, apply_overrides, load_config
    from stages.env.factory import make_env

    from .evaluate import plot_rollouts, rollout, summarize

    if (policy is None) == (not zero_residual):
        raise InputError(None, "--policy", "give exactly one of --policy policy.npz and --zero-residual")
    if policy is not None and env_config is not None:
        raise InputError(env_config, "--env-config", "only with --zero-residual: the policy's bundle holds its env config")
    if num_episodes < 1:
        raise InputError(None, "--num-episodes", f"is {num_episodes}; expected >= 1")
    check_output(out, force, ".json", inputs=[reference] + ([policy] if policy else []), kind="evaluation")
    png = out.with_suffix(".png")
    check_output(png, force)
    if rollouts is not None:
        check_output(rollouts, force, ".npz", inputs=[reference] + ([policy] if policy else []), kind="rollouts")
    meta, scene = checked_reference(reference, scene)
    task, hand = meta["task"], meta["hand"]
    hand_src = meta_hand(meta)  # the name, or the hand.yaml of a hand given by path
    bundle = read_policy(policy) if policy is not None else None
    if bundle is not None:
        check_policy_pair(policy, bundle.meta, task, hand, "the reference")
        env_cfg = ConfigDict(bundle.meta["env_config"], type_safe=False)
        # the bundle's PPO settings over the defaults (a bundle that lacks a key, e.g. the evaluation
        # settings eval_full_gravity / eval_pushes, evaluates with the default)
        ppo_cfg = ConfigDict({**default_ppo_config(task, hand_src).to_dict(), **bundle.meta["ppo_config"]},
                             type_safe=False)
    else:
        env_cfg, ppo_cfg = load_config(task, hand_src, env_config), default_ppo_config(task, hand_src)
    cfg = env_cfg if training_settings else eval_env_config(env_cfg, ppo_cfg)
    if not training_settings:
        cfg = apply_overrides(cfg, {"augment": {"enabled": starts == "augmented"}})
    env = make_env(task, hand_src, scene_xml=scene, reference=reference, cfg=cfg)
    fn = None
    if bundle is not None:
        if bundle.network["observation_size"] != {k: int(v[0]) for k, v in env.observation_size.items()}:
            raise InputError(policy, "meta.network.observation_size", f"is {bundle.network['observation_size']}; "
                             f"this env's is {env.observation_size}")
        fn = make_brax_policy(bundle.network, bundle.brax_params(), deterministic=True)
    settings = "training" if training_settings else f"evaluation, {starts} starts"
    click.echo(f"evaluating {task}-{hand}: {num_episodes} episodes, {'zero residual' if fn is None else policy} "
               f"({settings} settings)")
    res = rollout(env, num_episodes, seed=seed, policy=fn)
    summary = summarize(res)
    label = "zero-residual" if policy is None else str(policy)
    inputs = [reference] + ([scene] if scene else []) + ([policy] if policy else [])
    prov = provenance("evaluate", {"num_episodes": num_episodes, "training_settings": training_settings,
                                   "starts": starts, "env": cfg.to_dict()}, inputs, seed)
    with written_together():  # the report, its plot and the rollouts: all previous or all new
        write_json(out, "evaluation", summary, prov, {"task": task, "hand": hand, "policy": label,
                                                       "settings": "training" if training_settings else "evaluation",
                                                       "plot": png.name}, force=force)
        plot_rollouts(res, f"{task}-{hand}: {label}", png)
        if rollouts is not None:
            arrays = dict(res.trajectories(env.layout), success=res.success, keypoint_error=res.keypoint_error)
            write_npz(rollouts, "rollouts", arrays, prov, {"task": task, "hand": hand, "policy": label,
                                                           "settings": settings, "dt_s": float(env.dt),
                                                           "reference": str(reference)}, force=force)
    if rollouts is not None:
        click.echo(f"wrote {rollouts}")
    ends = ", ".join(f"{k} {v}" for k, v in summary["ends"].items() if v)
    lift = summary.get("object_lift_max_mean_m")
    lifted = "" if lift is None else f", object lifted {1000 * lift:.1f} mm at most on average"
    mm = lambda x: "n/a" if x is None else f"{1000 * x:.1f}"  # noqa: E731  (None: no finite error)
    click.echo(f"success {100 * summary['success_rate']:.0f} %, keypoint error mean "
               f"{mm(summary['keypoint_error_mean_m'])} mm (p95 {mm(summary['keypoint_error_p95_m'])}), "
               f"episodes {summary['episode_length_mean_s']:.2f} s on average{lifted}; ends: {ends}")
    by_phase = summary.get("keypoint_error_by_phase")
    if by_phase:
        click.echo("keypoint error mean by phase: " + ", ".join(
            f"{k.replace('_', ' ')} {mm(v['mean_m'])} mm" for k, v in by_phase.items() if v["frames"][1] > v["frames"][0]))
    per_step = summary.get("reward_terms_per_step")
    if per_step:
        fmt = lambda x: "-" if x is None else f"{x:.2f}"  # noqa: E731
        click.echo("reward per step, before / after the pickup: " + ", ".join(
            f"{k} {fmt(v['before_pickup'])} / {fmt(v['after_pickup'])}" for k, v in per_step.items()
            if v["all"] != 0.0))
    click.echo(f"wrote {out} and {png}")


if __name__ == "__main__":  # python -m stages.evaluate.cli
    main()
