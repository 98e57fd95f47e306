"""Pinocchio view of a scene MJCF: the same joints, sites and collision geometry as MuJoCo.

    pin_scene = PinScene.from_scene(build_scene(task, hand))   # or PinScene(xml_text)
    q = pin_scene.q_from_qpos(qpos)                   # MuJoCo qpos -> Pinocchio q
    p = pin_scene.site_positions(qpos, names)         # (S, 3) world positions
    J = pin_scene.site_jacobians(qpos, names)         # (S, 3, nv) in MuJoCo's velocity order

Pinocchio's MJCF parser (pin 4.1) reads only the first body tree under <worldbody>, so the scene
is split into one MJCF per top-level body (the robot on its wrist chain with the world geoms; the
object) and the models are joined with ``pin.appendModel``; every element comes from the scene
file itself, unchanged.

Conventions that differ between the two libraries, handled here:
- free joint q: MuJoCo [pos, quat wxyz], Pinocchio [pos, quat xyzw];
- free joint velocity: MuJoCo [linear in world, angular in body], Pinocchio [linear in body,
  angular in body]. ``site_jacobians`` returns columns in MuJoCo's qvel order and convention
  (J @ qvel = world velocity of the site), so it can be used with MuJoCo velocities directly;
- other joints are mapped by name.
"""

from __future__ import annotations

import copy
import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from stages.common.errors import InputError, one_line


@dataclass(frozen=True)
class _JointMap:
    name: str
    kind: str  # "free" or "scalar"
    mj_qpos: int
    mj_dof: int
    pin_q: int
    pin_v: int


def _split_worldbody(xml: str) -> list[str]:
    """One MJCF text per top-level body; world geoms/sites/lights go with the first one.
    Sections that name elements of other trees (actuators, sensors, contact excludes,
    equalities, tendons, keyframes) are dropped: Pinocchio needs only the kinematic tree."""
    root = ET.fromstring(xml)
    wb = root.find("worldbody")
    tops = [c for c in wb if c.tag == "body"]
    out = []
    for k, top in enumerate(tops):
        r2 = copy.deepcopy(root)
        for tag in ("actuator", "sensor", "contact", "equality", "tendon", "keyframe"):
            for el in r2.findall(tag):
                r2.remove(el)
        wb2 = r2.find("worldbody")
        for c in list(wb2):
            if c.tag == "body":
                if c.get("name") != top.get("name"):
                    wb2.remove(c)
            elif k > 0:
                wb2.remove(c)
        out.append(ET.tostring(r2, encoding="unicode"))
    return out


class PinScene:
    """Pinocchio model + Coal collision geometry of a scene MJCF, with MuJoCo name mapping."""

    def __init__(self, xml: str, mj_model: mujoco.MjModel | None = None, source: str | Path | None = None):
        self.xml = xml
        self.mj = mj_model if mj_model is not None else mujoco.MjModel.from_xml_string(xml)
        parts = _split_worldbody(xml)
        model = geom = None
        with tempfile.TemporaryDirectory() as tmp:
            for i, text in enumerate(parts):
                f = os.path.join(tmp, f"part{i}.xml")
                Path(f).write_text(text)
                try:
                    m_i = pin.buildModelFromMJCF(f)
                    g_i = pin.buildGeomFromMJCF(m_i, f, pin.GeometryType.COLLISION)
                except Exception as e:  # the parser raises RuntimeError/ValueError with its message
                    raise InputError(source, None, f"Pinocchio cannot read the scene MJCF: {one_line(e)}") from None
                if model is None:
                    model, geom = m_i, g_i
                else:
                    model, geom = pin.appendModel(model, m_i, geom, g_i, 0, pin.SE3.Identity())
        self.model: pin.Model = model
        self.geom_model: pin.GeometryModel = geom
        self.data = self.model.createData()
        self._map_joints()
        self._frame_ids: dict[str, int] = {}

    @classmethod
    def from_scene(cls, scene) -> PinScene:
        return cls(scene.xml, scene.model, source=f"scene {scene.task}-{scene.hand}")

    @classmethod
    def from_file(cls, path: str | Path) -> PinScene:
        path = Path(path)
        xml = path.read_text()
        # relative asset paths in the file are relative to it: load MuJoCo from the path
        return cls(xml, mujoco.MjModel.from_xml_path(str(path)), source=path)

    # ---- joint mapping ----
    def _map_joints(self):
        m = self.mj
        maps = []
        for jid in range(1, self.model.njoints):
            name = self.model.names[jid]
            jm = self.model.joints[jid]
            mid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
            if mid < 0:
                raise InputError(None, "joint", f"Pinocchio joint {name!r} has no MuJoCo joint of that name")
            t = m.jnt_type[mid]
            kind = "free" if t == mujoco.mjtJoint.mjJNT_FREE else "scalar"
            if kind == "scalar" and (jm.nq != 1 or t == mujoco.mjtJoint.mjJNT_BALL):
                raise InputError(None, "joint", f"joint {name!r}: unsupported joint type for the mapping")
            maps.append(_JointMap(name, kind, int(m.jnt_qposadr[mid]), int(m.jnt_dofadr[mid]), jm.idx_q, jm.idx_v))
        if self.model.nq != m.nq or self.model.nv != m.nv:
            raise InputError(None, None, f"Pinocchio (nq {self.model.nq}, nv {self.model.nv}) and MuJoCo "
                             f"(nq {m.nq}, nv {m.nv}) disagree on the scene's joints")
        self.joint_maps = tuple(maps)
        # permutations for the scalar joints
        sc = [j for j in maps if j.kind == "scalar"]
        self._sq_mj = np.array([j.mj_qpos for j in sc], dtype=np.int64)
        self._sq_pin = np.array([j.pin_q for j in sc], dtype=np.int64)
        self._sv_mj = np.array([j.mj_dof for j in sc], dtype=np.int64)
        self._sv_pin = np.array([j.pin_v for j in sc], dtype=np.int64)
        self._free = [j for j in maps if j.kind == "free"]

    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    def q_from_qpos(self, qpos: np.ndarray) -> np.ndarray:
        qpos = np.asarray(qpos, dtype=np.float64)
        q = np.zeros(self.model.nq)
        q[self._sq_pin] = qpos[self._sq_mj]
        for j in self._free:
            a, b = j.mj_qpos, j.pin_q
            q[b:b + 3] = qpos[a:a + 3]
            w, x, y, z = qpos[a + 3:a + 7] / np.linalg.norm(qpos[a + 3:a + 7])
            q[b + 3:b + 7] = (x, y, z, w)
        return q

    def qpos_from_q(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=np.float64)
        qpos = np.zeros(self.mj.nq)
        qpos[self._sq_mj] = q[self._sq_pin]
        for j in self._free:
            a, b = j.mj_qpos, j.pin_q
            qpos[a:a + 3] = q[b:b + 3]
            x, y, z, w = q[b + 3:b + 7]
            qpos[a + 3:a + 7] = (w, x, y, z)
        return qpos

    def v_from_qvel(self, qvel: np.ndarray, qpos: np.ndarray) -> np.ndarray:
        """MuJoCo qvel -> Pinocchio v (free joints: world linear -> body linear)."""
        qvel = np.asarray(qvel, dtype=np.float64)
        v = np.zeros(self.model.nv)
        v[self._sv_pin] = qvel[self._sv_mj]
        for j in self._free:
            R = _quat_wxyz_to_mat(np.asarray(qpos)[j.mj_qpos + 3:j.mj_qpos + 7])
            v[j.pin_v:j.pin_v + 3] = R.T @ qvel[j.mj_dof:j.mj_dof + 3]
            v[j.pin_v + 3:j.pin_v + 6] = qvel[j.mj_dof + 3:j.mj_dof + 6]
        return v

    def jacobian_to_mujoco(self, J_pin: np.ndarray, qpos: np.ndarray) -> np.ndarray:
        """Columns of a Pinocchio Jacobian (..., nv) re-ordered and converted so that
        J_mj @ qvel == J_pin @ v for the MuJoCo velocity qvel."""
        J = np.zeros(J_pin.shape[:-1] + (self.mj.nv,))
        J[..., self._sv_mj] = J_pin[..., self._sv_pin]
        for j in self._free:
            R = _quat_wxyz_to_mat(np.asarray(qpos)[j.mj_qpos + 3:j.mj_qpos + 7])
            J[..., j.mj_dof:j.mj_dof + 3] = J_pin[..., j.pin_v:j.pin_v + 3] @ R.T
            J[..., j.mj_dof + 3:j.mj_dof + 6] = J_pin[..., j.pin_v + 3:j.pin_v + 6]
        return J

    # ---- kinematics ----
    def frame_id(self, name: str) -> int:
        fid = self._frame_ids.get(name)
        if fid is None:
            if not self.model.existFrame(name):
                sites = sorted(f.name for f in self.model.frames if f.type == pin.FrameType.OP_FRAME)
                raise InputError(None, "site", f"site {name!r} not in the scene; sites: {', '.join(sites[:30])}"
                                 + (" ..." if len(sites) > 30 else ""))
            fid = self.model.getFrameId(name)
            self._frame_ids[name] = fid
        return fid

    def forward(self, qpos: np.ndarray) -> None:
        """Forward kinematics (joint and frame placements, geometry placements) at MuJoCo qpos."""
        self._q = self.q_from_qpos(qpos)
        self._qpos = np.asarray(qpos, dtype=np.float64).copy()
        pin.forwardKinematics(self.model, self.data, self._q)
        pin.updateFramePlacements(self.model, self.data)

    def site_positions(self, qpos: np.ndarray, names) -> np.ndarray:
        """World positions (S, 3) of sites (Pinocchio frames of the same name)."""
        self.forward(qpos)
        return np.stack([self.data.oMf[self.frame_id(n)].translation for n in names])

    def site_poses(self, qpos: np.ndarray, names) -> tuple[np.ndarray, np.ndarray]:
        """World positions (S, 3) and rotation matrices (S, 3, 3) of sites."""
        self.forward(qpos)
        ids = [self.frame_id(n) for n in names]
        return (np.stack([self.data.oMf[i].translation for i in ids]),
                np.stack([self.data.oMf[i].rotation for i in ids]))

    def site_jacobians(self, qpos: np.ndarray, names, mujoco_order: bool = True) -> np.ndarray:
        """Translational Jacobians (S, 3, nv) of the sites' world positions (LOCAL_WORLD_ALIGNED).
        Columns in MuJoCo's qvel order/convention (default) or Pinocchio's v."""
        self.forward(qpos)
        pin.computeJointJacobians(self.model, self.data, self._q)
        J = np.stack([pin.getFrameJacobian(self.model, self.data, self.frame_id(n),
                                           pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3] for n in names])
        return self.jacobian_to_mujoco(J, qpos) if mujoco_order else J

    def frame_jacobian6(self, qpos: np.ndarray, name: str, mujoco_order: bool = True) -> np.ndarray:
        """(6, nv) spatial Jacobian [linear; angular] of a site/body frame, LOCAL_WORLD_ALIGNED."""
        self.forward(qpos)
        pin.computeJointJacobians(self.model, self.data, self._q)
        J = pin.getFrameJacobian(self.model, self.data, self.frame_id(name), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return self.jacobian_to_mujoco(J, qpos) if mujoco_order else J


def _quat_wxyz_to_mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return pin.Quaternion(w, x, y, z).toRotationMatrix()
