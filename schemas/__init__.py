"""Versioned schemas, one JSON file per artifact kind (`<name>.schema.json`).

A schema file describes one artifact kind in a small declarative form that the artifact library
checks (`stages.common.schema`):

- ``name``, ``version`` (semver; readers reject an unknown major), ``container`` (mcap|npz|json|dir);
- ``arrays`` (npz) or ``channels`` (mcap, each with ``fields``): per field its ``shape`` (ints or
  dimension symbols such as ``"T"`` that must agree), ``dtype`` (float|int|bool|str), ``unit`` (SI),
  ``range`` (plausible values; catches millimetres labelled as metres), ``required``, ``monotonic``,
  ``measurement`` (a wall-clock value that differs between identical runs: left out of the sha256
  that provenance records for this artifact, `stages.common.artifacts.input_record`),
  ``unit_quaternion`` (the last axis holds wxyz quaternions of unit norm, within 1e-2; NaN rows of a
  nullable field are left alone);
- ``dims_min`` (npz): a dimension's least size, e.g. ``{"T": 2}``: a motion has two frames or more;
- ``meta_index`` (npz): a meta integer that indexes a dimension, e.g. ``{"pickup_index": "T"}``;
- ``meta``: a JSON Schema for the header's free-form ``meta`` object;
- ``data`` (json): a JSON Schema for the document's ``data``.

The JSON Schemas are draft 2020-12 with one addition: a number under ``minimum``, ``maximum`` or
their exclusive forms must also be finite. Python reads ``NaN`` and ``Infinity`` in JSON, and NaN
compares false with every bound, so a hand-edited ``"success_rate": NaN`` would pass ``[0, 1]``.
The writers put ``null`` where a value is not finite, and a schema lets ``null`` through where
that can happen.

For MCAP the JSON Schema of each channel's messages is derived from ``fields`` and registered in
the file, so any MCAP tool can decode it.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

SCHEMA_DIR = Path(__file__).resolve().parent


def available() -> list[str]:
    return sorted(p.name.removesuffix(".schema.json") for p in SCHEMA_DIR.glob("*.schema.json"))


@lru_cache(maxsize=None)
def _load(name: str) -> str:
    path = SCHEMA_DIR / f"{name}.schema.json"
    if not path.exists():
        raise KeyError(f"unknown schema '{name}'; available: {', '.join(available())}")
    return path.read_text()


def load(name: str) -> dict:
    """The schema dict for an artifact kind (a fresh copy each call)."""
    return json.loads(_load(name))
