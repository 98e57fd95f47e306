"""regrind-train over several local devices (brax's pmap) on CPU with two forced host devices
(XLA_FLAGS=--xla_force_host_platform_device_count=2, so it runs in a fresh process): with the
same total env count as tests/test_train.py's one-device toy run, the 2-device run gives that
run's step count, evaluation rows and curricula counter, the checkpoint layout of a one-device
bundle (params_template, what a one-device run writes), its training state holds the envs of
both devices, and its bundle runs through the same policy code. (One training run only: a second, one-device run here would double the test's
compile time for numbers test_train.py already pins.)
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = [pytest.mark.slow, pytest.mark.mjx]

SCRIPT = r"""
import json, sys
from pathlib import Path
sys.path.insert(0, sys.argv[1]); sys.path.insert(0, sys.argv[1] + "/tests")
import jax
from reference_helpers import write_still_reference
from stages.common.models.scene import build_scene
from stages.common.policy import read_policy
from stages.env.config import apply_overrides, default_config
from stages.train.config import default_ppo_config
from stages.train.train import train_policy

d = Path(sys.argv[2])
scene = build_scene("scissors", "leap", visual=False)
scene.write(d / "scene.xml")
write_still_reference(d / "reference.npz", scene, T=60)
ppo = apply_overrides(default_ppo_config("scissors", "leap"), dict(
    num_timesteps=64, num_envs=4, unroll_length=4, batch_size=4, num_minibatches=2, num_updates_per_batch=1,
    num_evals=2, num_eval_envs=4, policy_hidden_layer_sizes=[16, 16], value_hidden_layer_sizes=[16, 16]))
env = default_config("scissors", "leap")
from stages.common.policy import flatten_params, params_template
out = {"local_devices": jax.local_device_count()}
for n in (2,):
    res = train_policy("scissors", "leap", d / "reference.npz", d / f"dev{n}", env, ppo, scene_xml=d / "scene.xml",
                       seed=0, devices=n, log=lambda s: None)
    b = read_policy(res.policy_path)
    out[n] = {"env_steps": b.meta["env_steps"], "rows": [r["env_steps"] for r in res.history],
              "start_counter": b.meta["env_config"]["curriculum"]["start_counter"],
              "layout": {k: list(v.shape) for k, v in b.params.items()}, "devices": b.meta["links"][-1]["devices"],
              "actor": b.actor()([0.1] * b.network["observation_size"]["state"]).tolist(),
              "one_device_layout": {k: list(v.shape) for k, v in flatten_params(params_template(b.network)).items()}}
    from stages.common.artifacts import read_npz
    st = read_npz(res.policy_path.with_name("train_state.npz"), "train_state")
    out[n]["state"] = {"devices": st.meta["devices"], "env_steps": st.meta["env_steps"],
                       "counter": st.data["env/info/counter"].tolist()}
print("RESULT " + json.dumps(out))
"""


def test_two_devices_match_one(tmp_path):
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    p = subprocess.run([sys.executable, "-c", SCRIPT, str(ROOT), str(tmp_path)], env=env, capture_output=True,
                       text=True, timeout=1800)
    assert p.returncode == 0, p.stderr[-3000:]
    out = json.loads(next(line for line in p.stdout.splitlines() if line.startswith("RESULT "))[7:])
    assert out["local_devices"] == 2
    two = out["2"]
    assert two["devices"] == 2
    assert two["env_steps"] == 64 and two["rows"] == [0, 64]  # test_train.py's one-device run: the same
    assert two["start_counter"] == 0
    assert two["layout"] == two["one_device_layout"]
    assert len(two["actor"]) == 22 and all(abs(a) <= 1 for a in two["actor"])
    # the training state beside it: the envs of both devices on one axis, 16 control steps each
    assert two["state"] == {"devices": 2, "env_steps": 64, "counter": [16] * 4}
