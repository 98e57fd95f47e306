"""From a demo to a reference: resampling, object-scale scaling, object keypoints, the chosen
method, task-phase detection, quality metrics and the `reference` artifact's arrays and meta."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from stages.common import pairs
from stages.common.demo import Demo, resample
from stages.common.errors import InputError
from stages.common.geometry import quat_conj, quat_mul, quat_to_axis_angle
from stages.common.keypoints import OPENPOSE_NAMES
from stages.common.rates import REFERENCE_RATE_HZ

from .mesh import InteractionMesh, smoothed_adjacency
from .model import SceneModel, keypoint_map
from .rest import apply_offset, offset_angle_deg, rest_offset
from .solver import RetargetConfig, RetargetResult, retarget_interaction_mesh

METHODS = ("interaction-mesh", "ik", "ik-project")
PICKUP_LIFT = 0.01       # [m] object displacement from its first pose that counts as picked up (1x scale)
PICKUP_ANGLE = 0.15      # [rad] ... or rotation


@dataclass
class RetargetInputs:
    """Per-frame inputs at the retarget rate, already scaled to the pair's object scale."""

    t: np.ndarray                       # (T,)
    object_qpos: np.ndarray             # (T, 7) pos + quat wxyz
    object_joint: np.ndarray | None     # (T,)
    object_keypoints: np.ndarray        # (T, 50, 3)
    human_keypoints: np.ndarray         # (T, K, 3) in keypoint-map order
    human_keypoints21: np.ndarray       # (T, 21, 3)
    scale: float
    pivot: np.ndarray                   # (3,) the fixed point of the scaling
    keypoint_names: list[str]
    # the body-frame offset (d_pos [m], d_quat wxyz) that put the object at its own rest (rest.py), or None
    rest_offset: tuple[np.ndarray, np.ndarray] | None = None


def scale_about(points: np.ndarray, pivot: np.ndarray, s: float) -> np.ndarray:
    return pivot + s * (np.asarray(points, float) - pivot)


def prepare_inputs(demo: Demo, obj, hand, scale: float, rate_hz: float = REFERENCE_RATE_HZ, frames: int | None = None,
                   source: str | None = None, settle: bool = True) -> RetargetInputs:
    """Resample ``demo`` to ``rate_hz``, check the used hand keypoints for NaN, and scale the human
    keypoints and object position by ``scale / demo.object_scale`` about the pivot
    (x0, y0, 0): the object's first position projected on the table, so the table stays at z = 0.
    ``obj`` is the ObjectModel at the pair's scale (its keypoints are already scaled, its masses
    the scene's). ``settle``: move the object's trajectory by the body-frame offset that puts its
    first pose at the object's own rest (`rest.py`), where the demo starts with it lying still."""
    if demo.hand_keypoints is None:
        raise InputError(source, "/hand/keypoints", "the demo has no hand keypoints to retarget")
    d = demo if abs(demo.rate_hz - rate_hz) < 1e-9 else resample(demo, rate_hz)
    T = d.num_frames if frames is None else min(int(frames), d.num_frames)
    names = [h for h, _, _ in keypoint_map(hand)]
    idx = [OPENPOSE_NAMES.index(n) for n in names]
    hk21 = np.asarray(d.hand_keypoints[:T], float)
    bad = np.nonzero(~np.isfinite(hk21[:, idx]).all(axis=(1, 2)))[0]
    if len(bad):
        shown = ", ".join(str(int(b)) for b in bad[:10]) + (" ..." if len(bad) > 10 else "")
        raise InputError(source, "/hand/keypoints",
                         f"{len(bad)} frame(s) at {rate_hz:g} Hz have NaN in keypoints the hand uses: {shown}")
    s = float(scale) / float(demo.object_scale or 1.0)
    pos = np.asarray(d.object_pos[:T], float)
    pivot = np.array([pos[0, 0], pos[0, 1], 0.0])
    pos_s = scale_about(pos, pivot, s)
    quat = np.asarray(d.object_quat[:T], float)
    joint = None if d.object_joint is None else np.asarray(d.object_joint[:T], float)
    hk21_s = scale_about(hk21, pivot, s)
    if obj.hinge is None:
        joint_for_kp = None
    else:
        joint_for_kp = np.zeros(T) if joint is None else joint
    okp = obj.keypoints_world(pos_s, quat, joint_for_kp)
    offset = rest_offset(obj, pos_s, quat, okp) if settle else None
    if offset is not None:
        pos_s, quat = apply_offset(pos_s, quat, *offset)
        okp = obj.keypoints_world(pos_s, quat, joint_for_kp)
    return RetargetInputs(t=np.asarray(d.t[:T], float), object_qpos=np.concatenate([pos_s, quat], 1),
                          object_joint=joint if obj.hinge is not None else None, object_keypoints=okp,
                          human_keypoints=hk21_s[:, idx], human_keypoints21=hk21_s, scale=s, pivot=pivot,
                          keypoint_names=names, rest_offset=offset)


def retarget_config(task: str, hand=None, **overrides) -> RetargetConfig:
    """The RetargetConfig a pair's reference is made with: the defaults, then the hand config's
    settings for ``task`` (hand.yaml ``retarget.<task>``, e.g. LEAP's fingertip depth term for the
    scissors), then ``overrides`` (a command's options; None values are left out)."""
    from dataclasses import fields

    known = {f.name for f in fields(RetargetConfig)}
    pair = dict((getattr(hand, "retarget", None) or {}).get(task, {}))
    for k, v in pair.items():
        if k not in known:
            raise InputError(getattr(hand, "path", None), f"retarget.{task}.{k}",
                             f"is not a retargeting setting; expected one of {', '.join(sorted(known))}")
        flag = isinstance(getattr(RetargetConfig, k, None), bool)  # a switch (wall_ramp_from_on) takes true/false
        if isinstance(v, bool) != flag or not isinstance(v, (int, float, str)):
            raise InputError(getattr(hand, "path", None), f"retarget.{task}.{k}",
                             f"expected {'true or false' if flag else 'a number or name'}, got {v!r}")
    return RetargetConfig(**{**pair, **{k: v for k, v in overrides.items() if v is not None}})


def run_method(method: str, model: SceneModel, hand, inp: RetargetInputs, cfg: RetargetConfig | None = None,
               progress=None) -> RetargetResult:
    cfg = cfg or RetargetConfig()
    if method == "interaction-mesh":
        return retarget_interaction_mesh(model, hand, inp.object_qpos, inp.object_joint, inp.object_keypoints,
                                         inp.human_keypoints, inp.human_keypoints21, cfg, progress,
                                         scale=inp.scale)
    from .baselines import retarget_ik, retarget_ik_project

    if method == "ik":
        res = retarget_ik(model, hand, inp.object_qpos, inp.object_joint, inp.human_keypoints,
                          inp.human_keypoints21, cfg, progress=progress)
    elif method == "ik-project":
        res = retarget_ik_project(model, hand, inp.object_qpos, inp.object_joint, inp.human_keypoints,
                                  inp.human_keypoints21, cfg, progress=progress)
    else:
        raise InputError(None, "--method", f"expected one of {', '.join(METHODS)}, got {method!r}")
    res.energy = laplacian_energies(inp.object_keypoints, inp.human_keypoints, res.robot_keypoints,
                                    cfg.topology_window)
    res.flagged = res.flagged | (res.penetration > cfg.penetration_tol)
    return res


def laplacian_energies(object_kp: np.ndarray, human_kp: np.ndarray, robot_kp: np.ndarray,
                       topology_window: int = 1) -> np.ndarray:
    """Per frame sum_i ||L_i(target) - L_i(source)||^2 on the source mesh the interaction-mesh
    method optimises (edge weights `mesh.smoothed_adjacency` over ``topology_window`` frames), so
    every method is measured on the same mesh."""
    W = smoothed_adjacency(object_kp, human_kp, topology_window)
    return np.array([float(np.sum(InteractionMesh(o, h, w).residual(r) ** 2))
                     for o, h, r, w in zip(object_kp, human_kp, robot_kp, W, strict=False)])


# ------------------------------------------------------------------------------------------------
# task phases


def detect_phases(task: str, t: np.ndarray, object_pos: np.ndarray, object_quat: np.ndarray,
                  object_joint: np.ndarray | None, scale: float = 1.0) -> tuple[int, int]:
    """(pickup_index, use_index) from the object motion (README "## Retargeting"):

    - pickup: the first frame where the object has moved more than PICKUP_LIFT * scale from its
      first position, or turned more than PICKUP_ANGLE (0 if it never does);
    - use: the task module's ``use_index`` (`stages/tasks/<task>.py`; e.g. the scissors' hinge
      opening, the screwdriver's spin), pickup when its condition never holds; always >= pickup.
    """
    disp = np.linalg.norm(object_pos - object_pos[0], axis=1)
    rel = quat_mul(object_quat, quat_conj(np.broadcast_to(object_quat[0], object_quat.shape)))
    ang = np.linalg.norm(quat_to_axis_angle(rel), axis=1)
    moved = np.nonzero((disp > PICKUP_LIFT * scale) | (ang > PICKUP_ANGLE))[0]
    pickup = int(moved[0]) if len(moved) else 0
    use = pairs.task(task, "task").use_index(t, object_pos, object_quat, object_joint, pickup)
    return pickup, int(max(use, pickup))


# ------------------------------------------------------------------------------------------------
# the artifact


def reference_arrays(res: RetargetResult, inp: RetargetInputs, model: SceneModel, hand) -> dict[str, np.ndarray]:
    T = len(inp.t)
    fingertips = list(_fingertips(hand))
    tips = []
    if fingertips:
        for t in range(T):
            model.set_object(inp.object_qpos[t, :3], inp.object_qpos[t, 3:7],
                             None if inp.object_joint is None else inp.object_joint[t])
            model.forward(res.q[t])
            tips.append(model.site_pos(fingertips))
    arrays = {
        "t": inp.t, "qpos": res.qpos, "wrist_qpos": res.q[:, :6], "wrist_pos": res.wrist_pos,
        "wrist_quat": res.wrist_quat, "joint_pos": res.q[:, 6:], "object_pos": inp.object_qpos[:, :3],
        "object_quat": inp.object_qpos[:, 3:7],
        "object_joint": np.zeros(T) if inp.object_joint is None else inp.object_joint,
        "object_keypoints": inp.object_keypoints, "robot_keypoints": res.robot_keypoints,
        "human_keypoints": inp.human_keypoints, "status": res.status.astype(np.int64),
        "flagged": res.flagged.astype(bool), "objective": res.objective, "laplacian_energy": res.energy,
        "max_penetration": res.penetration, "iterations": res.iterations.astype(np.int64),
        "solve_time": res.solve_time,
    }
    if fingertips:
        arrays["fingertip_pos"] = np.array(tips)
    if res.object_distance is not None:
        arrays["object_distance"] = res.object_distance
    if res.contact_mask is not None:
        arrays["contact_mask"] = res.contact_mask.astype(bool)
        arrays["contact_distance"] = res.contact_distance
    return arrays


def _fingertips(hand) -> list[str]:
    ft = getattr(hand, "fingertip_sites", None) or {}
    return list(ft.values()) if isinstance(ft, dict) else list(ft)


def reference_meta(task: str, hand, method: str, inp: RetargetInputs, model: SceneModel, res: RetargetResult,
                   cfg: RetargetConfig, pickup: int, use: int, scene_sha256: str | None = None) -> dict:
    from .solver import velocity_bounds

    meta = {
        "rate_hz": float(cfg.rate_hz), "task": task, "hand": str(hand.name), "method": method,
        "object_scale": float(inp.scale), "joint_names": list(hand.joints), "keypoint_names": inp.keypoint_names,
        "keypoint_sites": list(model.keypoint_sites),
        "fingertip_sites": _fingertips(hand), "pickup_index": int(pickup), "use_index": int(use),
        "flagged_frames": [int(i) for i in np.nonzero(res.flagged)[0]],
        "scale_pivot": [float(x) for x in inp.pivot],
        # the body-frame offset that put the captured object at the robot object's own rest (rest.py)
        "object_rest_offset": None if inp.rest_offset is None else {
            "pos_m": [float(x) for x in inp.rest_offset[0]], "quat_wxyz": [float(x) for x in inp.rest_offset[1]],
            "angle_deg": offset_angle_deg(inp.rest_offset[1])},
        "variable_names": list(model.var_names),
        # unlimited joints as +-1e9 (JSON has no infinity)
        "variable_range": [[float(max(a, -1e9)), float(min(b, 1e9))] for a, b in zip(model.lower, model.upper, strict=True)],
        "velocity_limit": [float(v) for v in velocity_bounds(model, cfg, hand)],
    }
    if getattr(hand, "path", None) is not None:  # how evaluate and train find a hand given by path
        from stages.common.pairs import hand_ref

        ref = hand_ref(hand.path)
        if ref != meta["hand"]:  # (a hand under assets/hands is found by its name)
            meta["hand_yaml"] = ref
    if scene_sha256:
        meta["scene_sha256"] = scene_sha256
    return meta


def replace_cfg(cfg: RetargetConfig, **kw) -> RetargetConfig:
    return replace(cfg, **kw)
