"""Check a hand model against its vendor's URDF: the fingertips over random in-limit configurations.

    python -m stages.common.models.urdf_check path/to/robot.urdf --hand NAME_OR_HAND_YAML [--n 200] [--seed 0]

prints a JSON report and exits 1 when the fingertips disagree by 2 mm or more. What to compare comes
from the hand.yaml's ``urdf_check`` section, so a hand brings its own map (the LEAP hand's compares
with the official leap-hand/LEAP_Hand_Sim URDF):

    urdf_check:
      joints: {<our joint>: <URDF joint>, ...}                 # e.g. LEAP's motor ids "0".."15"
      tips: {<our fingertip site>: {link: <URDF link>, pos: [x, y, z]}, ...}   # the tip in that link

The URDF is read with Pinocchio (`buildModelFromUrdf`; meshes are not needed). Method:

- the two base frames are aligned by one fixed rigid transform, fitted at q = 0 (Kabsch, least
  squares) from the mapped joint origins and tip points of both models (where the hand's palm frame
  is the URDF's base frame by construction, as LEAP's, the fit is ~identity; its residual is
  reported);
- n random configurations, uniform within the joint limits common to both models (joints in the
  section's order), are compared after that transform; the report gives the max and mean tip
  distance [m] and the largest difference of the mapped joints' limits [rad].
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import mujoco
import numpy as np

from stages.common.errors import InputError, one_line
from stages.common.models.hand_config import HandConfig, load_hand_config
from stages.common.models.hands import hand_model
from stages.common.yaml_file import read_yaml_mapping

TOLERANCE_M = 2e-3


def kabsch(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R, t minimising sum |R src + t - dst|^2 (rows are points)."""
    cs, cd = src.mean(0), dst.mean(0)
    u, _, vt = np.linalg.svd((src - cs).T @ (dst - cd))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    R = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return R, cd - R @ cs


def urdf_map(cfg: HandConfig) -> tuple[dict[str, str], dict[str, tuple[str, tuple[float, float, float]]]]:
    """The hand.yaml's ``urdf_check``: ({our joint: URDF joint}, {our site: (URDF link, tip point)})."""
    sec = read_yaml_mapping(cfg.path).get("urdf_check")
    if not isinstance(sec, dict) or set(sec) != {"joints", "tips"}:
        raise InputError(cfg.path, "urdf_check", "missing or malformed: expected {joints: {<joint>: <URDF joint>}, "
                         "tips: {<site>: {link, pos}}} (what to compare with the vendor's URDF)")
    joints, tips = sec["joints"], sec["tips"]
    if not isinstance(joints, dict) or not joints or not all(isinstance(v, str) for v in joints.values()):
        raise InputError(cfg.path, "urdf_check.joints", "expected a mapping {<our joint>: <URDF joint name>}")
    for j in joints:
        if j not in cfg.joints:
            raise InputError(cfg.path, f"urdf_check.joints.{j}", f"not a joint of the hand; valid: {', '.join(cfg.joints)}")
    out = {}
    for site, t in (tips.items() if isinstance(tips, dict) else ()):
        pos = t.get("pos") if isinstance(t, dict) else None
        if (not isinstance(t, dict) or set(t) != {"link", "pos"} or not isinstance(pos, list) or len(pos) != 3
                or not all(isinstance(v, (int, float)) for v in pos)):
            raise InputError(cfg.path, f"urdf_check.tips.{site}", "expected {link: <URDF link>, pos: [x, y, z]}")
        out[site] = (str(t["link"]), tuple(float(v) for v in pos))
    if not out:
        raise InputError(cfg.path, "urdf_check.tips", "expected a mapping {<our fingertip site>: {link, pos}}")
    return dict(joints), out


def check_against_urdf(hand: str | Path, urdf_path: str | Path, n: int = 200, seed: int = 0) -> dict:
    """Compare the hand model's fingertips with the URDF's over n random in-limit configurations."""
    import pinocchio as pin

    cfg = load_hand_config(hand)
    joint_map, tips_map = urdf_map(cfg)

    urdf_path = Path(urdf_path)
    if not urdf_path.is_file():
        raise InputError(urdf_path, None, "reference URDF not found")
    try:
        pm = pin.buildModelFromUrdf(str(urdf_path))
    except Exception as e:
        raise InputError(urdf_path, None, f"Pinocchio cannot read the URDF: {one_line(e)}") from None
    pd = pm.createData()
    for name in joint_map.values():
        if not pm.existJointName(name):
            raise InputError(urdf_path, "joint", f"joint '{name}' missing (the hand.yaml's urdf_check.joints names it)")
    for link, _ in tips_map.values():
        if not pm.existFrame(link):
            raise InputError(urdf_path, "link", f"link '{link}' missing (the hand.yaml's urdf_check.tips names it)")

    m = hand_model(cfg, visual=False)
    for site in tips_map:
        if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site) < 0:
            raise InputError(cfg.path, f"urdf_check.tips.{site}", "not a site of the hand model")
    d = mujoco.MjData(m)
    jid = {j: m.joint(j).id for j in joint_map}
    qadr = {j: int(m.jnt_qposadr[i]) for j, i in jid.items()}
    uq = {j: pm.joints[pm.getJointId(u)].idx_q for j, u in joint_map.items()}
    lo = np.array([max(m.jnt_range[jid[j], 0], pm.lowerPositionLimit[uq[j]]) for j in joint_map])
    hi = np.array([min(m.jnt_range[jid[j], 1], pm.upperPositionLimit[uq[j]]) for j in joint_map])
    range_diff = max(
        max(abs(m.jnt_range[jid[j], 0] - pm.lowerPositionLimit[uq[j]]),
            abs(m.jnt_range[jid[j], 1] - pm.upperPositionLimit[uq[j]]))
        for j in joint_map
    )
    tip_frames = {s: (pm.getFrameId(link), np.array(off)) for s, (link, off) in tips_map.items()}

    def ours(q):
        for k, j in enumerate(joint_map):
            d.qpos[qadr[j]] = q[k]
        mujoco.mj_kinematics(m, d)
        joints = np.stack([d.xanchor[jid[j]] for j in joint_map])
        tips = np.stack([d.site_xpos[m.site(s).id] for s in tips_map])
        return joints, tips

    def theirs(q):
        qu = np.zeros(pm.nq)
        for k, j in enumerate(joint_map):
            qu[uq[j]] = q[k]
        pin.framesForwardKinematics(pm, pd, qu)
        joints = np.stack([pd.oMi[pm.getJointId(joint_map[j])].translation for j in joint_map])
        tips = np.stack([pd.oMf[f].act(off) for f, off in tip_frames.values()])
        return joints, tips

    # fixed alignment URDF base -> our palm frame, at q = 0
    q0 = np.clip(np.zeros(len(joint_map)), lo, hi)
    oj, ot = ours(q0)
    tj, tt = theirs(q0)
    src, dst = np.vstack([tj, tt]), np.vstack([oj, ot])
    R, t = kabsch(src, dst)
    fit_residual = float(np.linalg.norm(src @ R.T + t - dst, axis=1).max())

    rng = np.random.default_rng(seed)
    errs = np.zeros((n, len(tips_map)))
    for i in range(n):
        q = rng.uniform(lo, hi)
        _, ot = ours(q)
        _, tt = theirs(q)
        errs[i] = np.linalg.norm(tt @ R.T + t - ot, axis=1)
    angle = float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))
    return {
        "urdf": str(urdf_path),
        "hand": cfg.name,
        "n": n,
        "seed": seed,
        "max_error_m": float(errs.max()),
        "mean_error_m": float(errs.mean()),
        "max_error_per_tip_m": {s: float(errs[:, k].max()) for k, s in enumerate(tips_map)},
        "alignment": {"rotation_deg": angle, "translation_m": t.tolist(), "fit_residual_m": fit_residual},
        "joint_range_max_diff_rad": float(range_diff),
        "tolerance_m": TOLERANCE_M,
        "passed": bool(errs.max() < TOLERANCE_M),
    }


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m stages.common.models.urdf_check", description=__doc__.split("\n")[0])
    ap.add_argument("urdf", help="path to the vendor's URDF of the hand")
    ap.add_argument("--hand", required=True, help="hand name or hand.yaml path (with an urdf_check section)")
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    try:
        report = check_against_urdf(a.hand, a.urdf, a.n, a.seed)
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(report, indent=2))
    return 0 if report["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
