"""OptiTrack Motive CSV exports of rigid bodies (as Motive's "Export Tracking Data" writes them).

Layout::

    Format Version,1.23,Take Name,...,Capture Frame Rate,120.000000,...,Rotation Type,Quaternion,Length Units,Millimeters,...
    <blank>
    ,Type,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,...
    ,Name,<body>,<body>,...
    ,ID,1,1,...
    ,,Rotation,Rotation,Rotation,Rotation,Position,Position,Position,...
    Frame,Time (Seconds),X,Y,Z,W,X,Y,Z,...
    0,0.000000,...

The first row holds key,value pairs. Each data column is described by the header rows above the
``Frame`` row (type, name, id, kind, component). Quaternions are X Y Z W (converted to wxyz),
positions are in the export's ``Length Units`` (converted to metres); an untracked frame has empty
cells. An articulated object adds a column whose header says ``Joint Angle`` (degrees, unless the
header says rad).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError
from .input_checks import MAX_ABS_METRES, check_timestamps

LENGTH_UNITS = {"meters": 1.0, "metres": 1.0, "m": 1.0, "centimeters": 0.01, "centimetres": 0.01, "cm": 0.01,
                "millimeters": 0.001, "millimetres": 0.001, "mm": 0.001}


@dataclass
class MocapTrack:
    """One rigid body over time: times [s] (N,), position [m] (N, 3), quaternion wxyz (N, 4),
    joint angle [rad] (N,) or None; NaN rows where the body was not tracked."""

    time: np.ndarray
    position: np.ndarray
    quaternion: np.ndarray
    joint: np.ndarray | None
    rigid_body: str
    info: dict = field(default_factory=dict)

    @property
    def tracked(self) -> np.ndarray:
        ok = np.all(np.isfinite(self.position), -1) & np.all(np.isfinite(self.quaternion), -1)
        if self.joint is not None:
            ok &= np.isfinite(self.joint)
        return ok


def _cell(row: list[str], i: int) -> str:
    return row[i].strip() if i < len(row) else ""


def read_motive_csv(path: str | Path, rigid_body: str | None = None) -> MocapTrack:
    path = Path(path)
    if not path.exists():
        raise InputError(path, None, "does not exist")
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise InputError(path, None, f"is not a readable CSV file ({e})") from None
    if not rows or _cell(rows[0], 0) != "Format Version":
        raise InputError(path, "Format Version", "first row is not a Motive export header ('Format Version,...')")
    first = rows[0]
    info = {_cell(first, i): _cell(first, i + 1) for i in range(0, len(first) - 1, 2) if _cell(first, i)}
    rot_type = info.get("Rotation Type")
    if rot_type is None or rot_type.lower() != "quaternion":
        raise InputError(path, "Rotation Type", f"is {rot_type!r}; expected 'Quaternion' (export quaternions from Motive)")
    units = info.get("Length Units")
    if units is None or units.lower() not in LENGTH_UNITS:
        raise InputError(path, "Length Units", f"is {units!r}; expected Meters, Centimeters or Millimeters")
    scale = LENGTH_UNITS[units.lower()]

    frame_row = next((i for i, r in enumerate(rows) if _cell(r, 0) == "Frame"), None)
    if frame_row is None:
        raise InputError(path, "Frame", "header row 'Frame,Time (Seconds),...' is missing")
    if not _cell(rows[frame_row], 1).lower().startswith("time"):
        raise InputError(path, "Time (Seconds)", "column 2 of the 'Frame' row must be the time in seconds")
    header = [r for r in rows[1:frame_row] if any(c.strip() for c in r)]
    labelled = {(_cell(r, 1) or _cell(r, 0)).lower(): r for r in header if (_cell(r, 1) or _cell(r, 0))}
    if "type" not in labelled or "name" not in labelled:
        raise InputError(path, "Type/Name", "header rows ',Type,...' and ',Name,...' are missing")
    kind_rows = [r for r in header if not (_cell(r, 0) or _cell(r, 1))]
    ncol = max(len(r) for r in rows[: frame_row + 1])
    cols = []
    for c in range(2, ncol):
        cols.append({
            "col": c,
            "type": _cell(labelled["type"], c).lower(),
            "name": _cell(labelled["name"], c),
            "kind": " ".join(_cell(r, c) for r in kind_rows).strip().lower(),
            "component": _cell(rows[frame_row], c),
        })
    bodies = sorted({d["name"] for d in cols if d["type"] == "rigid body" and d["name"]})
    if rigid_body is None:
        if len(bodies) != 1:
            raise InputError(path, "Name", f"holds rigid bodies {bodies}; name the one to use (manifest mocap_rigid_body)")
        rigid_body = bodies[0]
    elif rigid_body not in bodies:
        same = [b for b in bodies if b.lower() == rigid_body.lower()]
        if len(same) != 1:
            raise InputError(path, "Name", f"has no rigid body '{rigid_body}' (found {bodies})")
        rigid_body = same[0]

    def column(kind: str, comp: str) -> int:
        for d in cols:
            if d["type"] == "rigid body" and d["name"] == rigid_body and d["kind"] == kind and d["component"].upper() == comp:
                return d["col"]
        raise InputError(path, f"{rigid_body} {kind.title()} {comp}", "column is missing")

    rot_cols = [column("rotation", a) for a in "XYZW"]
    pos_cols = [column("position", a) for a in "XYZ"]
    joint_candidates = [d for d in cols if any("joint angle" in d[k].lower() for k in ("type", "name", "kind", "component"))]
    joint_candidates.sort(key=lambda d: d["name"] != rigid_body)
    joint_col = joint_candidates[0] if joint_candidates else None
    joint_in_rad = joint_col is not None and any(
        "rad" in joint_col[k].lower() for k in ("type", "name", "kind", "component"))

    data_rows = [r for r in rows[frame_row + 1:] if any(c.strip() for c in r)]
    if len(data_rows) < 2:
        raise InputError(path, "Frame", f"has {len(data_rows)} data row(s); need at least 2")

    def numbers(c: int, label: str) -> np.ndarray:
        out = np.empty(len(data_rows))
        for i, r in enumerate(data_rows):
            s = _cell(r, c)
            try:
                out[i] = float(s) if s else np.nan
            except ValueError:
                raise InputError(path, label, f"row {frame_row + 2 + i}: {s!r} is not a number") from None
        return out

    time = check_timestamps(path, "Time (Seconds)", numbers(1, "Time (Seconds)"))
    quat_xyzw = np.stack([numbers(c, f"{rigid_body} Rotation {a}") for c, a in zip(rot_cols, "XYZW", strict=True)], -1)
    pos_raw = np.stack([numbers(c, f"{rigid_body} Position {a}") for c, a in zip(pos_cols, "XYZ", strict=True)], -1)
    finite = pos_raw[np.isfinite(pos_raw)]
    if finite.size == 0:
        raise InputError(path, f"{rigid_body} Position", "is empty in every row (rigid body never tracked)")
    pos = pos_raw * scale
    if np.abs(pos[np.isfinite(pos)]).max() > MAX_ABS_METRES:
        raise InputError(path, f"{rigid_body} Position",
                         f"values span [{finite.min():.4g}, {finite.max():.4g}] with 'Length Units,{units}'; "
                         f"expected positions within +-{MAX_ABS_METRES:g} m (millimetres labelled as {units}?)")
    quat = quat_xyzw[:, [3, 0, 1, 2]]
    ok = np.all(np.isfinite(quat), -1)
    n = np.linalg.norm(quat[ok], axis=-1)
    if n.size and np.abs(n - 1).max() > 1e-2:
        i = int(np.flatnonzero(ok)[np.argmax(np.abs(n - 1))])
        raise InputError(path, f"{rigid_body} Rotation", f"row {frame_row + 2 + i} is not a unit quaternion "
                                                         f"(norm {np.linalg.norm(quat[i]):.4g})")
    quat[ok] /= n[:, None]
    joint = None
    if joint_col is not None:
        joint = numbers(joint_col["col"], "Joint Angle")
        if not joint_in_rad:
            joint = np.deg2rad(joint)
    try:
        rate = float(info.get("Export Frame Rate") or info.get("Capture Frame Rate") or "nan")
    except ValueError:
        rate = float("nan")
    return MocapTrack(
        time=time, position=pos, quaternion=quat, joint=joint, rigid_body=rigid_body,
        info={"format_version": info.get("Format Version"), "length_units": units,
              "export_frame_rate": rate if np.isfinite(rate) else None, "rows": len(data_rows),
              "joint_angle_unit": None if joint_col is None else ("rad" if joint_in_rad else "deg")},
    )
