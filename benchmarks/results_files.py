"""Result files of the benchmarks: one device slug for every file name, and the env rows' merge
(shared by the benchmarks and merge_results.py, which import this module and not each other)."""

from __future__ import annotations

import json
import re
from pathlib import Path


def slug(kind: str) -> str:
    """A device name as a file-name part (``NVIDIA H100 80GB HBM3`` -> ``nvidia_h100_80gb_hbm3``)."""
    return re.sub(r"[^A-Za-z0-9]+", "_", kind).strip("_").lower()


def write_results(out: Path, doc: dict, rows: list[dict]) -> None:
    """Merge ``rows`` into ``out`` (same device only): a row replaces the earlier one of the same
    pair, tag and env count, so separate runs (a pair at a time, tuning variants) add up."""
    old_rows = []
    if out.exists():
        try:
            old = json.loads(out.read_text())
            if old.get("device") == doc["device"]:
                old_rows = old.get("results", [])
        except json.JSONDecodeError:
            pass
    key = lambda r: (r["pair"], r.get("tag", "default"), r["num_envs"])  # noqa: E731
    new_keys = {key(r) for r in rows}
    write_json(out, dict(doc, results=[r for r in old_rows if key(r) not in new_keys] + rows))


def write_json(out: Path, doc: dict) -> None:
    """``doc`` as indented JSON at ``out``, through a temp file renamed into place."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n")
    tmp.replace(out)
