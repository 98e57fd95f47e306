"""The env config from data: defaults, the task module's success and randomisation (lengths at the
hand's object scale), the hand.yaml `env` section; a hand by path; bad sections as one line."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import yaml

from stages.common import pairs
from stages.common.errors import InputError
from stages.env.config import check_pair, default_config, load_config

SKELETON = pairs.ROOT / "tests" / "assets" / "skeleton_hand" / "hand.yaml"

# the values the env's Python branches on hand and task gave before they moved to hand.yaml and the
# task modules (stages/env/config.py at 1f4f0b7): the four pairs' env must be unchanged, but for
# the screwdriver's CoM range, which since then moves along the tool's axis only (README, domain
# randomisation: off the axis it rolls the lying tool)
BEFORE = {
    "leap": dict(solver_iterations=4, ls_iterations=8, alpha_finger=0.3, action_l2=0.0, fingertip_table_force=-1.0,
                 friction_robot=[0.7, 1.3], finger_offset=0.03,
                 object_scale={"scissors": 2.0, "screwdriver": 1.5},
                 object_com={"scissors": [0.025, 0.01, 0.005], "screwdriver": [0.0, 0.03, 0.0]},
                 object_geom_scale={"scissors": None, "screwdriver": None}),
    "wuji": dict(solver_iterations=6, ls_iterations=12, alpha_finger=0.25, action_l2=0.5, fingertip_table_force=10.0,
                 friction_robot=[0.5, 1.5], finger_offset=0.0,
                 object_scale={"scissors": 1.0, "screwdriver": 1.0},
                 object_com={"scissors": [0.012, 0.005, 0.002], "screwdriver": [0.0, 0.02, 0.0]},
                 object_geom_scale={"scissors": {"xy": [1.0, 1.05], "z": [0.95, 1.0]},
                                    "screwdriver": {"xy": [1.0, 1.05], "z": [1.0, 1.0]}}),
}
SUCCESS = {"scissors": {"scissors_height": 0.05, "scissors_blade_dot": 0.7, "scissors_sweep": np.deg2rad(20.0)},
           "screwdriver": {"screwdriver_upright_dot": 0.9, "screwdriver_spin": 2 * np.pi}}


@pytest.mark.parametrize("task,hand", [(t, h) for t in ("scissors", "screwdriver") for h in ("leap", "wuji")])
def test_the_four_pairs_keep_their_values(task, hand):
    c, b = default_config(task, hand), BEFORE[hand]
    assert (c.task, c.hand, c.object_scale) == (task, hand, b["object_scale"][task])
    assert (c.sim.solver_iterations, c.sim.ls_iterations) == (b["solver_iterations"], b["ls_iterations"])
    assert c.action.alpha_finger == b["alpha_finger"] and c.reward.terms.action_l2.weight == b["action_l2"]
    assert c.termination.fingertip_table_force == b["fingertip_table_force"]
    assert list(c.randomize.friction_robot) == b["friction_robot"] and c.randomize.finger_offset == b["finger_offset"]
    assert list(c.randomize.object_com) == b["object_com"][task]
    geom = c.randomize.object_geom_scale
    assert (None if geom is None else {k: list(v) for k, v in dict(geom).items()}) == b["object_geom_scale"][task]
    assert dict(c.success) == pytest.approx(SUCCESS[task])
    # hand-neutral values are the same for every pair
    assert (c.sim.dt, c.sim.decimation, c.action.alpha_wrist_pos, c.action.alpha_wrist_rot) == (1 / 120, 4, 0.04, 0.25)


def _copy_hand(tmp_path, src, name, edit):
    own = tmp_path / name
    shutil.copytree(pairs.HANDS_DIR / src, own)
    raw = yaml.safe_load((own / "hand.yaml").read_text())
    raw["name"] = name
    edit(raw)
    (own / "hand.yaml").write_text(yaml.safe_dump(raw))
    return own / "hand.yaml"


def test_a_hand_by_path_gets_its_yaml_values_and_the_task_ranges_at_its_scale(tmp_path):
    same = _copy_hand(tmp_path, "leap", "leapcopy", lambda raw: None)
    a, b = load_config("screwdriver", same).to_dict(), load_config("screwdriver", "leap").to_dict()
    assert a.pop("hand") == "leapcopy" and b.pop("hand") == "leap"
    # the copy has no training recipe (configs/screwdriver-leap.yaml is the leap pair's): only that differs
    b["support"]["enabled"], b["termination"]["keypoint_error"], b["curriculum"] = False, 0.15, a["curriculum"]
    b["support"]["start"], b["support"]["up"], b["support"]["up_scale"] = 1.0, 0.02, 0.0
    b["support"]["zero_below"] = 0.0
    b["reward"]["terms"]["contacts"]["weight"] = b["reward"]["terms"]["fingertips"]["weight"] = 0.0
    b["rsi"]["failure_weight"] = 0.0
    b["action"]["squeeze"] = 0.0
    assert a == b

    def no_env_scale_2(raw):
        raw.pop("env")
        raw["object_scale"]["scissors"] = 2.0

    big = _copy_hand(tmp_path, "wuji", "big", no_env_scale_2)
    c = default_config("scissors", big)
    assert c.hand == "big" and c.object_scale == 2.0
    np.testing.assert_allclose(c.randomize.object_com, [0.024, 0.010, 0.004])  # the task's 1x range x 2
    # the skeleton test hand by its yaml: the defaults and the task's ranges at 1x
    s = default_config("scissors", SKELETON)
    assert s.hand == "skeleton" and s.sim.solver_iterations == 6 and list(s.randomize.object_com) == [0.012, 0.005, 0.002]


def test_bad_pairs_and_env_sections_are_one_line(tmp_path):
    with pytest.raises(InputError, match="unknown task 'hammer'"):
        default_config("hammer", "leap")
    with pytest.raises(InputError, match="no such hand"):
        check_pair("scissors", "shadow")
    bad = _copy_hand(tmp_path, "leap", "bad", lambda raw: raw["env"]["sim"].update(solver_iterations=0))
    with pytest.raises(InputError) as e:
        default_config("scissors", bad)
    msg = str(e.value)
    assert "hand.yaml" in msg and "'env'" in msg and "sim.solver_iterations" in msg and "> 0" in msg and "\n" not in msg
    bad = _copy_hand(tmp_path, "leap", "bad2", lambda raw: raw["env"]["tasks"]["scissors"].update(no_such={"x": 1}))
    with pytest.raises(InputError, match=r"env\.tasks\.scissors.*no_such.*no such key"):
        default_config("scissors", bad)
    bad = _copy_hand(tmp_path, "leap", "bad3", lambda raw: raw["env"]["tasks"].update(hammer={}))
    with pytest.raises(InputError, match=r"env\.tasks\.hammer.*unknown task"):
        default_config("scissors", bad)


def test_a_reference_at_another_rate_or_object_scale_is_refused():
    from stages.env.reference import check_reference_meta

    cfg = default_config("scissors", "leap")
    check_reference_meta({"rate_hz": 120.0, "object_scale": 2.0}, cfg, "ref.npz")
    check_reference_meta({}, cfg)  # a synthetic reference records neither
    with pytest.raises(InputError) as e:
        check_reference_meta({"rate_hz": 30.0}, cfg, "ref.npz")
    assert "ref.npz" in str(e.value) and "meta.rate_hz" in str(e.value) and "120 Hz" in str(e.value)
    with pytest.raises(InputError) as e:
        check_reference_meta({"rate_hz": 120.0, "object_scale": 1.0}, cfg, "ref.npz")
    assert "meta.object_scale" in str(e.value) and "hand.yaml object_scale.scissors" in str(e.value)
