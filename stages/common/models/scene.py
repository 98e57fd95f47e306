"""Task-hand scenes: hand on a floating 6-DoF wrist + object + table, one MJCF per pair.

    scene = build_scene(task, hand)              # at the pair's object scale (hand.yaml object_scale)
    m = scene.mj_model(); qpos = scene.default_qpos()
    scene.write(f"runs/{task}-{hand}/scene.xml")  # the same file loads in MuJoCo, MJX, Pinocchio, Coal

Layout (fixed, see the common conventions):
- world: table (collision plane ``table`` at z = 0 with a visual box ``table_visual`` below it);
- wrist chain world -> ``wrist_link_tx`` -> ... -> ``wrist_link_rz`` bodies with slide joints
  wrist_tx/ty/tz then hinges wrist_rx/ry/rz; the base ``wrist_link_tx`` sits at the world origin
  rotated by R0 = ``Scene.wrist_mount`` and the palm body is attached to the last link, so palm
  position = R0 t and rotation = R0 Rx Ry Rz (``Scene.palm_pose`` / ``Scene.wrist_qpos``); R0 puts
  the first hinge's axis 45 degrees up from the fingers' direction, away from every orientation the
  tasks pass through, and the palm faces the table with the fingers along world +x at the wrist
  angles ``Scene.palm_down_angles``;
- the hand's joints in hand.yaml order (names as in hand.yaml: the hand is attached without prefix);
- the object: free joint ``object_free`` then, for a hinged object (the scissors), hinge ``object_hinge``;
- qpos = [wrist 6, hand J, object 7 (pos, quat wxyz), hinge (0/1)]; qvel = [6, J, 6, (0/1)];
- actuators: 6 wrist position actuators (named after their joints), then the hand's.

MJX settings: primitives only (capsules, spheres, boxes, one plane), the hand config's excluded
body pairs plus collision bits so the hand never collides with itself except fingertip-fingertip,
the parts of a hinged object never collide with each other, contacts bounded by the custom numerics
``max_contact_points`` / ``max_geom_pairs``; Newton solver with few iterations, implicitfast,
timestep 1/120 s (`stages.common.rates.PHYSICS_DT`).
"""

from __future__ import annotations

import contextlib
import os
import warnings
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from stages.common.errors import InputError, one_line
from stages.common.models.hand_config import HandConfig, load_hand_config
from stages.common.models.objects import (
    N_KEYPOINTS,
    ObjectModel,
    add_object,
    keypoint_site,
    load_object,
)
from stages.common.rates import PHYSICS_DT

WRIST_JOINTS = ("wrist_tx", "wrist_ty", "wrist_tz", "wrist_rx", "wrist_ry", "wrist_rz")
TIMESTEP = PHYSICS_DT  # one reference frame per physics step
TABLE_GEOM = "table"
TABLE_HALF_EXTENTS = (0.6, 0.6, 0.02)  # [m] of the visual table box (its top face at z = 0)
# position servos of the floating wrist: kp [N/m | N m/rad], kv [N s/m | N m s/rad], force limit,
# joint armature (reflected inertia of the arm that would carry the hand), ctrl range (slides: a box
# in world x, y, z [m], mapped into the chain's base frame R0; hinges: per angle [rad])
WRIST_SLIDE = dict(kp=2000.0, kv=80.0, force=20.0, armature=0.5, ctrl=((-0.6, 0.6), (-0.6, 0.6), (-0.1, 0.8)))
# hinges: the wrist joints are unlimited and a retargeted spin (the screwdriver's 1.2 turns) takes
# them well past +-pi (ry = -7.6 rad seen), so the targets may span +-4 pi
WRIST_HINGE = dict(kp=60.0, kv=2.0, force=2.0, armature=0.005, ctrl=(-4 * np.pi, 4 * np.pi))
WRIST_LINK_MASS = 0.01  # [kg] of each intermediate wrist link (MuJoCo needs mass on moving bodies)
MJX_NUMERICS = {"max_contact_points": 32, "max_geom_pairs": 24}
SOLVER = dict(iterations=8, ls_iterations=16)  # 4 diverged in 1 of 4096 float32 GPU envs (H100 run)
DEFAULT_WRIST_CLEARANCE = 0.08  # [m] lowest hand geom above the table in default_qpos


@dataclass
class Scene:
    """One task-hand scene. Names index the compiled model; ids are MuJoCo geom/site ids."""

    task: str
    hand: str
    cfg: HandConfig
    obj: ObjectModel
    spec: mujoco.MjSpec = field(repr=False)
    visual: bool = True  # built with mesh visuals (build_scene's visual)

    @property
    def object_scale(self) -> float:
        return self.obj.scale

    @cached_property
    def xml(self) -> str:
        """The scene MJCF with absolute asset paths."""
        import re

        with _quiet():
            xml = self.spec.to_xml()
        # to_xml prints 6 significant digits; keep the timestep exact
        return re.sub(r'timestep="[^"]*"', f'timestep="{self.spec.option.timestep!r}"', xml, count=1)

    def mj_model(self) -> mujoco.MjModel:
        """A fresh compiled model (from the XML, so identical to what every reader of the file gets)."""
        return mujoco.MjModel.from_xml_string(self.xml)

    @cached_property
    def model(self) -> mujoco.MjModel:
        """A compiled model shared by this scene's helpers (do not modify)."""
        return self.mj_model()

    def write(self, path: str | Path, force: bool = False) -> Path:
        """Write the MJCF atomically (refusing to overwrite without ``force``). Mesh and texture
        paths stay absolute (this checkout's asset files, an installed package's), so the file
        loads from any folder on the machine: a copied or moved scene.xml still finds its meshes
        (a moved checkout needs the scene rebuilt). A leading comment records what the file is
        (task, hand, object scale, regrind version) and its provenance (`header_info`: stage
        "scene", the sha256 of every asset file it was built from), so the same assets give the
        same bytes in one checkout and MuJoCo/MJX/Pinocchio load it unchanged."""
        from stages.common.artifacts import atomic_path

        path = Path(path)
        with atomic_path(path, force=force) as tmp:
            tmp.write_text(self.header() + self.xml)
        return path

    def source_files(self) -> list[Path]:
        """The files this scene was built from: hand.yaml, the hand model file, object.yaml and
        every mesh/texture file the MJCF references (sorted, no duplicates)."""
        import re

        from stages.common.models.objects import object_yaml_path

        files = {Path(self.cfg.path).resolve(), Path(self.cfg.mjcf).resolve(), object_yaml_path(self.task).resolve()}
        files |= {Path(f).resolve() for f in re.findall(r'\bfile="([^"]*)"', self.xml)}
        return sorted(files)

    def provenance(self) -> dict:
        """Stage "scene" provenance: package version, config (task, hand, object scale, sizes) and
        the sha256 of `source_files` (paths relative to the repository, or pkg:<package>/...)."""
        from stages.common.artifacts import provenance, sha256_of

        prov = provenance("scene", {"task": self.task, "hand": self.hand, "object_scale": self.object_scale,
                                    "visual": self.visual, "nq": self.nq, "nv": self.nv, "nu": self.nu})
        prov["inputs"] = [{"path": portable_path(f), "sha256": sha256_of(f)} for f in self.source_files()]
        return prov

    def header(self) -> str:
        prov = self.provenance()
        return header_comment(f"task={self.task} hand={self.hand} object_scale={self.object_scale:g} "
                              f"nq={self.nq} nv={self.nv} nu={self.nu} regrind={prov['package_version']}; "
                              "built by stages.common.models.scene", prov)

    # ---- layout ----
    @property
    def num_hand_joints(self) -> int:
        return len(self.cfg.joints)

    @property
    def has_hinge(self) -> bool:
        return self.obj.hinge is not None

    @property
    def qpos_wrist(self) -> slice:
        return slice(0, 6)

    @property
    def qpos_hand(self) -> slice:
        return slice(6, 6 + self.num_hand_joints)

    @property
    def qpos_object(self) -> slice:
        """Object free joint: pos (3) then quat wxyz (4)."""
        return slice(6 + self.num_hand_joints, 13 + self.num_hand_joints)

    @property
    def qpos_hinge(self) -> slice:
        """The object's hinge angle (an empty slice for an object without a hinge)."""
        j = 13 + self.num_hand_joints
        return slice(j, j + int(self.has_hinge))

    @property
    def qvel_wrist(self) -> slice:
        return slice(0, 6)

    @property
    def qvel_hand(self) -> slice:
        return slice(6, 6 + self.num_hand_joints)

    @property
    def qvel_object(self) -> slice:
        """Object free joint velocity, MuJoCo convention: linear (world) then angular (body)."""
        return slice(6 + self.num_hand_joints, 12 + self.num_hand_joints)

    @property
    def qvel_hinge(self) -> slice:
        j = 12 + self.num_hand_joints
        return slice(j, j + int(self.has_hinge))

    @property
    def nq(self) -> int:
        return 13 + self.num_hand_joints + int(self.has_hinge)

    @property
    def nv(self) -> int:
        return 12 + self.num_hand_joints + int(self.has_hinge)

    @property
    def nu(self) -> int:
        return 6 + self.num_hand_joints

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Scalar joints of the robot (wrist + hand), actuator order."""
        return WRIST_JOINTS + tuple(self.cfg.joints)

    # ---- names and ids ----
    @property
    def hand_keypoint_sites(self) -> tuple[str, ...]:
        return self.cfg.keypoint_sites

    @property
    def object_keypoint_sites(self) -> tuple[str, ...]:
        return tuple(keypoint_site(i) for i in range(N_KEYPOINTS))

    @property
    def keypoint_sites(self) -> tuple[str, ...]:
        """Hand keypoint sites (hand.yaml order) then the 50 object keypoint sites."""
        return self.hand_keypoint_sites + self.object_keypoint_sites

    @property
    def fingertip_sites(self) -> dict[str, str]:
        return dict(self.cfg.fingertip_sites)

    def site_ids(self, names) -> np.ndarray:
        m = self.model
        return np.array([m.site(n).id for n in names], dtype=np.int64)

    @cached_property
    def hand_geoms(self) -> np.ndarray:
        """Collision geoms of the hand (wrist links and below)."""
        m = self.model
        root = m.body(wrist_link(WRIST_JOINTS[0])).id
        return np.array([g for g in range(m.ngeom) if _collides(m, g) and _under(m, m.geom_bodyid[g], root)], dtype=np.int64)

    @cached_property
    def object_geoms(self) -> np.ndarray:
        m = self.model
        root = m.body(self.obj.parts[0]).id
        return np.array([g for g in range(m.ngeom) if _collides(m, g) and _under(m, m.geom_bodyid[g], root)], dtype=np.int64)

    @cached_property
    def table_geom(self) -> int:
        return int(self.model.geom(TABLE_GEOM).id)

    @cached_property
    def excluded_body_pairs(self) -> set[tuple[int, int]]:
        """Body-id pairs (sorted) that never collide: the model's excludes."""
        m = self.model
        out = set()
        for i in range(m.nexclude):
            a, b = sorted(divmod(int(m.exclude_signature[i]), 1 << 16))
            out.add((a, b))
        return out

    def hand_object_pairs(self, include_table: bool = True) -> np.ndarray:
        """(P, 2) geom-id pairs [hand geom, object-or-table geom] that MuJoCo may collide."""
        m = self.model
        others = list(self.object_geoms) + ([self.table_geom] if include_table else [])
        pairs = [(a, b) for a in self.hand_geoms for b in others if can_collide(m, a, b, self.excluded_body_pairs)]
        return np.array(pairs, dtype=np.int64).reshape(-1, 2)

    # ---- configurations ----
    def default_qpos(self) -> np.ndarray:
        """Object lying on the table (body z up) at the origin, hand in its default pose above it,
        palm facing the table with the fingers along world +x (wrist angles
        ``palm_down_angles``), lowest hand geom DEFAULT_WRIST_CLEARANCE above the table."""
        m = self.model
        q = np.zeros(self.nq)
        q[3:6] = self.palm_down_angles
        q[self.qpos_hand] = self.cfg.default_pose
        pos, quat = self.obj.default_pose()
        q[self.qpos_object] = np.r_[pos, quat]
        d = mujoco.MjData(m)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        low = min(_geom_lowest_z(m, d, g) for g in self.hand_geoms)
        q[:3] = self.wrist_mount.T @ np.array([0.0, 0.0, DEFAULT_WRIST_CLEARANCE - low])
        return q

    @cached_property
    def wrist_mount(self) -> np.ndarray:
        """R0 (3, 3): orientation of the wrist chain's base (body ``wrist_link_tx``, at the world
        origin). The palm pose is p = R0 t, R = R0 Rx(rx) Ry(ry) Rz(rz) for wrist qpos (t, r).
        The chain is singular (gimbal lock) where the last hinge's axis lines up with the first's,
        and R0 puts the first one 45 degrees up from the fingers' direction (`FIRST_HINGE_AXIS`):
        with it along the fingers, the screwdriver's spin with the palm turned sideways swept the
        last axis through it twice a turn, and the retargeted wrist slid the tool 16 mm in the hand
        there (README "The reference's wrist lagged the turn"). Read from the compiled model,
        whose MJCF stores the base's quaternion to about 7 digits: the rotation the physics uses."""
        return mount_of(self.model)

    @cached_property
    def palm_down_angles(self) -> np.ndarray:
        """(3,) wrist hinge angles [rad] at which the palm faces the table with the fingers along
        world +x (the hand config's human wrist frame x = world +x, z = world -z)."""
        return Rotation.from_matrix(self.wrist_mount.T @ palm_down_mount(self.cfg)).as_euler("XYZ")

    def palm_pose(self, wrist_qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World palm (position, rotation matrix) from the 6 wrist joints."""
        return chain_pose(wrist_qpos, self.wrist_mount)

    def wrist_qpos(self, R: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The 6 wrist joints putting the palm at rotation R (3, 3), position p (3,)."""
        return chain_qpos(p, R, self.wrist_mount)

    def default_ctrl(self) -> np.ndarray:
        return self.default_qpos()[: self.nu].copy()


def wrist_link(joint: str) -> str:
    """Body carrying wrist joint ``joint`` (names differ from the joints': Pinocchio frames are
    looked up by name)."""
    return joint.replace("wrist_", "wrist_link_")


def _collides(m: mujoco.MjModel, g: int) -> bool:
    return bool(m.geom_contype[g] or m.geom_conaffinity[g])


def _under(m: mujoco.MjModel, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = m.body_parentid[body]
    return False


def can_collide(m: mujoco.MjModel, g1: int, g2: int, excluded: set | None = None) -> bool:
    """MuJoCo's contact filter: collision bits, same body, parent-child (filterparent) and excludes."""
    b1, b2 = m.geom_bodyid[g1], m.geom_bodyid[g2]
    if not ((m.geom_contype[g1] & m.geom_conaffinity[g2]) or (m.geom_contype[g2] & m.geom_conaffinity[g1])):
        return False
    if b1 == b2:
        return False
    w1, w2 = m.body_weldid[b1], m.body_weldid[b2]
    if w1 == w2:
        return False
    if not (m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT):
        p1, p2 = m.body_weldid[m.body_parentid[w1]], m.body_weldid[m.body_parentid[w2]]
        if (p1 == w2 or p2 == w1) and w1 != 0 and w2 != 0:
            return False
    if excluded is not None and tuple(sorted((int(b1), int(b2)))) in excluded:
        return False
    return True


def _geom_lowest_z(m: mujoco.MjModel, d: mujoco.MjData, g: int) -> float:
    R = d.geom_xmat[g].reshape(3, 3)
    s = m.geom_size[g]
    t = m.geom_type[g]
    z = d.geom_xpos[g][2]
    if t == mujoco.mjtGeom.mjGEOM_SPHERE:
        return z - s[0]
    if t == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return z - s[0] - abs(R[2, 2]) * s[1]
    if t == mujoco.mjtGeom.mjGEOM_BOX:
        return z - float(np.abs(R[2]) @ s)
    return z - m.geom_rbound[g]


REPO_ROOT = Path(__file__).resolve().parents[3]


SCENE_HEADER_VERSION = "1.0.0"
HEADER_MARKER = "regrind-header:"


def header_comment(summary: str, prov: dict) -> str:
    """The two comment lines a written scene file starts with: a readable ``summary`` and the
    {schema, provenance} header (`header_info` reads it; its provenance config's task and hand
    name the scene's pair, `stages.common.scene_check.scene_pair`)."""
    import json

    info = {"schema": {"name": "scene", "version": SCENE_HEADER_VERSION}, "provenance": prov}
    # "--" may not appear inside an XML comment; in JSON it can only be inside a string
    doc = json.dumps(info, sort_keys=True).replace("--", "-\\u002d")
    return f"<!-- regrind scene: {summary} -->\n<!-- {HEADER_MARKER} {doc} -->\n"


def header_info(text: str) -> dict | None:
    """The {schema, provenance} header a written scene file starts with (None when absent)."""
    import json
    import re

    mt = re.search(r"<!-- " + re.escape(HEADER_MARKER) + r" (\{.*?\}) -->", text[:65536])
    if mt is None:
        return None
    try:
        doc = json.loads(mt.group(1))
    except json.JSONDecodeError:
        return None
    return doc if isinstance(doc, dict) else None


def portable_path(p: Path) -> str:
    """A path that is the same in every checkout: relative to the repository, pkg:<package>/<rel>
    for a file of an installed package, else absolute."""
    p = Path(p).resolve()
    if p.is_relative_to(REPO_ROOT):
        return p.relative_to(REPO_ROOT).as_posix()
    parts = p.parts
    if "site-packages" in parts:
        return "pkg:" + "/".join(parts[parts.index("site-packages") + 1:])
    return str(p)


def resolve_portable_path(s: str) -> Path:
    """The file a `portable_path` string names in this checkout / environment."""
    if s.startswith("pkg:"):
        import importlib.util

        pkg, _, rel = s[4:].partition("/")
        spec = importlib.util.find_spec(pkg)
        if spec is None or not spec.submodule_search_locations:
            return Path(s)
        return Path(list(spec.submodule_search_locations)[0]) / rel
    return Path(s) if os.path.isabs(s) else REPO_ROOT / s


def _absolute_assets(spec: mujoco.MjSpec) -> None:
    """Make every mesh/texture file path absolute (resolved against the spec's dirs)."""
    for m in spec.meshes:
        if m.file and not os.path.isabs(m.file):
            m.file = str((Path(spec.meshdir or ".") / m.file).resolve())
    for t in spec.textures:
        if t.file and not os.path.isabs(t.file):
            t.file = str((Path(spec.texturedir or ".") / t.file).resolve())


def mount_of(m: mujoco.MjModel) -> np.ndarray:
    """R0 of a compiled scene: the rotation of the wrist chain's base body (``wrist_link_tx``,
    whose parent is the world)."""
    from stages.common.geometry import quat_to_mat

    return quat_to_mat(np.asarray(m.body(wrist_link(WRIST_JOINTS[0])).quat, np.float64))


def chain_pose(wrist_qpos: np.ndarray, mount: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World (position, rotation matrix) of the wrist chain's last link, the palm's mount, from the
    6 wrist joints on a base rotated by ``mount``: (R0 t, R0 Rx Ry Rz)."""
    w = np.asarray(wrist_qpos, dtype=np.float64)
    return mount @ w[:3], mount @ Rotation.from_euler("XYZ", w[3:6]).as_matrix()


def chain_qpos(p: np.ndarray, R: np.ndarray, mount: np.ndarray) -> np.ndarray:
    """The 6 wrist joints that put the chain's last link at world (position ``p``, rotation ``R``):
    the inverse of `chain_pose` (the angles as scipy's intrinsic XYZ gives them)."""
    return np.r_[mount.T @ np.asarray(p, np.float64),
                 Rotation.from_matrix(mount.T @ np.asarray(R, np.float64)).as_euler("XYZ")]


def palm_down_mount(cfg: HandConfig) -> np.ndarray:
    """The palm body's rotation when the palm faces the table with the fingers along world +x."""
    from stages.common.geometry import quat_to_mat

    R = np.diag([1.0, -1.0, -1.0]) @ quat_to_mat(cfg.wrist_to_palm_quat)
    return np.where(np.abs(R) < 1e-12, 0.0, R)


# [world] the wrist chain's first hinge axis: 45 degrees up from the fingers' direction (+x). The
# tasks' palm normals (the last hinge's axis) stay 42 degrees or more from it on all four
# references, against 0 for an axis along the fingers (LEAP's screwdriver spin) or across the palm
FIRST_HINGE_AXIS = np.array([1.0, 0.0, 1.0]) / np.sqrt(2.0)


def wrist_mount(cfg: HandConfig) -> np.ndarray:
    """Rotation R0 of the wrist chain's base (``Scene.wrist_mount``): the palm-down rotation turned
    by the least rotation that takes its first axis to FIRST_HINGE_AXIS."""
    P = palm_down_mount(cfg)
    u, v = P[:, 0], FIRST_HINGE_AXIS
    axis = np.cross(u, v)
    angle = np.arctan2(np.linalg.norm(axis), float(u @ v))
    turn = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix() if angle > 1e-12 else np.eye(3)
    return turn @ P




def _wrist(spec: mujoco.MjSpec, R0: np.ndarray):
    """The 6-DoF wrist chain, base rotated by R0; returns the last link (the palm's mount)."""
    from stages.common.geometry import mat_to_quat

    parent = spec.worldbody
    for k, name in enumerate(WRIST_JOINTS):
        b = parent.add_body(name=wrist_link(name))
        if k == 0:
            b.quat = mat_to_quat(R0)
        b.explicitinertial = True
        # a nonzero ipos: MjSpec.to_xml drops an <inertial> whose pos is exactly zero
        b.mass, b.inertia, b.ipos = WRIST_LINK_MASS, [1e-6, 1e-6, 1e-6], [0.0, 0.0, 1e-9]
        axis = np.eye(3)[k % 3]
        slide = k < 3
        b.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_SLIDE if slide else mujoco.mjtJoint.mjJNT_HINGE,
                    axis=axis, armature=(WRIST_SLIDE if slide else WRIST_HINGE)["armature"],
                    limited=mujoco.mjtLimited.mjLIMITED_FALSE)
        parent = b
    # slide ctrl ranges: the world box WRIST_SLIDE["ctrl"] seen in the base frame
    box = np.array(WRIST_SLIDE["ctrl"])  # (3, 2) world x, y, z
    corners = np.array(np.meshgrid(*box, indexing="ij")).reshape(3, -1)
    local = R0.T @ corners
    slide_ctrl = np.stack([local.min(1), local.max(1)], 1)
    for k, name in enumerate(WRIST_JOINTS):
        p = WRIST_SLIDE if k < 3 else WRIST_HINGE
        act = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=p["kp"], kv=p["kv"])
        act.ctrlrange = list(slide_ctrl[k]) if k < 3 else list(p["ctrl"])
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-p["force"], p["force"]]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    return parent


def build_scene(task: str, hand: str | Path | HandConfig, visual: bool = True) -> Scene:
    """Compose the task-hand scene. ``visual=False`` leaves out mesh visuals (physics only)."""
    from stages.common.models.hand_config import TASKS
    from stages.common.models.hands import (
        OBJECT_CONAFFINITY,
        OBJECT_CONTYPE,
        WORLD_CONAFFINITY,
        WORLD_CONTYPE,
        hand_spec,
    )

    if task not in TASKS:
        raise InputError(None, "task", f"unknown task {task!r}; expected one of {', '.join(TASKS)}")
    cfg = hand if isinstance(hand, HandConfig) else load_hand_config(hand)
    obj = load_object(task, cfg.object_scale[task], density=cfg.object_density.get(task))

    spec = mujoco.MjSpec()
    spec.modelname = f"{task}_{cfg.name}"
    spec.compiler.degree = False
    o = spec.option
    o.timestep = TIMESTEP
    o.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    o.solver = mujoco.mjtSolver.mjSOL_NEWTON
    o.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    o.iterations, o.ls_iterations = SOLVER["iterations"], SOLVER["ls_iterations"]
    o.disableflags |= mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    for k, v in MJX_NUMERICS.items():
        spec.add_numeric(name=k, data=[float(v)])
    spec.visual.global_.offwidth, spec.visual.global_.offheight = 1280, 720

    wb = spec.worldbody
    wb.add_geom(name=TABLE_GEOM, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[TABLE_HALF_EXTENTS[0], TABLE_HALF_EXTENTS[1], 0.01],
                contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY, condim=3, friction=[0.6, 0.005, 0.0001],
                rgba=[0.55, 0.45, 0.35, 1], group=3)
    wb.add_geom(name="table_visual", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(TABLE_HALF_EXTENTS),
                pos=[0, 0, -TABLE_HALF_EXTENTS[2]], contype=0, conaffinity=0, group=1, rgba=[0.55, 0.45, 0.35, 1])
    wb.add_light(name="top", pos=[0, 0, 1.5], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)

    mount = _wrist(spec, wrist_mount(cfg))
    child = hand_spec(cfg)
    _absolute_assets(child)
    if not visual:
        _strip_visual(child)
    _match_options(child, spec)
    frame = mount.add_frame()
    try:
        with _quiet():
            # no prefix on purpose: scene names = hand.yaml names (MuJoCo warns that an empty prefix
            # could clash; names are checked unique here and by the compile below)
            frame.attach_body(child.body(cfg.palm_body), "", "")
        add_object(spec, obj, visual=visual)
    except ValueError as e:  # MjSpec refuses a name the hand shares with the scene's wrist, table or object
        raise InputError(cfg.path, None, f"scene {task}-{cfg.name} cannot be composed: {one_line(e)} "
                                         "(a hand name the scene also uses?)") from None
    for g in spec.geoms:
        if g.parent.name in obj.parts and (g.contype or g.conaffinity):
            g.contype, g.conaffinity = OBJECT_CONTYPE, OBJECT_CONAFFINITY
    # every collision geom named (Pinocchio/Coal objects are matched to MuJoCo geoms by name)
    for k, g in enumerate(spec.geoms):
        if (g.contype or g.conaffinity) and not g.name:
            g.name = f"{g.parent.name}_collision{k}"
    _absolute_assets(spec)
    try:
        with _quiet():
            spec.compile()
    except Exception as e:
        raise InputError(cfg.path, None, f"scene {task}-{cfg.name} does not compile: {one_line(e)}") from None
    # keyframe "home" = default_qpos / default_ctrl (MuJoCo viewers and MJX-only tools use it)
    q0 = Scene(task, cfg.name, cfg, obj, spec).default_qpos()
    spec.add_key(name="home", qpos=list(q0), ctrl=list(q0[: 6 + len(cfg.joints)]))
    return Scene(task, cfg.name, cfg, obj, spec, visual)


_OPTION_FIELDS = ("timestep", "iterations", "ls_iterations", "integrator", "solver", "cone", "jacobian",
                  "disableflags", "enableflags", "tolerance", "ls_tolerance", "noslip_iterations", "impratio",
                  "gravity", "density", "viscosity", "o_margin", "o_solref", "o_solimp", "o_friction",
                  "ccd_iterations", "ccd_tolerance")


def _match_options(child: mujoco.MjSpec, parent: mujoco.MjSpec) -> None:
    """The scene's options win anyway; copying them into the child avoids MuJoCo's attach-conflict
    messages."""
    for f in _OPTION_FIELDS:
        if hasattr(parent.option, f):
            try:
                setattr(child.option, f, getattr(parent.option, f))
            except (TypeError, AttributeError):
                pass


@contextlib.contextmanager
def _quiet():
    """Silence MuJoCo's C-level warnings (printed on stdout/stderr, and appended to
    MUJOCO_LOG.TXT in the current folder by MuJoCo's default handler) and their Python warnings."""
    import sys

    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    handler = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda msg: None)
    try:
        with open(os.devnull, "w") as null, warnings.catch_warnings():
            warnings.simplefilter("ignore")
            os.dup2(null.fileno(), 1)
            os.dup2(null.fileno(), 2)
            try:
                yield
            finally:
                _libc_fflush()
                os.dup2(saved[0], 1)
                os.dup2(saved[1], 2)
    finally:
        mujoco.set_mju_user_warning(handler)
        for fd in saved:
            os.close(fd)


def _libc_fflush() -> None:
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


def _strip_visual(spec: mujoco.MjSpec) -> None:
    for g in list(spec.geoms):
        if g.type == mujoco.mjtGeom.mjGEOM_MESH and not (g.contype or g.conaffinity):
            spec.delete(g)
    used = {g.meshname for g in spec.geoms if g.type == mujoco.mjtGeom.mjGEOM_MESH}
    for m in list(spec.meshes):
        if m.name not in used:
            spec.delete(m)
