"""Bad input fails with one clear line (file, field, expectation), a non-zero exit, and writes nothing."""

import json
import zipfile

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from ingest_helpers import arctic_sequence, save_arctic_npy, write_capture

from stages.common.artifacts import MCAP_HEADER_RECORD, provenance
from stages.common.demo import Demo, write_demo
from stages.common.geometry import axis_angle_to_quat
from stages.ingest.cli import main as ingest
from stages.inspect.cli import main as inspect


def fails(tmp_path, args, *expect, out_name="out.mcap"):
    """Run regrind-ingest ARGS --out OUT; assert exit 2, one 'error:' line containing ``expect``, no output."""
    out = tmp_path / out_name
    r = CliRunner().invoke(ingest, [str(a) for a in args] + ["--out", str(out)])
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    for e in expect:
        assert e in lines[0], f"{e!r} not in {lines[0]!r}"
    assert not out.exists()
    assert not list(tmp_path.glob(f".{out_name}.*")), "temporary file left behind"
    return lines[0]


# -------------------------------------------------------------------------------- capture folders


@pytest.fixture
def cap(tmp_path):
    write_capture(tmp_path / "cap", frames=8, cameras=3)
    return tmp_path / "cap"


def _edit_jsonl(path, fn):
    recs = [json.loads(line) for line in path.read_text().splitlines()]
    fn(recs)
    path.write_text("".join(json.dumps(r) + "\n" for r in recs))


def test_camera_ids_differ_between_calibration_and_detections(tmp_path):
    write_capture(tmp_path / "cap", frames=8, cameras=3, det_ids=["cam0", "cam1", "camX"])
    line = fails(tmp_path, ["capture", tmp_path / "cap"], "capture.json", "data.detections",
                 "['cam0', 'cam1', 'camX']", "['cam0', 'cam1', 'cam2']")
    assert "must match" in line


def test_nan_timestamp_in_detections(tmp_path, cap):
    _edit_jsonl(cap / "detections" / "cam1.jsonl", lambda r: r[3].update(timestamp=float("nan")))
    fails(tmp_path, ["capture", cap], "cam1.jsonl", "line 4: timestamp", "finite")


def test_non_monotonic_timestamps_in_detections(tmp_path, cap):
    def swap(r):
        r[2]["timestamp"], r[3]["timestamp"] = r[3]["timestamp"], r[2]["timestamp"]
    _edit_jsonl(cap / "detections" / "cam0.jsonl", swap)
    fails(tmp_path, ["capture", cap], "cam0.jsonl", "timestamp", "not strictly increasing")


def test_unsynchronised_cameras(tmp_path, cap):
    _edit_jsonl(cap / "detections" / "cam2.jsonl", lambda r: [x.update(timestamp=x["timestamp"] + 0.02) for x in r])
    fails(tmp_path, ["capture", cap], "cam2.jsonl", "not synchronised")


def test_detection_with_wrong_shape(tmp_path, cap):
    def cut(r):
        k = next(i for i, x in enumerate(r) if x["keypoints"] is not None)
        r[k]["keypoints"] = r[k]["keypoints"][:20]
    _edit_jsonl(cap / "detections" / "cam0.jsonl", cut)
    fails(tmp_path, ["capture", cap], "cam0.jsonl", "keypoints", "shape (20, 3)", "expected (21, 3)")


def test_confidence_outside_unit_interval(tmp_path, cap):
    def bad(r):
        k = next(i for i, x in enumerate(r) if x["keypoints"] is not None)
        r[k]["keypoints"][3][2] = 7.0
    _edit_jsonl(cap / "detections" / "cam0.jsonl", bad)
    fails(tmp_path, ["capture", cap], "cam0.jsonl", "confidence", "[0, 1]")


def _edit_mocap(cap, fn):
    lines = (cap / "mocap.csv").read_text().splitlines()
    fn(lines)
    (cap / "mocap.csv").write_text("\n".join(lines) + "\n")


def test_mocap_millimetres_labelled_as_metres(tmp_path, cap):
    _edit_mocap(cap, lambda ls: ls.__setitem__(0, ls[0].replace("Length Units,Millimeters", "Length Units,Meters")))
    fails(tmp_path, ["capture", cap], "mocap.csv", "scissors Position", "Length Units,Meters", "millimetres")


def test_mocap_non_monotonic_and_nan_time(tmp_path, cap):
    def swap(ls):
        a, b = ls[10].split(","), ls[11].split(",")
        a[1], b[1] = b[1], a[1]
        ls[10], ls[11] = ",".join(a), ",".join(b)
    _edit_mocap(cap, swap)
    fails(tmp_path, ["capture", cap], "mocap.csv", "Time (Seconds)", "not strictly increasing")
    _edit_mocap(cap, swap)
    _edit_mocap(cap, lambda ls: ls.__setitem__(12, ",".join(["5", "nan"] + ls[12].split(",")[2:])))
    fails(tmp_path, ["capture", cap], "mocap.csv", "Time (Seconds)", "NaN")


def test_mocap_euler_export_and_missing_column(tmp_path, cap):
    original = (cap / "mocap.csv").read_text()
    _edit_mocap(cap, lambda ls: ls.__setitem__(0, ls[0].replace("Rotation Type,Quaternion", "Rotation Type,XYZ")))
    fails(tmp_path, ["capture", cap], "mocap.csv", "Rotation Type", "Quaternion")
    (cap / "mocap.csv").write_text(original)
    _edit_mocap(cap, lambda ls: ls.__setitem__(6, ls[6].replace("Time (Seconds),X,Y,Z,W", "Time (Seconds),X,Y,Z,Q")))
    fails(tmp_path, ["capture", cap], "mocap.csv", "scissors Rotation W", "missing")


def test_mocap_does_not_cover_the_camera_frames(tmp_path):
    write_capture(tmp_path / "cap", frames=8, cameras=2, mocap_offset=0.0)
    fails(tmp_path, ["capture", tmp_path / "cap"], "mocap.csv", "mocap_time_offset_s", "camera frames span")


def test_calibration_in_millimetres_and_bad_rotation(tmp_path, cap):
    calib = json.loads((cap / "calibration.json").read_text())
    good = json.dumps(calib)
    calib["cameras"][1]["t"] = [v * 1000 for v in calib["cameras"][1]["t"]]
    (cap / "calibration.json").write_text(json.dumps(calib))
    fails(tmp_path, ["capture", cap], "calibration.json", "cameras[1].t", "millimetres")
    calib = json.loads(good)
    calib["cameras"][0]["R"][0][0] *= 2
    (cap / "calibration.json").write_text(json.dumps(calib))
    fails(tmp_path, ["capture", cap], "calibration.json", "cameras[0].R", "rotation")


def test_unknown_manifest_version_and_missing_files(tmp_path, cap):
    doc = json.loads((cap / "capture.json").read_text())
    doc["schema"]["version"] = "9.0.0"
    (cap / "capture.json").write_text(json.dumps(doc))
    fails(tmp_path, ["capture", cap], "capture.json", "schema.version", "unknown major version")
    doc["schema"]["version"] = "1.0.0"
    del doc["data"]["mocap"]
    (cap / "capture.json").write_text(json.dumps(doc))
    fails(tmp_path, ["capture", cap], "capture.json", "mocap")
    doc["data"]["mocap"] = "mocap.csv"
    (cap / "capture.json").write_text(json.dumps(doc))
    (cap / "detections" / "cam2.jsonl").unlink()
    fails(tmp_path, ["capture", cap], "cam2.jsonl", "does not exist")
    fails(tmp_path, ["capture", tmp_path / "nowhere"], "nowhere", "not a capture folder")


# -------------------------------------------------------------------------------- ARCTIC and HDF5


def test_arctic_translation_already_in_metres(tmp_path):
    seq, _ = arctic_sequence(T=10)
    seq["params"]["obj_trans"] = seq["params"]["obj_trans"] / 1000.0
    src = save_arctic_npy(tmp_path / "seq.npy", seq)
    fails(tmp_path, ["arctic", src], "seq.npy", "params/obj_trans", "expected millimetres", "look like metres")


def test_arctic_wrong_shape_missing_key_and_nan(tmp_path):
    seq, _ = arctic_sequence(T=10)
    bad = dict(seq, world_coord={"joints.right": seq["world_coord"]["joints.right"][:, :20]})
    fails(tmp_path, ["arctic", save_arctic_npy(tmp_path / "a.npy", bad)], "a.npy", "world_coord/joints.right",
          "shape (10, 20, 3)", "expected (T, 21, 3)")
    bad = dict(seq, params={k: v for k, v in seq["params"].items() if k != "obj_rot"})
    fails(tmp_path, ["arctic", save_arctic_npy(tmp_path / "b.npy", bad)], "b.npy", "params/obj_rot", "missing")
    bad = dict(seq, params=dict(seq["params"], obj_arti=seq["params"]["obj_arti"][:7]))
    fails(tmp_path, ["arctic", save_arctic_npy(tmp_path / "c.npy", bad)], "c.npy", "params/obj_arti", "other fields have 10")
    rot = seq["params"]["obj_rot"].copy()
    rot[4, 1] = np.nan
    bad = dict(seq, params=dict(seq["params"], obj_rot=rot))
    fails(tmp_path, ["arctic", save_arctic_npy(tmp_path / "d.npy", bad)], "d.npy", "params/obj_rot", "NaN")
    (tmp_path / "e.npy").write_bytes(b"not numpy")
    fails(tmp_path, ["arctic", tmp_path / "e.npy"], "e.npy", "not a readable")
    fails(tmp_path, ["arctic", tmp_path / "missing.npy"], "missing.npy", "does not exist")


def _h5(path, T=10, **override):
    from stages.common.keypoints import MANO_TO_OPENPOSE  # noqa: F401  (layout documented there)

    s = np.arange(T) / 30.0
    qpos = np.zeros((T, 30))
    qpos[:, 0:3] = 0.1
    qpos[:, 3:7] = axis_angle_to_quat(np.stack([0 * s, 0 * s, s], -1))
    data = {"mano_joint_coord": 0.2 + 0.01 * np.ones((T, 21, 3)), "qpos": qpos}
    data.update(override)
    with h5py.File(path, "w") as f:
        for k, v in data.items():
            if v is not None:
                f.create_dataset(k, data=v)
    return path


def test_hdf5_bad_inputs(tmp_path):
    T = 10
    fails(tmp_path, ["hdf5", _h5(tmp_path / "a.h5", qpos=np.zeros((T, 29)))], "a.h5", "qpos", "expected (T, 30)")
    fails(tmp_path, ["hdf5", _h5(tmp_path / "b.h5", qpos=None)], "b.h5", "/qpos", "missing")
    q = np.zeros((T, 30))
    q[:, 3] = 1
    q[:, 0:3] = 250.0     # millimetres in a metres field
    fails(tmp_path, ["hdf5", _h5(tmp_path / "c.h5", qpos=q)], "c.h5", "object position", "millimetres")
    q[:, 0:3] = 0.1
    q[:, 3] = 0.5         # not a unit quaternion
    fails(tmp_path, ["hdf5", _h5(tmp_path / "d.h5", qpos=q)], "d.h5", "quaternion", "unit")
    bad_t = np.arange(T) / 30.0
    bad_t[5] = bad_t[4]
    fails(tmp_path, ["hdf5", _h5(tmp_path / "e.h5", timestamps=bad_t)], "e.h5", "timestamps", "not strictly increasing")
    fails(tmp_path, ["hdf5", _h5(tmp_path / "f.h5"), "--source-rate", "0"], "f.h5", "--source-rate", "positive")
    fails(tmp_path, ["hdf5", _h5(tmp_path / "g.h5", mano_joint_coord=np.full((T, 21, 3), 200.0))], "g.h5",
          "mano_joint_coord", "millimetres")


# -------------------------------------------------------------------------------- input demos


def _demo(T=10):
    t = np.arange(T) / 30.0
    return Demo(t=t, object_pos=np.zeros((T, 3)), object_quat=np.tile([1.0, 0, 0, 0], (T, 1)), rate_hz=30.0,
                source="synth", hand_keypoints=np.full((T, 21, 3), 0.1))


def test_truncated_input_mcap(tmp_path):
    p = write_demo(tmp_path / "in.mcap", _demo(), provenance("test"))
    data = p.read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) // 2])
    fails(tmp_path, ["demo", tmp_path / "cut.mcap"], "cut.mcap", "truncated")


def test_unknown_schema_version_of_input_demo(tmp_path):
    from mcap.writer import Writer

    header = {"schema": {"name": "demo", "version": "2.0.0"}, "provenance": provenance("test"), "meta": {}}
    with open(tmp_path / "v2.mcap", "wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata(MCAP_HEADER_RECORD, {"json": json.dumps(header)})
        w.finish()
    fails(tmp_path, ["demo", tmp_path / "v2.mcap"], "v2.mcap", "schema.version", "unknown major version")


def _demo_with_message(tmp_path, topic, index, edit):
    """A demo MCAP whose ``topic`` message ``index`` is edited by ``edit(message dict)``."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    src = write_demo(tmp_path / "in.mcap", _demo(), provenance("test"))
    out = tmp_path / "edited.mcap"
    with open(src, "rb") as f, open(out, "wb") as g:
        reader, w = make_reader(f), Writer(g)
        w.start()
        for rec in reader.iter_metadata():
            w.add_metadata(rec.name, dict(rec.metadata))
        channels, counts = {}, {}
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if channel.topic not in channels:
                sid = w.register_schema(schema.name, schema.encoding, schema.data)
                channels[channel.topic] = w.register_channel(channel.topic, channel.message_encoding, sid)
            msg = json.loads(message.data)
            n = counts[channel.topic] = counts.get(channel.topic, -1) + 1
            if channel.topic == topic and n == index:
                edit(msg)
            w.add_message(channels[channel.topic], message.log_time, json.dumps(msg).encode(), message.publish_time)
        w.finish()
    return out


@pytest.mark.parametrize("edit, expect", [
    (lambda m: m.update(position="abc"), "in message 3: 'abc' is missing or not a float value"),
    (lambda m: m.pop("quaternion"), "in message 3: None is missing"),
    (lambda m: m.update(quaternion=[1.0, 0.0, 0.0]), "in message 3: [1.0, 0.0, 0.0] is missing or not a float value "
     "of the shape of message 0's ((4,))"),
])
def test_a_malformed_message_is_named(tmp_path, edit, expect):
    """One message's field of another type or shape, or missing, names the field and the message
    (numpy's "setting an array element with a sequence" named neither)."""
    path = _demo_with_message(tmp_path, "/object/pose", 3, edit)
    fails(tmp_path, ["demo", path], "edited.mcap", "/object/pose.", expect)


def test_rate_that_leaves_no_motion_or_would_fill_the_memory(tmp_path):
    p = write_demo(tmp_path / "in.mcap", _demo(), provenance("test"))
    fails(tmp_path, ["demo", p, "--rate", "1e9"], "in.mcap", "--rate", "expected at most 2000 Hz")
    fails(tmp_path, ["demo", p, "--rate", "0.01"], "in.mcap", "--rate", "at least two frames")


def test_output_must_be_mcap(tmp_path):
    p = write_demo(tmp_path / "in.mcap", _demo(), provenance("test"))
    fails(tmp_path, ["demo", p], "out.npz", ".mcap", out_name="out.npz")


def test_existing_output_kept_unless_force(tmp_path):
    seq, _ = arctic_sequence(T=10)
    src = save_arctic_npy(tmp_path / "seq.npy", seq)
    out = write_demo(tmp_path / "demo.mcap", _demo(), provenance("test"))
    precious = out.read_bytes()
    r = CliRunner().invoke(ingest, ["arctic", str(src), "--out", str(out)])
    assert r.exit_code == 2 and "--force" in r.stderr and out.read_bytes() == precious
    # a failing run with --force keeps the old file too
    bad = dict(seq, params={k: v for k, v in seq["params"].items() if k != "obj_trans"})
    r = CliRunner().invoke(ingest, ["arctic", str(save_arctic_npy(tmp_path / "bad.npy", bad)), "--out", str(out), "--force"])
    assert r.exit_code == 2 and out.read_bytes() == precious
    r = CliRunner().invoke(ingest, ["arctic", str(src), "--out", str(out), "--force"])
    assert r.exit_code == 0 and out.read_bytes() != precious


def test_inspect_rejects_what_ingest_rejects(tmp_path):
    p = write_demo(tmp_path / "in.mcap", _demo(), provenance("test"))
    data = p.read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) // 2])
    r = CliRunner().invoke(inspect, [str(tmp_path / "cut.mcap"), "--validate"])
    assert r.exit_code != 0 and "truncated" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    write_capture(tmp_path / "cap", frames=6, cameras=2, det_ids=["cam0", "camZ"])
    r = CliRunner().invoke(inspect, [str(tmp_path / "cap"), "--validate"])
    assert r.exit_code == 1 and "camZ" in r.stderr


def test_mocap_rigid_body_not_in_the_export(tmp_path, cap):
    doc = json.loads((cap / "capture.json").read_text())
    doc["data"]["mocap_rigid_body"] = "screwdriver"
    (cap / "capture.json").write_text(json.dumps(doc))
    fails(tmp_path, ["capture", cap], "mocap.csv", "Name", "no rigid body 'screwdriver'", "['scissors']")


def test_folders_and_wrong_kinds_given_as_input_files(tmp_path):
    """A folder, a non-HDF5 file or a reference NPZ where a source file / demo is expected: one line each."""
    (tmp_path / "seq").mkdir()
    fails(tmp_path, ["hdf5", tmp_path / "seq"], "seq", "is a folder; expected an HDF5 file")
    fails(tmp_path, ["arctic", tmp_path / "seq"], "seq", "is a folder; expected an ARCTIC")
    fails(tmp_path, ["demo", tmp_path / "seq"], "seq", "is a folder; expected a file")
    (tmp_path / "x.h5").write_bytes(b"not hdf5 at all")
    fails(tmp_path, ["hdf5", tmp_path / "x.h5"], "x.h5", "is not a readable HDF5 file")
    ref = tmp_path / "reference.npz"
    with zipfile.ZipFile(ref, "w") as zf:
        zf.writestr("__header__.npy", b"")
    fails(tmp_path, ["demo", ref], "reference.npz", "expected a 'demo' artifact (MCAP)")


def test_unknown_task_is_refused(tmp_path, cap):
    fails(tmp_path, ["capture", cap, "--task", "knife"], "field '--task'", "scissors, screwdriver", "'knife'")


def test_output_same_as_input_is_refused_with_force(tmp_path):
    src = write_demo(tmp_path / "d.mcap", _demo(), provenance("test"))
    before = src.read_bytes()
    r = CliRunner().invoke(ingest, ["demo", str(src), "--out", str(tmp_path / "." / "d.mcap"), "--force", "--rate", "60"])
    assert r.exit_code == 2 and "is also an input" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert src.read_bytes() == before


def test_capture_given_a_file(tmp_path):
    src = write_demo(tmp_path / "demo.mcap", _demo(), provenance("test"))
    fails(tmp_path, ["capture", src], "demo.mcap", "is a file, not a capture folder", "regrind-ingest demo")


def test_click_usage_errors_are_one_line_in_every_cli(tmp_path):
    """Unknown choices, bad option values and missing arguments: one 'error:' line, exit 2."""
    from stages.augment.cli import main as augment
    from stages.render.cli import main as render
    from stages.retarget.cli import main as retarget
    from stages.scene.cli import main as scene
    from stages.synth.cli import main as synth
    from stages.triangulate.cli import main as triangulate

    out = str(tmp_path / "x")
    cases = [(synth, ["--task", "knife", "--out", out], "'knife' is not one of"),
             (ingest, ["arctic", "s.npy", "--out", out + ".mcap", "--hand", "middle"], "'middle' is not one of"),
             (triangulate, ["d.mcap", "--out", out + ".mcap", "--inlier-px", "0"], "--inlier-px"),
             (scene, ["--task", "hammer", "--hand", "leap", "--out", out + ".xml"], "'hammer' is not one of"),
             (retarget, ["run", "d.mcap", "--task", "knife", "--hand", "leap", "--out", out + ".npz"], "'knife'"),
             (retarget, ["run", "--task", "scissors"], "Missing argument 'DEMO'"),
             (augment, ["r.npz", "--out", out + ".npz", "--num", "many"], "'many' is not a valid integer"),
             (render, ["r.npz", "--out", out + ".mp4", "--lookat", "1,2"], "--lookat"),
             (inspect, [], "Missing argument 'FILE'")]
    for cli, args, match in cases:
        r = CliRunner().invoke(cli, args)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert r.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error: ") and match in lines[0], r.stderr
    assert list(tmp_path.iterdir()) == []


def test_unknown_subcommand_is_one_line(tmp_path):
    """An unknown subcommand or group option of a group CLI: one 'error:' line, exit 2, no usage block."""
    from stages.retarget.cli import main as retarget

    for cli, args, match in ((ingest, ["bogus"], "No such command 'bogus'"),
                             (retarget, ["bogus", "x.npz"], "No such command 'bogus'"),
                             (retarget, ["--bogus"], "No such option '--bogus'")):
        r = CliRunner().invoke(cli, args)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert r.exit_code == 2 and lines == [lines[0]] and lines[0].startswith("error: ") and match in lines[0], r.stderr
        assert lines[0].endswith("(see --help)") and "Usage:" not in r.output
    r = CliRunner().invoke(retarget, ["--help"])
    assert r.exit_code == 0 and "compare" in r.output and "plot" in r.output


# -------------------------------------------------------------------------------- every stage CLI


def _tree(root):
    """Every file and folder under ``root``, files with their size and mtime (to assert that nothing changed)."""
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns) if p.is_file() else "folder"
            for p in root.rglob("*")}


def refused(root, cli, args, *expect, code=2):
    """Run CLI ARGS in-process: exit ``code``, one 'error:' line (no traceback, no usage block)
    containing every ``expect``, and no file created, changed or removed under ``root``."""
    before = _tree(root)
    r = CliRunner().invoke(cli, [str(a) for a in args])
    assert r.exit_code == code, (r.output, r.exc_info)
    assert r.exc_info is None or r.exc_info[0] is SystemExit, r.exc_info
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), r.output
    assert "Traceback" not in r.output
    for e in expect:
        assert e in lines[0], f"{e!r} not in {lines[0]!r}"
    assert _tree(root) == before, "files were created, changed or removed"
    return lines[0]


def _clis():
    from stages.augment.cli import main as augment
    from stages.retarget.cli import main as retarget
    from stages.scene.cli import main as scene
    from stages.synth.cli import main as synth
    from stages.triangulate.cli import main as triangulate

    return synth, triangulate, scene, retarget, augment


def _unwritable(tmp_path):
    """A folder this process cannot write in: a read-only folder, or (as root, who may write
    anywhere a mode forbids) a folder under /sys."""
    import os
    import tempfile

    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        os.close(tempfile.mkstemp(dir=ro)[0])
    except OSError:
        return ro
    for p in ro.iterdir():
        p.unlink()
    return __import__("pathlib").Path("/sys/regrind-no-such-folder")


def test_output_folder_not_writable_is_refused_before_any_work(tmp_path, cap):
    synth, triangulate, scene, retarget, augment = _clis()
    ro = _unwritable(tmp_path)
    demo = tmp_path / "d.mcap"
    CliRunner().invoke(ingest, ["capture", str(cap), "--out", str(demo)])
    ref = tmp_path / "reference.npz"
    ref.write_bytes(b"")
    cases = [(synth, ["--task", "scissors", "--out", ro / "capture"]),
             (ingest, ["capture", cap, "--out", ro / "demo.mcap"]),
             (triangulate, [demo, "--out", ro / "demo3d.mcap"]),
             (triangulate, [demo, "--out", tmp_path / "demo3d.mcap", "--report", ro / "report.json"]),
             (scene, ["--task", "scissors", "--hand", "leap", "--out", ro / "sub" / "scene.xml"]),
             (retarget, ["run", demo, "--task", "scissors", "--hand", "leap", "--out", ro / "reference.npz"]),
             (augment, [ref, "--out", ro / "augment.npz"])]
    for cli, args in cases:
        refused(tmp_path, cli, args, str(ro.parent if not ro.exists() else ro), "cannot")


def test_output_folder_not_writable_is_refused_in_every_other_stage(tmp_path, pairs):
    """The stages that read a reference, a policy or a fit refuse an output folder they cannot
    write before any work too: train, evaluate, render, retarget plot, sysid apply, deploy."""
    from deploy_helpers import write_toy_policy

    from stages.deploy.cli import main as deploy
    from stages.evaluate.cli import main as evaluate
    from stages.render.cli import main as render
    from stages.sysid.cli import main as sysid
    from stages.train.cli import main as train

    retarget = _clis()[3]
    d, scenes = pairs
    ref, scene = d / "reference.npz", scenes[("scissors", "leap")]
    pol = write_toy_policy(tmp_path / "toy.npz")
    ro = _unwritable(tmp_path)
    cases = [(train, [ref, "--out", ro / "policy", "--scene", scene]),
             (evaluate, [ref, "--zero-residual", "--out", ro / "ev.json", "--scene", scene]),
             (render, [ref, "--out", ro / "v.mp4", "--scene", scene]),
             (retarget, ["plot", ref, "--out", ro / "plots"]),
             (sysid, ["apply", tmp_path / "sysid.json", "--scene", scene, "--out", ro / "scene.xml"]),
             (deploy, ["run", pol, "--reference", ref, "--scene", scene, "--out", ro / "log.mcap", "--steps", 2])]
    for cli, args in cases:
        refused(tmp_path, cli, args, str(ro.parent if not ro.exists() else ro), "cannot")


def test_force_replaces_only_what_the_stage_writes(tmp_path, cap):
    """--force must not overwrite a capture's capture.json with a report, a folder of other files
    with a capture, a PNG with a scene file, or a text file with a plot."""
    synth, triangulate, scene, _, _ = _clis()
    demo = tmp_path / "d.mcap"
    CliRunner().invoke(ingest, ["capture", str(cap), "--out", str(demo)])
    refused(tmp_path, triangulate, [demo, "--out", tmp_path / "d3.mcap", "--report", cap / "capture.json", "--force"],
            "capture.json", "a 'capture' artifact", "only a 'triangulation' artifact")
    (tmp_path / "precious").mkdir()
    (tmp_path / "precious" / "thesis.txt").write_text("years of work")
    refused(tmp_path, synth, ["--task", "scissors", "--out", tmp_path / "precious", "--force"],
            "precious", "a folder of other files", "'capture'")
    (tmp_path / "plot.xml").write_bytes(b"\x89PNG\r\n\x1a\n" + b"0" * 64)
    refused(tmp_path, scene, ["--task", "scissors", "--hand", "leap", "--out", tmp_path / "plot.xml", "--force"],
            "plot.xml", "a PNG image", "an MJCF scene file")
    (tmp_path / "notes.png").write_text("my notes")
    refused(tmp_path, triangulate, [demo, "--out", tmp_path / "d3.mcap", "--report", tmp_path / "notes.json", "--force"],
            "notes.png", "not a file this stage writes", "a PNG image")


def test_force_replaces_only_an_artifact_of_the_stages_kind(tmp_path, cap, pairs):
    """evaluate over a capture's capture.json, retarget and augment over a policy bundle: refused
    with --force, the other artifact kept."""
    from deploy_helpers import write_toy_policy

    from stages.evaluate.cli import main as evaluate

    retarget, augment = _clis()[3:]
    d, _ = pairs
    demo = tmp_path / "d.mcap"
    CliRunner().invoke(ingest, ["capture", str(cap), "--out", str(demo)])
    pol = write_toy_policy(tmp_path / "policy.npz")
    refused(tmp_path, evaluate, [d / "reference.npz", "--zero-residual", "--out", cap / "capture.json", "--force"],
            "capture.json", "a 'capture' artifact", "only an 'evaluation' artifact")
    refused(tmp_path, retarget, ["run", demo, "--task", "scissors", "--hand", "leap", "--out", pol, "--force"],
            "policy.npz", "a 'policy' artifact", "'reference' artifact")
    refused(tmp_path, augment, [d / "reference.npz", "--out", pol, "--force"],
            "policy.npz", "a 'policy' artifact", "only an 'augment' artifact")


def test_synth_names_its_options(tmp_path):
    synth = _clis()[0]
    refused(tmp_path, synth, ["--task", "scissors", "--out", tmp_path / "c", "--drop-rate", "1.5"], "--drop-rate")
    refused(tmp_path, synth, ["--task", "scissors", "--out", tmp_path / "c", "--noise-px", "-1"], "--noise-px")
    refused(tmp_path, synth, ["--task", "scissors", "--out", tmp_path / "c", "--noise-px", "nan"], "--noise-px")


def _hand_yaml(tmp_path, edit):
    """A copy of LEAP's hand.yaml (its MJCF by absolute path) with ``edit`` applied."""
    from pathlib import Path

    import yaml

    hands = Path(__file__).resolve().parents[1] / "assets" / "hands"
    raw = yaml.safe_load((hands / "leap" / "hand.yaml").read_text())
    raw["mjcf"] = str(hands / "leap" / "leap_right.xml")
    edit(raw)
    (tmp_path / "hand").mkdir(exist_ok=True)
    path = tmp_path / "hand" / "hand.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def test_hand_yaml_omitting_a_joint_names_the_joint(tmp_path):
    scene = _clis()[2]

    def drop(raw):
        raw["joints"].remove("if_dip")
        raw["default_pose"].pop()
    hand = _hand_yaml(tmp_path, drop)
    refused(tmp_path, scene, ["--task", "scissors", "--hand", hand, "--out", tmp_path / "scene.xml"],
            "hand.yaml", "field 'joints'", "omits", "if_dip")
    # the joint list shortened and the default pose left whole: the joint is named, not the pose
    hand = _hand_yaml(tmp_path, lambda raw: raw["joints"].remove("if_dip"))
    refused(tmp_path, scene, ["--task", "scissors", "--hand", hand, "--out", tmp_path / "scene.xml"],
            "hand.yaml", "field 'joints'", "omits", "if_dip")
    d = _demo()
    d.task = "scissors"
    demo = write_demo(tmp_path / "demo.mcap", d, provenance("test"))
    retarget = _clis()[3]
    refused(tmp_path, retarget, ["run", demo, "--task", "scissors", "--hand", hand, "--out", tmp_path / "ref.npz"],
            "hand.yaml", "field 'joints'", "omits", "if_dip")


def test_hand_name_clashing_with_the_scene_is_one_line(tmp_path):
    """A hand site named like one of the scene's own (object keypoint sites): MjSpec refuses it
    while the scene is composed; one line naming the hand.yaml and the name, not a traceback."""
    scene = _clis()[2]

    def clash(raw):
        raw.setdefault("sites", []).append({"name": "object_kp_00", "body": raw["palm_body"], "pos": [0, 0, 0]})
    hand = _hand_yaml(tmp_path, clash)
    refused(tmp_path, scene, ["--task", "scissors", "--hand", hand, "--out", tmp_path / "scene.xml"],
            "hand.yaml", "object_kp_00", "cannot be composed")


def test_triangulate_smooth_window_must_fit_the_demo(tmp_path, cap):
    triangulate = _clis()[1]
    demo = tmp_path / "d.mcap"
    CliRunner().invoke(ingest, ["capture", str(cap), "--out", str(demo)])
    refused(tmp_path, triangulate, [demo, "--out", tmp_path / "d3.mcap", "--smooth", "savgol", "--smooth-window", "1001"],
            "--smooth-window", "1001", "8 frames")
    refused(tmp_path, triangulate, [demo, "--out", tmp_path / "d3.mcap", "--smooth", "savgol", "--smooth-window", "4"],
            "--smooth-window", "odd")
    # checked whenever given: with another smoother (or none) it would be ignored
    for smoother in ("none", "oneeuro"):
        refused(tmp_path, triangulate, [demo, "--out", tmp_path / "d3.mcap", "--smooth", smoother,
                                        "--smooth-window", "1001"], "--smooth-window", "--smooth savgol", smoother)
    refused(tmp_path, triangulate, [demo, "--out", tmp_path / "d3.mcap", "--smooth-window", "5"],
            "--smooth-window", "--smooth savgol")


# -------------------------------------------------------------------------------- hygiene


def test_building_a_scene_leaves_no_mujoco_log_and_mjx_prints_nothing(tmp_path, monkeypatch):
    import subprocess
    import sys
    from pathlib import Path

    from stages.common.models.scene import build_scene

    monkeypatch.chdir(tmp_path)
    build_scene("screwdriver", "leap", visual=False).mj_model()
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    # without the optional warp package mujoco.mjx prints "Failed to import warp" on import
    r = subprocess.run([sys.executable, "-c", "from stages.common.jax_compat import import_mjx_quietly; "
                        "import_mjx_quietly(); import mujoco.mjx"], capture_output=True, text=True,
                       cwd=Path(__file__).resolve().parents[1], env=dict(__import__("os").environ, JAX_PLATFORMS="cpu"))
    assert r.returncode == 0 and r.stdout == "", r.stdout + r.stderr
    # nor does a stage whose command imports the env (regrind-retarget feedforward printed it)
    (tmp_path / "bad.npz").write_bytes(b"not an npz")
    r = subprocess.run([sys.executable, "-c", "import sys; from stages.retarget.cli import main; main(sys.argv[1:])", "feedforward", str(tmp_path / "bad.npz"), "--out",
                        str(tmp_path / "ff.npz")], capture_output=True, text=True,
                       cwd=Path(__file__).resolve().parents[1], env=dict(__import__("os").environ, JAX_PLATFORMS="cpu"))
    assert r.returncode == 2 and "warp" not in r.stdout + r.stderr, r.stdout + r.stderr
    assert (r.stdout + r.stderr).strip().startswith("error:") and "bad.npz" in r.stderr, r.stdout + r.stderr


# -------------------------------------------------------------------------------- pairs that do not match


@pytest.fixture(scope="module")
def pairs(tmp_path_factory):
    """Scene files of three pairs and a scissors-leap reference (still pose) in its own folder."""
    from reference_helpers import write_still_reference

    from stages.common.models.scene import build_scene

    d = tmp_path_factory.mktemp("pairs")
    scenes = {}
    for task, hand in (("scissors", "leap"), ("screwdriver", "leap"), ("scissors", "wuji")):
        sc = build_scene(task, hand, visual=False)
        (d / f"{task}-{hand}").mkdir()
        scenes[(task, hand)] = sc.write(d / f"{task}-{hand}" / "scene.xml")
        if (task, hand) == ("scissors", "leap"):
            write_still_reference(d / "reference.npz", sc, T=30)
    return d, scenes


def _fake_policy(path, task, hand):
    """A schema-valid policy bundle of another pair (its parameters never used)."""
    from stages.common.artifacts import write_npz

    network = {"policy_hidden_layer_sizes": [4], "value_hidden_layer_sizes": [4], "activation": "swish",
               "distribution": "tanh_normal", "policy_obs_key": "state", "value_obs_key": "state",
               "observation_size": {"state": 3}, "action_size": 2}
    meta = {"task": task, "hand": hand, "network": network, "env_config": {}, "ppo_config": {}, "env_steps": 0,
            "complete": True}
    return write_npz(path, "policy", {"params/policy/w": np.zeros(2)}, provenance("test"), meta)


def test_reference_and_scene_of_different_pairs_are_refused(tmp_path, pairs):
    """A scissors-leap reference with the screwdriver or the WUJI scene (--scene or scene.xml beside
    it): augment, train, evaluate, render and deploy refuse it before any work, train leaves no
    policy folder."""
    from deploy_helpers import write_toy_policy

    from stages.augment.cli import main as augment
    from stages.deploy.cli import main as deploy
    from stages.evaluate.cli import main as evaluate
    from stages.render.cli import main as render
    from stages.train.cli import main as train

    d, scenes = pairs
    ref = tmp_path / "reference.npz"
    ref.write_bytes((d / "reference.npz").read_bytes())
    pol = write_toy_policy(tmp_path / "toy.npz")  # a scissors-leap policy
    for other in (("screwdriver", "leap"), ("scissors", "wuji")):
        sc = scenes[other]
        name = f"{other[0]}-{other[1]}"
        for cli, args in ((augment, [ref, "--out", tmp_path / "augment.npz", "--scene", sc]),
                          (train, [ref, "--out", tmp_path / "policy", "--scene", sc]),
                          (evaluate, [ref, "--zero-residual", "--out", tmp_path / "ev.json", "--scene", sc]),
                          (render, [ref, "--out", tmp_path / "v.mp4", "--scene", sc]),
                          (deploy, ["run", pol, "--reference", ref, "--scene", sc, "--out", tmp_path / "log.mcap",
                                    "--steps", 2])):
            refused(tmp_path, cli, args, str(sc), f"is a {name} scene", "scissors-leap")
    # a scene without its header (hand-edited): judged by its joints and nq
    sc = tmp_path / "scene.xml"
    sc.write_text("\n".join(ln for ln in scenes[("screwdriver", "leap")].read_text().splitlines()
                            if "regrind-header" not in ln))
    refused(tmp_path, train, [ref, "--out", tmp_path / "policy"], "reference.npz", "qpos", "30 columns", "nq = 29")
    sc.write_text("\n".join(ln for ln in scenes[("scissors", "wuji")].read_text().splitlines()
                            if "regrind-header" not in ln))
    refused(tmp_path, evaluate, [ref, "--zero-residual", "--out", tmp_path / "ev.json"], "meta.joint_names",
            "another hand")


def test_policy_of_another_pair_is_refused(tmp_path, pairs):
    """train --resume, evaluate --policy and deploy run with another pair's policy: the pair is
    named (not the network), and train leaves no policy folder."""
    from stages.deploy.cli import main as deploy
    from stages.evaluate.cli import main as evaluate
    from stages.train.cli import main as train

    d, scenes = pairs
    pol = _fake_policy(tmp_path / "other.npz", "screwdriver", "wuji")
    ref = d / "reference.npz"
    refused(tmp_path, train, [ref, "--out", tmp_path / "policy", "--resume", pol, "--scene", scenes[("scissors", "leap")]],
            "other.npz", "meta.task/hand", "screwdriver-wuji", "scissors-leap")
    refused(tmp_path, evaluate, [ref, "--policy", pol, "--out", tmp_path / "ev.json", "--scene", scenes[("scissors", "leap")]],
            "other.npz", "screwdriver-wuji", "scissors-leap")
    refused(tmp_path, deploy, ["run", pol, "--reference", ref, "--scene", scenes[("scissors", "leap")], "--out",
                               tmp_path / "log.mcap", "--steps", 2], "other.npz", "screwdriver-wuji", "scissors-leap")


def test_retarget_refuses_a_scene_of_another_pair_and_an_implausible_demo(tmp_path, pairs):
    """A scene, a demo and a --task that disagree, and a hand 3 m from the object: refused before
    retargeting, each naming the input (not the unwritten reference)."""
    retarget = _clis()[3]
    _, scenes = pairs
    d = _demo()
    d.task = "scissors"
    d.object_pos = np.tile([0.0, 0.0, 0.02], (len(d.t), 1))
    demo = write_demo(tmp_path / "demo.mcap", d, provenance("test"))
    out = tmp_path / "reference.npz"
    refused(tmp_path, retarget, ["run", demo, "--task", "scissors", "--hand", "leap", "--out", out,
                                 "--scene", scenes[("screwdriver", "leap")]], "is a screwdriver-leap scene", "--task/--hand")
    refused(tmp_path, retarget, ["run", demo, "--task", "scissors", "--hand", "leap", "--out", out,
                                 "--scene", scenes[("scissors", "wuji")]], "is a scissors-wuji scene")
    refused(tmp_path, retarget, ["run", demo, "--task", "screwdriver", "--hand", "leap", "--out", out],
            "demo.mcap", "meta.task", "a 'scissors' demo, not 'screwdriver'")
    d.hand_keypoints = d.hand_keypoints + [3.0, 0.0, 0.0]  # a hand 3 m away from the object
    far = write_demo(tmp_path / "far.mcap", d, provenance("test"))
    refused(tmp_path, retarget, ["run", far, "--task", "scissors", "--hand", "leap", "--out", out],
            "far.mcap", "/hand/keypoints", "never closer than 3.10 m", "within 1 m")


def test_parser_errors_are_whole_and_inspect_names_a_violation_once(tmp_path, cap):
    """A YAML or JSON error keeps its whole message (where it is and what was found), on one line;
    inspect --validate names each violation once."""
    scene = _clis()[2]
    hand = tmp_path / "hand.yaml"
    hand.write_text("name: leap\njoints: [a, b\nmjcf: x.xml\n")
    line = refused(tmp_path, scene, ["--task", "scissors", "--hand", hand, "--out", tmp_path / "s.xml"],
                   "hand.yaml", "not valid YAML")
    assert "line 2" in line and "expected" in line, line
    with open(cap / "detections" / "cam0.jsonl", "a") as f:
        f.write('{"frame": 99, "timestamp": \n')
    line = fails(tmp_path, ["capture", cap], "cam0.jsonl", "is not valid JSON")
    assert "Expecting value" in line and "column" in line, line
    for name, text, expect in (("capture.json", '{"schema": {"name": "capture", ', "Expecting property name"),
                               ("calibration.json", '{"cameras": [1, 2,', "Expecting value")):
        good = (cap / name).read_text()
        (cap / name).write_text(text)
        line = fails(tmp_path, ["capture", cap], name, "is not valid JSON", expect, "line 1 column")
        (cap / name).write_text(good)
    write_capture(tmp_path / "cap2", frames=6, cameras=2, det_ids=["cam0", "camZ"])
    r = CliRunner().invoke(inspect, [str(tmp_path / "cap2"), "--validate"])
    assert r.exit_code == 1 and r.output.count("camZ") == 1 and r.stderr.count("camZ") == 1, r.output


def test_batched_cholesky_side_by_side_does_not_deadlock_on_two_cpus():
    """The CPU training stall: concurrent batched LAPACK factorisations on XLA's CPU thread pool
    (stages.common.jax_compat.CPU_XLA_FLAGS). Without the flag this hangs on two CPUs."""
    import os
    import subprocess
    import sys

    code = """
import os
os.sched_setaffinity(0, sorted(os.sched_getaffinity(0))[:2])
from stages.common.jax_compat import avoid_cpu_deadlock
avoid_cpu_deadlock()
import jax, jax.numpy as jnp
def f(xs):
    def body(c, _):
        return tuple(x + 1e-3 * (l := jnp.linalg.cholesky(x)) @ jnp.swapaxes(l, -1, -2) for x in c), None
    return jax.lax.scan(body, xs, None, length=20)[0]
xs = tuple(jnp.broadcast_to(jnp.eye(30) * (2.0 + i), (64, 30, 30)) for i in range(8))
for _ in range(5):
    jax.block_until_ready(jax.jit(f)(xs))
print("done")
"""
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env.pop("XLA_FLAGS", None)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env,
                       cwd=__import__("pathlib").Path(__file__).resolve().parents[1])
    assert r.returncode == 0 and "done" in r.stdout, r.stderr[-2000:]


def test_make_checks_the_pair_and_sets_up_the_environment_first(tmp_path):
    import shutil
    import subprocess
    from pathlib import Path

    if shutil.which("make") is None:
        pytest.skip("no make")
    import os

    root = Path(__file__).resolve().parents[1]
    # a clean make environment: under `make test` the parent's MAKEFLAGS/MAKELEVEL would make the
    # child print "Entering directory" lines
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MAKELEVEL", "MFLAGS", "MAKEOVERRIDES")}
    for var, val in (("HAND", "bogus"), ("TASK", "knife")):
        r = subprocess.run(["make", "-n", "all", f"{var}={val}"], cwd=root, capture_output=True, text=True, env=env)
        assert r.returncode == 2 and f"{var}={val} is not a" in r.stderr and r.stdout == "", r.stderr
    # on a fresh machine (no environment yet) `make all` and `make test` create it first
    venv = tmp_path / "venv"
    for goal in ("all", "test"):
        r = subprocess.run(["make", "-n", goal, f"VENV={venv}"], cwd=root, capture_output=True, text=True, env=env)
        first = r.stdout.splitlines()[0]
        assert r.returncode == 0 and "-m venv" in first and str(venv) in first, r.stdout
    assert not venv.exists()


def test_a_pair_that_trains_on_its_feedforward_gets_it_from_make_and_train_refuses_the_bare_reference(tmp_path, pairs):
    """scissors-leap's recipe says feedforward.train_on: `make all` builds reference_ff.npz and the
    policy targets read it (screwdriver-leap's: neither); regrind-train refuses it the reference
    without target_offset before it compiles anything."""
    import os
    import shutil
    import subprocess
    from pathlib import Path

    from stages.env.config import load_config, training_reference
    from stages.train.cli import main as train

    assert load_config("scissors", "leap").feedforward.train_on
    assert not load_config("screwdriver", "leap").feedforward.train_on
    d, scenes = pairs
    refused(tmp_path, train, [d / "reference.npz", "--out", tmp_path / "policy", "--scene", scenes[("scissors", "leap")]],
            "reference.npz", "target_offset", "feedforward.train_on", "make feedforward")
    if shutil.which("make") is None:
        pytest.skip("no make")
    root = Path(__file__).resolve().parents[1]
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MAKELEVEL", "MFLAGS", "MAKEOVERRIDES")}
    # make reads the switch with grep: it agrees with the recipe loader for every pair
    for task, hand in (("scissors", "leap"), ("screwdriver", "leap"), ("scissors", "wuji"), ("screwdriver", "wuji")):
        ff = bool(load_config(task, hand).feedforward.train_on)
        run = tmp_path / f"{task}-{hand}"  # (nothing built there: make -n prints every stage's command)
        common = [f"TASK={task}", f"HAND={hand}", f"RUN={run}", f"VENV={tmp_path / 'venv'}"]
        out = {goal: subprocess.run(["make", "-n", goal, *common], cwd=root, capture_output=True, text=True,
                                    env=env).stdout for goal in ("all", "evaluate")}
        assert (f"--out {run}/reference_ff.npz" in out["all"]) is ff, out["all"]
        ev = [ln for ln in out["evaluate"].splitlines() if "regrind-evaluate" in ln]
        assert len(ev) == 1 and ev[0].split()[1] == f"{run}/{'reference_ff' if ff else 'reference'}.npz", ev
        assert str(training_reference(run, task, hand)) == ev[0].split()[1]  # the benchmarks' default


def test_config_values_of_wrong_type_or_range_are_refused(tmp_path, pairs):
    """Env and PPO config overrides: a type and a range per key, refused before any work (train
    leaves no policy folder, no metrics.jsonl.partial); an unknown key or a YAML error is one line too."""
    from stages.evaluate.cli import main as evaluate
    from stages.train.cli import main as train

    d, scenes = pairs
    ref, scene = d / "reference.npz", scenes[("scissors", "leap")]
    for opt, text, expect in (("--env-config", "sim: {episode_steps: abc}\n", "'sim.episode_steps' is 'abc'; expected an integer"),
                              ("--env-config", "sim: {episode_steps: -5}\n", "'sim.episode_steps' is -5; expected a number > 0"),
                              ("--env-config", "sim: 3\n", "'sim' is 3; expected a mapping"),
                              ("--env-config", "termination: {workspace_min: [1, 2]}\n", "a list of 3 values"),
                              ("--ppo-config", "learning_rate: fast\n", "'learning_rate' is 'fast'; expected a finite number"),
                              ("--ppo-config", "discounting: 1.5\n", "expected a number in [0, 1]"),
                              ("--ppo-config", "normalize_observations: 3\n", "expected true or false"),
                              ("--ppo-config", "activation: relux\n", "'activation': is 'relux'; expected one of swish"),
                              ("--ppo-config", "learning_rate_schedule: SOMETIMES\n",
                               "'learning_rate_schedule': is 'SOMETIMES'; expected null, NONE or ADAPTIVE_KL")):
        cfg = tmp_path / "over.yaml"
        cfg.write_text(text)
        refused(tmp_path, train, [ref, "--out", tmp_path / "policy", "--scene", scene, opt, cfg], "over.yaml", expect)
    for opt, text, expect in (("--ppo-config", "learnin_rate: 0.1\n", "'learnin_rate': no such key"),
                              ("--ppo-config", "learning_rate: [1, 2\nx: 3\n", "not valid YAML")):
        cfg = tmp_path / "over.yaml"
        cfg.write_text(text)
        refused(tmp_path, train, [ref, "--out", tmp_path / "policy", "--scene", scene, opt, cfg], "over.yaml", expect)
    # regrind-evaluate --zero-residual takes env overrides the same way
    for text, expect in (("sim: {episode_steps: abc}\n", "'sim.episode_steps' is 'abc'; expected an integer"),
                         ("sim: {episode_steps: -5}\n", "'sim.episode_steps' is -5; expected a number > 0"),
                         ("sim: {episod_steps: 3}\n", "'sim.episod_steps': no such key")):
        cfg = tmp_path / "over.yaml"
        cfg.write_text(text)
        refused(tmp_path, evaluate, [ref, "--zero-residual", "--out", tmp_path / "ev.json", "--scene", scene,
                                     "--env-config", cfg], "over.yaml", expect)


def test_implausible_options_and_unroutable_rates_are_refused_before_any_work(tmp_path, cap, pairs):
    """augment --max-dxy 100 is refused as the option (not reported later on the unwritten output's
    wrist_pos); ingest demo of a triangulated demo at another --rate names the command that does it
    (--drop-detections)."""
    triangulate, augment = _clis()[1], _clis()[4]
    d, _ = pairs
    refused(tmp_path, augment, [d / "reference.npz", "--out", tmp_path / "a.npz", "--max-dxy", 100],
            "--max-dxy", "100.0 m", "0 to 0.3 m")
    demo, demo3d = tmp_path / "d.mcap", tmp_path / "d3.mcap"
    CliRunner().invoke(ingest, ["capture", str(cap), "--out", str(demo)])
    r = CliRunner().invoke(triangulate, [str(demo), "--out", str(demo3d)])
    assert r.exit_code == 0, r.output
    refused(tmp_path, ingest, ["demo", demo3d, "--out", tmp_path / "e.mcap", "--rate", 120], "d3.mcap", "--rate",
            f"regrind-ingest demo {demo3d} --rate 120 --drop-detections")


def test_policy_bundle_without_the_evaluation_settings_evaluates_with_the_defaults(tmp_path, pairs):
    """A policy bundle whose meta.ppo_config lacks keys (eval_full_gravity, eval_pushes: an older
    or a hand-made bundle) is evaluated with the defaults of the missing ones, not a traceback
    (regrind-evaluate's episodes replaced by `interrupt_helpers.fake_rollout`: nothing is compiled)."""
    from interrupt_helpers import evaluate_with_fake_rollouts

    from stages.common.artifacts import write_npz
    from stages.common.policy import flatten_params, network_meta, params_template
    from stages.common.ppo_config import default_ppo_config
    from stages.env.config import default_config
    from stages.env.factory import make_env

    d, scenes = pairs
    cfg = default_config("scissors", "leap")
    env = make_env("scissors", "leap", scene_xml=scenes[("scissors", "leap")], reference=d / "reference.npz", cfg=cfg)
    ppo = default_ppo_config("scissors", "leap")
    ppo.policy_hidden_layer_sizes, ppo.value_hidden_layer_sizes = [8], [8]
    network = network_meta(env.observation_size, env.action_size, ppo)
    meta = {"task": "scissors", "hand": "leap", "network": network, "env_config": cfg.to_dict(),
            "ppo_config": {"num_envs": 8}, "env_steps": 0, "complete": True}
    pol = write_npz(tmp_path / "policy.npz", "policy", flatten_params(params_template(network)), provenance("test"), meta)
    out = tmp_path / "evaluation.json"
    with pytest.raises(SystemExit) as e:
        evaluate_with_fake_rollouts(d / "reference.npz", "--policy", pol, "--num-episodes", 2, "--out", out,
                                    "--scene", scenes[("scissors", "leap")])
    assert e.value.code == 0 and out.exists() and out.with_suffix(".png").exists()


def test_conflicting_or_non_finite_options_and_files_of_another_kind(tmp_path):
    """scene --all with a pair or a file of its own, --json without --check, a NaN threshold, a
    binary file as a YAML override and a file that is not a zip as an NPZ: one line each."""
    from stages.evaluate.cli import main as evaluate

    _, triangulate, scene, _, _ = _clis()
    refused(tmp_path, scene, ["--all", "--task", "scissors", "--out-dir", tmp_path / "runs"], "--all",
            "leave out --task")
    refused(tmp_path, scene, ["--task", "scissors", "--hand", "leap", "--out", tmp_path / "s.xml", "--json"],
            "--json", "goes with --check")
    demo = write_demo(tmp_path / "in.mcap", _demo(), provenance("test"))
    refused(tmp_path, triangulate, [demo, "--out", tmp_path / "t.mcap", "--inlier-px", "nan"], "--inlier-px",
            "nan is not a finite number")
    (tmp_path / "bin.yaml").write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    (tmp_path / "text.npz").write_text("not a zip")
    refused(tmp_path, evaluate, [tmp_path / "text.npz", "--zero-residual", "--out", tmp_path / "e.json"],
            "text.npz", "is not an NPZ file (not a zip archive")
    refused(tmp_path, inspect, [tmp_path / "text.npz", "--validate"], "text.npz", "is not an NPZ file", code=2)
    from stages.common.errors import InputError
    from stages.common.yaml_file import read_yaml_mapping

    with pytest.raises(InputError, match=r"bin\.yaml: is not a text file \(not UTF-8\); expected a YAML file"):
        read_yaml_mapping(tmp_path / "bin.yaml")
    with pytest.raises(InputError, match=r"is a folder; expected a YAML file"):
        read_yaml_mapping(tmp_path)
