"""The WUJI pairs' training recipes are the LEAP pairs' (issue 9: the same recipe), except the keys
their comments justify: env side the finger residual only, PPO side nothing. No MJX compile."""

from __future__ import annotations

import pytest
import yaml

from stages.env.config import CONFIG_DIR as ENV_DIR
from stages.env.config import default_config, load_config
from stages.train.config import CONFIG_DIR as PPO_DIR
from stages.train.config import default_ppo_config, load_ppo_config

TASKS = ("scissors", "screwdriver")
# what the WUJI env recipe sets beyond the LEAP one (nested keys) and why: README "Training recipe per pair"
WUJI_ONLY = {"action": {"alpha_finger": 0.3}}
# what a LEAP env recipe sets otherwise than the WUJI one: screwdriver-leap's squeeze in the targets
# (WUJI's vendor servos turn a 3-5 mm squeeze into no lift: README "A squeeze in the targets") and
# the support's start it allows (the squeezed zero residual passes the success gate down to 0.05)
# and scissors-leap's training on its feedforward reference (the search finds none for WUJI's
# scissors: they drop at the pickup, step 76 of 240, with or without it; README "Training recipe per pair")
LEAP_ONLY = {"screwdriver": {"action": {"squeeze": 0.003}, "support": {"start": 0.1}},
             "scissors": {"feedforward": {"train_on": True}}}


def _yaml(path):
    return yaml.safe_load(path.read_text())


@pytest.mark.parametrize("task", TASKS)
def test_wuji_env_recipe_is_leaps_plus_the_finger_residual(task):
    leap, wuji = _yaml(ENV_DIR / f"{task}-leap.yaml"), _yaml(ENV_DIR / f"{task}-wuji.yaml")
    for section, keys in LEAP_ONLY.get(task, {}).items():
        assert {k: leap[section].pop(k) for k in keys} == keys
        for k in keys:
            wuji.get(section, {}).pop(k, None)  # the WUJI recipe keeps its own value, or none
        for recipe in (leap, wuji):
            if section in recipe and not recipe[section]:
                del recipe[section]
    assert {k: v for k, v in wuji.items() if k not in WUJI_ONLY} == leap
    assert {k: wuji[k] for k in WUJI_ONLY} == WUJI_ONLY
    # read by default for the pair, over the hand's own env section (hand.yaml: 0.25)
    c, d = load_config(task, "wuji"), default_config(task, "wuji")
    assert d.action.alpha_finger == 0.25 and c.action.alpha_finger == 0.3
    assert c.support.enabled and list(c.curriculum.gravity_min) == [9.81] and c.termination.keypoint_error == 0.06
    assert c.reward.terms.contacts.weight == 1.0 and c.rsi.failure_weight == 0.5
    # the hand's own values stay the hand's (the recipe does not touch them)
    assert (c.sim.solver_iterations, c.reward.terms.action_l2.weight, c.termination.fingertip_table_force) == (6, 0.5, 10.0)


@pytest.mark.parametrize("task", TASKS)
def test_wuji_ppo_recipe_is_leaps(task):
    assert _yaml(PPO_DIR / f"{task}-wuji.yaml") == _yaml(PPO_DIR / f"{task}-leap.yaml")
    c, d = load_ppo_config(task, "wuji").to_dict(), default_ppo_config(task, "wuji").to_dict()
    assert c != d and c == load_ppo_config(task, "leap").to_dict()
    assert c["init_action_std"] == 0.2 and c["zero_init_actor_mean"] and c["num_envs"] == 4096
