"""regrind-sysid recovers the hidden dynamics of logs made by the deploy sim backend (over several
excitation seeds, with realistic sensor noise, and on an excitation that drives the servos into
their force limit), and gives the same artifact when re-run from the saved logs. The references
are the sim backend's hidden parameters."""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from deploy_helpers import write_pair

HIDDEN = dict(delay=2, kp=0.8, kd=1.2, damping=1.5, armature=0.7, frictionloss=1.3)
GAP = ["--delay", "2", "--kp-scale", "0.8", "--kd-scale", "1.2", "--damping-scale", "1.5", "--armature-scale", "0.7",
       "--frictionloss-scale", "1.3"]
# Done-when tolerances of the issue: gain scales 5 %, damping and armature 20 %, the delay exactly
ISSUE = dict(kp=0.05, kd=0.05, damping=0.2, armature=0.2)


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    d = tmp_path_factory.mktemp("sysid")
    scene, ref = write_pair(d, T=30)
    return d, scene, ref


def replay(pair, name, seed, duration, *extra):
    """A sim-backend replay of the excitation under the hidden gap: the log's path."""
    from stages.deploy.cli import main

    d, _, ref = pair
    out = d / f"{name}.mcap"
    if not out.exists():
        args = ["replay", str(ref), "--out", str(out), "--no-realtime", "--duration", str(duration), "--seed", str(seed),
                *GAP, *extra]
        res = CliRunner().invoke(main, args)
        assert res.exit_code == 0, res.output
    return out


def fit(pair, log, out, *extra):
    from stages.common.artifacts import read_json
    from stages.sysid.cli import main

    d, scene, _ = pair
    res = CliRunner().invoke(main, ["fit", str(log), "--scene", str(scene), "--out", str(d / out), "--max-nfev", "30",
                                    *extra])
    assert res.exit_code == 0, res.output
    return read_json(d / out, "sysid")


def relative_errors(s, scene):
    """Per parameter, the fitted values relative to the hidden ones, minus 1 (per joint)."""
    from stages.common.hand_sim import load_model, nominal_dynamics

    n = nominal_dynamics(load_model(scene))
    return {"kp": np.array(s["kp_scale"]) / HIDDEN["kp"] - 1, "kd": np.array(s["kd_scale"]) / HIDDEN["kd"] - 1,
            "damping": np.array(s["damping"]) / n.damping / HIDDEN["damping"] - 1,
            "armature": np.array(s["armature"]) / n.armature / HIDDEN["armature"] - 1,
            "frictionloss": np.array(s["frictionloss"]) / n.frictionloss / HIDDEN["frictionloss"] - 1}


def assert_recovered(s, scene, tol):
    assert s["delay_steps"] == HIDDEN["delay"] and s["delay_s"] == pytest.approx(2 / 30)
    err = relative_errors(s, scene)
    for k, t in tol.items():
        assert np.max(np.abs(err[k])) < t, (k, dict(zip(s["joint_names"], err[k].round(4), strict=True)))
    return err


def test_sysid_recovers_hidden_parameters_and_reruns_identically(pair):
    from stages.common.artifacts import read_json
    from stages.common.hand_sim import load_model, nominal_dynamics
    from stages.sysid.cli import main

    d, scene, _ = pair
    log = replay(pair, "seed0", 0, 3)
    art = fit(pair, log, "sysid.json")
    s = art.data
    # noise-free: the hidden values give zero cost and the fit finds them, far inside the issue's tolerances
    assert_recovered(s, scene, {**ISSUE, "frictionloss": 0.2})
    assert_recovered(s, scene, dict.fromkeys(ISSUE, 1e-3))
    assert s["restarted_joints"] == []  # the excitation keeps the servos off their limit: no wrong minimum
    assert s["rms"]["q_after_rad"] < 0.05 * s["rms"]["q_before_rad"]
    assert len(s["std"]["kp_scale"]) == 16 and art.provenance["inputs"][0]["path"] == str(log)
    assert (d / "sysid.png").read_bytes()[:4] == b"\x89PNG"
    # the same saved log gives the same artifact, byte for byte
    again = fit(pair, log, "again.json", "--no-plot")
    assert read_json(d / "sysid.json").data == again.data
    # training takes it: a scene with the identified dynamics and the lag range
    res = CliRunner().invoke(main, ["apply", str(d / "sysid.json"), "--scene", str(scene), "--out",
                                    str(d / "scene_sysid.xml"), "--overrides", str(d / "sysid_env.yaml")])
    assert res.exit_code == 0, res.output
    fitted = nominal_dynamics(load_model(d / "scene_sysid.xml"))
    np.testing.assert_allclose(fitted.damping, s["damping"], rtol=1e-6)
    m2 = load_model(d / "scene_sysid.xml")
    np.testing.assert_allclose(m2.actuator_gainprm[6:, 0], 3.0 * np.array(s["kp_scale"]), rtol=1e-6)
    from stages.env.config import load_config

    cfg = load_config("scissors", "leap", d / "sysid_env.yaml")
    assert cfg.obs.max_lag == 2


@pytest.mark.parametrize("seed", [1, 2])
def test_sysid_recovers_hidden_parameters_for_other_excitation_seeds(pair, seed):
    """Seed 2 at 3 s left th_mcp's kp 53 % off before the excitation kept the servos off their limit."""
    s = fit(pair, replay(pair, f"seed{seed}", seed, 3), f"seed{seed}.json", "--no-plot").data
    assert_recovered(s, pair[1], dict.fromkeys(ISSUE, 1e-3))
    assert s["restarted_joints"] == []


def test_sysid_refits_joints_left_in_a_wrong_minimum(pair):
    """An excitation that drives the servos into their force limit (as a policy run's log may): the
    first fit leaves joints in wrong minima; refitted from several starts they come out right."""
    log = replay(pair, "saturating", 2, 3, "--force-fraction", "10")
    s = fit(pair, log, "saturating.json", "--no-plot").data
    assert s["restarted_joints"]  # th_mcp among them: stuck at kp x1.22 for x0.8 without the restarts
    assert_recovered(s, pair[1], dict.fromkeys(ISSUE, 1e-3))


def test_sysid_with_sensor_noise_is_within_the_issue_tolerances(pair):
    """0.5 mrad encoder and 0.5 mN m torque noise on a 6 s excitation (the default length)."""
    log = replay(pair, "noisy", 0, 6, "--joint-noise", "0.0005", "--effort-noise", "0.0005")
    s = fit(pair, log, "noisy.json", "--no-plot").data
    err = assert_recovered(s, pair[1], ISSUE)
    # the reported standard errors account for it: every gain error within 4 of them
    for k, name in (("kp", "kp_scale"), ("kd", "kd_scale")):
        z = np.abs(err[k] * HIDDEN[k]) / np.array(s["std"][name])
        assert np.all(z < 4.0), (k, z.round(2))


def test_sysid_of_a_finer_stepped_hand_finds_the_delay_and_reads_weaker_gains(pair):
    """A hand stepped at dt / 4 (deploy --substeps 4: nearer a continuous one) fitted at the training
    step: the delay is still found exactly, and what the fit makes of the step is gains no stronger
    than the hidden ones, some weaker (README Sysid, "A hand stepped finer than the model":
    benchmarks/sysid_step_bias.py measured kp x0.65-1.0 of the hidden on LEAP; with this gap's lighter
    armature the light joints read down to x0.46, the flexion joints at x0.89-1.0)."""
    s = fit(pair, replay(pair, "substeps4", 0, 3, "--substeps", "4"), "substeps4.json", "--no-plot").data
    assert s["delay_steps"] == HIDDEN["delay"]
    kp = np.array(s["kp_scale"]) / HIDDEN["kp"]
    assert np.all(kp < 1.05) and np.all(kp > 0.3) and kp.min() < 0.9, dict(zip(s["joint_names"], kp.round(3),
                                                                               strict=True))
    assert s["rms"]["q_after_rad"] < 0.2 * s["rms"]["q_before_rad"]


def test_bad_logs_are_one_line(pair, tmp_path):
    from stages.sysid.cli import main

    d, scene, _ = pair
    res = CliRunner().invoke(main, ["fit", str(tmp_path / "missing.mcap"), "--scene", str(scene), "--out",
                                    str(tmp_path / "s.json")])
    assert res.exit_code == 2 and "missing.mcap" in res.output and len(res.output.strip().splitlines()) == 1
    assert not (tmp_path / "s.json").exists()


def test_bad_force_fraction_is_one_line(pair, tmp_path):
    from stages.deploy.cli import main

    d, _, ref = pair
    res = CliRunner().invoke(main, ["replay", str(ref), "--out", str(tmp_path / "r.mcap"), "--no-realtime",
                                    "--force-fraction", "0"])
    assert res.exit_code == 2 and "--force-fraction" in res.output and len(res.output.strip().splitlines()) == 1
    assert not (tmp_path / "r.mcap").exists()


def test_logs_of_another_hand_are_refused(pair, tmp_path):
    """LEAP and Allegro both have 16 hand joints: a log is matched to the scene by its hand, and
    logs of two hands are not fitted together."""
    import shutil

    from stages.common.artifacts import read_mcap, write_mcap
    from stages.sysid.cli import main

    d, scene, _ = pair
    log = replay(pair, "short", 0, 1.0)
    art = read_mcap(log, "deploy_log")
    other = write_mcap(tmp_path / "allegro.mcap", "deploy_log", art.data, art.provenance, dict(art.meta, hand="allegro"))
    shutil.copy(log, tmp_path / "leap.mcap")
    for logs, expect in (([other], "allegro.mcap: field 'meta.hand': is 'allegro'; the scene"),
                         ([tmp_path / "leap.mcap", other], "allegro.mcap: field 'meta.hand': is 'allegro'")):
        res = CliRunner().invoke(main, ["fit", *map(str, logs), "--scene", str(scene), "--out", str(tmp_path / "s.json")])
        assert res.exit_code == 2 and expect in res.output and len(res.output.strip().splitlines()) == 1, res.output
    assert not (tmp_path / "s.json").exists()


def test_apply_checks_the_fit_and_keeps_the_scene_pair(pair, tmp_path):
    """sysid apply refuses a fit with NaN, too few values or an impossible delay, never replaces a
    YAML it did not write (a recipe given as --overrides), and writes a scene that still names its
    pair (the other stages' pair check, regrind-inspect)."""
    import shutil

    from stages.common.artifacts import sha256_of
    from stages.common.scene_check import scene_pair
    from stages.inspect.cli import main as inspect_main
    from stages.sysid.cli import main

    d, scene, _ = pair
    s = fit(pair, replay(pair, "short", 0, 1.0), "short.json", "--no-plot")
    good = d / "short.json"
    doc = json.loads(good.read_text())
    for name, edit, expect in (("nan", lambda x: x["data"]["kp_scale"].__setitem__(0, float("nan")),
                                "data.kp_scale.0': nan is not a finite number"),  # (the schema's bound)
                               ("short", lambda x: x["data"].__setitem__("damping", x["data"]["damping"][:3]),
                                f"data.damping': has 3 values, expected {len(s.data['joint_names'])}"),
                               ("delay", lambda x: x["data"].__setitem__("delay_steps", 1000),
                                "data.delay_steps': is 1000, expected 0..20")):
        bad = json.loads(json.dumps(doc))
        edit(bad)
        (tmp_path / f"{name}.json").write_text(json.dumps(bad))
        res = CliRunner().invoke(main, ["apply", str(tmp_path / f"{name}.json"), "--scene", str(scene), "--out",
                                        str(tmp_path / f"{name}.xml")])
        assert res.exit_code == 2 and expect in res.output and len(res.output.strip().splitlines()) == 1, res.output
        assert not (tmp_path / f"{name}.xml").exists()
    recipe = shutil.copy(Path(__file__).parents[1] / "stages/env/configs/scissors-leap.yaml", tmp_path / "recipe.yaml")
    digest = sha256_of(recipe)
    out = tmp_path / "scene_sysid.xml"
    res = CliRunner().invoke(main, ["apply", str(good), "--scene", str(scene), "--out", str(out), "--overrides",
                                    str(recipe), "--force"])
    assert res.exit_code == 2 and "is not an env overrides file written by regrind-sysid apply" in res.output
    assert sha256_of(recipe) == digest and not out.exists()
    overrides = tmp_path / "overrides.yaml"
    for _ in range(2):  # and its own overrides file it replaces with --force
        res = CliRunner().invoke(main, ["apply", str(good), "--scene", str(scene), "--out", str(out), "--overrides",
                                        str(overrides), "--force"])
        assert res.exit_code == 0, res.output
    assert scene_pair(out) == ("scissors", "leap")
    res = CliRunner().invoke(inspect_main, [str(out), "--validate"])
    assert res.exit_code == 0 and "valid" in res.output, res.output
