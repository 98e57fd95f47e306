"""Config trees and their overrides, shared by the env, training and evaluation configs.

``ConfigDict`` (ml_collections' when installed, else a minimal attribute dict with the same use, for
a bare GPU image) and ``apply_overrides``: a nested mapping of overrides checked by key, type and
range against the defaults (``check_value``), the way every YAML override file and hand.yaml's
``env`` section lands; ``with_yaml_overrides`` reads such a file.
"""

from __future__ import annotations

from pathlib import Path

try:
    from ml_collections import ConfigDict
except ImportError:  # a bare GPU image: a minimal attribute dict with the same use
    class ConfigDict(dict):
        def __init__(self, d=None, type_safe=True):
            super().__init__()
            for k, v in (d or {}).items():
                self[k] = ConfigDict(v) if isinstance(v, dict) and not isinstance(v, ConfigDict) else v

        def __getattr__(self, k):
            try:
                return self[k]
            except KeyError:
                raise AttributeError(k) from None

        def __setattr__(self, k, v):
            self[k] = v

        def to_dict(self):
            return {k: v.to_dict() if isinstance(v, ConfigDict) else v for k, v in self.items()}


def with_yaml_overrides(c: ConfigDict, path: str | Path | None, default_path: Path) -> ConfigDict:
    """``c`` with the overrides of the YAML file ``path`` (which must exist) or, without one, of
    ``default_path`` where that exists; an unknown key fails naming the file and the key."""
    p = Path(path) if path is not None else default_path
    if not p.exists():
        if path is None:
            return c
        from stages.common.errors import InputError

        raise InputError(p, None, "does not exist (a YAML file of config overrides)")
    # only when overrides exist (the GPU image may lack pyyaml)
    from stages.common.errors import InputError
    from stages.common.yaml_file import read_yaml_mapping

    try:
        return apply_overrides(c, read_yaml_mapping(p, empty_ok=True))
    except (KeyError, ValueError) as e:
        raise InputError(p, None, str(e.args[0])) from None


# ranges of config keys (env and PPO, by leaf name) beyond the type their default gives
POSITIVE = {"dt", "decimation", "episode_steps", "solver_iterations", "ls_iterations", "learning_rate",
            "clipping_epsilon", "reward_scaling", "keypoint_error", "hand_object_distance", "failure_bins"}
# (time_scale 0: the curricula's end state from the first step, what evaluations run)
NON_NEGATIVE = {"time_scale", "entropy_cost", "max_grad_norm", "clip", "min_remaining_steps", "max_dxy", "max_dpsi", "start_counter",
                "pos_noise", "rot_noise", "joint_noise", "max_lag", "push_start", "push_full", "robot_qpos_noise",
                "wrist_pos_noise", "object_pos_noise", "object_rot_noise", "finger_offset", "failure_lead_s"}
UNIT_INTERVAL = {"discounting", "gae_lambda", "failure_weight", "failure_decay"}
# optional sections: null switches them off (e.g. no geometry scaling for a hand's printed tools)
NULLABLE = {"object_geom_scale", "friction_all"}
# optional [lo, hi] ranges of positive factors (default None: off)
OPTIONAL_RANGES = {"friction_all"}
# lists whose length is free (network widths, curriculum schedules)
ANY_LENGTH = {"policy_hidden_layer_sizes", "value_hidden_layer_sizes", "gravity_steps", "gravity_min", "gravity_max"}


def check_value(key: str, default, value) -> None:
    """A config override has its default's type (an int where an int is, a number where a float
    is, a list of numbers where one is, as many for a range or vector of 2 or 3, a mapping where
    a section is) and lies in its key's range;
    a ValueError names the key, the value and what was expected. Defaults of None take anything."""
    import math

    leaf = key.rsplit(".", 1)[-1]

    def bad(expected):
        raise ValueError(f"config '{key}' is {value!r}; expected {expected}")

    def number(x):
        return isinstance(x, (int, float)) and not isinstance(x, bool)

    if value is None and leaf in NULLABLE:
        return
    if default is None and leaf in OPTIONAL_RANGES:
        if not (isinstance(value, (list, tuple)) and len(value) == 2 and all(number(x) and math.isfinite(x) for x in value)
                and 0 < value[0] <= value[1]):
            bad("null or a range [lo, hi] of factors, 0 < lo <= hi")
        return
    if default is None:
        return
    if isinstance(default, bool):
        if not isinstance(value, bool):
            bad("true or false")
    elif isinstance(default, int):
        if not isinstance(value, int) or isinstance(value, bool):
            bad("an integer")
    elif isinstance(default, float):
        if not number(value) or not math.isfinite(value):
            bad("a finite number")
    elif isinstance(default, str):
        if not isinstance(value, str):
            bad("a string")
    elif isinstance(default, (list, tuple)):
        # 2 or 3 values are a [lo, hi] range or an xyz vector: the same length; longer lists are schedules
        fixed = len(default) in (2, 3) and leaf not in ANY_LENGTH
        if not isinstance(value, (list, tuple)) or (fixed and len(value) != len(default)):
            bad(f"a list of {len(default)} values" if fixed else "a list")
        if all(number(x) for x in default) and not all(number(x) and math.isfinite(x) for x in value):
            bad("a list of finite numbers")
    elif isinstance(default, (dict, ConfigDict)):
        if not isinstance(value, dict):
            bad("a mapping (a section of the config)")
        return
    if number(value):
        if leaf in POSITIVE and not value > 0:
            bad("a number > 0")
        if leaf in NON_NEGATIVE and not value >= 0:
            bad("a number >= 0")
        if leaf in UNIT_INTERVAL and not 0 <= value <= 1:
            bad("a number in [0, 1]")


def apply_overrides(c: ConfigDict, over: dict) -> ConfigDict:
    c = ConfigDict(c.to_dict(), type_safe=False)

    def rec(node, d, where):
        for k, v in d.items():
            if k not in node:
                raise KeyError(f"config override '{where}{k}': no such key")
            if isinstance(v, dict) and isinstance(node[k], ConfigDict):
                rec(node[k], v, f"{where}{k}.")
            else:
                check_value(f"{where}{k}", node[k], v)
                node[k] = v

    rec(c, over, "")
    return c
