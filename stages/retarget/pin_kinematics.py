"""Pinocchio kinematics of the scene's robot (wrist + hand), parsed from the same MJCF as MuJoCo
(by `stages.common.models.kinematics.PinScene`):
keypoint-site positions, their frame Jacobians and body Jacobians (LOCAL_WORLD_ALIGNED) for the
retargeting variables. Sites Pinocchio's MJCF parser drops (bodies without a joint) are added as
operational frames at their MuJoCo placement in their body."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from stages.common.errors import InputError

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class PinocchioKinematics:
    def __init__(self, xml: str | Path, mj_model: mujoco.MjModel, var_names, site_ids, body_ids):
        from stages.common.models.kinematics import PinScene

        text = str(xml)
        if text.lstrip().startswith("<"):
            self.model = PinScene(text, mj_model).model
        else:
            self.model = PinScene.from_file(text).model
        md = self.model
        self.data = md.createData()
        self.q_idx, self.v_idx = [], []
        for n in var_names:
            if not md.existJointName(n):
                raise InputError(xml if len(xml) < 300 else None, f"joint {n}", "not in the Pinocchio model")
            j = md.joints[md.getJointId(n)]
            if j.nq != 1:
                raise InputError(None, f"joint {n}", "must be a 1-DoF joint in Pinocchio")
            self.q_idx.append(j.idx_q)
            self.v_idx.append(j.idx_v)
        self.q_idx, self.v_idx = np.array(self.q_idx), np.array(self.v_idx)
        self.q = pin.neutral(md)
        m = mj_model
        self.site_frames = [self._frame_for_site(m, int(s)) for s in site_ids]
        self.body_frames = {int(b): self._frame_for_body(m, int(b)) for b in body_ids}

    def _frame_for_body(self, m, b: int) -> int:
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)
        if not self.model.existFrame(name, pin.FrameType.BODY):
            raise InputError(None, f"body {name}", "not a body frame of the Pinocchio model")
        return self.model.getFrameId(name, pin.FrameType.BODY)

    def _frame_for_site(self, m, s: int) -> int:
        md = self.model
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, s)
        if md.existFrame(name, pin.FrameType.OP_FRAME):
            return md.getFrameId(name, pin.FrameType.OP_FRAME)
        body = self._frame_for_body(m, int(m.site_bodyid[s]))
        parent = md.frames[body]
        w, x, y, z = m.site_quat[s]
        place = pin.SE3(pin.Quaternion(w, x, y, z).toRotationMatrix(), np.array(m.site_pos[s], float))
        return md.addFrame(pin.Frame(name, parent.parentJoint, body, parent.placement * place,
                                     pin.FrameType.OP_FRAME))

    def forward(self, q: np.ndarray) -> None:
        self.q[self.q_idx] = q
        pin.computeJointJacobians(self.model, self.data, self.q)  # also runs forward kinematics
        pin.updateFramePlacements(self.model, self.data)

    def keypoints(self) -> np.ndarray:
        return np.array([self.data.oMf[f].translation for f in self.site_frames])

    def keypoint_jacobians(self) -> np.ndarray:
        return np.stack([pin.getFrameJacobian(self.model, self.data, f, LWA)[:3, self.v_idx]
                         for f in self.site_frames])

    def body_jacobian(self, body: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(origin (3,), Jp (3, n), Jr (3, n)) of a MuJoCo body's frame."""
        f = self.body_frames[body]
        J = pin.getFrameJacobian(self.model, self.data, f, LWA)[:, self.v_idx]
        return self.data.oMf[f].translation.copy(), J[:3], J[3:]
