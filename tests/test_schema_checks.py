"""The schema checks beyond shapes and dtypes: a version that is not a version string, quaternions
of other than unit norm, a motion of fewer than two frames, a meta index past the frames, and
headers that are not mappings, each one line naming the file and the field."""

import json

import numpy as np
import pytest
from click.testing import CliRunner
from test_render import _reference

from stages.common.artifacts import HEADER_KEY, provenance, read_npz, write_npz
from stages.common.errors import SchemaError
from stages.inspect.cli import main as inspect


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    from stages.common.models.scene import build_scene

    arrays, meta = _reference(build_scene("scissors", "leap", visual=False), 6)
    path = write_npz(tmp_path_factory.mktemp("schema") / "reference.npz", "reference", arrays,
                     provenance("test", {}, [], 0), meta)
    return path, arrays, meta


def _edited(reference, tmp_path, name, arrays=None, meta=None, header=None):
    """A copy of the reference with some arrays, meta entries or header entries replaced."""
    path, arrays0, meta0 = reference
    with np.load(path) as z:
        doc = json.loads(str(z[HEADER_KEY]))
        data = {k: z[k] for k in z.files if k != HEADER_KEY}
    data.update(arrays or {})
    doc["meta"].update(meta or {})
    doc.update(header or {})
    out = tmp_path / name
    np.savez(out, **data, **{HEADER_KEY: np.array(json.dumps(doc))})
    return out


def _inspect_line(path):
    r = CliRunner().invoke(inspect, [str(path), "--validate"])
    lines = [s for s in r.output.splitlines() if s.startswith("error:")]
    assert r.exit_code != 0 and len(lines) == 1, r.output
    return lines[0]


def test_the_unedited_reference_reads(reference):
    assert read_npz(reference[0], "reference").meta["pickup_index"] == 0


@pytest.mark.parametrize("edit, field, message", [
    (dict(header={"schema": {"name": "reference", "version": "abc"}}), "schema.version",
     "is 'abc', expected a version string"),
    (dict(header={"schema": {"name": "reference", "version": None}}), "schema.version", "is None"),
    (dict(arrays={"object_quat": np.zeros((6, 4))}), "object_quat", "has a quaternion of norm 0 at index [0]"),
    (dict(arrays={"wrist_quat": np.tile([2.0, 0, 0, 0], (6, 1))}), "wrist_quat", "of norm 2 at index [0]"),
    (dict(meta={"pickup_index": 5000}), "meta.pickup_index", "is 5000, expected an index along the fields' 'T' axis (0..5)"),
    (dict(meta={"use_index": 6}), "meta.use_index", "(0..5)"),
])
def test_bad_reference_is_one_line(reference, tmp_path, edit, field, message):
    path = _edited(reference, tmp_path, "bad.npz", **edit)
    with pytest.raises(SchemaError) as e:
        read_npz(path, "reference")
    assert e.value.field == field and message in str(e.value)
    line = _inspect_line(path)
    assert "bad.npz" in line and field in line and message in line


def test_one_frame_is_not_a_motion(reference, tmp_path):
    path, arrays, meta = reference
    cut = {k: v[:1] for k, v in arrays.items()}
    short = _edited(reference, tmp_path, "short.npz", arrays=cut, meta={"use_index": 0})
    with pytest.raises(SchemaError, match=r"short\.npz: has 1 along its fields' 'T' axis, expected at least 2"):
        read_npz(short, "reference")


@pytest.mark.parametrize("text", ['{"schema": ["reference", "1.0.0"], "data": {}}', '{"schema": "evaluation"}', "[1, 2]"])
def test_json_header_that_is_not_a_mapping(tmp_path, text):
    path = tmp_path / "e.json"
    path.write_text(text)
    assert "is not a regrind artifact" in _inspect_line(path) or "not a JSON object" in _inspect_line(path)


def test_json_that_is_not_utf8(tmp_path):
    path = tmp_path / "e.json"
    path.write_bytes(b"\xff\xfe{}")
    assert "e.json: is not valid UTF-8 JSON" in _inspect_line(path)


def _evaluation(tmp_path, **data):
    from stages.common.artifacts import write_json

    n = 2
    doc = dict(num_episodes=n, success_rate=0.5, keypoint_error_mean_m=0.004, keypoint_error_median_m=0.003,
               keypoint_error_p95_m=0.009, episode_length_mean_s=2.0, ends={"keypoint_error": 1},
               episode_success=[True, False], episode_termination=["time_limit", "keypoint_error"],
               episode_length_steps=[60, 30], episode_keypoint_error_mean_m=[0.003, 0.005], episode_reward=[1.0, 0.5])
    path = write_json(tmp_path / "evaluation.json", "evaluation", doc, provenance("test", {}, [], 0),
                      {"task": "scissors", "hand": "leap", "policy": "zero-residual", "settings": "evaluation"})
    text = path.read_text()
    for key, value in data.items():  # edited as a user's script would, past the writer's checks
        text = text.replace(f'"{key}": {json.dumps(doc[key])}', f'"{key}": {value}')
    path.write_text(text)
    return path


def test_written_evaluation_reads(tmp_path):
    from stages.common.artifacts import read_json

    assert read_json(_evaluation(tmp_path), "evaluation").data["success_rate"] == 0.5


@pytest.mark.parametrize("field, value", [("success_rate", "NaN"), ("keypoint_error_mean_m", "Infinity"),
                                          ("success_rate", "1.5")])
def test_bounded_number_that_is_not_finite_or_within(tmp_path, field, value):
    """JSON as Python reads it admits NaN, which compares false with every bound: a NaN success
    rate passed a schema of "minimum": 0, "maximum": 1."""
    from stages.common.artifacts import read_json

    path = _evaluation(tmp_path, **{field: value})
    assert f'"{field}": {value}' in path.read_text()
    with pytest.raises(SchemaError) as e:
        read_json(path, "evaluation")
    assert e.value.field == f"data.{field}"
    line = _inspect_line(path)
    assert "evaluation.json" in line and f"data.{field}" in line


def test_evaluation_of_episodes_that_all_diverged_at_once_is_written(tmp_path):
    """With no finite keypoint error at all the summary's errors are null, not NaN, and the
    report still writes and reads (the schema refuses NaN where it bounds a number)."""
    from stages.common.artifacts import read_json, write_json
    from stages.evaluate.evaluate import Rollouts, summarize

    r = Rollouts(keypoint_error=np.full((2, 3), np.nan), length=np.array([1, 1]), success=np.array([False, False]),
                 termination=np.array(["nan", "nan"]), reward=np.zeros(2), dt=0.033)
    summary = summarize(r)
    assert summary["keypoint_error_mean_m"] is None and summary["ends"]["nan"] == 2
    path = write_json(tmp_path / "evaluation.json", "evaluation", summary, provenance("test", {}, [], 0),
                      {"task": "scissors", "hand": "leap", "policy": "p.npz", "settings": "evaluation"})
    assert read_json(path, "evaluation").data["keypoint_error_p95_m"] is None


def test_evaluation_reports_the_error_per_phase(tmp_path):
    """summarize's keypoint_error_by_phase: the steps that tracked frames before the pickup, from it
    to the use, and in the use, each phase's mean of them; written and read back by the schema."""
    from stages.common.artifacts import read_json, write_json
    from stages.evaluate.evaluate import Rollouts, summarize

    ref_index = np.array([[0, 2, 4, 6, 8], [1, 3, 5, -1, -1]])
    err = np.array([[1, 1, 3, 5, 5], [1, 3, 3, np.nan, np.nan]]) * 1e-3
    r = Rollouts(keypoint_error=err, length=np.array([5, 3]), success=np.array([True, False]),
                 termination=np.array(["", "keypoint_error"]), reward=np.ones(2), dt=0.033,
                 ref_index=ref_index, pickup_index=2, use_index=6, num_frames=10)
    path = write_json(tmp_path / "evaluation.json", "evaluation", summarize(r), provenance("test", {}, [], 0),
                      {"task": "scissors", "hand": "leap", "policy": "p.npz", "settings": "evaluation"})
    got = read_json(path, "evaluation").data["keypoint_error_by_phase"]
    assert {k: (v["frames"], v["steps"]) for k, v in got.items()} == {
        "before_pickup": ([0, 2], 2), "pickup_to_use": ([2, 6], 4), "use": ([6, 10], 2)}
    np.testing.assert_allclose([got[k]["mean_m"] for k in ("before_pickup", "pickup_to_use", "use")],
                               [1e-3, 2.5e-3, 5e-3], rtol=1e-12)
