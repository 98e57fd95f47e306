"""Hand configs: `assets/hands/<hand>/hand.yaml`, one file per robot hand, beside its MJCF or URDF.

`load_hand_config(name_or_path)` reads and validates the file against the hand model and returns a
`HandConfig`. Every problem raises `InputError` with one line naming the yaml file, the field and,
for a name that is not in the model, the valid choices. Fields (see README "Robot hands"):

    name             str
    mjcf             model file, relative to the yaml, or `pkg:<package>/<relative path>`
                     (a file inside an installed Python package); .xml (MJCF) or .urdf
    palm_body        body carrying the hand (no joint of its own); the scene mounts it on the wrist
    joints           actuated joint names, in the model's tree order (= qpos and actuator order)
    actuators        {default: {kp, kd, force_limit}, <joint>: {...}}: position servo per joint
    default_pose     one angle per joint [rad], inside the joint ranges
    keypoints        [{human: <OpenPose name>, site: <site>, weight: >= 0}]; unlisted humans dropped
    fingertip_sites  {thumb, index, middle, ring[, little]: <site>}
    collision_exclude [[body-or-geom, body-or-geom], ...]
    wrist_to_palm    {pos: [3], quat: [4] wxyz}: the palm body frame in the human wrist frame
    object_scale     {<task>: s, ...}: one per registered task (pairs.tasks())
    object_density   optional {<task>: kg/m^3}: the scaled object is a uniform 3D print of this
                     effective density (material density x fill fraction) instead of the object
                     file's steel and plastic
  optional:
    sites            [{name, body, pos: [3]}]: sites added by code (for a vendor file without them)
    collision        file (relative to the yaml) of primitive collision geoms that replace the
                     model's mesh collisions; format in `stages.common.models.hands`
    env              the hand's tracking-env defaults: a nested mapping of keys of
                     `stages.env.config.default_config` (checked there, by key, type and range),
                     plus `tasks: {<task>: {...}}` for the values of one task-hand pair
                     (`hand_env` reads it without the model, as the env does)
    urdf_check       {joints: {<joint>: <URDF joint>}, tips: {<site>: {link, pos}}}: how
                     `stages.common.models.urdf_check` compares the model with the vendor's URDF
    tip_sites        `end` (default: the fingertip keypoint sites are at the fingers' ends) or `pad`
                     (at the centre of the fingertip's pad, as the human tip keypoints are): how far
                     the retargeter's fingertip depth term reaches past the human tip keypoint
    retarget         {<task>: {<RetargetConfig field>: value}}: one pair's retargeting settings
                     (`stages.retarget.pipeline.retarget_config` checks the fields), e.g. the
                     fingertip depth term for a hand whose fingers reach through the scaled rings
"""

from __future__ import annotations

import importlib.util
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stages.common import pairs
from stages.common.errors import InputError
from stages.common.keypoints import OPENPOSE_NAMES
from stages.common.yaml_file import read_yaml_mapping

HANDS_DIR = pairs.HANDS_DIR
REQUIRED = ("name", "mjcf", "palm_body", "joints", "actuators", "default_pose", "keypoints",
            "fingertip_sites", "collision_exclude", "wrist_to_palm", "object_scale")
OPTIONAL = ("sites", "collision", "object_density", "env", "urdf_check", "tip_sites", "retarget")
TIP_SITES = ("end", "pad")
FINGERTIPS_REQUIRED = ("thumb", "index", "middle", "ring")
FINGERTIPS_ALLOWED = FINGERTIPS_REQUIRED + ("little",)
TASKS = pairs.tasks()  # every hand gives each task an object scale
ACTUATOR_FIELDS = ("kp", "kd", "force_limit")


@dataclass(frozen=True)
class Actuator:
    kp: float
    kd: float
    force_limit: float


@dataclass(frozen=True)
class Keypoint:
    human: str
    site: str
    weight: float

    @property
    def index(self) -> int:
        """OpenPose index of the human keypoint."""
        return OPENPOSE_NAMES.index(self.human)


@dataclass(frozen=True)
class ExtraSite:
    name: str
    body: str
    pos: tuple[float, float, float]


@dataclass(frozen=True)
class HandConfig:
    name: str
    path: Path  # the yaml file
    mjcf: Path  # resolved model file (.xml or .urdf)
    palm_body: str
    joints: tuple[str, ...]
    actuators: tuple[Actuator, ...]  # one per joint, in `joints` order
    default_pose: np.ndarray  # (J,)
    keypoints: tuple[Keypoint, ...]
    fingertip_sites: dict[str, str]
    collision_exclude: tuple[tuple[str, str], ...]
    wrist_to_palm_pos: np.ndarray  # (3,)
    wrist_to_palm_quat: np.ndarray  # (4,) wxyz, unit
    object_scale: dict[str, float]
    sites: tuple[ExtraSite, ...] = ()
    object_density: dict[str, float] = field(default_factory=dict)  # [kg/m^3] per task; absent: the object's materials
    collision: Path | None = None
    joint_ranges: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (J, 2) from the model
    env: dict = field(default_factory=dict)  # the `env` section (hand-level overrides, `tasks`)
    tip_sites: str = "end"  # the tip keypoint sites: at the fingers' ends, or their pads' centres ("pad")
    retarget: dict = field(default_factory=dict)  # {task: {RetargetConfig field: value}}

    @property
    def num_joints(self) -> int:
        return len(self.joints)

    @property
    def keypoint_indices(self) -> np.ndarray:
        """OpenPose indices of the used human keypoints, in `keypoints` order."""
        return np.array([k.index for k in self.keypoints], dtype=np.int64)

    @property
    def keypoint_sites(self) -> tuple[str, ...]:
        return tuple(k.site for k in self.keypoints)

    @property
    def keypoint_weights(self) -> np.ndarray:
        return np.array([k.weight for k in self.keypoints], dtype=np.float64)

    @property
    def dropped_keypoints(self) -> tuple[str, ...]:
        used = {k.human for k in self.keypoints}
        return tuple(n for n in OPENPOSE_NAMES if n not in used)

    @property
    def kp(self) -> np.ndarray:
        return np.array([a.kp for a in self.actuators])

    @property
    def kd(self) -> np.ndarray:
        return np.array([a.kd for a in self.actuators])

    @property
    def force_limit(self) -> np.ndarray:
        return np.array([a.force_limit for a in self.actuators])


def resolve_model_path(spec: str, base: Path, source: Path, field_name: str = "mjcf") -> Path:
    """`pkg:<package>/<rel>` -> file inside the installed package; else a path relative to `base`."""
    if not isinstance(spec, str) or not spec:
        raise InputError(source, field_name, "expected a file path or pkg:<package>/<relative path>")
    if spec.startswith("pkg:"):
        pkg, _, rel = spec[4:].partition("/")
        found = importlib.util.find_spec(pkg) if pkg else None
        if found is None or not found.submodule_search_locations:
            raise InputError(source, field_name, f"package '{pkg}' is not installed (pip install it, e.g. the "
                             f"project's optional extra)")
        path = Path(list(found.submodule_search_locations)[0]) / rel
    else:
        path = (base / spec).resolve()
    if not path.is_file():
        raise InputError(source, field_name, f"file not found: {path}")
    return path


def _num(value, source, fld, *, lo=-math.inf, hi=math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(source, fld, f"expected a number, got {value!r}")
    if not lo <= value <= hi:
        raise InputError(source, fld, f"expected a value in [{lo}, {hi}], got {value}")
    return float(value)


# a hand's frames lie within this of each other [m]: a wrist-to-palm offset or a site's offset from
# its body of 80 (millimetres written as metres) is refused instead of mounting the palm 80 m away
MAX_OFFSET_M = 0.3


def _within_reach(pos: np.ndarray, source, fld) -> None:
    if np.linalg.norm(pos) > MAX_OFFSET_M:
        raise InputError(source, fld, f"is {np.linalg.norm(pos):.4g} m long, expected an offset in metres within "
                         f"{MAX_OFFSET_M} m (millimetres?)")


def _vec(value, n, source, fld) -> np.ndarray:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        got = f"{len(value)} values" if isinstance(value, (list, tuple)) else repr(value)
        raise InputError(source, fld, f"expected a list of {n} numbers, got {got}")
    return np.array([_num(v, source, f"{fld}[{i}]") for i, v in enumerate(value)])


def _choices(names) -> str:
    names = sorted(n for n in names if n)
    return ", ".join(names) if len(names) <= 40 else ", ".join(names[:40]) + f", ... ({len(names)} in all)"


_PLURAL = {"body": "bodies", "body or geom": "bodies and geoms"}


def _check_name(name, valid, source, fld, kind) -> str:
    if not isinstance(name, str):
        raise InputError(source, fld, f"expected a {kind} name, got {name!r}")
    if name not in valid:
        kinds = _PLURAL.get(kind, kind + "s")
        raise InputError(source, fld, f"{kind} '{name}' not in the model; valid {kinds}: {_choices(valid)}")
    return name


def _keyed(value, required, allowed, source, fld) -> dict:
    """A mapping that must hold every `required` key and only `allowed` keys."""
    if not isinstance(value, dict):
        raise InputError(source, fld, f"expected a mapping with keys {', '.join(required)}")
    for key in required:
        if key not in value:
            raise InputError(source, f"{fld}.{key}", "missing")
    for key in value:
        if key not in allowed:
            raise InputError(source, f"{fld}.{key}", f"unknown key; valid: {', '.join(allowed)}")
    return value


find_hand_yaml = pairs.hand_yaml


@dataclass(frozen=True)
class HandEnv:
    """What the tracking env takes from a hand.yaml for one task (no model needed)."""

    path: Path            # the yaml file (error messages name it)
    name: str             # the hand's name (stages.common.pairs.hand_name)
    object_scale: float   # object_scale.<task>
    overrides: dict       # env, without `tasks`: the hand's env defaults
    task_overrides: dict  # env.tasks.<task>: the pair's values


def _env_section(raw: dict, path: Path) -> dict:
    env = raw.get("env") or {}
    if not isinstance(env, dict):
        raise InputError(path, "env", f"expected a mapping of env config keys, got {env!r}")
    per_task = env.get("tasks") or {}
    if not isinstance(per_task, dict) or not all(isinstance(v, dict) for v in per_task.values()):
        raise InputError(path, "env.tasks", f"expected a mapping {{<task>: {{env config keys}}}}, got {per_task!r}")
    for t in per_task:
        if t not in TASKS:
            raise InputError(path, f"env.tasks.{t}", f"unknown task; valid: {', '.join(TASKS)}")
    return env


def hand_env(name_or_path: str | Path, task: str) -> HandEnv:
    """The object scale and the env section of a hand's yaml for ``task``, read without loading
    the hand model (the env runs where the vendor package of a `pkg:` model may be missing)."""
    path = find_hand_yaml(name_or_path)
    raw = read_yaml_mapping(path)
    scales = raw.get("object_scale")
    if not isinstance(scales, dict) or task not in scales:
        raise InputError(path, f"object_scale.{task}", f"missing: the hand has no object scale for task {task!r}")
    env = _env_section(raw, path)
    return HandEnv(path=path, name=pairs.hand_name(name_or_path),
                   object_scale=_num(scales[task], path, f"object_scale.{task}", lo=1e-3),
                   overrides={k: v for k, v in env.items() if k != "tasks"},
                   task_overrides=dict((env.get("tasks") or {}).get(task) or {}))


def load_hand_config(name_or_path: str | Path) -> HandConfig:
    """Load and validate a hand config by hand name (folder under assets/hands) or yaml path."""
    path = find_hand_yaml(name_or_path)
    raw = read_yaml_mapping(path)
    for key in REQUIRED:
        if key not in raw:
            raise InputError(path, key, "missing required field")
    unknown = sorted(set(raw) - set(REQUIRED) - set(OPTIONAL))
    if unknown:
        raise InputError(path, unknown[0], f"unknown field; valid fields: {', '.join(REQUIRED + OPTIONAL)}")

    name = raw["name"]
    if not isinstance(name, str) or not name:
        raise InputError(path, "name", "expected a non-empty string")
    model_path = resolve_model_path(raw["mjcf"], path.parent, path)

    collision = None
    if raw.get("collision") is not None:
        collision = resolve_model_path(raw["collision"], path.parent, path, "collision")

    sites = []
    for i, s in enumerate(raw.get("sites") or []):
        fld = f"sites[{i}]"
        if not isinstance(s, dict) or set(s) != {"name", "body", "pos"}:
            raise InputError(path, fld, "expected {name, body, pos}")
        if not isinstance(s["name"], str):
            raise InputError(path, f"{fld}.name", "expected a string")
        site_pos = _vec(s["pos"], 3, path, f"{fld}.pos")
        _within_reach(site_pos, path, f"{fld}.pos")
        sites.append(ExtraSite(s["name"], s["body"], tuple(site_pos)))

    # names in the model, from MuJoCo (which also compiles URDF)
    from stages.common.models.hands import model_names

    names = model_names(model_path, path, collision)
    for i, s in enumerate(sites):
        _check_name(s.body, names["body"], path, f"sites[{i}].body", "body")
        if s.name in names["site"]:
            raise InputError(path, f"sites[{i}].name", f"site '{s.name}' already exists in the model")
    site_names = set(names["site"]) | {s.name for s in sites}

    palm = _check_name(raw["palm_body"], names["body"], path, "palm_body", "body")

    joints = raw["joints"]
    if not isinstance(joints, list) or not joints:
        raise InputError(path, "joints", "expected a non-empty list of joint names")
    for i, j in enumerate(joints):
        _check_name(j, names["joint"], path, f"joints[{i}]", "joint")
    if len(set(joints)) != len(joints):
        raise InputError(path, "joints", "joint names repeat")
    missing = [j for j in names["joint"] if j not in set(joints)]
    if missing:
        # every joint of the model is a hand joint: the scene's qpos layout and actuators follow this list
        raise InputError(path, "joints", f"omits the model's joint(s) {', '.join(missing)} ({Path(model_path).name}); "
                         f"expected every joint, in tree order: {', '.join(names['joint'])}")
    tree_order = [j for j in names["joint"] if j in set(joints)]
    if tree_order != list(joints):
        raise InputError(path, "joints", f"expected the model's tree (qpos) order: {', '.join(tree_order)}")
    ranges = np.array([names["range"][j] for j in joints])

    acts = raw["actuators"]
    if not isinstance(acts, dict):
        raise InputError(path, "actuators", "expected a mapping {default: {kp, kd, force_limit}, <joint>: {...}}")
    for key in acts:
        if key != "default":
            _check_name(key, set(joints), path, f"actuators.{key}", "joint")
    actuators = []
    for j in joints:
        merged = {**(acts.get("default") or {}), **(acts.get(j) or {})}
        for k in ACTUATOR_FIELDS:
            if k not in merged:
                raise InputError(path, f"actuators.{j}.{k}", "missing (give it per joint or under actuators.default)")
        extra = sorted(set(merged) - set(ACTUATOR_FIELDS))
        if extra:
            raise InputError(path, f"actuators.{j}.{extra[0]}", f"unknown field; valid: {', '.join(ACTUATOR_FIELDS)}")
        actuators.append(Actuator(*(_num(merged[k], path, f"actuators.{j}.{k}", lo=0.0) for k in ACTUATOR_FIELDS)))

    pose = _vec(raw["default_pose"], len(joints), path, "default_pose")
    for i, (v, (lo, hi)) in enumerate(zip(pose, ranges, strict=True)):
        if not lo - 1e-9 <= v <= hi + 1e-9:
            raise InputError(path, f"default_pose[{i}]", f"{v} outside the range [{lo}, {hi}] of joint {joints[i]}")

    kps = raw["keypoints"]
    if not isinstance(kps, list) or not kps:
        raise InputError(path, "keypoints", "expected a non-empty list of {human, site, weight}")
    keypoints = []
    for i, k in enumerate(kps):
        fld = f"keypoints[{i}]"
        if not isinstance(k, dict) or set(k) != {"human", "site", "weight"}:
            raise InputError(path, fld, "expected {human, site, weight}")
        if k["human"] not in OPENPOSE_NAMES:
            raise InputError(path, f"{fld}.human", f"unknown human keypoint {k['human']!r}; valid: "
                             f"{', '.join(OPENPOSE_NAMES)}")
        _check_name(k["site"], site_names, path, f"{fld}.site", "site")
        keypoints.append(Keypoint(k["human"], k["site"], _num(k["weight"], path, f"{fld}.weight", lo=0.0)))
    humans = [k.human for k in keypoints]
    if len(set(humans)) != len(humans):
        raise InputError(path, "keypoints", "a human keypoint is listed twice")

    tips = _keyed(raw["fingertip_sites"], FINGERTIPS_REQUIRED, FINGERTIPS_ALLOWED, path, "fingertip_sites")
    for f, s in tips.items():
        _check_name(s, site_names, path, f"fingertip_sites.{f}", "site")

    excl = raw["collision_exclude"]
    if not isinstance(excl, list):
        raise InputError(path, "collision_exclude", "expected a list of [body-or-geom, body-or-geom] pairs")
    bodies_geoms = set(names["body"]) | set(names["geom"])
    exclude = []
    for i, pair in enumerate(excl):
        if not isinstance(pair, list) or len(pair) != 2:
            raise InputError(path, f"collision_exclude[{i}]", f"expected a pair [a, b], got {pair!r}")
        for k, nm in enumerate(pair):
            _check_name(nm, bodies_geoms, path, f"collision_exclude[{i}][{k}]", "body or geom")
        exclude.append((pair[0], pair[1]))

    w2p = raw["wrist_to_palm"]
    if not isinstance(w2p, dict) or set(w2p) != {"pos", "quat"}:
        raise InputError(path, "wrist_to_palm", "expected {pos: [x, y, z], quat: [w, x, y, z]}")
    pos = _vec(w2p["pos"], 3, path, "wrist_to_palm.pos")
    _within_reach(pos, path, "wrist_to_palm.pos")
    quat = _vec(w2p["quat"], 4, path, "wrist_to_palm.quat")
    if abs(np.linalg.norm(quat) - 1.0) > 1e-6:
        raise InputError(path, "wrist_to_palm.quat", f"expected a unit quaternion, norm is {np.linalg.norm(quat):.6g}")

    scale = _keyed(raw["object_scale"], TASKS, TASKS, path, "object_scale")
    object_scale = {t: _num(scale[t], path, f"object_scale.{t}", lo=1e-3) for t in TASKS}
    dens = raw.get("object_density") or {}
    if not isinstance(dens, dict) or not set(dens) <= set(TASKS):
        raise InputError(path, "object_density", f"expected a mapping from some of {list(TASKS)} to kg/m^3, got {dens!r}")
    object_density = {t: _num(v, path, f"object_density.{t}", lo=50.0) for t, v in dens.items()}
    env = _env_section(raw, path)
    tip_sites = raw.get("tip_sites", "end")
    if tip_sites not in TIP_SITES:
        raise InputError(path, "tip_sites", f"expected one of {', '.join(TIP_SITES)}, got {tip_sites!r}")
    retarget = raw.get("retarget") or {}
    if not isinstance(retarget, dict) or not set(retarget) <= set(TASKS) \
            or not all(isinstance(v, dict) for v in retarget.values()):
        raise InputError(path, "retarget", f"expected a mapping from some of {list(TASKS)} to settings, got {retarget!r}")

    return HandConfig(
        name=name, path=path.resolve(), mjcf=model_path, palm_body=palm, joints=tuple(joints),
        actuators=tuple(actuators), default_pose=pose, keypoints=tuple(keypoints),
        fingertip_sites=dict(tips), collision_exclude=tuple(exclude), wrist_to_palm_pos=pos,
        wrist_to_palm_quat=quat / np.linalg.norm(quat), object_scale=object_scale, sites=tuple(sites),
        collision=collision, joint_ranges=ranges, object_density=object_density, env=env, tip_sites=tip_sites,
        retarget={t: dict(v) for t, v in retarget.items()},
    )
