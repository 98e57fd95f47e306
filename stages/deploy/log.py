"""The run log: a ``deploy_log`` MCAP, streamed while the robot moves so a killed run keeps its data.

Every tick is appended to ``<out>.partial`` (an MCAP stream: header metadata first, then one JSON
message per channel and tick, no chunking, flushed each tick) and kept in memory. ``finish``
writes the validated artifact ``<out>`` (`stages.common.artifacts.write_mcap`: temporary file,
rename) and removes the partial stream; Ctrl-C and SIGTERM end a run through ``finish``. A process
killed outright leaves the partial stream, whose every complete message ``recover`` turns into
the same artifact (``stop_reason: killed``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

import numpy as np

import schemas
from stages.common.artifacts import MCAP_HEADER_RECORD, check_output, make_header, write_mcap
from stages.common.errors import InputError
from stages.common.schema import message_json_schema

KIND = "deploy_log"
SAMPLE_CHANNELS = ("/mocap/natnet",)  # rows at their source's rate; every other channel has one row per tick


def partial_path(out: str | Path) -> Path:
    out = Path(out)
    return out.with_name(out.name + ".partial")


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        if v.dtype.kind == "f":
            obj = v.astype(object)
            obj[~np.isfinite(v)] = None
            return obj.tolist()
        return v.tolist()
    if isinstance(v, (np.floating, float)):
        return None if not np.isfinite(v) else float(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


class LogWriter:
    def __init__(self, out: str | Path, prov: dict, meta: Mapping[str, Any], force: bool = False):
        from mcap.writer import Writer

        self.out = Path(out)
        check_output(self.out, force, ".mcap", kind="deploy_log")
        self.partial = partial_path(self.out)
        self.prov, self.meta, self.force = prov, dict(meta), force
        self.schema = schemas.load(KIND)
        self.rows: dict[str, list[dict]] = {}
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.partial, "wb")
        self._w = Writer(self._f, use_chunking=False, use_summary_offsets=False, use_statistics=False)
        self._w.start(profile="", library="regrind deploy")
        self._w.add_metadata(MCAP_HEADER_RECORD, {"json": json.dumps(make_header(KIND, prov, self.meta), sort_keys=True)})
        self._channels: dict[str, int] = {}
        self._seq = 0
        self.closed = False

    def _channel(self, topic: str) -> int:
        if topic not in self._channels:
            spec = self.schema["channels"][topic]
            sid = self._w.register_schema(name=f"regrind.{KIND}{topic.replace('/', '.')}", encoding="jsonschema",
                                          data=json.dumps(message_json_schema(spec)).encode())
            self._channels[topic] = self._w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        return self._channels[topic]

    def write(self, topic: str, row: Mapping[str, Any]) -> None:
        row = dict(row)
        row.setdefault("frame", len(self.rows.get(topic, [])))
        self.rows.setdefault(topic, []).append(row)
        stamp = max(int(round(float(row["t"]) * 1e9)), 0)
        msg = json.dumps({k: _jsonable(v) for k, v in row.items()}).encode()
        self._w.add_message(self._channel(topic), log_time=stamp, data=msg, publish_time=stamp, sequence=self._seq)
        self._seq += 1

    def flush(self) -> None:
        self._f.flush()

    def finish(self, meta_update: Mapping[str, Any] | None = None) -> Path:
        """Write the artifact ``out`` (validated) and drop the partial stream."""
        if self.closed:
            return self.out
        self.closed = True
        self._w.finish()
        self._f.close()
        meta = dict(self.meta, **(meta_update or {}))
        write_mcap(self.out, KIND, stack_rows(self.rows), self.prov, meta, force=True)
        self.partial.unlink(missing_ok=True)
        return self.out


def stack_rows(rows: Mapping[str, list[dict]]) -> dict[str, dict[str, np.ndarray]]:
    """{topic: [row, ...]} -> {topic: {field: array stacked over rows}}; None (JSON null) -> NaN."""
    return {topic: {k: _column([m[k] for m in msgs]) for k in msgs[0]} for topic, msgs in rows.items() if msgs}


def _column(vals: list) -> np.ndarray:
    first = vals[0]
    if isinstance(first, (str, np.str_)):
        return np.asarray(vals, dtype=str)
    if isinstance(first, (bool, np.bool_)):
        return np.asarray(vals, dtype=bool)
    if isinstance(first, (int, np.integer)):
        return np.asarray(vals, dtype=np.int64)
    return np.array([np.asarray(v, dtype=object) if isinstance(v, list) else v for v in vals],
                    dtype=object).astype(np.float64) if any(isinstance(v, list) or v is None for v in vals) \
        else np.asarray(vals, dtype=np.float64)


def recover(partial: str | Path, out: str | Path, force: bool = False) -> tuple[Path, int]:
    """A complete ``deploy_log`` from a partial stream left by a killed run: every message that
    was written in full, ``meta.stop_reason = killed``. Returns (path, ticks)."""
    from mcap.records import Channel, Message, Metadata
    from mcap.stream_reader import StreamReader

    partial, out = Path(partial), Path(out)
    if not partial.is_file():
        raise InputError(partial, None, "does not exist (a run's .partial log stream)")
    check_output(out, force, ".mcap", inputs=[partial], kind="deploy_log")
    header, topics, rows = None, {}, {}
    with open(partial, "rb") as f:
        try:
            for rec in StreamReader(f, skip_magic=False).records:
                if isinstance(rec, Metadata) and rec.name == MCAP_HEADER_RECORD:
                    header = json.loads(rec.metadata["json"])
                elif isinstance(rec, Channel):
                    topics[rec.id] = rec.topic
                elif isinstance(rec, Message) and rec.channel_id in topics:
                    rows.setdefault(topics[rec.channel_id], []).append(json.loads(rec.data))
        except Exception:  # noqa: BLE001 - the stream ends inside a record: keep what came before
            pass
    if header is None or header.get("schema", {}).get("name") != KIND:
        raise InputError(partial, MCAP_HEADER_RECORD, "is missing: not a regrind-deploy log stream")
    ticks = rows.get("/deploy/tick", [])
    if not ticks:
        raise InputError(partial, "/deploy/tick", "holds no complete tick")
    # the last tick may have only some of its once-a-tick channels; sample streams keep every row
    n = min(len(v) for k, v in rows.items() if k not in SAMPLE_CHANNELS)
    rows = {k: v if k in SAMPLE_CHANNELS else v[:n] for k, v in rows.items()}
    meta = dict(header.get("meta", {}), stop_reason="killed")
    meta.setdefault("summary", {})["ticks"] = n
    write_mcap(out, KIND, stack_rows(rows), header["provenance"], meta, force=force)
    return out, n
