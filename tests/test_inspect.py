"""regrind-inspect on every artifact kind: header, provenance, fields with shapes/units/statistics,
time span; --validate and --json."""

import json

import numpy as np
from click.testing import CliRunner
from ingest_helpers import write_capture

from stages.common.artifacts import HEADER_KEY, provenance, sha256_of, write_npz
from stages.common.demo import Demo, write_demo
from stages.common.geometry import axis_angle_to_quat
from stages.inspect.cli import main as inspect


def inspect_json(path, *extra, code=0):
    r = CliRunner().invoke(inspect, [str(path), "--json", *extra])
    assert r.exit_code == code, r.output
    return json.loads(r.stdout)


def field(summary, name):
    return next(f for f in summary["fields"] if f["name"] == name)


def _demo(T=25, rate=30.0):
    t = 2.0 + np.arange(T) / rate
    kp = 0.2 + 0.01 * np.arange(T * 63, dtype=float).reshape(T, 21, 3) / (T * 63)
    kp[3, 4] = np.nan
    kp[7] = np.nan
    return Demo(t=t, object_pos=np.c_[np.linspace(-0.1, 0.3, T), np.zeros(T), np.full(T, 0.02)],
                object_quat=axis_angle_to_quat(np.c_[np.zeros(T), np.zeros(T), np.linspace(0, 1, T)]),
                object_joint=np.linspace(0.0, 0.6, T), rate_hz=rate, source="synth", hand_keypoints=kp, task="scissors")


def test_demo_summary_numbers_match_the_arrays(tmp_path):
    src = tmp_path / "input.txt"
    src.write_text("raw")
    d = _demo()
    p = write_demo(tmp_path / "d.mcap", d, provenance("ingest", {"rate": None}, [src], seed=7))
    s = inspect_json(p, "--validate")
    assert s["kind"] == "demo" and s["version"] == "1.0.0" and s["container"] == "mcap" and s["valid"]
    prov = s["provenance"]
    assert prov["stage"] == "ingest" and prov["seed"] == 7 and prov["config"] == {"rate": None}
    assert prov["inputs"] == [{"path": str(src), "sha256": sha256_of(src)}] and prov["package_version"]
    kp = field(s, "/hand/keypoints.keypoints")
    assert kp["shape"] == [25, 21, 3] and kp["unit"] == "m" and kp["nan"] == 3 + 63
    assert np.isclose(kp["min"], np.nanmin(d.hand_keypoints)) and np.isclose(kp["max"], np.nanmax(d.hand_keypoints))
    assert np.isclose(kp["mean"], np.nanmean(d.hand_keypoints))
    pos = field(s, "/object/pose.position")
    assert pos["shape"] == [25, 3] and np.isclose(pos["min"], -0.1) and np.isclose(pos["max"], 0.3)
    assert field(s, "/object/joint.angle")["unit"] == "rad"
    span = next(x for x in s["time"] if x["channel"] == "/object/pose")
    assert span["frames"] == 25 and np.isclose(span["start_s"], 2.0) and np.isclose(span["duration_s"], 24 / 30)
    assert np.isclose(span["rate_hz"], 30.0)
    assert s["meta"]["task"] == "scissors" and s["warnings"] == []
    # a changed input is a warning, not a violation
    src.write_text("changed")
    s = inspect_json(p, "--validate")
    assert s["valid"] and "sha256 mismatch" in s["warnings"][0]


def test_human_readable_output_lists_fields_and_validity(tmp_path):
    p = write_demo(tmp_path / "d.mcap", _demo(), provenance("ingest"))
    r = CliRunner().invoke(inspect, [str(p), "--validate"])
    assert r.exit_code == 0
    for word in ("kind demo 1.0.0", "/hand/keypoints.keypoints", "(25, 21, 3)", "/object/pose", "valid", "rate [Hz]"):
        assert word in r.stdout, word


def _reference_arrays(T=4, J=2, K=3):
    t = np.arange(T) / 120.0
    quat = np.tile([1.0, 0, 0, 0], (T, 1))
    return {
        "t": t, "qpos": np.zeros((T, 6 + J + 7 + 1)), "wrist_qpos": np.zeros((T, 6)), "wrist_pos": np.full((T, 3), 0.1),
        "wrist_quat": quat, "joint_pos": np.linspace(0, 1, T * J).reshape(T, J), "object_pos": np.zeros((T, 3)),
        "object_quat": quat, "object_joint": np.zeros(T), "object_keypoints": np.zeros((T, 50, 3)),
        "robot_keypoints": np.zeros((T, K, 3)), "human_keypoints": np.zeros((T, K, 3)),
        "status": np.zeros(T, dtype=np.int64), "flagged": np.zeros(T, dtype=bool),
        "objective": np.array([1.0, np.nan, 2.0, 3.0]), "laplacian_energy": np.zeros(T),
        "max_penetration": np.zeros(T), "iterations": np.full(T, 3, dtype=np.int64), "solve_time": np.full(T, 1e-3),
    }


REF_META = {"rate_hz": 120.0, "task": "scissors", "hand": "leap", "method": "ik", "object_scale": 2.0,
            "joint_names": ["j0", "j1"], "keypoint_names": ["a", "b", "c"], "pickup_index": 0, "use_index": 1}


def test_npz_artifact_and_a_broken_one(tmp_path):
    p = write_npz(tmp_path / "ref.npz", "reference", _reference_arrays(), provenance("retarget"), REF_META)
    s = inspect_json(p, "--validate")
    assert s["kind"] == "reference" and s["container"] == "npz" and s["valid"]
    jp = field(s, "joint_pos")
    assert jp["shape"] == [4, 2] and jp["unit"] == "rad" and jp["min"] == 0.0 and jp["max"] == 1.0
    assert field(s, "objective")["nan"] == 1 and field(s, "object_keypoints")["shape"] == [4, 50, 3]
    assert np.isclose(s["time"][0]["rate_hz"], 120.0)
    # the same file with a field cut short: still described, but --validate names the field and fails
    import zipfile

    arrays = _reference_arrays()
    arrays["joint_pos"] = arrays["joint_pos"][:3]
    with zipfile.ZipFile(p) as z:
        header = np.load(z.open(f"{HEADER_KEY}.npy"))
    np.savez(tmp_path / "broken.npz", **{HEADER_KEY: header}, **arrays)
    s = inspect_json(tmp_path / "broken.npz", "--validate", code=1)
    assert not s["valid"] and "joint_pos" in s["violations"][0]
    assert field(s, "joint_pos")["shape"] == [3, 2]
    r = CliRunner().invoke(inspect, [str(tmp_path / "broken.npz")])
    assert r.exit_code == 0 and "violation" in r.stderr   # without --validate: described, exit 0


def test_capture_folder_and_its_manifest(tmp_path):
    gt = write_capture(tmp_path / "cap", frames=9, cameras=2)
    s = inspect_json(tmp_path / "cap", "--validate")
    assert s["kind"] == "capture" and s["container"] == "dir" and s["valid"]
    assert [c["id"] for c in s["cameras"]] == gt["ids"]
    det = field(s, "detections/cam0.uvc")
    assert det["shape"] == [9, 21, 3] and det["nan"] == int(np.isnan(gt["uvc"][:, 0]).sum())
    cam = next(x for x in s["time"] if x["channel"] == "camera frames")
    assert cam["frames"] == 9 and np.isclose(cam["rate_hz"], 30.0, rtol=1e-3)
    mocap = next(x for x in s["time"] if x["channel"].startswith("mocap"))
    assert np.isclose(mocap["rate_hz"], 120.0)
    assert field(s, "mocap.position")["unit"] == "m"
    s2 = inspect_json(tmp_path / "cap" / "capture.json", "--validate")
    assert s2["kind"] == "capture" and s2["valid"] and s2["data"]["mocap"] == "mocap.csv"


def test_not_an_artifact(tmp_path):
    (tmp_path / "x.txt").write_text("hello")
    r = CliRunner().invoke(inspect, [str(tmp_path / "x.txt")])
    assert r.exit_code == 2 and "unknown artifact type" in r.stderr
    r = CliRunner().invoke(inspect, [str(tmp_path / "none.mcap")])
    assert r.exit_code == 2 and "does not exist" in r.stderr


def test_json_or_npz_without_a_regrind_header_is_refused(tmp_path):
    """A JSON schema, a plain JSON object or a header-less NPZ: exit 2, one line, even without --validate."""
    from pathlib import Path

    import schemas

    (tmp_path / "plain.json").write_text('{"a": 1}')
    np.savez(tmp_path / "plain.npz", x=np.zeros(3))
    for p in (Path(schemas.__file__).parent / "demo.schema.json", tmp_path / "plain.json", tmp_path / "plain.npz"):
        for extra in ([], ["--json"]):
            r = CliRunner().invoke(inspect, [str(p), *extra])
            lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
            assert r.exit_code == 2 and len(lines) == 1 and "not a regrind artifact" in lines[0], r.output
            assert lines[0].startswith(f"error: {p}") and r.stdout == ""


def test_scene_xml_shows_its_provenance(tmp_path):
    from stages.common.models.scene import build_scene

    p = build_scene("screwdriver", "leap", visual=False).write(tmp_path / "scene.xml")
    s = inspect_json(p, "--validate")
    assert s["kind"] == "scene" and s["container"] == "xml" and s["valid"] and not s["warnings"]
    assert s["provenance"]["stage"] == "scene" and s["provenance"]["config"]["object_scale"] == 1.5
    assert "assets/objects/screwdriver/object.yaml" in [i["path"] for i in s["provenance"]["inputs"]]
    r = CliRunner().invoke(inspect, [str(p)])
    assert r.exit_code == 0 and "stage scene" in r.stdout and "assets/hands/leap/hand.yaml" in r.stdout
    (tmp_path / "plain.xml").write_text("<mujoco/>")
    r = CliRunner().invoke(inspect, [str(tmp_path / "plain.xml")])
    assert r.exit_code == 2 and "not a regrind artifact" in r.stderr
