"""regrind-train reference.npz --out policy/ [--scene scene.xml] [--env-config F] [--ppo-config F]
[--num-timesteps N] [--num-envs N] [--resume policy.npz] [--seed 0] [--force]"""

from __future__ import annotations

from pathlib import Path

import click

from stages.common.cli import Command, FiniteFloat, force_option, run_cli, seed_option
from stages.common.errors import InputError


@click.command(cls=Command)
@click.argument("reference", type=click.Path(path_type=Path))
@click.option("--out", type=click.Path(path_type=Path), required=True,
              help="output folder: policy.npz, metrics.jsonl, training.png")
@click.option("--scene", type=click.Path(path_type=Path), default=None,
              help="scene MJCF (default: scene.xml beside the reference, else built from task/hand)")
@click.option("--env-config", type=click.Path(path_type=Path), multiple=True,
              help="YAML overrides of the env config (default: stages/env/configs/<task>-<hand>.yaml if present); "
                   "given again, applied in order (the recipe, then sysid's overrides)")
@click.option("--ppo-config", type=click.Path(path_type=Path), default=None,
              help="YAML overrides of the PPO config (default: stages/train/configs/<task>-<hand>.yaml if present)")
@click.option("--num-timesteps", type=int, default=None, help="transitions to train on, summed over envs")
@click.option("--num-envs", type=int, default=None, help="parallel envs")
@click.option("--num-evals", type=int, default=None, help="evaluations (and checkpoints), the first before training")
@click.option("--max-walltime", type=FiniteFloat(0.0, None, min_open=True), default=None,
              help="stop at the first evaluation after this many seconds (the bundle is marked complete: false)")
@click.option("--resume", type=click.Path(path_type=Path), default=None,
              help="a policy.npz to continue from: exactly where the train_state.npz written with it is beside it, "
                   "else its network, normaliser and value function (the rest restarts)")
@click.option("--continue", "chain", is_flag=True,
              help="one link of a training chain: continue OUT/policy.npz where it exists (else --resume, else from "
                   "scratch) and update OUT in place; a complete chain is left as it is")
@click.option("--devices", type=int, default=None,
              help="local GPUs to spread the envs over (default: every local device); --num-envs is the total")
@click.option("--coordinator", default=None, metavar="HOST:PORT",
              help="several hosts: process 0's address (jax.distributed); give --num-processes and --process-id too")
@click.option("--num-processes", type=int, default=None, help="several hosts: one process per host")
@click.option("--process-id", type=int, default=None, help="several hosts: this process's index (0 writes the outputs)")
@seed_option
@force_option
@run_cli
def main(reference: Path, out: Path, scene: Path | None, env_config: tuple[Path, ...], ppo_config: Path | None,
         num_timesteps: int | None, num_envs: int | None, num_evals: int | None, max_walltime: float | None,
         resume: Path | None, chain: bool, devices: int | None, coordinator: str | None, num_processes: int | None,
         process_id: int | None, seed: int, force: bool):
    """Train a residual PPO policy that tracks REFERENCE's object keypoints in the MJX env."""
    from stages.common.jax_compat import prepare_jax

    prepare_jax()
    multi = (coordinator, num_processes, process_id)
    if any(v is not None for v in multi):
        if any(v is None for v in multi):
            raise InputError(None, "--coordinator", "several hosts need all of --coordinator, --num-processes and "
                             "--process-id")
        if not 0 <= process_id < num_processes:
            raise InputError(None, "--process-id", f"is {process_id}; expected 0..{num_processes - 1}")
        import jax

        jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes, process_id=process_id)
    from stages.common.pairs import meta_hand
    from stages.common.policy import read_policy
    from stages.common.scene_check import check_policy_pair, checked_reference
    from stages.env.config import load_config

    from .config import check_ppo_config, load_ppo_config
    from .train import train_policy

    if out.exists() and not out.is_dir():
        raise InputError(out, None, "exists and is not a folder (--out is the output folder)")
    meta, scene = checked_reference(reference, scene)
    task, hand = meta["task"], meta["hand"]
    hand_src = meta_hand(meta)  # the name, or the hand.yaml of a hand given by path
    env_cfg = load_config(task, hand_src, env_config or None)
    ppo_cfg = load_ppo_config(task, hand_src, ppo_config)
    for key, val in (("num_timesteps", num_timesteps), ("num_envs", num_envs), ("num_evals", num_evals)):
        if val is not None:
            ppo_cfg[key] = val
    check_ppo_config(ppo_cfg, str(ppo_config or "--num-* options"))
    bundle = read_policy(resume) if resume is not None else None
    if bundle is not None:
        check_policy_pair(resume, bundle.meta, task, hand, f"the reference {reference}")
    res = train_policy(task, hand, reference, out, env_cfg, ppo_cfg, scene_xml=scene, seed=seed, resume=bundle,
                       force=force, log=click.echo, max_walltime_s=max_walltime, chain=chain,
                       devices=devices)
    click.echo(f"wrote {res.policy_path}, {res.metrics_path} and {out / 'training.png'} ({res.env_steps:,d} env steps)")


if __name__ == "__main__":  # python -m stages.train.cli (where the console scripts are not installed)
    main()
