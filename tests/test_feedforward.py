"""regrind-retarget feedforward (stages/retarget/feedforward.py): the per-frame offsets put each
policy step's searched offset at the frame the env reads for that step; the written reference,
stepped by the env's own control rule, scores what the search recorded; same seed, same offsets."""

import numpy as np
import pytest
from click.testing import CliRunner

from stages.retarget import feedforward as fwd

TINY = ["--knot", "2", "--horizon", "2", "--samples", "4", "--iters", "1"]


def test_per_frame_puts_each_step_at_the_frame_the_env_reads():
    """Policy step p reads frame min((p + 1) * decimation, T - 1) (TrackingEnv.step: ref_index +
    decimation from 0): that frame holds step p's offset; nothing before the start's frame; linear
    between; the last offset held to the end."""
    rng = np.random.default_rng(1)
    dec, T, start = 4, 50, 3
    off = rng.uniform(-1, 1, (9, 2))  # steps 3..11; step 11 reads frame 48
    pf = fwd.per_frame(off, start, dec, T)
    assert pf.shape == (T, 2)
    for k, p in enumerate(range(start, start + len(off))):
        np.testing.assert_allclose(pf[min((p + 1) * dec, T - 1)], off[k], rtol=0, atol=1e-15)
    assert not pf[: start * dec + 1].any()
    np.testing.assert_allclose(pf[(start + 1) * dec + 2], 0.5 * (off[0] + off[1]), atol=1e-15)
    np.testing.assert_allclose(pf[-1], off[-1], atol=1e-15)


@pytest.fixture(scope="module")
def still_run(tmp_path_factory):
    """The screwdriver-leap scene and a still 40-frame reference whose object rises 2 cm (the hand
    open at its default pose, so nothing the offsets do lifts it): 9 policy steps."""
    from reference_helpers import write_still_reference

    from stages.common.models.scene import build_scene

    d = tmp_path_factory.mktemp("feedforward")
    sc = build_scene("screwdriver", "leap", visual=False)
    sc.write(d / "scene.xml")
    write_still_reference(d / "reference.npz", sc, T=40, lift=0.02)
    return d


def run_feedforward(d, out, *extra):
    from stages.retarget.cli import main

    return CliRunner().invoke(main, ["feedforward", str(d / "reference.npz"), "--out", str(out), *TINY, *extra])


def test_the_written_feedforward_replays_to_the_searched_error(still_run, tmp_path):
    from stages.common.artifacts import read_npz
    from stages.env.plain import PlainEnv

    out = tmp_path / "reference_ff.npz"
    r = run_feedforward(still_run, out)
    assert r.exit_code == 0, r.output
    import matplotlib.image

    png = matplotlib.image.imread(out.with_suffix(".png"))  # a whole PNG: the two panels' figure
    assert png.shape[0] == 800 and png.shape[1] == 1000
    src, ff = read_npz(still_run / "reference.npz", "reference"), read_npz(out, "reference")
    assert ff.header["schema"]["version"].startswith("1.2")
    assert ff.provenance["stage"] == "retarget.feedforward" and ff.provenance["seed"] == 0
    for k, v in src.data.items():  # every input array as it was
        np.testing.assert_array_equal(ff.data[k], v)
    rec = ff.meta["target_offset"]
    off = np.asarray(ff.data["target_offset"], np.float64)
    # the residual's range bounds the offsets; none before the search's start
    env = PlainEnv("screwdriver", "leap", still_run / "scene.xml", out)
    assert off.shape == (40, env.m.nu) and rec["start_step"] == 0 and rec["of_steps"] == 9
    assert np.all(np.abs(off) <= env.alpha * (1 + 1e-6))
    assert len(rec["error_mm"]) == 9
    # the env's control rule on the written reference (its target_offset in the targets, nothing
    # added) gives the per-step error the search scored
    err = env.rollout(env.reset(), 0, np.zeros((env.steps, env.m.nu)), terminate=False)
    np.testing.assert_allclose(1e3 * err, rec["error_mm"], atol=0.02)
    # the object rises 2 cm in the reference and stays on the table: the error grows with the lift
    assert rec["error_mm"][-1] == pytest.approx(20.0 * 36 / 39, abs=1.5)


def test_same_seed_same_offsets_another_seed_others(still_run, tmp_path):
    from stages.common.artifacts import read_npz

    outs = [tmp_path / f"{name}.npz" for name in ("a", "b", "c")]
    for out, seed in zip(outs, (0, 0, 1), strict=True):
        r = run_feedforward(still_run, out, "--seed", str(seed))
        assert r.exit_code == 0, r.output
    a, b, c = (np.asarray(read_npz(o, "reference").data["target_offset"]) for o in outs)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_refuses_a_reference_with_a_feedforward_and_an_existing_output(still_run, tmp_path):
    out = tmp_path / "ff.npz"
    assert run_feedforward(still_run, out).exit_code == 0
    again = run_feedforward(still_run, out)
    assert again.exit_code == 2 and "--force" in again.output
    from stages.retarget.cli import main

    r = CliRunner().invoke(main, ["feedforward", str(out), "--out", str(tmp_path / "ff2.npz"), "--scene",
                                  str(still_run / "scene.xml"), *TINY])
    assert r.exit_code == 2 and "target_offset" in r.output and "already there" in r.output
    assert len(r.output.strip().splitlines()) == 1
    r = run_feedforward(still_run, tmp_path / "ff3.npz", "--knot", "0")
    assert r.exit_code == 2 and "--knot" in r.output


def test_refuses_a_scene_of_another_pair(still_run, tmp_path):
    """Another pair's scene is one line naming it (it was a ValueError from the env's reference)."""
    from stages.common.models.scene import build_scene

    build_scene("scissors", "leap", visual=False).write(tmp_path / "scissors.xml")
    r = run_feedforward(still_run, tmp_path / "ff.npz", "--scene", str(tmp_path / "scissors.xml"))
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1, r.output
    assert "scissors.xml: field 'task/hand': is a scissors-leap scene; the reference" in r.output
    assert not (tmp_path / "ff.npz").exists()
