"""Robot hand models for MuJoCo (and, through their MJCF, Pinocchio and Coal).

    cfg = load_hand_config(hand)            # a hand name (pairs.hands()) or a path to a hand.yaml
    spec = hand_spec(cfg)                   # mujoco.MjSpec: the hand alone, palm body at the top
    model = hand_model(cfg)                 # compiled mujoco.MjModel (palm fixed in the world)
    xml = hand_xml(cfg)                     # self-contained MJCF text (absolute mesh paths)

What `hand_spec` guarantees, for any hand config:
- the palm body (`cfg.palm_body`) is a direct child of the world body, without joints;
- collision geometry is primitives only (capsules, spheres, boxes); with a `collision` file in the
  config the model's own collision geoms are turned visual-only (contype = conaffinity = 0) and the
  file's primitives are added;
- collision bits (`COLLISION_BITS`): hand geoms contype 1 / conaffinity 6 (collide with objects and
  the world, not with the hand), fingertip geoms contype 9 / conaffinity 14 (also with each other);
  objects should use contype 2 / conaffinity 5, the table/world contype 4 / conaffinity 3;
- the config's extra `sites` exist; `collision_exclude` pairs are added as body excludes (a geom
  name stands for its body);
- actuators: exactly one position actuator per `cfg.joints` entry, in that order, named after the
  joint, with kp, kv = kd, forcerange = +-force_limit and ctrlrange = the joint range.

To put the hand in a scene, attach the palm under a frame or site of a parent spec:

    child = hand_spec(cfg)
    frame = wrist_body.add_frame()                       # in the parent spec
    frame.attach_body(child.body(cfg.palm_body), "hand/", "")   # names get the prefix "hand/"

Collision-primitive file format (`collision:` in hand.yaml), YAML:

    geoms:
      - {name: str, body: str, type: capsule, size: [r], fromto: [x0, y0, z0, x1, y1, z1]}
      - {name: str, body: str, type: sphere,  size: [r], pos: [x, y, z]}
      - {name: str, body: str, type: box,     size: [hx, hy, hz], pos: [3], quat: [4] (optional)}
      # optional per geom: tip: true (fingertip collision bits)
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from stages.common.errors import InputError, one_line
from stages.common.yaml_file import read_yaml_mapping

if TYPE_CHECKING:  # annotations only: hand_config imports this module (model_names), not the reverse
    from stages.common.models.hand_config import HandConfig

COLLISION_BITS = {"hand": 1, "object": 2, "world": 4, "fingertip": 8}
HAND_CONTYPE, HAND_CONAFFINITY = 1, 2 | 4
TIP_CONTYPE, TIP_CONAFFINITY = 1 | 8, 2 | 4 | 8
OBJECT_CONTYPE, OBJECT_CONAFFINITY = 2, 1 | 4
WORLD_CONTYPE, WORLD_CONAFFINITY = 4, 1 | 2
PRIMITIVES = {"capsule": mujoco.mjtGeom.mjGEOM_CAPSULE, "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
              "box": mujoco.mjtGeom.mjGEOM_BOX}
_SIZE_LEN = {"capsule": 1, "sphere": 1, "box": 3}


def _urdf_text(model_path: Path) -> str:
    """URDF text with MuJoCo compiler options that keep the root link as a (jointless) body."""
    import xml.etree.ElementTree as ET

    root = ET.parse(model_path).getroot()
    mj = root.find("mujoco")
    if mj is None:
        mj = ET.Element("mujoco")
        root.insert(0, mj)
    compiler = mj.find("compiler")
    if compiler is None:
        compiler = ET.SubElement(mj, "compiler")
    compiler.set("fusestatic", "false")  # else the root link (the palm) melts into the world body
    compiler.set("discardvisual", "true")
    compiler.set("meshdir", compiler.get("meshdir", str(model_path.parent)))
    return ET.tostring(root, encoding="unicode")


def _load_spec(model_path: Path, source: Path | str) -> mujoco.MjSpec:
    urdf = model_path.suffix.lower() == ".urdf"
    try:
        spec = mujoco.MjSpec.from_string(_urdf_text(model_path)) if urdf else mujoco.MjSpec.from_file(str(model_path))
    except Exception as e:  # mujoco raises ValueError with the parser message
        raise InputError(source, "mjcf", f"{model_path}: {one_line(e)}") from None
    if urdf:  # URDF meshes that are not there are left out: give primitives in the `collision` file
        for mesh in list(spec.meshes):
            if not (Path(spec.meshdir) / mesh.file).is_file():
                for g in list(spec.geoms):
                    if g.meshname == mesh.name:
                        spec.delete(g)
                spec.delete(mesh)
        return spec
    # mesh and texture paths stay valid wherever the spec is written or attached
    base = model_path.parent
    spec.meshdir = str((base / spec.meshdir).resolve()) if spec.meshdir else str(base)
    spec.texturedir = str((base / spec.texturedir).resolve()) if spec.texturedir else str(base)
    return spec


def _compile(spec: mujoco.MjSpec, source: Path | str, fld: str = "mjcf") -> mujoco.MjModel:
    try:
        return spec.compile()
    except Exception as e:
        raise InputError(source, fld, f"model does not compile: {one_line(e)}") from None


def load_collision(path: Path) -> list[dict]:
    """Read and check a collision-primitive file; returns its geom entries."""
    raw = read_yaml_mapping(Path(path))
    if not isinstance(raw.get("geoms"), list):
        raise InputError(path, "geoms", "expected a list of primitive geoms")
    out = []
    for i, g in enumerate(raw["geoms"]):
        fld = f"geoms[{i}]"
        if not isinstance(g, dict):
            raise InputError(path, fld, "expected a mapping")
        for k in ("name", "body", "type", "size"):
            if k not in g:
                raise InputError(path, f"{fld}.{k}", "missing")
        if g["type"] not in PRIMITIVES:
            raise InputError(path, f"{fld}.type", f"{g['type']!r} is not a primitive; valid: {', '.join(PRIMITIVES)}")
        if not isinstance(g["size"], list) or len(g["size"]) != _SIZE_LEN[g["type"]]:
            raise InputError(path, f"{fld}.size", f"expected {_SIZE_LEN[g['type']]} numbers for a {g['type']}")
        place = "fromto" if g["type"] == "capsule" else "pos"
        if place not in g or len(g[place]) != (6 if place == "fromto" else 3):
            raise InputError(path, f"{fld}.{place}", "missing or wrong length")
        out.append(g)
    return out


@lru_cache(maxsize=32)
def _model_names_cached(model_path: str, source: str, collision: str | None) -> dict:
    spec = _load_spec(Path(model_path), source)
    m = _compile(spec, source)

    def names(objtype, n):
        return [mujoco.mj_id2name(m, objtype, i) for i in range(n)]

    joints = names(mujoco.mjtObj.mjOBJ_JOINT, m.njnt)
    geoms = names(mujoco.mjtObj.mjOBJ_GEOM, m.ngeom)
    if collision:
        geoms += [g["name"] for g in load_collision(Path(collision))]
    return {
        "body": names(mujoco.mjtObj.mjOBJ_BODY, m.nbody)[1:],
        "joint": joints,
        "site": names(mujoco.mjtObj.mjOBJ_SITE, m.nsite),
        "geom": [g for g in geoms if g],
        "range": {j: tuple(m.jnt_range[i]) for i, j in enumerate(joints)},
    }


def model_names(model_path: Path, source: Path | str, collision: Path | None = None) -> dict:
    """Names in a model file: {body, joint (tree order), site, geom: [names], range: {joint: (lo, hi)}}."""
    return _model_names_cached(str(model_path), str(source), str(collision) if collision else None)


def hand_spec(cfg: HandConfig, visual: bool = True, options_from: mujoco.MjSpec | None = None) -> mujoco.MjSpec:
    """The hand alone as an MjSpec, ready to compile or to attach to a scene (see module doc).

    visual=False drops every geom that does not collide (visual meshes and primitives) and the
    meshes they used: a lighter model for MJX and for batch kinematics (bodies keep their explicit
    inertials; both shipped hands have them). The hand file's physics options are replaced by
    MuJoCo's defaults, or by those of `options_from` (the scene spec: no attach-conflict warnings).
    """
    spec = _load_spec(cfg.mjcf, cfg.path)
    palm = spec.body(cfg.palm_body)
    if palm is None or palm.parent.name != "world":
        raise InputError(cfg.path, "palm_body", f"body '{cfg.palm_body}' must be a direct child of the world body")
    if palm.joints:
        raise InputError(cfg.path, "palm_body", f"body '{cfg.palm_body}' must have no joint (the scene adds the wrist)")
    # physics options belong to the scene: reset the hand file's to MuJoCo's defaults or the scene's
    fresh = (options_from or mujoco.MjSpec()).option
    for attr in [a for a in dir(fresh) if not a.startswith("_")]:
        try:
            setattr(spec.option, attr, getattr(fresh, attr))
        except (AttributeError, TypeError):
            pass
    # nothing but the hand in the world: no floors, lights or other bodies that would clash in a scene
    for g in list(spec.worldbody.geoms):
        spec.delete(g)
    for lt in list(spec.worldbody.lights):
        spec.delete(lt)
    for b in list(spec.worldbody.bodies):
        if b.name != cfg.palm_body:
            spec.delete(b)

    if cfg.collision is not None:
        for g in spec.geoms:
            if g.contype or g.conaffinity:
                g.contype, g.conaffinity = 0, 0
        for i, g in enumerate(load_collision(cfg.collision)):
            body = spec.body(g["body"])
            if body is None:
                raise InputError(cfg.collision, f"geoms[{i}].body", f"body '{g['body']}' not in the model")
            tip = bool(g.get("tip", False))
            kw = dict(name=g["name"], type=PRIMITIVES[g["type"]], group=3,
                      contype=TIP_CONTYPE if tip else HAND_CONTYPE,
                      conaffinity=TIP_CONAFFINITY if tip else HAND_CONAFFINITY,
                      rgba=[0.9, 0.5, 0.2, 0.4], density=0.0)
            size = list(g["size"]) + [0.0] * (3 - len(g["size"]))
            geom = body.add_geom(**kw)
            geom.size = size
            if g["type"] == "capsule":
                geom.fromto = list(map(float, g["fromto"]))
            else:
                geom.pos = list(map(float, g["pos"]))
                if "quat" in g:
                    geom.quat = list(map(float, g["quat"]))
            geom.friction = [1.0 if tip else 0.8, 0.005, 0.0001]
            geom.condim = 4 if tip else 3

    if not visual:
        for g in list(spec.geoms):
            if g.contype == 0 and g.conaffinity == 0:
                spec.delete(g)
        for mesh in list(spec.meshes):
            spec.delete(mesh)
        for mat in list(spec.materials):
            spec.delete(mat)
        for tex in list(spec.textures):
            spec.delete(tex)

    for s in cfg.sites:
        site = spec.body(s.body).add_site(name=s.name, pos=list(s.pos), size=[0.003, 0, 0], group=4,
                                          rgba=[0, 0.6, 1, 1])
        del site

    for a, b in cfg.collision_exclude:
        spec.add_exclude(bodyname1=_body_of(spec, a), bodyname2=_body_of(spec, b))

    for act in list(spec.actuators):
        spec.delete(act)
    for j, a, (lo, hi) in zip(cfg.joints, cfg.actuators, cfg.joint_ranges, strict=True):
        act = spec.add_actuator(name=j, target=j, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=a.kp, kv=a.kd)
        act.ctrlrange = [lo, hi]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-a.force_limit, a.force_limit]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    return spec


def _body_of(spec: mujoco.MjSpec, name: str) -> str:
    if spec.body(name) is not None:
        return name
    geom = spec.geom(name)
    return geom.parent.name


def hand_model(cfg: HandConfig, visual: bool = True) -> mujoco.MjModel:
    """Compiled MuJoCo model of the hand alone (palm fixed at the world origin)."""
    return _compile(hand_spec(cfg, visual), cfg.path)


def hand_xml(cfg: HandConfig) -> str:
    """The hand alone as MJCF text (mesh paths absolute), e.g. for Pinocchio's MJCF parser."""
    spec = hand_spec(cfg)
    _compile(spec, cfg.path)
    return spec.to_xml()


def hand_pinocchio(cfg: HandConfig):
    """Pinocchio model of the hand alone, parsed from `hand_xml(cfg)` (the same numbers MuJoCo uses).

    Every MuJoCo site is a Pinocchio frame of the same name. Pinocchio's MJCF parser drops sites of
    bodies without a joint (the palm); those are added here as operational frames on the parsed
    body frame, at the site's placement in its body as written in the MJCF.
    """
    import tempfile

    import pinocchio as pin

    spec = hand_spec(cfg)
    _compile(spec, cfg.path)
    xml = spec.to_xml()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{cfg.name}.xml"
        path.write_text(xml)
        model = pin.buildModelFromMJCF(str(path))
    reparsed = mujoco.MjModel.from_xml_string(xml)  # site placements as written in the XML
    for i in range(reparsed.nsite):
        name = mujoco.mj_id2name(reparsed, mujoco.mjtObj.mjOBJ_SITE, i)
        if model.existFrame(name):
            continue
        body = mujoco.mj_id2name(reparsed, mujoco.mjtObj.mjOBJ_BODY, reparsed.site_bodyid[i])
        parent = model.frames[model.getFrameId(body)]
        w, x, y, z = reparsed.site_quat[i]
        local = pin.SE3(pin.Quaternion(w, x, y, z).toRotationMatrix(), reparsed.site_pos[i].copy())
        model.addFrame(pin.Frame(name, parent.parentJoint, model.getFrameId(body),
                                 parent.placement * local, pin.FrameType.OP_FRAME))
    return model


def site_positions(model: mujoco.MjModel, data: mujoco.MjData, sites) -> np.ndarray:
    """World positions (len(sites), 3) of named sites after mj_kinematics/mj_forward."""
    return np.stack([data.site_xpos[model.site(s).id] for s in sites])
