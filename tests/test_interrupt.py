"""Interrupt safety: a Ctrl-C at any point of a stage leaves no partial or temporary file and keeps
the previous output (each file is its previous or its new complete version); a kill (SIGKILL,
which no handler sees) leaves the previous output too, and the temporary file it could not remove
is removed by the next run. Ctrl-C is a KeyboardInterrupt raised where Python runs next, so it is
raised here at chosen calls of a real run (counted by a profile function): spread over the whole
run, dense from the first output write on, and just before every rename (a complete temporary
file not yet in place; between a capture folder's two renames). Where a stage's own work would
take minutes on CPU (training, evaluation's rollouts, sysid's fit), the outputs it ends with are
written by the real code from a stand-in's results; regrind-deploy keeps the log of a run that
happened (its contract is a log, not the previous output: see its test below)."""

import os
import shutil
import sys
from pathlib import Path

import click
import pytest
from click.testing import CliRunner
from ingest_helpers import write_capture
from interrupt_helpers import (
    EVALUATE,
    FIRST_ROW,
    REPO,
    TRAIN_FINAL_WRITES,
    TRAIN_FIRST_CHECKPOINT,
    fake_rollout,
    hidden,
    run_killed,
    swallowed_interrupts,
    train_final_writes,
    train_first_checkpoint,
)


class _Calls:
    """A profile function that counts the Python and builtin calls made while click invokes the
    command (where an installed command turns a KeyboardInterrupt into 'Aborted!' and exit 1),
    notes where outputs start being written (``atomic_path``, a temporary folder) and every
    rename (``os.replace``/``os.rename``: a finished temporary file or folder about to take its
    place), and raises KeyboardInterrupt at call number ``at``."""

    def __init__(self, at=-1):
        self.at, self.n, self.first_write, self.renames = at, 0, None, []
        self.main = None  # click's outermost invoke frame while it runs; False once it returned
        self.fired = False
        self.swallowed = False  # the KeyboardInterrupt was raised in a finaliser, which Python ignores

    def __call__(self, frame, event, arg):
        if self.main is False:
            return
        if self.main is None:
            if event == "call" and frame.f_code.co_name == "invoke" \
                    and frame.f_code.co_filename.endswith(os.path.join("click", "core.py")):
                self.main = frame
            return
        if event == "return" and frame is self.main:
            self.main = False
            return
        if event not in ("call", "c_call"):
            return
        self.n += 1
        if event == "call" and self.first_write is None and frame.f_code.co_name in ("atomic_path", "atomic_dir"):
            self.first_write = self.n
        elif event == "c_call" and arg in (os.replace, os.rename):
            self.renames.append(self.n)
        if self.n == self.at:
            sys.setprofile(None)
            self.fired = True
            raise KeyboardInterrupt


def _traced(cli, args, calls):
    """Invoke ``cli`` under the profile function ``calls``. An interrupt that lands in a finaliser
    (a generator closed by the garbage collector, a ``__del__``) is printed and ignored by Python,
    as a real Ctrl-C there would be: such a run goes on, and ``calls.swallowed`` says so."""
    prev = sys.getprofile()
    with swallowed_interrupts(lambda: calls.fired) as seen:
        sys.setprofile(calls)
        try:
            return CliRunner().invoke(cli, [str(a) for a in args])
        finally:
            sys.setprofile(prev)
            calls.swallowed = bool(seen)


def _files(folder):
    """Every file (its bytes) and folder (None) under ``folder``, hidden ones included."""
    return {str(p.relative_to(folder)): p.read_bytes() if p.is_file() else None for p in folder.rglob("*")}


def _digests(folder):
    """Every file (its sha256 as a provenance input: an NPZ artifact without its measurement arrays,
    i.e. a reference without its wall-clock solve times) and folder (None) under ``folder``."""
    from stages.common.artifacts import input_record

    return {str(p.relative_to(folder)): input_record(p)["sha256"] if p.is_file() else None for p in folder.rglob("*")}


def _restore(folder, files):
    for p in sorted(folder.rglob("*"), reverse=True):
        if p.is_file():
            p.unlink()
        elif p.is_dir():
            p.rmdir()
    for name, data in sorted(files.items()):
        if data is None:
            (folder / name).mkdir(parents=True, exist_ok=True)
        else:
            (folder / name).parent.mkdir(parents=True, exist_ok=True)
            (folder / name).write_bytes(data)


def _points(calls, before=3, after=10):
    """Call numbers to interrupt at: ``before`` spread over the checks and the work, ``after``
    spread from the first write to the end, and every rename of a finished temporary file."""
    first = calls.first_write
    pts = {1 + (k + 1) * (first - 1) // (before + 1) for k in range(before)}
    pts |= {first + k * (calls.n - first) // after for k in range(after)}
    pts |= set(calls.renames)
    return sorted(p for p in pts if 1 <= p < calls.n)


def assert_interrupt_safe(cli, old_args, new_args, out_dir, before=3, after=10):
    """Write the previous output with ``old_args``; then interrupt a run of ``new_args --force``
    at many points: every time, exit 1 ('Aborted!'), the same files as before and each one its
    previous or its new bytes (no partial and no temporary file), all of them previous or all new
    (compared by `_digests`: a reference's solve times differ between any two runs)."""
    r = CliRunner().invoke(cli, [str(a) for a in old_args])
    assert r.exit_code == 0, r.output
    old_files, old = _files(out_dir), _digests(out_dir)
    r = CliRunner().invoke(cli, [str(a) for a in new_args])  # warm (caches filled, as in the runs below)
    assert r.exit_code == 0, r.output
    new = _digests(out_dir)
    assert set(new) == set(old) and any(new[f] != old[f] for f in old), "the new run must change the output"
    return old, new, interrupt_everywhere(cli, new_args, out_dir, old_files, old, new, before, after)


def interrupt_everywhere(cli, args, out_dir, old_files, old, new, before, after):
    """Interrupt runs of ``args`` at many points (`_points`), each starting from the files
    ``old_files`` (whose `_digests` are ``old``; a complete run leaves ``new``): every time, exit 1
    ('Aborted!') and under ``out_dir`` the files of ``old`` or of ``new``, each file whole and
    all of them previous or all new. Returns the points."""
    _restore(out_dir, old_files)
    calls = _Calls()
    r = _traced(cli, args, calls)
    assert r.exit_code == 0 and _digests(out_dir) == new, r.output
    assert calls.first_write is not None and calls.renames
    points = _points(calls, before, after)
    fired = 0
    for at in points:
        for shift in range(8):  # an interrupt Python ignored (in a finaliser): the run must finish; the next call
            _restore(out_dir, old_files)
            c = _Calls(at + shift)
            r = _traced(cli, args, c)
            now = _digests(out_dir)
            if not c.swallowed:
                break
            assert r.exit_code == 0 and now == new, (at + shift, r.output)
        else:
            pytest.fail(f"the interrupts at calls {at}..{at + shift} all landed in finalisers")
        at += shift
        if not c.fired:  # (a run may make a few calls fewer than the counted one)
            assert r.exit_code == 0 and now == new, (at, r.output)
            continue
        fired += 1
        assert r.exit_code == 1 and "Aborted" in r.output, (at, r.output, r.exc_info)
        assert set(now) in (set(old), set(new)), (at, sorted(set(now) ^ set(old)))
        for f, data in now.items():
            assert data in (old.get(f), new.get(f)), f"{f} is neither its previous nor its new version (call {at})"
        # the files of one run belong together (an artifact and its report or plot)
        assert now in (old, new), f"previous {sorted(f for f in now if now[f] == old.get(f) != new.get(f))} beside " \
                                  f"new {sorted(f for f in now if now[f] == new.get(f) != old.get(f))} (call {at})"
    assert fired >= len(points) - 1, (fired, points, calls.n)
    return points


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    from reference_helpers import write_still_reference

    from stages.common.models.scene import build_scene
    from stages.ingest.cli import main as ingest

    d = tmp_path_factory.mktemp("inputs")
    write_capture(d / "cap", frames=8, cameras=3)
    write_capture(d / "cap10", frames=10, cameras=3)
    r = CliRunner().invoke(ingest, ["capture", str(d / "cap"), "--out", str(d / "demo.mcap")])
    assert r.exit_code == 0, r.output
    sc = build_scene("scissors", "leap", visual=False)
    write_still_reference(d / "reference.npz", sc, T=30)
    sc.write(d / "scene.xml")
    return d


def test_ingest_interrupted(tmp_path, inputs):
    from stages.ingest.cli import main as ingest

    out = tmp_path / "demo.mcap"
    assert_interrupt_safe(ingest, ["capture", inputs / "cap", "--out", out],
                          ["capture", inputs / "cap10", "--out", out, "--force"], tmp_path)


def test_triangulate_interrupted(tmp_path, inputs):
    """Three outputs (demo, report JSON, plot): each kept or replaced whole."""
    from stages.triangulate.cli import main as triangulate

    out = tmp_path / "demo3d.mcap"
    old, _, _ = assert_interrupt_safe(triangulate, [inputs / "demo.mcap", "--out", out, "--seed", 0],
                                      [inputs / "demo.mcap", "--out", out, "--seed", 0, "--max-gap", 0,
                                       "--smooth", "savgol", "--smooth-window", 5, "--force"], tmp_path, before=2,
                                      after=4)
    assert set(old) == {"demo3d.mcap", "demo3d_report.json", "demo3d_report.png"}


def test_scene_interrupted(tmp_path):
    from stages.scene.cli import main as scene

    out = tmp_path / "scene.xml"
    assert_interrupt_safe(scene, ["--task", "scissors", "--hand", "leap", "--out", out, "--no-visual"],
                          ["--task", "scissors", "--hand", "leap", "--out", out, "--force"], tmp_path, before=2,
                          after=5)


def test_augment_interrupted(tmp_path, inputs):
    from stages.augment.cli import main as augment

    out = tmp_path / "augment.npz"
    args = [inputs / "reference.npz", "--out", out, "--num", 2]
    old, _, _ = assert_interrupt_safe(augment, args + ["--seed", 0], args + ["--seed", 1, "--force"], tmp_path,
                                      before=1, after=2)
    assert set(old) == {"augment.npz", "augment.png"}


def test_synth_interrupted(tmp_path):
    """A capture folder is built beside --out and swapped in by two renames (the previous folder
    aside, the new one in): interrupted before or between them, the previous capture stays."""
    from stages.synth.cli import main as synth

    args = ["--task", "scissors", "--out", tmp_path / "capture", "--duration", 2, "--cameras", 2, "--no-preview",
            "--quiet"]
    _, _, points = assert_interrupt_safe(synth, args + ["--seed", 0], args + ["--seed", 1, "--force"], tmp_path,
                                         before=0, after=0)
    assert len(points) >= 3  # at least: the capture.json rename inside the new folder and the two swaps


def test_inspect_writes_no_file(tmp_path, inputs):
    """regrind-inspect only prints: an interrupted inspect has nothing to leave behind."""
    from stages.inspect.cli import main as inspect

    before = {p.name for p in inputs.iterdir()}
    r = CliRunner().invoke(inspect, [str(inputs / "reference.npz"), "--validate", "--json"])
    assert r.exit_code == 0, r.output
    assert {p.name for p in inputs.iterdir()} == before


def test_killed_while_the_temporary_file_is_complete(tmp_path):
    """SIGKILL (no handler runs) just before a finished temporary scene file is renamed: the
    previous scene.xml is untouched and a temporary file stays; the next run removes it."""
    from stages.scene.cli import main as scene

    out = tmp_path / "scene.xml"
    r = CliRunner().invoke(scene, ["--task", "scissors", "--hand", "leap", "--out", str(out), "--no-visual"])
    assert r.exit_code == 0, r.output
    old = out.read_bytes()
    p = run_killed([sys.executable, "-m", "stages.scene.cli", "--task", "scissors", "--hand", "leap", "--out", out,
                    "--force"], "SIGKILL", "scene.xml", timeout=120)
    assert p.returncode == -9, p.stdout + p.stderr
    assert out.read_bytes() == old
    left = hidden(tmp_path)
    assert len(left) == 1 and left[0].startswith(".scene.xml.") and left[0].endswith(".tmp"), left
    r = CliRunner().invoke(scene, ["--task", "scissors", "--hand", "leap", "--out", str(out), "--force"])
    assert r.exit_code == 0, r.output
    assert [q.name for q in tmp_path.iterdir()] == ["scene.xml"] and out.read_bytes() != old


@pytest.fixture(scope="module")
def hand_demo(tmp_path_factory):
    """A short demo with hand keypoints (0.1 s of synth's scissors motion at the grasp), for regrind-retarget."""
    from stages.common.artifacts import provenance
    from stages.common.demo import Demo, write_demo
    from stages.synth.tasks import make_motion

    m = make_motion("scissors")
    t0 = m.phases["approach"][1] - 0.2
    k = (m.t >= t0 - 1e-9) & (m.t <= t0 + 0.1 + 1e-9)
    demo = Demo(t=m.t[k] - m.t[k][0], object_pos=m.object_pos[k], object_quat=m.object_quat[k], rate_hz=m.rate_hz,
                source="synth", hand_keypoints=m.keypoints[k], object_joint=m.object_joint[k], task=m.task)
    return write_demo(tmp_path_factory.mktemp("hand_demo") / "demo.mcap", demo, provenance("synth"))


def _retarget_args(demo, out, frames):
    return ["run", demo, "--task", "scissors", "--hand", "leap", "--out", out, "--method", "ik", "--frames", frames]


def test_retarget_interrupted(tmp_path, hand_demo):
    from stages.retarget.cli import main as retarget

    out = tmp_path / "reference.npz"
    assert_interrupt_safe(retarget, _retarget_args(hand_demo, out, 6), _retarget_args(hand_demo, out, 8) + ["--force"],
                          tmp_path, before=2, after=3)


def test_retarget_plot_interrupted(tmp_path, hand_demo):
    """regrind-retarget plot: the trajectories and the interaction mesh of a frame, interrupted at
    calls spread over it and before every rename, are both of the previous reference or both of
    the new one."""
    from stages.common.artifacts import read_npz, write_npz
    from stages.retarget.cli import main as retarget

    refs = [tmp_path / "refs" / f"{n}.npz" for n in ("old", "new")]
    r = CliRunner().invoke(retarget, [str(a) for a in _retarget_args(hand_demo, refs[0], 5)])
    assert r.exit_code == 0, r.output
    art = read_npz(refs[0], "reference")  # the new reference: its joints and robot keypoints moved
    write_npz(refs[1], "reference", dict(art.data, joint_pos=art.data["joint_pos"] + 0.01,
                                         robot_keypoints=art.data["robot_keypoints"] + 0.002), art.provenance, art.meta)
    out = tmp_path / "plots"
    old, new, _ = assert_interrupt_safe(retarget, ["plot", refs[0], "--out", out],
                                        ["plot", refs[1], "--out", out, "--force"], out, before=0, after=2)
    assert set(old) == {"trajectories.png", "mesh_frame00000.png"} and all(old[f] != new[f] for f in old)


def test_retarget_compare_interrupted(tmp_path, hand_demo):
    """regrind-retarget compare: its plot, interrupted at calls spread over it and before its
    rename, is the previous one or the new one, whole."""
    from stages.common.artifacts import read_npz, write_npz
    from stages.retarget.cli import main as retarget

    refs = [tmp_path / "refs" / f"{n}.npz" for n in ("old", "new")]
    r = CliRunner().invoke(retarget, [str(a) for a in _retarget_args(hand_demo, refs[0], 5)])
    assert r.exit_code == 0, r.output
    art = read_npz(refs[0], "reference")
    write_npz(refs[1], "reference", dict(art.data, joint_pos=art.data["joint_pos"] + 0.01,
                                         robot_keypoints=art.data["robot_keypoints"] + 0.002), art.provenance, art.meta)
    out = tmp_path / "cmp"
    old, new, _ = assert_interrupt_safe(retarget, ["compare", refs[0], "--out", out],
                                        ["compare", refs[0], refs[1], "--out", out, "--force"], out, before=0, after=2)
    assert set(old) == {"compare.png"} and old["compare.png"] != new["compare.png"]


def test_retarget_killed(tmp_path, hand_demo):
    """A real SIGINT (Ctrl-C) or SIGKILL of regrind-retarget just before its finished reference
    is renamed into place: the previous reference.npz stays whole; the Ctrl-C leaves nothing
    else, the kill its temporary file, which the re-run (completing) removes."""
    from stages.common.artifacts import read_npz
    from stages.retarget.cli import main as retarget

    out = tmp_path / "reference.npz"
    r = CliRunner().invoke(retarget, [str(a) for a in _retarget_args(hand_demo, out, 6)])
    assert r.exit_code == 0, r.output
    old = out.read_bytes()
    cmd = [Path(sys.executable).parent / "regrind-retarget"] + _retarget_args(hand_demo, out, 8) + ["--force"]
    p = run_killed(cmd, "SIGINT", "reference.npz", timeout=120)
    assert p.returncode == 1 and "Aborted!" in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert out.read_bytes() == old and hidden(tmp_path) == []
    p = run_killed(cmd, "SIGKILL", "reference.npz", timeout=120)
    assert p.returncode == -9, p.stderr
    left = hidden(tmp_path)
    assert out.read_bytes() == old and len(left) == 1 and left[0].startswith(".reference.npz."), left
    r = CliRunner().invoke(retarget, [str(a) for a in cmd[1:]])
    assert r.exit_code == 0, r.output
    assert hidden(tmp_path) == [] and len(read_npz(out, "reference").data["t"]) == 8


def _metrics_rows(seed):
    """metrics.jsonl rows of a toy training run: two evaluations and training episodes between them."""
    import json

    ev = {"eval/episode_reward": float(seed), "eval/keypoint_error_m": 0.02, "eval/success_rate": 0.0,
          "eval/avg_episode_length": 15.0}
    rows = [dict(ev, env_steps=0, walltime_s=1.0), {"env_steps": 32, "walltime_s": 2.0, "train/success_rate": 0.0,
                                                    "train/support": 1.0},
            dict(ev, env_steps=64, walltime_s=3.0, **{"eval/keypoint_error_m": 0.01 * (1 + seed)})]
    return "".join(json.dumps(r, sort_keys=True) + "\n" for r in rows)


@click.command()
@click.argument("bundle", type=click.Path(path_type=Path))
@click.argument("out", type=click.Path(path_type=Path))
def _train_final_writes(bundle, out):
    """regrind-train's final writes, as a command (`interrupt_helpers.train_final_writes`)."""
    train_final_writes(bundle, out)


@pytest.fixture(scope="module")
def toy_bundles(tmp_path_factory):
    """Two toy policy bundles: the previous run's and the final one of the run being written."""
    from deploy_helpers import write_toy_policy

    d = tmp_path_factory.mktemp("bundles")
    return write_toy_policy(d / "previous.npz", seed=0), write_toy_policy(d / "final.npz", seed=1)


def _before_final_writes(out, bundles):
    """A policy folder as regrind-train has it just before its final writes: the previous outputs
    (policy.npz, metrics.jsonl, training.png) and this run's rows in metrics.jsonl.partial."""
    out.mkdir()
    (out / "metrics.jsonl.partial").write_text(_metrics_rows(0))
    train_final_writes(bundles[0], out)
    assert sorted(p.name for p in out.iterdir()) == ["metrics.jsonl", "policy.npz", "training.png"]
    (out / "metrics.jsonl.partial").write_text(_metrics_rows(1))
    return out


def test_train_final_writes_interrupted(tmp_path, toy_bundles):
    """regrind-train's final policy.npz, metrics.jsonl and training.png (`write_outputs`, which
    train_policy ends with; here on a toy bundle's params, so nothing is compiled) interrupted at
    calls spread over it and before every rename: the three all previous with the run's
    metrics.jsonl.partial beside them (the rows a chain's next link continues from), or all new
    without it, and nothing else."""
    out = _before_final_writes(tmp_path / "policy", toy_bundles)
    old_files, old = _files(out), _digests(out)
    r = CliRunner().invoke(_train_final_writes, [str(toy_bundles[1]), str(out)])
    assert r.exit_code == 0, r.output
    new = _digests(out)
    assert set(new) == set(old) - {"metrics.jsonl.partial"} and all(new[f] != old[f] for f in new)
    points = interrupt_everywhere(_train_final_writes, [toy_bundles[1], out], out, old_files, old, new, before=1,
                                  after=6)
    assert len(points) >= 10


def test_train_final_writes_killed(tmp_path, toy_bundles):
    """A real SIGKILL of the final writes just before policy.npz is renamed (the last rename):
    metrics.jsonl and training.png are new, policy.npz still the previous one beside the journal;
    the next read of the policy (the next link, regrind-evaluate, regrind-deploy) finishes the
    renames and removes metrics.jsonl.partial. A real Ctrl-C there: the run finishes them first."""
    from stages.common.policy import read_policy

    clean = _before_final_writes(tmp_path / "clean", toy_bundles)
    train_final_writes(toy_bundles[1], clean)
    new = _digests(clean)
    out = _before_final_writes(tmp_path / "killed", toy_bundles)
    old = _digests(out)
    cmd = [sys.executable, "-c", TRAIN_FINAL_WRITES, toy_bundles[1], out]
    p = run_killed(cmd, "SIGKILL", "policy.npz", timeout=60)
    assert p.returncode == -9, p.stderr
    now = _digests(out)
    assert [now[f] == old[f] for f in ("policy.npz", "metrics.jsonl", "training.png")] == [True, False, False]
    assert "metrics.jsonl.partial" in now and sorted(n.rsplit(".", 1)[1] for n in hidden(out)) == ["commit", "tmp"]
    assert read_policy(out / "policy.npz").meta["network"]
    assert _digests(out) == new and hidden(out) == []

    out = _before_final_writes(tmp_path / "interrupted", toy_bundles)
    p = run_killed(cmd[:-1] + [out], "SIGINT", "policy.npz", timeout=60)
    assert p.returncode == -2 and "KeyboardInterrupt" in p.stderr, p.stderr
    assert _digests(out) == new and hidden(out) == []


@click.command()
@click.argument("bundle", type=click.Path(path_type=Path))
@click.argument("out", type=click.Path(path_type=Path))
def _train_first_checkpoint(bundle, out):
    """regrind-train's first checkpoint of a fresh run, as a command (`interrupt_helpers.train_first_checkpoint`)."""
    train_first_checkpoint(bundle, out)


def _previous_run(out, bundles):
    """A policy folder a complete run left: policy.npz, metrics.jsonl, training.png."""
    _before_final_writes(out, bundles)
    train_final_writes(bundles[0], out)
    assert sorted(p.name for p in out.iterdir()) == ["metrics.jsonl", "policy.npz", "training.png"]
    return out


def test_train_first_checkpoint_interrupted(tmp_path, toy_bundles):
    """`regrind-train --force` over a previous run: its first checkpoint (`write_checkpoint`, at
    the evaluation before training) puts the new policy.npz, its train_state.npz and the run's
    metrics.jsonl.partial in place and removes the previous metrics.jsonl and training.png,
    together. Interrupted at calls
    spread over it and before every rename: the folder is all of the previous run, or the new
    checkpoint with its rows; never the new checkpoint beside the previous run's metrics and plot."""
    out = _previous_run(tmp_path / "policy", toy_bundles)
    old_files, old = _files(out), _digests(out)
    r = CliRunner().invoke(_train_first_checkpoint, [str(toy_bundles[1]), str(out)])
    assert r.exit_code == 0, r.output
    new = _digests(out)
    assert set(new) == {"policy.npz", "train_state.npz", "metrics.jsonl.partial"}
    assert new["policy.npz"] != old["policy.npz"]
    assert (out / "metrics.jsonl.partial").read_text() == FIRST_ROW
    points = interrupt_everywhere(_train_first_checkpoint, [toy_bundles[1], out], out, old_files, old, new, before=1,
                                  after=6)
    assert len(points) >= 8


def test_train_first_checkpoint_killed(tmp_path, toy_bundles):
    """A real SIGKILL of that first checkpoint just before policy.npz is renamed (the last rename):
    the journal decides the new set, and the next read of the policy (a `--continue` link,
    regrind-evaluate) finishes it: the new checkpoint, its training state and its rows, the
    previous metrics.jsonl and training.png gone. Killed just before train_state.npz is renamed
    (after the rows'): the previous policy has no training state beside it until the set is finished."""
    from stages.common.policy import read_policy

    clean = _previous_run(tmp_path / "clean", toy_bundles)
    train_first_checkpoint(toy_bundles[1], clean)
    new = _digests(clean)
    out = _previous_run(tmp_path / "killed", toy_bundles)
    old = _digests(out)
    p = run_killed([sys.executable, "-c", TRAIN_FIRST_CHECKPOINT, toy_bundles[1], out], "SIGKILL", "policy.npz",
                   timeout=60)
    assert p.returncode == -9, p.stderr
    now = _digests(out)  # (the removals follow the renames)
    assert [now[f] == old[f] for f in ("policy.npz", "metrics.jsonl", "training.png")] == [True, True, True]
    assert now["metrics.jsonl.partial"] == new["metrics.jsonl.partial"] and now["train_state.npz"] == new["train_state.npz"]
    assert sorted(n.rsplit(".", 1)[1] for n in hidden(out)) == ["commit", "tmp"]
    assert read_policy(out / "policy.npz").meta["complete"] is False
    assert _digests(out) == new and hidden(out) == []

    out = _previous_run(tmp_path / "killed_first", toy_bundles)
    p = run_killed([sys.executable, "-c", TRAIN_FIRST_CHECKPOINT, toy_bundles[1], out], "SIGKILL", "train_state.npz",
                   timeout=60)
    assert p.returncode == -9, p.stderr
    # (the journal decided the new set; only metrics.jsonl.partial, renamed first, is in place)
    now = {f: d for f, d in _digests(out).items() if not f.startswith(".")}
    assert now == dict(old, **{"metrics.jsonl.partial": new["metrics.jsonl.partial"]})
    assert read_policy(out / "policy.npz").meta["complete"] is False
    assert _digests(out) == new and hidden(out) == []


def test_train_force_run_stopped_after_its_first_checkpoint(tmp_path, inputs, toy_bundles, monkeypatch):
    """train_policy with --force over a previous run, a Ctrl-C after its first checkpoint (the
    PPO loop and the MJX env replaced by stand-ins that call the real progress and checkpoint
    callbacks, so nothing is compiled): the folder holds the new checkpoint, its training state
    and its row, not the previous metrics.jsonl and training.png; a `--continue` link then
    completes the run from them (exactly: it gets the state file's callback). A run that writes
    no checkpoint (nothing to train) writes its outputs all the same, and no training state."""
    import json
    from types import SimpleNamespace

    from interrupt_helpers import toy_train_state

    import stages.env.factory
    import stages.train.ppo as ppo
    from stages.common.policy import flatten_params, read_policy
    from stages.env.config import default_config
    from stages.train.config import load_ppo_config
    from stages.train.train import train_policy

    obs = {"state": (3 + 6 + 1 + 3 * 22 + 1,), "privileged_state": (90,)}
    monkeypatch.setattr(stages.env.factory, "make_env", lambda *a, **k: SimpleNamespace(
        observation_size=obs, action_size=22, episode_steps=15))
    ev = {"eval/episode_reward": 1.0, "eval/avg_episode_length": 15.0}

    first = {}

    def stopped(env, eval_env, **kw):  # the evaluation and checkpoint before training, then a Ctrl-C
        first["params"] = kw["restore_params"]
        kw["progress_fn"](0, ev)
        kw["checkpoint_fn"](0, kw["restore_params"], *toy_train_state(flatten_params(kw["restore_params"]), 0))
        raise KeyboardInterrupt

    def finishing(env, eval_env, **kw):  # the last evaluation and checkpoint
        assert kw["resume"] is not None and kw["restore_params"] is None  # the state file's continuation
        params, steps = first["params"], kw["env_steps"] + kw["num_timesteps"]
        kw["progress_fn"](steps, ev)
        kw["checkpoint_fn"](steps, params, *toy_train_state(flatten_params(params), steps))
        return params, ev

    (tmp_path / "ppo.yaml").write_text("num_timesteps: 64\nnum_envs: 4\nbatch_size: 4\nnum_minibatches: 2\n"
                                       "num_evals: 2\nnum_eval_envs: 4\npolicy_hidden_layer_sizes: [16, 16]\n"
                                       "value_hidden_layer_sizes: [16, 16]\nzero_init_actor_mean: true\n")
    ppo_cfg = load_ppo_config("scissors", "leap", tmp_path / "ppo.yaml")
    out = _previous_run(tmp_path / "policy", toy_bundles)

    def train(**kw):
        return train_policy("scissors", "leap", inputs / "reference.npz", out, default_config("scissors", "leap"),
                            ppo_cfg, scene_xml=inputs / "scene.xml", log=lambda _: None, **kw)

    monkeypatch.setattr(ppo, "train", stopped)
    with pytest.raises(KeyboardInterrupt):
        train(force=True)
    assert sorted(p.name for p in out.iterdir()) == ["metrics.jsonl.partial", "policy.npz", "train_state.npz"]
    b = read_policy(out / "policy.npz")
    assert b.meta["complete"] is False and b.provenance["stage"] == "train" and b.meta["env_steps"] == 0
    assert [json.loads(r)["env_steps"] for r in (out / "metrics.jsonl.partial").read_text().splitlines()] == [0]

    monkeypatch.setattr(ppo, "train", finishing)
    train(chain=True)
    assert sorted(p.name for p in out.iterdir()) == ["metrics.jsonl", "policy.npz", "train_state.npz", "training.png"]
    assert read_policy(out / "policy.npz").meta["complete"] is True
    assert [json.loads(r)["env_steps"] for r in (out / "metrics.jsonl").read_text().splitlines()] == [0, 64]

    # a run with nothing to train (PPO returns before any callback, e.g. --num-timesteps 0)
    monkeypatch.setattr(ppo, "train", lambda env, eval_env, **kw: (kw["restore_params"], {}))
    train(force=True)
    assert sorted(p.name for p in out.iterdir()) == ["metrics.jsonl", "policy.npz", "training.png"]
    assert (out / "metrics.jsonl").read_text() == ""


def _evaluate_args(inputs, out, seed):
    """regrind-evaluate --rollouts of the test reference, the rollouts in a folder of their own."""
    return [inputs / "reference.npz", "--zero-residual", "--num-episodes", 2, "--out", out / "evaluation.json",
            "--rollouts", out / "rollouts" / "rollouts.npz", "--seed", seed]


def test_evaluate_interrupted(tmp_path, inputs, monkeypatch):
    """regrind-evaluate --rollouts (its episodes from `fake_rollout`, which compiles nothing; the
    command is otherwise the real one) interrupted at calls spread over it and before every
    rename: the report, its plot and the rollouts (in another folder, with a journal there) are
    all previous or all new."""
    import stages.evaluate.evaluate as ev
    from stages.evaluate.cli import main as evaluate

    monkeypatch.setattr(ev, "rollout", fake_rollout)
    old, _, points = assert_interrupt_safe(evaluate, _evaluate_args(inputs, tmp_path, 0),
                                           _evaluate_args(inputs, tmp_path, 1) + ["--force"], tmp_path, before=2,
                                           after=4)
    assert set(old) == {"evaluation.json", "evaluation.png", "rollouts", "rollouts/rollouts.npz"} and len(points) >= 8


def test_evaluate_killed(tmp_path, inputs, monkeypatch):
    """A real SIGKILL of regrind-evaluate --rollouts just before its report is renamed (the last
    rename): the plot and the rollouts are new, the report still the previous one; the next read of
    the rollouts (regrind-render's) finishes the renames. A real Ctrl-C there: the command finishes
    them, then ends ('Aborted!')."""
    from stages.common.artifacts import read_artifact, read_json

    def seeds():
        return [read_json(tmp_path / "evaluation.json").provenance["seed"],
                read_artifact(tmp_path / "rollouts" / "rollouts.npz").provenance["seed"]]

    def evaluate(seed, *signal):
        return run_killed([sys.executable, "-c", EVALUATE, *_evaluate_args(inputs, tmp_path, seed), "--force"],
                          *signal, timeout=120)

    import stages.evaluate.evaluate as ev
    from stages.evaluate.cli import main

    monkeypatch.setattr(ev, "rollout", fake_rollout)
    r = CliRunner().invoke(main, [str(a) for a in _evaluate_args(inputs, tmp_path, 0)])
    assert r.exit_code == 0, r.output
    old = _digests(tmp_path)
    p = evaluate(1, "SIGKILL", "evaluation.json")
    assert p.returncode == -9, p.stderr
    now = _digests(tmp_path)
    assert [f for f in old if now.get(f) != old[f]] == ["evaluation.png", "rollouts/rollouts.npz"]
    assert any(n.endswith(".commit") for n in hidden(tmp_path)) and hidden(tmp_path / "rollouts")
    assert read_artifact(tmp_path / "rollouts" / "rollouts.npz").provenance["seed"] == 1
    assert hidden(tmp_path) == hidden(tmp_path / "rollouts") == [] and seeds() == [1, 1]
    p = evaluate(2, "SIGINT", "evaluation.json")
    assert p.returncode == 1 and "Aborted!" in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert hidden(tmp_path) == hidden(tmp_path / "rollouts") == [] and seeds() == [2, 2]


def test_render_interrupted(tmp_path, inputs):
    """regrind-render's video (MP4 through ffmpeg) and contact sheet, interrupted at calls spread
    over it and before every rename: both previous or both new, no temporary file."""
    from stages.common.gl import RenderError, choose_backend, gl_context

    try:
        choose_backend()
        gl_context(16, 16)
    except RenderError as e:
        pytest.skip(f"no headless OpenGL on this machine: {e}")
    from stages.render.cli import main as render

    args = [inputs / "reference.npz", "--out", tmp_path / "reference.mp4", "--width", 48, "--height", 36,
            "--sheet-frames", 2, "--no-markers"]
    old, _, _ = assert_interrupt_safe(render, args, args + ["--azimuth", 60, "--force"], tmp_path, before=2, after=4)
    assert set(old) == {"reference.mp4", "reference.png"}


_FITS = {}


def _fit_once(logs, m, **kw):
    """`stages.sysid.fit.fit`, computed once per log and settings (the interrupted runs repeat it)."""
    from stages.sysid.fit import fit

    key = (tuple(str(log.path) for log in logs), tuple(sorted(kw.items())))
    if key not in _FITS:
        _FITS[key] = fit(logs, m, **kw)
    return _FITS[key]


@pytest.fixture(scope="module")
def sysid_runs(tmp_path_factory, inputs):
    """Two 1 s deploy replays of the test reference under different hidden gains, and a fit of each."""
    from stages.deploy.cli import main as deploy
    from stages.sysid.cli import main as sysid

    d = tmp_path_factory.mktemp("sysid")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("stages.sysid.sysid.fit", _fit_once)
        for name, kp in (("a", 0.8), ("b", 0.9)):
            r = CliRunner().invoke(deploy, ["replay", str(inputs / "reference.npz"), "--out", str(d / f"{name}.mcap"),
                                            "--no-realtime", "--duration", "1", "--delay", "1", "--kp-scale", str(kp)])
            assert r.exit_code == 0, r.output
            args = _sysid_fit_args(inputs, d / f"{name}.mcap", d / f"{name}.json") + ["--no-plot"]
            r = CliRunner().invoke(sysid, [str(a) for a in args])
            assert r.exit_code == 0, r.output
    return d


def _sysid_fit_args(inputs, log, out):
    return ["fit", log, "--scene", inputs / "scene.xml", "--out", out, "--max-delay", 1, "--max-nfev", 5]


def _small_plot(data, m, res, names, path):
    """A stand-in for `stages.sysid.sysid.plot_fit` (whose 16 panels take most of a fit command's
    calls), written the same way: a PNG of the fit's delay and first gain, through atomic_path."""
    from PIL import Image

    from stages.common.artifacts import atomic_path

    with atomic_path(path, force=True) as tmp:
        Image.new("L", (2, 2), int(100 * res.dynamics.kp_scale[0]) + res.dynamics.delay).save(tmp, format="PNG")


def test_sysid_fit_interrupted(tmp_path, inputs, sysid_runs, monkeypatch):
    """regrind-sysid fit (the fit computed once per log, a small plot in place of its 16 panels):
    the fit and its plot, interrupted at calls spread over the command and before every rename,
    are both previous or both new."""
    from stages.sysid.cli import main as sysid

    monkeypatch.setattr("stages.sysid.sysid.fit", _fit_once)
    monkeypatch.setattr("stages.sysid.sysid.plot_fit", _small_plot)
    out = tmp_path / "sysid.json"
    old, _, _ = assert_interrupt_safe(sysid, _sysid_fit_args(inputs, sysid_runs / "a.mcap", out),
                                      _sysid_fit_args(inputs, sysid_runs / "b.mcap", out) + ["--force"], tmp_path,
                                      before=2, after=3)
    assert set(old) == {"sysid.json", "sysid.png"}


def test_sysid_apply_interrupted(tmp_path, inputs, sysid_runs):
    """regrind-sysid apply: the identified scene and its env overrides, interrupted at calls spread
    over the command and before every rename, are both previous or both new."""
    from stages.sysid.cli import main as sysid

    def args(fit):
        return ["apply", sysid_runs / fit, "--scene", inputs / "scene.xml", "--out", tmp_path / "scene_sysid.xml",
                "--overrides", tmp_path / "env.yaml"]

    old, new, _ = assert_interrupt_safe(sysid, args("a.json"), args("b.json") + ["--force"], tmp_path, before=2,
                                        after=4)
    assert set(old) == {"scene_sysid.xml", "env.yaml"} and old["scene_sysid.xml"] != new["scene_sysid.xml"]


def test_deploy_log_interrupted_or_killed_while_written(tmp_path, inputs, toy_bundles):
    """regrind-deploy's log given a real Ctrl-C (after the run, as it is written) or killed just
    before it is renamed into place: the previous log stays whole and the run's stream
    LOG.mcap.partial stays beside it (the run happened: `recover` makes its log); the kill's
    temporary file is removed by the next command that writes that log. (A Ctrl-C during the run
    stops it after the tick and writes the log: tests/test_deploy.py.)"""
    from stages.common.artifacts import read_mcap
    from stages.deploy.cli import main as deploy

    out = tmp_path / "log.mcap"
    args = ["run", toy_bundles[0], "--reference", inputs / "reference.npz", "--out", out, "--no-realtime"]
    r = CliRunner().invoke(deploy, [str(a) for a in args])
    assert r.exit_code == 0, r.output
    old = out.read_bytes()
    cmd = [sys.executable, "-m", "stages.deploy.cli"] + args + ["--force", "--delay", "1"]
    p = run_killed(cmd, "SIGINT", "log.mcap", timeout=120)
    assert p.returncode == 1 and "Aborted!" in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert out.read_bytes() == old and hidden(tmp_path) == [] and sorted(q.name for q in tmp_path.iterdir()) == [
        "log.mcap", "log.mcap.partial"]
    p = run_killed(cmd, "SIGKILL", "log.mcap", timeout=120)
    assert p.returncode == -9, p.stderr
    assert out.read_bytes() == old and len(hidden(tmp_path)) == 1 and hidden(tmp_path)[0].startswith(".log.mcap.")
    r = CliRunner().invoke(deploy, ["recover", str(tmp_path / "log.mcap.partial"), "--out", str(out), "--force"])
    assert r.exit_code == 0, r.output
    log = read_mcap(out, "deploy_log")
    assert log.meta["stop_reason"] == "killed" and log.meta["backend_config"]["gaps"]["delay"] == 1
    assert hidden(tmp_path) == []


def _make_all(run, sig=None, name=None, seed=0, frames=8):
    """`make all` into the folder ``run`` with tiny stage options (optionally signalled, see
    `run_killed`), in a clean make environment (no MAKEFLAGS of a `make test` around it)."""
    args = ["make", "all", f"RUN={run}", f"SEED={seed}", "SYNTH_OPTS=--duration 2 --cameras 2 --no-preview --quiet",
            f"RETARGET_OPTS=--method ik --frames {frames}", "AUGMENT_OPTS=--num 2",
            # (no feedforward: an IK reference of 8 frames has no contacts to search it on, and
            # the search is minutes; its own writes are tests/test_feedforward.py's)
            "FF_TRAIN="]
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MAKELEVEL", "MFLAGS", "MAKEOVERRIDES")}
    return run_killed(args, sig, name, timeout=300, env=env)


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("make") is None or not (REPO / ".venv" / ".regrind-setup").exists(),
                    reason="needs make and the environment of `make setup`")
def test_make_all_interrupted(tmp_path):
    """`make all` given a Ctrl-C (SIGINT to make and the stage it runs, as a terminal sends it) or
    killed (SIGKILL to both) while a stage puts its outputs in place: every output is whole, the
    files of one stage belong together, make deletes none of them, and the next `make all`
    completes the chain."""
    from stages.common.artifacts import input_changed, read_npz

    run = tmp_path / "run"
    p = _make_all(run)
    assert p.returncode == 0, p.stdout + p.stderr
    old = _digests(run)
    assert {"capture/capture.json", "demo3d_report.json", "reference.npz", "augment.npz", "augment.png"} <= set(old)

    # Ctrl-C just after synth swapped its new capture folder in: make (.PRECIOUS) keeps capture.json
    os.utime(run / "capture" / "capture.json", (0, 0))  # out of date
    p = _make_all(run, "SIGINT", "capture after", seed=1)
    assert p.returncode == -2 and "Deleting" not in p.stderr and "Traceback" not in p.stderr, p.stderr
    now = _digests(run)
    capture = [f for f in old if f.startswith("capture/") and old[f] is not None]
    changed = {f for f in capture if now[f] != old[f]}  # (the seed does not change the calibration)
    assert changed == set(capture) - {"capture/calibration.json"}, changed
    assert hidden(run) == [] and hidden(run / "capture") == []
    assert {f: now[f] for f in now if f not in capture} == {f: old[f] for f in old if f not in capture}

    # Ctrl-C as retarget is about to put its reference in place: the previous reference and
    # augment stay, the new demo, its report and plot (triangulate) are in place together
    p = _make_all(run, "SIGINT", "reference.npz", seed=1, frames=9)
    assert p.returncode == -2 and "Aborted!" in p.stderr and "Traceback" not in p.stderr, p.stderr
    now = _digests(run)
    assert all(now[f] != old[f] for f in ("demo.mcap", "demo3d.mcap", "demo3d_report.json", "demo3d_report.png"))
    assert all(now[f] == old[f] for f in ("scene.xml", "reference.npz", "augment.npz", "augment.png"))
    assert hidden(run) == []

    # killed between augment's two renames (augment.png new, augment.npz still the previous one):
    # the journal beside them decided the new pair, and the next make all completes it
    p = _make_all(run, "SIGKILL", "augment.npz", seed=1, frames=9)
    assert p.returncode == -9, p.stderr
    now = _digests(run)
    assert now["reference.npz"] != old["reference.npz"] and now["augment.npz"] == old["augment.npz"]
    assert now["augment.png"] != old["augment.png"] and any(n.endswith(".commit") for n in hidden(run))
    p = _make_all(run, seed=1, frames=9)
    assert p.returncode == 0 and "regrind-augment" in p.stdout and "regrind-retarget" not in p.stdout, p.stdout
    assert hidden(run) == [] and _digests(run)["augment.png"] == now["augment.png"]
    aug = read_npz(run / "augment.npz", "augment")
    assert not input_changed(aug.provenance["inputs"][0], run / "reference.npz")
