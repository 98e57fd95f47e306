"""Checking data against a schema file (see `schemas/__init__.py` for the format)."""

from __future__ import annotations

import math
import re
from typing import Any, Mapping

import jsonschema
import numpy as np

from .errors import SchemaError

_DTYPE_KINDS = {"float": "fc", "int": "iu", "bool": "b", "str": "USO"}

# ``"format": "task"`` in a meta schema: a task of the registry (a new task module needs no schema edit)
_FORMATS = jsonschema.FormatChecker()


@_FORMATS.checks("task")
def _is_task(value: Any) -> bool:
    from .pairs import tasks

    return not isinstance(value, str) or value in tasks()  # a non-string is the "type" keyword's to refuse


def _finite_within(keyword_check):
    """A bound keyword that also refuses NaN and infinities: JSON as Python reads it admits NaN,
    which compares false with every bound and so passed ``"minimum": 0, "maximum": 1``."""

    def check(validator, bound, instance, schema):
        if isinstance(instance, float) and not math.isfinite(instance):
            yield jsonschema.ValidationError(f"{instance} is not a finite number (expected one within its bounds)")
            return
        yield from keyword_check(validator, bound, instance, schema)

    return check


_BASE = jsonschema.Draft202012Validator
_Validator = jsonschema.validators.extend(_BASE, {
    k: _finite_within(_BASE.VALIDATORS[k]) for k in ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum")})


def validate(instance: Any, schema: Mapping[str, Any], format_checker: jsonschema.FormatChecker | None = None) -> None:
    """``jsonschema.validate`` for regrind's schemas (draft 2020-12), where a bounded number must
    also be finite; raises ``jsonschema.ValidationError`` (the most relevant one, as jsonschema's)."""
    error = jsonschema.exceptions.best_match(_Validator(schema, format_checker=format_checker).iter_errors(instance))
    if error is not None:
        raise error


def major(version: str) -> int:
    return int(str(version).split(".")[0])


def check_version(source: str, schema: dict, found_name: str, found_version: str) -> None:
    if found_name != schema["name"]:
        raise SchemaError(source, "schema.name", f"is '{found_name}', expected a '{schema['name']}' artifact")
    if not isinstance(found_version, str) or not re.fullmatch(r"\d+(\.\d+)*", found_version):
        raise SchemaError(source, "schema.version", f"is {found_version!r}, expected a version string "
                          f"such as '{schema['version']}'")
    if major(found_version) != major(schema["version"]):
        raise SchemaError(
            source,
            "schema.version",
            f"{found_version} has unknown major version (this regrind reads {schema['name']} "
            f"{major(schema['version'])}.x)",
        )


def check_fields(
    source: str,
    specs: Mapping[str, dict],
    data: Mapping[str, np.ndarray],
    prefix: str = "",
    dims: dict[str, int] | None = None,
) -> dict[str, int]:
    """Check arrays against field specs; returns the bound dimension symbols.

    Raises SchemaError naming the first offending field.
    """
    dims = {} if dims is None else dims
    for name, spec in specs.items():
        label = f"{prefix}{name}"
        if name not in data:
            if spec.get("required", True):
                raise SchemaError(source, label, "is missing")
            continue
        arr = np.asarray(data[name])
        want = spec.get("shape", [])
        if arr.ndim != len(want):
            raise SchemaError(source, label, f"has shape {arr.shape}, expected {_fmt_shape(want)}")
        for axis, (have, w) in enumerate(zip(arr.shape, want, strict=True)):
            if isinstance(w, int):
                if have != w:
                    raise SchemaError(source, label, f"has shape {arr.shape}, expected {_fmt_shape(want)}")
            else:
                bound = dims.setdefault(w, have)
                if bound != have:
                    raise SchemaError(
                        source, label, f"has {have} along axis {axis} ('{w}'), other fields have {bound}"
                    )
        kind = spec.get("dtype")
        if kind and arr.size and arr.dtype.kind not in _DTYPE_KINDS[kind]:
            raise SchemaError(source, label, f"has dtype {arr.dtype}, expected {kind}")
        if kind == "float" and arr.size:
            if not spec.get("nullable", False) and not np.all(np.isfinite(arr)):
                bad = np.argwhere(~np.isfinite(arr))[0].tolist()
                raise SchemaError(source, label, f"has a NaN/inf value at index {bad}")
            lo_hi = spec.get("range")
            if lo_hi is not None:
                finite = arr[np.isfinite(arr)]
                if finite.size and (finite.min() < lo_hi[0] or finite.max() > lo_hi[1]):
                    unit = spec.get("unit", "")
                    raise SchemaError(
                        source,
                        label,
                        f"values span [{finite.min():.4g}, {finite.max():.4g}] {unit}, outside the plausible "
                        f"range [{lo_hi[0]}, {lo_hi[1]}] {unit} (wrong units, e.g. millimetres labelled as metres?)",
                    )
        if spec.get("unit_quaternion") and kind == "float" and arr.size:
            # a quaternion is a rotation only at unit norm: an all-zero one (a placeholder) or one
            # in other units would otherwise reach scipy's or MuJoCo's conversions downstream
            norm = np.linalg.norm(arr.astype(np.float64), axis=-1)
            bad = np.isfinite(norm) & (np.abs(norm - 1.0) > 1e-2)
            if bad.any():
                at = np.argwhere(bad)[0].tolist()
                raise SchemaError(source, label, f"has a quaternion of norm {norm[tuple(at)]:.4g} at index {at}, "
                                  "expected unit quaternions (wxyz)")
        if spec.get("monotonic") and arr.size > 1:
            d = np.diff(arr.astype(np.float64))
            if not np.all(d > 0):
                i = int(np.argmax(~(d > 0)))
                raise SchemaError(
                    source, label, f"is not strictly increasing (index {i}: {arr[i].item()!r} -> {arr[i + 1].item()!r})"
                )
    return dims


def check_dims(source: str, schema: dict, dims: Mapping[str, int], meta: Any) -> None:
    """The schema's ``dims_min`` (a dimension's least size, e.g. two frames for a motion) and
    ``meta_index`` (a meta integer that indexes a dimension, e.g. ``pickup_index`` into ``T``)."""
    for dim, least in schema.get("dims_min", {}).items():
        if dim in dims and dims[dim] < least:
            raise SchemaError(source, None, f"has {dims[dim]} along its fields' '{dim}' axis, expected at least {least}")
    if not isinstance(meta, dict):
        return
    for key, dim in schema.get("meta_index", {}).items():
        value = meta.get(key)
        if dim in dims and isinstance(value, int) and not isinstance(value, bool) and not 0 <= value < dims[dim]:
            raise SchemaError(source, f"meta.{key}", f"is {value}, expected an index along the fields' '{dim}' "
                              f"axis (0..{dims[dim] - 1})")


def check_meta(source: str, schema: dict, meta: Any) -> None:
    meta_schema = schema.get("meta")
    if meta_schema is None:
        return
    try:
        validate(meta, meta_schema, format_checker=_FORMATS)
    except jsonschema.ValidationError as e:
        path = ".".join(str(p) for p in e.absolute_path) or "(root)"
        message = e.message
        if e.validator == "format" and e.validator_value == "task":
            from .pairs import tasks

            message = f"unknown task {e.instance!r}; expected one of {', '.join(tasks())}"
        raise SchemaError(source, f"meta.{path}", message) from None


def message_json_schema(channel_spec: dict) -> dict:
    """JSON Schema of one MCAP message, derived from the channel's field specs."""

    def leaf(spec: dict) -> dict:
        kind = spec.get("dtype", "float")
        scalar: dict = {"float": {"type": ["number", "null"] if spec.get("nullable") else "number"},
                        "int": {"type": "integer"}, "bool": {"type": "boolean"}, "str": {"type": "string"}}[kind]
        node = dict(scalar)
        for dim in reversed(spec.get("shape", [])):
            node = {"type": "array", "items": node} | ({"minItems": dim, "maxItems": dim} if isinstance(dim, int) else {})
        if "unit" in spec:
            node["description"] = f"[{spec['unit']}] " + spec.get("description", "")
        return node

    fields = channel_spec["fields"]
    return {
        "type": "object",
        "properties": {k: leaf(v) for k, v in fields.items()},
        "required": [k for k, v in fields.items() if v.get("required", True)],
    }


def _fmt_shape(shape: list) -> str:
    return "(" + ", ".join(str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
