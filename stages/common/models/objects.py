"""Task objects (one per task module): loaded from their asset, and added to a MuJoCo spec.

Each object lives in ``assets/objects/<task>/``: ``object.yaml`` (dimensions, frame, parts, joint,
masses and inertias, primitive collision geoms, the 50 keypoints) plus visual meshes (binary STL).
Everything there is written by the generator (``stages.common.models.object_meshes``, from each task
module's ``build_object``: ``python -m stages.common.models.object_meshes --rebuild``);
:func:`load_object` reads only the asset.

Frames (1x scale; an object at scale s is uniformly scaled by s about its body origin): each
object's ``frame`` field in its object.yaml says where its origin and axes are (written by its task
module's ``build_object``). An object has one root part (carrying the free joint) and at most one
hinge, turning a child part by theta about an axis of the parent's frame.

Collision geometry is capsules only (MJX collides capsules with capsules, boxes, spheres and
planes; no cylinders). Masses come from the visual solids' volumes and material densities.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from stages.common import pairs
from stages.common.errors import InputError
from stages.common.geometry import mat_to_quat, quat_mul, quat_rotate, quat_to_mat
from stages.common.yaml_file import read_yaml_mapping

ASSET_DIR = Path(__file__).resolve().parents[3] / "assets" / "objects"
TASKS = pairs.tasks()
N_KEYPOINTS = 50
DENSITY = {"steel": 7850.0, "plastic": 1150.0}  # [kg/m^3]


# --------------------------------------------------------------------------------------------
# Loaded model
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Capsule:
    """A collision capsule in its part's frame: segment p0-p1 [m], radius [m]."""

    name: str
    p0: np.ndarray
    p1: np.ndarray
    radius: float


@dataclass(frozen=True)
class Part:
    name: str
    parent: str | None
    mass: float  # [kg]
    com: np.ndarray  # (3,) [m] in the part frame
    inertia_diag: np.ndarray  # (3,) [kg m^2] principal moments about the COM
    inertia_quat: np.ndarray  # (4,) wxyz, principal axes in the part frame
    meshes: tuple[tuple[str, str], ...]  # (file, material)
    capsules: tuple[Capsule, ...]


@dataclass(frozen=True)
class Hinge:
    """An object's revolute joint (the scissors' pivot): child part turns by theta about ``axis`` at ``pos``
    (both in the parent frame)."""

    name: str
    parent: str
    child: str
    axis: np.ndarray
    pos: np.ndarray
    range: tuple[float, float]  # [rad]
    damping: float  # [N m s/rad]
    frictionloss: float  # [N m]
    armature: float  # [kg m^2]


@dataclass(frozen=True)
class ObjectModel:
    """An object at one scale. Positions in [m]; quaternions wxyz.

    ``parts`` lists body names, root first; ``keypoints_local[i]`` is keypoint i in the frame of
    part ``parts[keypoint_part[i]]``.
    """

    task: str
    scale: float
    parts: tuple[str, ...]
    part_info: tuple[Part, ...]
    keypoints_local: np.ndarray  # (50, 3)
    keypoint_part: np.ndarray  # (50,) int
    hinge: Hinge | None
    asset_dir: Path
    length: float  # [m] overall length at this scale
    rest_height: float  # [m] body-origin height when lying on the table (body z up)
    colors: dict[str, tuple[float, ...]] = field(default_factory=dict)  # visual rgba per material (object.yaml)

    # ---- kinematics (numpy, vectorised over leading axes) ----
    def part_poses(self, pos, quat, joint=None) -> tuple[np.ndarray, np.ndarray]:
        """World poses of every part: (pos (..., P, 3), quat (..., P, 4) wxyz) from the root
        pose (pos (..., 3), quat (..., 4)) and the hinge angle (...) [rad] (ignored without one)."""
        pos = np.asarray(pos, dtype=np.float64)
        quat = np.asarray(quat, dtype=np.float64)
        poses_p, poses_q = [pos], [quat]
        if self.hinge is not None:
            theta = np.zeros(pos.shape[:-1]) if joint is None else np.asarray(joint, dtype=np.float64)
            theta = np.broadcast_to(theta, pos.shape[:-1])
            h = self.hinge
            axis = h.axis / np.linalg.norm(h.axis)
            q_rel = np.concatenate([np.cos(theta / 2)[..., None], np.sin(theta / 2)[..., None] * axis], -1)
            poses_p.append(pos + quat_rotate(quat, np.broadcast_to(h.pos, pos.shape)))
            poses_q.append(quat_mul(quat, q_rel))
        return np.stack(poses_p, -2), np.stack(poses_q, -2)

    def keypoints_world(self, pos, quat, joint=None) -> np.ndarray:
        """World positions (..., 50, 3) of the keypoints."""
        pp, pq = self.part_poses(pos, quat, joint)
        R = quat_to_mat(pq)[..., self.keypoint_part, :, :]  # (..., 50, 3, 3)
        return np.einsum("...kij,kj->...ki", R, self.keypoints_local) + pp[..., self.keypoint_part, :]

    def blade_axes_world(self, pos, quat, joint=None) -> np.ndarray:
        """A two-part hinged object's parts' body +x in world, (..., 2, 3) as [root, child] (the
        scissors' blade axes: [bottom, top])."""
        if self.hinge is None:
            raise ValueError("blade_axes_world is defined for a two-part hinged object (two blades) only")
        _, pq = self.part_poses(pos, quat, joint)
        return quat_to_mat(pq)[..., :, 0]

    def long_axis_world(self, quat) -> np.ndarray:
        """The body +y in world, (..., 3) (the screwdriver's long axis, towards the tip)."""
        return quat_to_mat(np.asarray(quat, dtype=np.float64))[..., :, 1]

    # ---- geometry ----
    def visual_meshes(self) -> dict[str, list[trimesh.Trimesh]]:
        """Visual meshes per part, in the part frame at this scale."""
        out = {}
        for p in self.part_info:
            out[p.name] = [_load_mesh(self.asset_dir / f, self.scale) for f, _ in p.meshes]
        return out

    def mesh_file(self, rel: str) -> Path:
        return self.asset_dir / rel

    def default_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Lying on the table (body z up, origin at the table centre), (pos, quat)."""
        return np.array([0.0, 0.0, self.rest_height]), np.array([1.0, 0.0, 0.0, 0.0])


def _load_mesh(path: Path, scale: float) -> trimesh.Trimesh:
    m = trimesh.load(path, force="mesh")  # process: merge the STL triangle soup
    m.apply_scale(scale)
    return m


# --------------------------------------------------------------------------------------------
# Loading and validation
# --------------------------------------------------------------------------------------------

def _need(d, key, src, where, kind=None):
    if not isinstance(d, dict) or key not in d:
        raise InputError(src, f"{where}{key}", "missing")
    v = d[key]
    if kind is not None and not isinstance(v, kind):
        raise InputError(src, f"{where}{key}", f"expected {kind.__name__ if isinstance(kind, type) else kind}, got {type(v).__name__}")
    return v


def _vec(d, key, src, where, n):
    v = _need(d, key, src, where)
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(src, f"{where}{key}", f"expected {n} numbers, got {v!r}") from None
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise InputError(src, f"{where}{key}", f"expected {n} finite numbers, got {v!r}")
    return a


def _num(d, key, src, where, lo=None):
    v = _need(d, key, src, where)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise InputError(src, f"{where}{key}", f"expected a number, got {v!r}")
    if lo is not None and v <= lo:
        raise InputError(src, f"{where}{key}", f"expected a number > {lo}, got {v!r}")
    return float(v)


def object_yaml_path(task_or_path: str | Path) -> Path:
    p = Path(task_or_path)
    if p.suffix in (".yaml", ".yml"):
        return p
    if str(task_or_path) in TASKS:
        return ASSET_DIR / str(task_or_path) / "object.yaml"
    raise InputError(None, "task", f"unknown task {task_or_path!r}; expected one of {', '.join(TASKS)} or a path to object.yaml")


def load_object(task: str | Path, scale: float = 1.0, density: float | None = None) -> ObjectModel:
    """Load ``assets/objects/<task>/object.yaml`` (or an explicit object.yaml path) at ``scale``.

    ``density`` [kg/m^3]: the object is one uniform material (a 3D print: the material's density
    x its effective fill fraction) instead of the file's materials; masses, centres of mass and
    inertias are then recomputed from the part's meshes at this scale.

    Raises InputError (one line naming the file and field) on a malformed file."""
    src = object_yaml_path(task)
    if not src.is_file():
        raise InputError(src, None, "object file not found")
    if not (isinstance(scale, (int, float)) and np.isfinite(scale) and scale > 0):
        raise InputError(src, "scale", f"expected a positive number, got {scale!r}")
    doc = read_yaml_mapping(src)
    name = _need(doc, "name", src, "", str)
    s = float(scale)
    parts_doc = _need(doc, "parts", src, "", list)
    if not parts_doc:
        raise InputError(src, "parts", "expected at least one part")
    parts: list[Part] = []
    names: list[str] = []
    for i, pd in enumerate(parts_doc):
        w = f"parts[{i}]."
        pname = _need(pd, "name", src, w, str)
        parent = pd.get("parent") if isinstance(pd, dict) else None
        if i == 0 and parent is not None:
            raise InputError(src, w + "parent", "the first part is the root and has no parent")
        if i > 0 and parent not in names:
            raise InputError(src, w + "parent", f"expected one of the earlier parts {names}, got {parent!r}")
        inertia = _need(pd, "inertia", src, w, dict)
        diag = _vec(inertia, "diag", src, w + "inertia.", 3)
        if np.any(diag <= 0):
            raise InputError(src, w + "inertia.diag", f"expected positive moments, got {diag.tolist()}")
        iq = _vec(inertia, "quat", src, w + "inertia.", 4)
        meshes = []
        for j, md in enumerate(_need(pd, "meshes", src, w, list)):
            f = _need(md, "file", src, f"{w}meshes[{j}].", str)
            mat = _need(md, "material", src, f"{w}meshes[{j}].", str)
            if mat not in DENSITY:
                raise InputError(src, f"{w}meshes[{j}].material", f"expected one of {sorted(DENSITY)}, got {mat!r}")
            if not (src.parent / f).is_file():
                raise InputError(src, f"{w}meshes[{j}].file", f"mesh file {src.parent / f} not found")
            meshes.append((f, mat))
        caps = []
        for j, cd in enumerate(_need(pd, "collision", src, w, list)):
            cw = f"{w}collision[{j}]."
            if _need(cd, "type", src, cw, str) != "capsule":
                raise InputError(src, cw + "type", f"expected 'capsule', got {cd['type']!r}")
            fromto = _vec(cd, "fromto", src, cw, 6)
            caps.append(Capsule(_need(cd, "name", src, cw, str), fromto[:3] * s, fromto[3:] * s,
                                _num(cd, "radius", src, cw, lo=0.0) * s))
        if not caps:
            raise InputError(src, w + "collision", "expected at least one collision capsule")
        mass, com, diag, iq = _num(pd, "mass", src, w, lo=0.0) * s**3, _vec(pd, "com", src, w, 3) * s, diag * s**5, iq
        if density is not None:
            solids = [(_load_mesh(src.parent / f, s), "print") for f, _ in meshes]
            mass, com, diag, iq = mass_props(solids, {"print": float(density)})
        parts.append(Part(pname, parent, mass, com, diag, iq / np.linalg.norm(iq), tuple(meshes), tuple(caps)))
        names.append(pname)
    hinge = None
    if doc.get("joint") is not None:
        jd = doc["joint"]
        w = "joint."
        if _need(jd, "type", src, w, str) != "hinge":
            raise InputError(src, w + "type", f"expected 'hinge', got {jd['type']!r}")
        child = _need(jd, "child", src, w, str)
        if child not in names[1:]:
            raise InputError(src, w + "child", f"expected one of {names[1:]}, got {child!r}")
        rng = _vec(jd, "range", src, w, 2)
        if rng[0] >= rng[1]:
            raise InputError(src, w + "range", f"expected lower < upper, got {rng.tolist()}")
        # joint torques scale like force x length (mass x length^2 / time^2): s^4
        hinge = Hinge(_need(jd, "name", src, w, str), parts[names.index(child)].parent, child,
                      _vec(jd, "axis", src, w, 3), _vec(jd, "pos", src, w, 3) * s, (float(rng[0]), float(rng[1])),
                      _num(jd, "damping", src, w) * s**4, _num(jd, "frictionloss", src, w) * s**4,
                      _num(jd, "armature", src, w) * s**5)
    elif len(parts) > 1:
        raise InputError(src, "joint", "an object with several parts needs a joint")
    kd = _need(doc, "keypoints", src, "", list)
    if len(kd) != N_KEYPOINTS:
        raise InputError(src, "keypoints", f"expected {N_KEYPOINTS} keypoints, got {len(kd)}")
    kp, kpart = np.zeros((N_KEYPOINTS, 3)), np.zeros(N_KEYPOINTS, dtype=np.int64)
    for i, k in enumerate(kd):
        w = f"keypoints[{i}]."
        part = _need(k, "part", src, w, str)
        if part not in names:
            raise InputError(src, w + "part", f"expected one of {names}, got {part!r}")
        kpart[i] = names.index(part)
        kp[i] = _vec(k, "pos", src, w, 3) * s
    length = _num(doc, "length", src, "", lo=0.0) * s
    rest = _num(doc, "rest_height", src, "", lo=0.0) * s
    if name != src.parent.name and src.parent.parent == ASSET_DIR:
        raise InputError(src, "name", f"expected {src.parent.name!r} (the folder name), got {name!r}")
    colors = {}
    for mat, rgba in (_need(doc, "colors", src, "", dict) if "colors" in doc else {}).items():
        c = _vec(doc["colors"], mat, src, "colors.", 4)
        if np.any(c < 0) or np.any(c > 1):
            raise InputError(src, f"colors.{mat}", f"expected 4 numbers in [0, 1] (rgba), got {rgba!r}")
        colors[str(mat)] = tuple(float(v) for v in c)
    return ObjectModel(name, s, tuple(names), tuple(parts), kp, kpart, hinge, src.parent, length, rest, colors)


# --------------------------------------------------------------------------------------------
# MJCF (MuJoCo spec) of an object
# --------------------------------------------------------------------------------------------

FREE_JOINT = "object_free"
# Armature on the object's free joint [kg m^2 on the rotations, kg on the translations]: a
# numerical regulariser, not physics. At 1x scale the objects' smallest principal inertia is tiny
# (scissors long axis 2.5e-6 kg m^2); the MJX env's 4-iteration Newton solve leaves its
# unconverged error mostly on that axis, which spins the object up until implicitfast diverges
# (WUJI scissors: 58 of 400 random-residual episodes in MuJoCo C float64; 0 with 1e-5 and 6
# solver iterations, the WUJI env default). 1e-5 is about 10 % of the larger axes at 1x and
# 1 % at LEAP's 2x (inertia grows as s^5).
FREE_JOINT_ARMATURE = 1e-5
HINGE_JOINT = "object_hinge"
DEFAULT_RGBA = (0.75, 0.75, 0.78, 1.0)  # a material the object.yaml gives no colour


def _capsule_frame(c: Capsule) -> tuple[np.ndarray, np.ndarray, float]:
    """Centre, wxyz quat (capsule z along the segment) and half-length of a capsule."""
    d = c.p1 - c.p0
    L = float(np.linalg.norm(d))
    z = d / L
    # rotation taking +z to z (shortest arc)
    w = 1.0 + z[2]
    q = np.array([w, -z[1], z[0], 0.0]) if w > 1e-9 else np.array([0.0, 1.0, 0.0, 0.0])
    return 0.5 * (c.p0 + c.p1), q / np.linalg.norm(q), 0.5 * L


def add_object(spec, obj: ObjectModel, visual: bool = True, keypoint_sites: bool = True,
               friction: tuple[float, float, float] = (0.8, 0.005, 0.0001)):
    """Add ``obj`` to ``spec``'s worldbody: root body with free joint ``object_free``, child
    parts (hinge ``object_hinge``), capsule collision geoms ``<part>_<capsule>``, visual mesh
    geoms (group 2, no contact) and keypoint sites ``object_kp_00..49``. Returns the root body."""
    import mujoco

    pos, quat = obj.default_pose()
    bodies = {}
    for p in obj.part_info:
        parent = spec.worldbody if p.parent is None else bodies[p.parent]
        b = parent.add_body(name=p.name)
        if p.parent is None:
            b.pos, b.quat = pos, quat
            fj = b.add_freejoint(name=FREE_JOINT)
            fj.armature = FREE_JOINT_ARMATURE
        else:
            h = obj.hinge
            b.pos = h.pos
            b.add_joint(name=HINGE_JOINT, type=mujoco.mjtJoint.mjJNT_HINGE, axis=h.axis, range=list(h.range),
                        limited=mujoco.mjtLimited.mjLIMITED_TRUE, damping=h.damping, frictionloss=h.frictionloss,
                        armature=h.armature)
        b.explicitinertial = True
        b.mass, b.ipos, b.iquat, b.inertia = p.mass, p.com, p.inertia_quat, p.inertia_diag
        for c in p.capsules:
            cpos, cq, half = _capsule_frame(c)
            b.add_geom(name=f"{p.name}_{c.name}", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[c.radius, half, 0],
                       pos=cpos, quat=cq, friction=list(friction), rgba=[0.8, 0.3, 0.2, 0.4], group=3,
                       contype=1, conaffinity=1, condim=3, density=0)
        if visual:
            for k, (f, mat) in enumerate(p.meshes):
                mname = f"{obj.task}_{Path(f).stem}"
                if spec.mesh(mname) is None:
                    spec.add_mesh(name=mname, file=str(obj.mesh_file(f)), scale=[obj.scale] * 3)
                rgba = list(obj.colors.get(mat, DEFAULT_RGBA))
                b.add_geom(name=f"{p.name}_visual{k}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mname,
                           contype=0, conaffinity=0, group=2, density=0, rgba=rgba)
        bodies[p.name] = b
    if keypoint_sites:
        for i in range(N_KEYPOINTS):
            bodies[obj.parts[obj.keypoint_part[i]]].add_site(
                name=keypoint_site(i), pos=obj.keypoints_local[i], size=[0.002 * obj.scale, 0, 0], group=4,
                rgba=[1, 1, 0, 1])
    return bodies[obj.parts[0]]


def keypoint_site(i: int) -> str:
    return f"object_kp_{i:02d}"


def mass_props(meshes: list[tuple[trimesh.Trimesh, str]], density: dict[str, float] = DENSITY):
    """Mass [kg], COM (3,), principal moments (3,), principal-axes quat wxyz of a union of solids."""
    M, mc = 0.0, np.zeros(3)
    for m, mat in meshes:
        M += density[mat] * m.volume
        mc += density[mat] * m.volume * m.center_mass
    com = mc / M
    I = np.zeros((3, 3))
    for m, mat in meshes:
        mm = density[mat] * m.volume
        d = m.center_mass - com
        I += m.moment_inertia * density[mat] + mm * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    ev, vec = np.linalg.eigh(I)
    if np.linalg.det(vec) < 0:
        vec[:, 2] *= -1
    return M, com, ev, mat_to_quat(vec)
