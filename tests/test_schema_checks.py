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
