"""The trained policies shipped in policies/<task>-<hand>/ evaluated on CPU with regrind-evaluate:
a few episodes from the demo's start at full gravity, randomisation on, no object support. The
bar each must hold is its own record's (record.json `ci_bar`: the success rate the shipped policy
reached over 64 episodes, less the sampling margin of a 4-episode check), so a regression of the
env, the physics or the bundle format shows here.

Each policy ships with the reference it was trained on (reference.npz beside it); the scene is
built from the registry, as `make all` builds it.
"""

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted(p for p in (ROOT / "policies").glob("*/record.json")
                 if json.loads(p.read_text()).get("ci_bar") is not None)

pytestmark = [pytest.mark.slow, pytest.mark.mjx]


@pytest.mark.parametrize("record", SHIPPED, ids=[p.parent.name for p in SHIPPED])
def test_shipped_policy_succeeds_on_cpu(record, tmp_path):
    """The scene and the evaluation as a user runs them: `regrind-scene` and `regrind-evaluate`,
    each in its own process (in the suite's worker process, after other test files, this policy's
    4 episodes once all failed where a fresh process passes them: what those files leave behind
    is not what a user's run sees)."""
    import subprocess
    import sys

    from stages.common.artifacts import read_json

    rec = json.loads(record.read_text())
    d = record.parent
    scene = tmp_path / "scene.xml"
    task, hand = rec["pair"].split("-")
    run = lambda *args: subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, cwd=ROOT)  # noqa: E731
    res = run("stages.scene.cli", "--task", task, "--hand", hand, "--no-visual", "--out", str(scene))
    assert res.returncode == 0, res.stderr[-2000:]
    out = tmp_path / "evaluation.json"
    res = run("stages.evaluate.cli", str(d / "reference.npz"), "--policy", str(d / "policy.npz"), "--scene", str(scene),
              "--num-episodes", "4", "--out", str(out), "--seed", "0")
    assert res.returncode == 0, res.stderr[-2000:]
    rep = read_json(out, "evaluation").data
    assert rep["success_rate"] >= rec["ci_bar"]["success_rate"], rep
    assert rep["keypoint_error_mean_m"] <= rec["ci_bar"]["keypoint_error_mean_m"], rep


@pytest.mark.parametrize("record", SHIPPED, ids=[p.parent.name for p in SHIPPED])
def test_shipped_reference_is_the_one_the_policy_trained_on(record):
    """The reference beside a shipped policy has the content the policy's last link recorded for
    its training reference (a chain on reference_ff.npz must not ship beside the plain one)."""
    from stages.common.artifacts import input_changed
    from stages.common.policy import read_policy

    d = record.parent
    inputs = [i for i in read_policy(d / "policy.npz").provenance["inputs"] if i["path"].endswith("reference.npz")]
    assert len(inputs) == 1, inputs
    assert not input_changed(inputs[0], d / "reference.npz")
