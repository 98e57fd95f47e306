"""One environment config per task-hand pair: ``default_config(task, hand)`` -> ml_collections
ConfigDict. A user edits a copy in code or puts overrides in ``stages/env/configs/<task>-<hand>.yaml``
(a nested mapping with the same keys) and calls ``load_config(task, hand)``.

Units: SI; angles in rad; curriculum thresholds in env steps (control steps per env).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from stages.common import pairs

# the config tree and its checked overrides live in stages/common (training and evaluation use them too)
from stages.common.config_overrides import (  # noqa: F401 - re-exported
    ConfigDict,
    apply_overrides,
    check_value,
    with_yaml_overrides,
)
from stages.common.errors import InputError
from stages.common.models.hand_config import hand_env
from stages.common.rates import PHYSICS_DT

from . import curriculum, reward

CONFIG_DIR = Path(__file__).resolve().parent / "configs"


def check_pair(task: str, hand: str | Path) -> tuple[str, str]:
    """(task, hand name) of a registered task and a hand name or hand.yaml path
    (`stages.common.pairs.check_pair`; InputError, one line, otherwise)."""
    return pairs.check_pair(task, hand)


def default_config(task: str, hand: str | Path) -> ConfigDict:
    """The env config of (task, hand): the defaults below, the task's success parameters and
    randomisation ranges (its module in stages/tasks, lengths at the hand's object scale), then
    the hand.yaml's ``env`` section (``env.tasks.<task>`` last). ``hand``: a name or a hand.yaml path."""
    task, _ = check_pair(task, hand)
    spec = pairs.task(task)
    he = hand_env(hand, task)
    c = ConfigDict()
    c.task, c.hand = task, he.name
    c.object_scale = he.object_scale

    c.sim = ConfigDict(dict(
        dt=PHYSICS_DT, decimation=4, episode_steps=270,
        # MJX solver budget per substep (a hand's objects may converge in less: hand.yaml env.sim)
        solver_iterations=6, ls_iterations=12,
        # custom numerics bounding MJX collision work per geom-type group; None keeps the scene's
        max_contact_points=None, max_geom_pairs=None,
        # JAX matmul precision inside reset/step ('float32', 'tensorfloat32', ...; None: JAX's default,
        # which is TF32 for float32 on recent NVIDIA GPUs)
        matmul_precision=None,
        simplify_collisions=False,  # True: only robot-object, robot-table, object-table pairs collide
        # targets of unlimited hinges (the wrist rotations) are not clamped to the actuator's
        # ctrlrange: retargeted wrist angles leave [-pi, pi] (e.g. ry = -7.6 rad)
        unclamp_unlimited_hinges=True,
    ), type_safe=False)
    # residual action: q_target = q_ref(t) + alpha * a (per DoF); a in [-1, 1] nominally
    # alpha: None (use the three group values) or a list with one value per actuator (6 wrist + J)
    # squeeze: [m] the contacting keypoints' targets pressed past the object's surface
    # (stages/common/grip.py), added to the reference's targets; 0: the reference's own targets
    c.action = ConfigDict(dict(alpha_wrist_pos=0.04, alpha_wrist_rot=0.25, alpha_finger=0.25,
                               alpha=None, clip=2.0, squeeze=0.0), type_safe=False)
    table = {k: {"shaping": v[0], "scale": v[1], "weight": v[2]} for k, v in reward.REWARD_TABLE.items()}
    c.reward = ConfigDict(dict(terms=table, early_termination=reward.EARLY_TERMINATION,
                               contact_force=reward.CONTACT_FORCE))
    c.termination = ConfigDict(dict(
        workspace_min=[-0.6, -0.6, -0.1], workspace_max=[0.6, 0.6, 1.0],  # object position box [m]
        hand_object_distance=0.5, keypoint_error=0.15,
        fingertip_table_force=10.0,  # N; < 0 disables
    ))
    # reference-state starts; failure_*: weighted towards where the env's episodes end early
    # (stages/env/starts.py; weight 0: uniform)
    c.rsi = ConfigDict(dict(enabled=True, min_remaining_steps=30, robot_qpos_noise=0.01, wrist_pos_noise=0.005,
                            object_pos_noise=0.002, object_rot_noise=0.02, failure_weight=0.0, failure_bins=16,
                            failure_lead_s=0.5, failure_decay=0.95))
    c.augment = ConfigDict(dict(enabled=True, max_dxy=0.05, max_dpsi=float(np.deg2rad(30.0))))
    rand = spec.randomization  # at object scale 1: lengths scale with the object
    c.randomize = ConfigDict(dict(
        enabled=True,
        object_com=[float(x) * he.object_scale for x in rand.get("object_com", (0.0, 0.0, 0.0))],  # +- per body axis [m]
        object_geom_scale=rand.get("object_geom_scale"),  # None or {xy: [lo, hi], z: [lo, hi]}
        friction_robot=[0.5, 1.5],
        friction_other=[0.5, 1.5],  # table and object
        # None or [lo, hi]: one more factor per env on every geom's sliding friction. A surface that
        # is slicker than modelled (skin, a print's finish) lowers every contact together; the
        # per-geom draws above do not, since MuJoCo gives a contact the larger of its two geoms'
        # coefficients (a LEAP tip on the screwdriver: at least x0.70 of nominal, x1.06 at the median)
        friction_all=None,
        mass_robot=[0.95, 1.05], mass_object=[0.8, 1.2],  # inertia scaled with mass
        kp=[0.9, 1.1], kd=[0.9, 1.1],
        finger_offset=0.0,  # +- rad on the finger targets (a hand's calibration error)
    ), type_safe=False)
    c.curriculum = ConfigDict(dict(
        time_scale=1.0,  # thresholds x time_scale (< 1: faster ramps)
        start_counter=0,  # the counter's value at the first reset (a resumed run continues the ramps)
        gravity_steps=list(curriculum.GRAVITY_STEPS), gravity_min=list(curriculum.GRAVITY_MIN),
        gravity_max=list(curriculum.GRAVITY_MAX),
        push_start=130_000, push_full=170_000, push_lin_vel=0.5, push_ang_vel=1.0, push_interval=[1.0, 5.0],
    ))
    # object support (stages/env/support.py): the object's state pulled towards the reference after
    # every substep by a per-env level that fades as its episodes succeed; a training aid (evaluation
    # and deployment run without). down: decay factor per fully covered good episode; per failure
    # the level goes to level * (1 + up_scale) + up; a good episode below zero_below ends the
    # support (level 0; 0: off); pickup_gate: only episodes that started at or before the pickup
    # lower the level
    c.support = ConfigDict(dict(enabled=False, adaptive=True, start=1.0, down=0.15, up=0.02, up_scale=0.0,
                                zero_below=0.0, success_error=0.02, pickup_gate=False))
    # the search of a reference's open-loop feedforward (`regrind-retarget feedforward`, `make
    # feedforward`; stages/retarget/feedforward.py), in this env's physics; the env itself reads
    # only the reference's target_offset. train_on: the pair's policy trains (and is evaluated and
    # deployed) on the reference with its feedforward, runs/<pair>/reference_ff.npz: `make all`
    # builds it, the Makefile's TRAIN_REF defaults to it and regrind-train refuses a reference
    # without target_offset
    c.feedforward = ConfigDict(dict(knot=4, horizon=8, samples=64, iters=6, lead_s=0.75, train_on=False))
    c.obs = ConfigDict(dict(pos_noise=0.002, rot_noise=0.02, joint_noise=0.02, max_lag=2))
    c.success = ConfigDict(dict(spec.success))  # the task's criterion (its module's env_success hooks)
    for where, over in (("env", he.overrides), (f"env.tasks.{task}", he.task_overrides)):
        if over:
            try:
                c = apply_overrides(c, over)
            except (KeyError, ValueError) as e:
                raise InputError(he.path, where, str(e.args[0])) from None
    return c


def load_config(task: str, hand: str | Path,
                path: str | Path | Sequence[str | Path] | None = None) -> ConfigDict:
    """Default config with YAML overrides from ``path`` or ``configs/<task>-<hand name>.yaml`` if present.

    ``path`` may be several files, applied in order: a fine-tune passes the pair's recipe and then
    sysid's overrides (``regrind-sysid apply --overrides``), which hold only what was identified."""
    c = default_config(task, hand)
    default_path = CONFIG_DIR / f"{c.task}-{c.hand}.yaml"
    paths = [path] if path is None or isinstance(path, (str, Path)) else list(path)
    for p in paths or [None]:
        c = with_yaml_overrides(c, p, default_path)
    return c


def training_reference(run: str | Path, task: str, hand: str | Path) -> Path:
    """The reference in the run folder ``run`` that the pair's policy trains, is evaluated and
    deployed on: ``reference_ff.npz`` where the pair's recipe trains on its feedforward
    (``feedforward.train_on``), else ``reference.npz`` (the Makefile's default TRAIN_REF)."""
    return Path(run) / ("reference_ff.npz" if load_config(task, hand).feedforward.train_on else "reference.npz")


if __name__ == "__main__":  # python -m stages.env.config TASK HAND [OVERRIDES.yaml]: the resolved config
    import sys

    import yaml

    if len(sys.argv) not in (3, 4):
        sys.exit("usage: python -m stages.env.config TASK HAND [OVERRIDES.yaml]")
    resolved = load_config(sys.argv[1], sys.argv[2], sys.argv[3] if len(sys.argv) == 4 else None)
    print(yaml.safe_dump(resolved.to_dict(), sort_keys=False, default_flow_style=None), end="")
