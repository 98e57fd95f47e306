"""What an artifact holds: header, fields with shapes/units/statistics, time span; and its violations.

`summarize` reads a file leniently (header and raw data, no schema checks) so that even an
artifact that breaks its schema can be described; `validate` runs every check a reader would
(the artifact library, plus the demo time base and a capture folder's files) and returns the
violations, with input files whose sha256 no longer matches the provenance as warnings.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

import schemas

from ..common.artifacts import (
    HEADER_KEY,
    MCAP_HEADER_RECORD,
    input_changed,
    parse_npz_header,
    read_artifact,
    sha256_of,
)
from ..common.errors import InputError, RegrindError, one_line


def _container(path: Path) -> str:
    if path.is_dir():
        return "dir"
    return {".npz": "npz", ".mcap": "mcap", ".json": "json", ".xml": "xml"}.get(path.suffix.lower(), "unknown")


def _as_float(values: list) -> np.ndarray | None:
    try:
        arr = np.array(values, dtype=object)
        if arr.dtype == object:
            arr = np.where(arr == None, np.nan, arr)  # noqa: E711
        return arr.astype(np.float64)
    except (TypeError, ValueError):
        return None


def field_stats(name: str, arr: np.ndarray, spec: dict | None = None) -> dict:
    """Shape, dtype, unit and min/max/mean over finite values, NaN count."""
    arr = np.asarray(arr)
    spec = spec or {}
    out: dict[str, Any] = {"name": name, "shape": list(arr.shape), "dtype": str(arr.dtype), "unit": spec.get("unit"),
                           "min": None, "max": None, "mean": None, "nan": 0}
    if arr.dtype.kind in "fiub" and arr.size:
        x = arr.astype(np.float64)
        finite = np.isfinite(x)
        out["nan"] = int((~finite).sum())
        if finite.any():
            out["min"], out["max"], out["mean"] = float(x[finite].min()), float(x[finite].max()), float(x[finite].mean())
    return out


def _time_span(name: str, t: np.ndarray) -> dict:
    t = np.asarray(t, dtype=np.float64)
    span = {"channel": name, "frames": int(len(t)), "start_s": None, "end_s": None, "duration_s": None, "rate_hz": None}
    if len(t):
        span.update(start_s=float(np.nanmin(t)), end_s=float(np.nanmax(t)))
        span["duration_s"] = span["end_s"] - span["start_s"]
        if len(t) > 1 and span["duration_s"] > 0:
            span["rate_hz"] = (len(t) - 1) / span["duration_s"]
    return span


def _schema(kind: str | None) -> dict:
    try:
        return schemas.load(kind) if kind else {}
    except KeyError:
        return {}


def _schema_name(header: Any) -> str | None:
    """The header's ``schema.name``, or None where the header or its schema is not a mapping (a
    damaged or foreign file: reported below as not a regrind artifact, never a traceback)."""
    schema = header.get("schema") if isinstance(header, dict) else None
    return schema.get("name") if isinstance(schema, dict) else None


def _mcap_raw(path: Path) -> tuple[dict, dict[str, list[dict]]]:
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            header = {}
            for rec in reader.iter_metadata():
                if rec.name == MCAP_HEADER_RECORD:
                    header = json.loads(rec.metadata["json"])
            rows: dict[str, list[dict]] = {}
            for _, channel, message in reader.iter_messages(log_time_order=False):
                rows.setdefault(channel.topic, []).append(json.loads(message.data))
    except Exception as e:
        raise InputError(path, None, f"is not a complete MCAP file (truncated or damaged: {type(e).__name__}: {e})") from None
    return header, rows


def summarize(path: str | Path) -> dict:
    """A JSON-ready description of any regrind artifact (npz, mcap, json, capture folder)."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, None, "does not exist")
    container = _container(path)
    fields: list[dict] = []
    times: list[dict] = []
    extra: dict[str, Any] = {}
    if container == "mcap":
        header, rows = _mcap_raw(path)
        schema = _schema(_schema_name(header))
        for topic in sorted(rows):
            msgs = rows[topic]
            specs = schema.get("channels", {}).get(topic, {}).get("fields", {})
            names = sorted({k for m in msgs for k in m}, key=lambda k: (k not in ("t", "frame"), k))
            for n in names:
                arr = _as_float([m.get(n) for m in msgs])
                if arr is None:
                    continue
                stats = field_stats(f"{topic}.{n}", arr, specs.get(n))
                if n in specs and specs[n].get("dtype", "float") != "float":
                    stats["dtype"] = specs[n]["dtype"]
                fields.append(stats)
                if n == "t":
                    times.append(_time_span(topic, arr))
    elif container == "npz":
        import zipfile

        if not zipfile.is_zipfile(path):  # np.load would try it as a pickle and suggest allow_pickle
            raise InputError(path, None, "is not an NPZ file (not a zip archive: truncated, or another kind of file)")
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except Exception as e:
            raise InputError(path, None, f"is not a readable NPZ file ({type(e).__name__}: {e})") from None
        header = parse_npz_header(path, arrays.pop(HEADER_KEY)) if HEADER_KEY in arrays else {}
        schema = _schema(_schema_name(header))
        specs = schema.get("arrays", {})
        for n in sorted(arrays):
            fields.append(field_stats(n, arrays[n], specs.get(n)))
        if "t" in arrays:
            times.append(_time_span("t", arrays["t"]))
    elif container in ("json", "dir"):
        doc_path = path / "capture.json" if container == "dir" else path
        if not doc_path.exists():
            raise InputError(path, None, "is a folder without capture.json (not a capture folder)")
        try:
            doc = json.loads(doc_path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise InputError(doc_path, None, f"is not valid UTF-8 JSON ({e})") from None
        if not isinstance(doc, dict):
            raise InputError(doc_path, None, "is not a JSON object (not a regrind artifact)")
        header = {k: v for k, v in doc.items() if k != "data"}
        schema = _schema(_schema_name(header))
        data = doc.get("data")
        if isinstance(data, dict):
            extra["data"] = {k: (v if isinstance(v, (str, int, float, bool)) or v is None else
                                 f"<{type(v).__name__} of {len(v)}>") for k, v in data.items()}
        if container == "dir" or _schema_name(header) == "capture":
            cap_fields, cap_times, cap_extra = _capture_summary(doc_path.parent)
            fields += cap_fields
            times += cap_times
            extra.update(cap_extra)
    elif container == "xml":
        header = _scene_header(path)
        schema = {"title": "task-hand scene MJCF (regrind-scene)"}
    else:
        raise InputError(path, None, "unknown artifact type; expected .npz, .mcap, .json, a scene .xml or a capture folder")
    name = _schema_name(header)
    if not isinstance(name, str) or not name:
        raise InputError(path, None, "is not a regrind artifact (no header with schema.name; "
                                     "expected a file written by a regrind stage)")
    meta = dict(header["meta"]) if isinstance(header.get("meta"), dict) else {}
    if isinstance(meta.get("calibration"), dict):
        cams = meta["calibration"].get("cameras", [])
        meta["calibration"] = f"<{len(cams)} cameras: {', '.join(str(c.get('id')) for c in cams)}>"
    return {
        "path": str(path),
        "container": container,
        "kind": header.get("schema", {}).get("name"),
        "version": header.get("schema", {}).get("version"),
        "title": schema.get("title"),
        "provenance": header.get("provenance"),
        "meta": meta,
        "fields": fields,
        "time": times,
        **extra,
    }


def _scene_header(path: Path) -> dict:
    """The provenance comment of a scene MJCF written by regrind-scene ({} when absent)."""
    from ..common.models.scene import header_info

    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            text = f.read(65536)
    except OSError as e:
        raise InputError(path, None, f"cannot be read ({e.strerror})") from None
    return header_info(text) or {}


def _validate_scene(path: Path, warnings: list[str]) -> None:
    """A scene MJCF: its header, that MuJoCo loads it, and whether its asset files changed."""
    import mujoco

    from ..common.models.scene import resolve_portable_path

    header = _scene_header(path)
    if header.get("schema", {}).get("name") != "scene":
        raise InputError(path, None, "is not a regrind scene (no regrind-header comment)")
    try:
        mujoco.MjModel.from_xml_path(str(path))
    except Exception as e:  # noqa: BLE001
        raise InputError(path, None, f"does not load in MuJoCo: {one_line(e)}") from None
    for inp in header.get("provenance", {}).get("inputs", []) or []:
        p = resolve_portable_path(str(inp.get("path", "")))
        if not p.exists():
            warnings.append(f"asset {inp.get('path')} is missing here")
        elif inp.get("sha256") and sha256_of(p) != inp["sha256"]:
            warnings.append(f"asset {inp.get('path')} has changed since this scene was written (sha256 mismatch)")


def _capture_summary(folder: Path) -> tuple[list[dict], list[dict], dict]:
    """Cameras, detections and mocap of a capture folder (empty when it cannot be read; `validate`
    reports why)."""
    from ..common.capture import read_capture

    try:
        cap = read_capture(folder)
    except RegrindError:
        return [], [], {}
    fields, times = [], [_time_span("camera frames", cap.t)]
    for j, cam in enumerate(cap.cameras):
        fields.append(field_stats(f"detections/{cam['id']}.uvc", cap.uvc[:, j], {"unit": "px, px, 1"}))
    m = cap.mocap
    fields += [field_stats("mocap.position", m.position, {"unit": "m"}),
               field_stats("mocap.quaternion", m.quaternion, {}),]
    if m.joint is not None:
        fields.append(field_stats("mocap.joint", m.joint, {"unit": "rad"}))
    times.append(_time_span("mocap (mocap clock)", m.time))
    cams = [{"id": c["id"], "image_size": c["image_size"], "fx": c["K"][0][0]} for c in cap.cameras]
    return fields, times, {"cameras": cams, "mocap_rigid_body": m.rigid_body}


def validate(path: str | Path) -> tuple[list[str], list[str]]:
    """(violations, warnings) of an artifact: schema, kind, version, fields, shapes, units, demo time
    base, a capture folder's calibration/detections/mocap; inputs whose sha256 changed are warnings."""
    path = Path(path)
    violations: list[str] = []
    warnings: list[str] = []
    try:
        if _container(path) == "xml":
            _validate_scene(path, warnings)
            return violations, warnings
        art = read_artifact(path)
        if art.kind == "demo":
            from ..common.demo import read_demo

            read_demo(path)
        if art.kind == "capture":
            from ..common.capture import interpolate_mocap, read_capture

            cap = read_capture(path)
            interpolate_mocap(cap.mocap, cap.mocap_offset_s, cap.t, cap.folder / cap.data["mocap"])
        for inp in art.provenance.get("inputs", []) or []:
            p = Path(inp.get("path", ""))
            if p.exists() and inp.get("sha256") and input_changed(inp, p):
                warnings.append(f"input {p} has changed since this artifact was made (sha256 mismatch)")
    except RegrindError as e:
        violations.append(str(e))
    return violations, warnings
