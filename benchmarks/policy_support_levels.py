"""How much of a policy's success is the object support's? The policy evaluated from the demo's
start (evaluation settings: full gravity, randomisation on, no augmentation) with the support held
at fixed levels (no fade), in the MJX env on the CPU.

    python benchmarks/policy_support_levels.py runs/screwdriver-leap checkpoints/screwdriver-leap/policy.npz \
        [--levels 0 0.01 0.02 0.04] [--episodes 8] [--zero-residual] [--out FILE]

Training evaluates without support, but trains where each env's level has settled; a policy that
runs every episode to the demo's end at its envs' level and none at 0 has learned a grip that is
the support's. Per level: success, episode lengths and mean keypoint error; and, from the
reference's first expected fingertip contact to the pickup, the mean distance of each fingertip to
the object, the policy's and the reference's (a policy that keeps its fingers off the lying tool
and snatches it at the pickup shows there); and what each reward term paid per step before and
after the pickup (`stages.evaluate.evaluate.reward_terms_per_step`). ``--zero-residual`` runs the
zero residual instead, in the policy's env config (its reward and recipe): where the two differ
by term is what the policy has learned to earn, and to give up. Writes
``benchmarks/results/policy_support_levels_<pair>.json`` (``..._zero_residual.json``).
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import time
from pathlib import Path

import mujoco
import numpy as np
from results_files import write_json

from stages.common.jax_compat import prepare_jax

RESULTS = Path(__file__).resolve().parent / "results"
LEVELS = (0.0, 0.005, 0.01, 0.02, 0.04, 0.08)


def rollouts_at_levels(env, policy, levels, episodes: int, seed: int = 0):
    """`stages.evaluate.evaluate.rollout` of ``episodes`` episodes per level, levels in blocks,
    each episode's support held at its level (the env's config: support on, not adaptive)."""
    import jax.numpy as jnp

    from stages.evaluate.evaluate import rollout

    lv = jnp.repeat(jnp.asarray(levels, jnp.float32), episodes)
    return rollout(env, len(levels) * episodes, seed=seed, policy=policy,
                   prepare=lambda s: s.replace(info={**s.info, "support": lv}))


def fingertip_geoms(m, layout) -> list[list[int]]:
    """Per fingertip site of the env's layout, its colliding geoms (the layout's fingertip_geoms on
    that site's body): the hand's own sites, not a geom-name convention (WUJI's tip geoms are not
    named ``*_tip`` as LEAP's are)."""
    return [[int(g) for g in layout.fingertip_geoms if m.geom_bodyid[g] == m.site_bodyid[s]]
            for s in layout.fingertip_sites]


def tip_distances(m, qpos, tips, object_geoms):
    """(len(qpos), len(tips)) distance [m] of each fingertip (its geoms) to the nearest object geom."""
    d = mujoco.MjData(m)
    fromto = np.zeros(6)
    out = np.zeros((len(qpos), len(tips)))
    for i, q in enumerate(qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)  # the geoms' poses, which mj_geomDistance reads
        out[i] = [min(mujoco.mj_geomDistance(m, d, t, g, 0.2, fromto) for t in tip for g in object_geoms)
                  for tip in tips]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path, help="runs/<pair> (reference.npz, scene.xml)")
    ap.add_argument("policy", type=Path)
    ap.add_argument("--levels", nargs="+", type=float, default=list(LEVELS))
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--zero-residual", action="store_true", help="the zero residual in the policy's env config")
    ap.add_argument("--reference", type=Path, default=None,
                    help="the reference the policy trained on (default: the pair's training reference in RUN)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    prepare_jax()
    from stages.common.policy import make_brax_policy, read_policy
    from stages.common.ppo_config import default_ppo_config, eval_env_config
    from stages.env.config import ConfigDict, apply_overrides, training_reference
    from stages.env.factory import make_env
    from stages.evaluate.evaluate import reward_terms_per_step

    bundle = read_policy(args.policy)
    task, hand = bundle.meta["task"], bundle.meta["hand"]
    env_cfg = ConfigDict(bundle.meta["env_config"], type_safe=False)
    ppo_cfg = ConfigDict({**default_ppo_config(task, hand).to_dict(), **bundle.meta["ppo_config"]}, type_safe=False)
    cfg = apply_overrides(eval_env_config(env_cfg, ppo_cfg), {"augment": {"enabled": False},
                                                             "support": {"enabled": True, "adaptive": False}})
    reference = args.reference or training_reference(args.run, task, hand)
    env = make_env(task, hand, scene_xml=args.run / "scene.xml", reference=reference, cfg=cfg)
    policy = None if args.zero_residual else make_brax_policy(bundle.network, bundle.brax_params(), deterministic=True)
    t0 = time.time()
    r = rollouts_at_levels(env, policy, args.levels, args.episodes, args.seed)
    wall = time.time() - t0

    m = env.mj_model
    obj = np.asarray(env.layout.object_geoms)
    sites = [int(x) for x in np.asarray(env.layout.fingertip_sites)]
    tips = fingertip_geoms(m, env.layout)
    ref = np.load(reference, allow_pickle=True)
    mask = np.asarray(ref["contact_mask"]).any(axis=1)
    dec = int(cfg.sim.decimation)
    pickup = int(round(float(env.ref.t_pickup) / float(env.dt)))
    first = int(np.ceil(np.argmax(mask) / dec))  # the first policy step whose frame expects a contact
    steps = np.arange(first, pickup)
    ref_tips = tip_distances(m, np.asarray(ref["qpos"])[np.clip(steps * dec, 0, len(mask) - 1)], tips, obj)

    doc = {"benchmark": "a policy at fixed object-support levels (MJX on the CPU, the demo's start, evaluation "
                        "settings, no augmentation)",
           "pair": f"{task}-{hand}", "policy": str(args.policy), "policy_env_steps": bundle.meta.get("env_steps"),
           "zero_residual": args.zero_residual,
           "episodes_per_level": args.episodes, "seed": args.seed, "machine": platform.machine(),
           "pickup_step": pickup, "approach_steps": [first, pickup], "tips": [m.site(t).name for t in sites],
           "reference_tip_distance_mm": np.round(1000 * ref_tips.mean(axis=0), 1).tolist(),
           "wall_s": round(wall, 1), "levels": []}
    print(f"{task}-{hand}: {args.policy} ({bundle.meta.get('env_steps')} env steps), pickup at step {pickup}; "
          f"fingertip distance over steps {first}-{pickup}: reference {doc['reference_tip_distance_mm']} mm")
    print(f"{'level':>6s} {'success':>8s} {'length':>7s} {'kp mm':>6s}  tips mm (policy)")
    n = args.episodes
    for j, level in enumerate(args.levels):
        cols = slice(j * n, (j + 1) * n)
        approach = [tip_distances(m, r.qpos[e, steps], tips, obj) for e in range(j * n, (j + 1) * n)
                    if r.length[e] > steps[-1]]
        tips_mm = (np.round(1000 * np.mean([a.mean(axis=0) for a in approach], axis=0), 1).tolist()
                   if approach else None)
        row = {"level": level, "success_rate": float(r.success[cols].mean()), "lengths": r.length[cols].tolist(),
               "length_mean": float(r.length[cols].mean()),
               "keypoint_error_mean_mm": round(float(np.nanmean(r.keypoint_error[cols])) * 1000, 2),
               "policy_tip_distance_mm": tips_mm,
               "reward_terms_per_step": reward_terms_per_step(dataclasses.replace(
                   r, ref_index=r.ref_index[cols], reward_terms={k: v[cols] for k, v in r.reward_terms.items()}))}
        doc["levels"].append(row)
        print(f"{level:6.3f} {row['success_rate']:8.2f} {row['length_mean']:7.1f} {row['keypoint_error_mean_mm']:6.1f}"
              f"  {tips_mm}")
    out = args.out or RESULTS / f"policy_support_levels_{task}_{hand}{'_zero_residual' if args.zero_residual else ''}.json"
    write_json(out, doc)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
