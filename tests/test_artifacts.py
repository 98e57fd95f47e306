"""The artifact library: round trips, atomic writes, determinism and clear refusals."""

import json
import os
import re
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from interrupt_helpers import swallowed_interrupts

from stages.common.artifacts import provenance, read_artifact, read_mcap, write_json, write_mcap
from stages.common.demo import Demo, read_demo, resample, write_demo
from stages.common.errors import InputError, OutputExistsError, SchemaError
from stages.common.geometry import axis_angle_to_quat, quat_angle


def _demo(T=31, rate=30.0):
    t = np.arange(T) / rate
    rng = np.random.default_rng(0)
    kp = 0.3 + 0.05 * rng.standard_normal((T, 21, 3))
    kp[3, 5] = np.nan
    aa = np.stack([np.zeros(T), np.zeros(T), np.linspace(0, 1.0, T)], -1)
    return Demo(t=t, object_pos=np.c_[np.linspace(0, 0.1, T), np.zeros(T), np.full(T, 0.02)],
                object_quat=axis_angle_to_quat(aa), object_joint=np.linspace(0, 0.5, T), rate_hz=rate,
                source="synth", hand_keypoints=kp, task="scissors")


def test_demo_round_trip_keeps_values_and_nan(tmp_path):
    d = _demo()
    p = write_demo(tmp_path / "d.mcap", d, provenance("test", {"a": 1}, seed=3))
    back = read_demo(p)
    np.testing.assert_allclose(back.hand_keypoints, d.hand_keypoints, equal_nan=True)
    np.testing.assert_allclose(back.object_quat, d.object_quat)
    assert back.task == "scissors" and back.rate_hz == 30.0
    art = read_artifact(p)
    assert art.kind == "demo" and art.provenance["config"] == {"a": 1} and art.provenance["seed"] == 3


def test_same_input_same_bytes(tmp_path):
    d = _demo()
    a = write_demo(tmp_path / "a.mcap", d, provenance("test"))
    b = write_demo(tmp_path / "b.mcap", d, provenance("test"))
    assert a.read_bytes() == b.read_bytes()


def test_existing_output_kept_without_force(tmp_path):
    p = tmp_path / "d.mcap"
    write_demo(p, _demo(), provenance("test"))
    before = p.read_bytes()
    with pytest.raises(OutputExistsError):
        write_demo(p, _demo(5), provenance("test"))
    assert p.read_bytes() == before
    write_demo(p, _demo(5), provenance("test"), force=True)
    assert read_demo(p).num_frames == 5


def test_truncated_mcap_is_refused(tmp_path):
    p = write_demo(tmp_path / "d.mcap", _demo(), provenance("test"))
    data = p.read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="truncated"):
        read_demo(tmp_path / "cut.mcap")


def test_unknown_major_version_and_wrong_kind(tmp_path):
    p = write_json(tmp_path / "c.json", "capture", {"calibration": "c.json", "detections": {}, "mocap": "m.csv",
                                                    "camera_rate_hz": 30}, provenance("test"), {"task": "scissors"})
    doc = json.loads(p.read_text())
    doc["schema"]["version"] = "9.0.0"
    p.write_text(json.dumps(doc))
    with pytest.raises(SchemaError, match="unknown major version"):
        read_artifact(p)
    d = write_demo(tmp_path / "d.mcap", _demo(), provenance("test"))
    with pytest.raises(SchemaError, match="expected a 'capture' artifact"):
        read_mcap(d, "capture")


def test_wrong_shape_non_monotonic_and_millimetres_are_refused(tmp_path):
    d = _demo()
    with pytest.raises(SchemaError, match=r"keypoints.*shape"):
        write_mcap(tmp_path / "x.mcap", "demo", {"/object/pose": d.channels()["/object/pose"],
                                                 "/hand/keypoints": {"t": d.t, "keypoints": d.hand_keypoints[:, :20]}},
                   provenance("test"), d.meta())
    t = d.t.copy()
    t[4] = t[2]
    with pytest.raises(SchemaError, match="not strictly increasing"):
        write_mcap(tmp_path / "x.mcap", "demo", {"/object/pose": {"t": t, "position": d.object_pos,
                                                                  "quaternion": d.object_quat}}, provenance("test"), d.meta())
    with pytest.raises(SchemaError, match="millimetres"):
        write_mcap(tmp_path / "x.mcap", "demo", {"/object/pose": {"t": d.t, "position": d.object_pos * 1000 + 100,
                                                                  "quaternion": d.object_quat}}, provenance("test"), d.meta())
    assert not (tmp_path / "x.mcap").exists()


def test_resample_slerp_matches_analytic_rotation():
    d = _demo(T=31)
    r = resample(d, 120.0)
    assert r.num_frames == 121
    # the demo spins about z at a constant rate: 1 rad over 1 s
    ref = axis_angle_to_quat(np.stack([np.zeros(121), np.zeros(121), r.t], -1))
    assert np.max(quat_angle(r.object_quat, ref)) < 1e-9
    np.testing.assert_allclose(r.object_joint, 0.5 * r.t, atol=1e-12)


def test_npz_header_is_plain_json(tmp_path):
    # a user can open the artifact with nothing but numpy and zipfile
    import schemas
    from stages.common.artifacts import HEADER_KEY

    assert "demo" in schemas.available()
    p = tmp_path / "d.mcap"
    write_demo(p, _demo(), provenance("test"))
    assert not zipfile.is_zipfile(p)
    assert HEADER_KEY == "__header__"


def test_wrong_container_folder_and_output_checks(tmp_path):
    """A reference NPZ given where a demo MCAP is expected names both kinds; a folder is not a file;
    an output folder or a wrong suffix is refused before any work, even with force."""

    from stages.common.artifacts import check_output, read_npz

    d = write_demo(tmp_path / "d.mcap", _demo(), provenance("test"))
    c = write_json(tmp_path / "c.json", "capture", {"calibration": "c.json", "detections": {}, "mocap": "m.csv",
                                                    "camera_rate_hz": 30}, provenance("test"), {"task": "scissors"})
    with pytest.raises(SchemaError, match=r"is a 'demo' artifact \(MCAP\); expected a 'reference' artifact \(NPZ\)"):
        read_npz(d, "reference")
    with pytest.raises(SchemaError, match=r"is a 'capture' artifact \(JSON\); expected a 'demo' artifact \(MCAP\)"):
        read_demo(c)
    (tmp_path / "dir.mcap").mkdir()
    with pytest.raises(InputError, match="is a folder; expected a file"):
        read_demo(tmp_path / "dir.mcap")
    with pytest.raises(InputError, match="is a folder; expected a file path"):
        write_demo(tmp_path / "dir.mcap", _demo(), provenance("test"), force=True)
    with pytest.raises(InputError, match=r"output must end in \.npz"):
        check_output(tmp_path / "r.mcap", True, ".npz")
    check_output(tmp_path / "new" / "r.npz", False, ".npz")
    # new files get the umask's mode, not mkstemp's 0600
    mask = os.umask(0o022)
    try:
        q = write_demo(tmp_path / "sub" / "e.mcap", _demo(), provenance("test"))
    finally:
        os.umask(mask)
    assert (q.stat().st_mode & 0o777) == 0o644


def test_output_that_is_an_input_is_refused_even_with_force(tmp_path):
    from stages.common.artifacts import check_output

    d = write_demo(tmp_path / "d.mcap", _demo(), provenance("test"))
    with pytest.raises(InputError, match="is also an input"):
        check_output(tmp_path / "." / "d.mcap", True, ".mcap", inputs=[d])
    check_output(tmp_path / "e.mcap", True, ".mcap", inputs=[d])


def test_meta_task_is_checked_against_the_registry(monkeypatch):
    """Every schema's meta.task accepts exactly the registered tasks (no list in the schema files):
    an unknown one is one line naming the field and the tasks; a newly registered task passes."""
    import schemas
    from stages.common import pairs
    from stages.common.schema import check_meta

    props = {n: schemas.load(n).get("meta", {}).get("properties", {}).get("task") for n in schemas.available()}
    props = {n: p for n, p in props.items() if p is not None}
    assert not [n for n, p in props.items() if "enum" in p]
    with_task = [n for n, p in props.items() if p.get("format") == "task"]  # a demo's task may be null or any
    assert {"reference", "augment", "policy", "evaluation", "rollouts", "deploy_log", "sysid"} <= set(with_task)
    for name in with_task:
        prop = props[name]
        schema = {"meta": {"type": "object", "properties": {"task": prop}}}
        for t in pairs.tasks():
            check_meta(name, schema, {"task": t})
        with pytest.raises(SchemaError, match=r"field 'meta\.task': unknown task 'hammer'; expected one of "
                           + re.escape(", ".join(pairs.tasks()))):
            check_meta(name, schema, {"task": "hammer"})
        with pytest.raises(SchemaError, match=r"field 'meta\.task'"):
            check_meta(name, schema, {"task": 3})
    monkeypatch.setattr(pairs, "tasks", lambda: ("hammer", "scissors", "screwdriver"))
    check_meta("reference", {"meta": {"type": "object", "properties": {"task": prop}}}, {"task": "hammer"})



# --------------------------------------------------------------------------------------------
# outputs written together (an artifact and its plots), killed or interrupted while put in place


def _seed(path):
    """The provenance seed of a demo, read without finishing the interrupted writes beside it."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        for rec in make_reader(f).iter_metadata():
            if rec.name == "regrind.header":
                return json.loads(rec.metadata["json"])["provenance"]["seed"]


def _state(outs):
    """The seed each file of a set written by `write_set` was written with."""
    return [_seed(outs[0])] + [int(p.read_text().split()[-1]) for p in outs[1:]]


@pytest.fixture
def written_set(tmp_path):
    """A demo and two companion files (one in another folder), written together with seed 0."""
    from interrupt_helpers import write_set

    src = write_demo(tmp_path / "src.mcap", _demo(), provenance("test"))
    outs = [tmp_path / "out" / "demo.mcap", tmp_path / "out" / "demo.dat", tmp_path / "other" / "demo.dat"]
    write_set(src, 0, *outs)
    assert _state(outs) == [0, 0, 0]
    return src, outs


def _kill_set(src, outs, signal_name, name):
    from interrupt_helpers import WRITE_SET, run_killed

    return run_killed([sys.executable, "-c", WRITE_SET, src, 1, *outs], signal_name, name, timeout=60)


def test_a_set_killed_during_its_renames_is_completed_by_the_next_reader_or_writer(written_set):
    """SIGKILL just before the artifact's rename (the last one): its plots are new and it is still
    the previous one, with the journals saying so; the next read of it, or the next output check in
    either folder, finishes the renames before anything else."""
    from interrupt_helpers import hidden, write_set

    from stages.common.artifacts import check_output

    src, outs = written_set
    for finish in (lambda: read_demo(outs[0]), lambda: check_output(outs[2], True)):
        r = _kill_set(src, outs, "SIGKILL", "demo.mcap")
        assert r.returncode == -9, r.stdout + r.stderr
        assert _state(outs) == [0, 1, 1]
        assert [n.endswith(".commit") for n in hidden(outs[2].parent)] == [True]
        finish()
        assert _state(outs) == [1, 1, 1]
        assert hidden(outs[0].parent) == hidden(outs[2].parent) == []
        write_set(src, 0, *outs)


def test_a_set_killed_before_its_commit_keeps_the_previous_files(written_set):
    """SIGKILL just before the commit journal's rename (every new file complete, the other folder's
    journal in place): nothing was decided, so the next check in the other folder removes every
    temporary file of the set; the next one beside the artifact its unfinished journal."""
    from interrupt_helpers import hidden

    from stages.common.artifacts import check_output

    src, outs = written_set
    r = _kill_set(src, outs, "SIGKILL", ".demo.mcap.*.commit")
    assert r.returncode == -9, r.stdout + r.stderr
    assert _state(outs) == [0, 0, 0]
    assert len(hidden(outs[0].parent)) == 3 and len(hidden(outs[2].parent)) == 2  # temporaries and journals
    check_output(outs[2], True)
    assert [n.endswith(".commit.tmp") for n in hidden(outs[0].parent)] == [True] and hidden(outs[2].parent) == []
    read_demo(outs[0])
    assert hidden(outs[0].parent) == [] and _state(outs) == [0, 0, 0]


@pytest.mark.parametrize("name, seed", [(".demo.mcap.*.commit", 0), ("demo.dat", 1)])
def test_a_set_interrupted_while_put_in_place_is_all_previous_or_all_new(written_set, name, seed):
    """SIGINT (a Ctrl-C) just before the commit: all previous; during the renames: they are
    finished first. Either way nothing is left beside the files."""
    from interrupt_helpers import hidden

    src, outs = written_set
    r = _kill_set(src, outs, "SIGINT", name)
    assert r.returncode == -2 and "KeyboardInterrupt" in r.stderr, r.stdout + r.stderr
    assert _state(outs) == [seed] * 3
    assert hidden(outs[0].parent) == hidden(outs[2].parent) == []


def test_writability_probe_has_its_own_name_and_never_stays(tmp_path, monkeypatch):
    """The probe check_writable creates is named by the pid and thread (two runs at once never
    share it) and is removed even by a Ctrl-C right after it was created; one a killed process
    left is removed by the next check there, one of a running process is not touched."""
    import subprocess
    import threading

    from stages.common import artifacts

    opened = []
    real_open, real_close = os.open, os.close
    monkeypatch.setattr(os, "open", lambda p, *a: opened.append(Path(p).name) or real_open(p, *a))
    artifacts.check_writable(tmp_path / "x.npz")
    assert opened == [f".regrind-probe.{os.getpid()}.{threading.get_ident()}.tmp"]
    assert list(tmp_path.iterdir()) == []

    def interrupted(fd):
        real_close(fd)
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "close", interrupted)
    with pytest.raises(KeyboardInterrupt):
        artifacts.check_writable(tmp_path / "x.npz")
    monkeypatch.setattr(os, "close", real_close)
    assert list(tmp_path.iterdir()) == []

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    (tmp_path / f".regrind-probe.{dead}.1.tmp").touch()
    (tmp_path / f".regrind-probe.{os.getppid()}.1.tmp").touch()
    artifacts.check_writable(tmp_path / "x.npz")
    assert [p.name for p in tmp_path.iterdir()] == [f".regrind-probe.{os.getppid()}.1.tmp"]


# --------------------------------------------------------------------------------------------
# a Ctrl-C at every call of a write; a folder written as one (atomic_dir); the flush to the disk


def _tree(folder):
    return {str(p.relative_to(folder)): p.read_text() if p.is_file() else None for p in sorted(folder.rglob("*"))}


def _interrupted_at_every_call(folder, write, reset, old, new):
    """Run ``write()`` with a KeyboardInterrupt (a Ctrl-C) raised at its n-th Python or builtin
    call, for n = 1, 2, ... until a run completes: each run leaves ``folder`` (`_tree`) as ``old``
    or as ``new`` (``reset()`` then puts it back to ``old``). Returns how many runs were
    interrupted and which of the two states they left."""
    n, seen = 0, set()
    while True:
        n += 1
        count = [0]

        def profile(frame, event, arg, n=n, count=count):
            if event in ("call", "c_call"):
                count[0] += 1
                if count[0] == n:
                    sys.setprofile(None)
                    raise KeyboardInterrupt

        with swallowed_interrupts() as swallowed:
            sys.setprofile(profile)
            try:
                try:
                    write()
                finally:
                    sys.setprofile(None)
                interrupted = False
            except KeyboardInterrupt:
                interrupted = True
        now = _tree(folder)
        assert now in (old, new), (n, sorted(now))
        if swallowed:  # that run went on to the end: it wrote the new version
            assert now == new, n
            reset()
            continue
        if not interrupted:
            return n - 1, seen
        seen.add("new" if now == new else "old")
        if now == new:
            reset()


def test_a_folder_interrupted_at_every_call_is_its_previous_or_its_new_version(tmp_path):
    """atomic_dir: a Ctrl-C at any call, from naming the temporary folder to removing the previous
    one, leaves the previous folder or the new one and nothing beside it; the new folder gets the
    mode a new folder gets here."""

    from interrupt_helpers import write_folder

    out = tmp_path / "capture"
    write_folder(out, "old")
    old = _tree(tmp_path)
    new = {k: (None if v is None else "new") for k, v in old.items()}
    runs, seen = _interrupted_at_every_call(tmp_path, lambda: write_folder(out, "new"),
                                            lambda: write_folder(out, "old"), old, new)
    assert runs > 50 and seen == {"old", "new"}
    mask = os.umask(0)
    os.umask(mask)
    assert (out.stat().st_mode & 0o777) == 0o777 & ~mask


def _folder_kill(out, signal_name, name):
    from interrupt_helpers import WRITE_FOLDER, run_killed

    return run_killed([sys.executable, "-c", WRITE_FOLDER, out, "new"], signal_name, name, timeout=60)


def test_a_folder_killed_while_swapped_in_is_put_back_by_the_next_check(tmp_path):
    """SIGKILL between atomic_dir's two renames (the previous folder aside, the new one not yet in
    place): the next check of that output puts the previous folder back and removes the new one;
    killed before them, the next check removes the complete temporary folder."""
    from interrupt_helpers import hidden, write_folder

    from stages.common.artifacts import check_output

    out = tmp_path / "capture"
    write_folder(out, "old")
    r = _folder_kill(out, "SIGKILL", "capture")
    assert r.returncode == -9, r.stdout + r.stderr
    left = hidden(tmp_path)
    assert not out.exists() and len(left) == 2 and left[1].startswith(".capture.old.") and left[0].endswith(".tmp")
    check_output(out, True, folder=True)
    assert hidden(tmp_path) == [] and (out / "sub" / "b.txt").read_text() == "old"
    r = _folder_kill(out, "SIGKILL", ".capture.old.*")
    assert r.returncode == -9 and len(hidden(tmp_path)) == 1 and hidden(tmp_path)[0].endswith(".tmp")
    check_output(out, True, folder=True)
    assert hidden(tmp_path) == [] and (out / "a.txt").read_text() == "old"


def test_a_set_interrupted_at_every_call_is_all_previous_or_all_new(tmp_path):
    """written_together (with a working file to remove once the new set is in place, as train's
    metrics.jsonl.partial): a Ctrl-C at any call leaves both outputs previous with the working file,
    or both new without it, and nothing else."""
    from stages.common.artifacts import atomic_path, written_together

    a, b, work = tmp_path / "a.txt", tmp_path / "sub" / "b.txt", tmp_path / "a.txt.partial"

    def write(text):
        with written_together(remove=[work]):
            for p in (a, b):
                with atomic_path(p, force=True) as tmp:
                    tmp.write_text(text)

    work.write_text("rows")
    write("old")
    assert not work.exists()
    work.write_text("rows")
    old = _tree(tmp_path)
    new = {k: ("new" if k in ("a.txt", "sub/b.txt") else v) for k, v in old.items() if k != "a.txt.partial"}
    runs, seen = _interrupted_at_every_call(tmp_path, lambda: write("new"),
                                            lambda: write("old") or work.write_text("rows"), old, new)
    assert runs > 50 and seen == {"old", "new"}


def test_a_write_is_flushed_to_the_disk_before_its_rename(tmp_path, monkeypatch):
    """atomic_path fsyncs the finished temporary file before renaming it into place, then the folder."""

    from stages.common.artifacts import atomic_path

    events = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(os, "fsync", lambda fd: events.append(("fsync", os.readlink(f"/proc/self/fd/{fd}")))
                        or real_fsync(fd))
    monkeypatch.setattr(os, "replace", lambda s, d: events.append(("replace", str(d))) or real_replace(s, d))
    with atomic_path(tmp_path / "x.json") as tmp:
        tmp.write_text("{}")
        name = str(tmp)
    assert events == [("fsync", name), ("replace", str(tmp_path / "x.json")), ("fsync", str(tmp_path))]


def test_force_replaces_an_xml_file_only_when_its_root_is_mujoco(tmp_path):
    """An MJCF file is one whose root element is <mujoco>, after an optional BOM, XML declaration
    and comments of any length (a scene's provenance comment: WUJI's fills 5 KB); a URDF with a
    <mujoco> extension block, or one that only mentions <mujoco> in a comment, is not replaced."""
    from stages.common.artifacts import check_output

    mjcf = {"plain.xml": b'<mujoco model="x"/>',
            "long_header.xml": b'<?xml version="1.0"?>\n<!-- ' + b"x" * 6000 + b" -->\n<mujoco>\n</mujoco>\n",
            "bom.xml": b'\xef\xbb\xbf<!-- a -->\n<!-- b --><mujoco model="m">\n</mujoco>\n'}
    other = {"urdf.xml": b'<robot name="r"><mujoco><compiler/></mujoco></robot>',
             "comment.xml": b"<!-- <mujoco> -->\n<robot/>", "prefix.xml": b"<mujocox/>"}
    for name, data in {**mjcf, **other}.items():
        (tmp_path / name).write_bytes(data)
    for name in mjcf:
        check_output(tmp_path / name, True, ".xml")
    for name in other:
        with pytest.raises(InputError, match="not a file this stage writes; --force replaces only an MJCF scene file"):
            check_output(tmp_path / name, True, ".xml")


def test_a_killed_writers_temporary_files_go_though_its_pid_names_another_process(tmp_path):
    """A temporary file named by a pid that now names a process started after the file (pids are
    reused: a killed `make all`'s stage's files outlived it once), or a zombie (exited, not reaped),
    is a dead writer's and is removed; one named by a running process that started before it is
    kept."""
    import subprocess
    import time

    from stages.common.artifacts import _alive, remove_stale_temps

    if not Path("/proc/self/stat").exists():
        pytest.skip("no /proc")
    out = tmp_path / "augment.npz"
    mine = tmp_path / f".augment.npz.{os.getpid()}.abc123.tmp"
    mine.write_bytes(b"partial")
    zombie = subprocess.Popen([sys.executable, "-c", "pass"])
    while Path(f"/proc/{zombie.pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z":
        time.sleep(0.01)  # exited, and nobody has waited for it
    dead = tmp_path / f".augment.npz.{zombie.pid}.def456.tmp"
    dead.write_bytes(b"partial")
    remove_stale_temps(out)
    assert mine.exists() and not dead.exists()
    zombie.wait()
    # a pid whose process started after the file was last changed is another process's
    newer = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        assert _alive(newer.pid) and _alive(newer.pid, since=time.time() + 1.0)
        assert not _alive(newer.pid, since=time.time() - 5.0)
    finally:
        newer.kill()
        newer.wait()
