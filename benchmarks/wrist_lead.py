"""A reference whose wrist targets lead by the servos' damping lag: a MuJoCo position actuator
pushes kp (q_target - q) - kv qdot, so a wrist following the reference at velocity v trails it by
kv v / kp (40 ms of motion on the slides, kp 2000 N/m, kv 80 N s/m; 33 ms on the hinges). This
writes RUN/reference.npz's copy with target_offset = (kv / kp) dq_ref/dt on the six wrist
actuators (np.gradient over the reference's t), zero on the fingers: what a trajectory controller
that damps the tracking error's velocity, not the joint's, would command.

    python benchmarks/wrist_lead.py runs/scissors-leap --out runs/scissors-leap-lead/reference.npz

(an experiment: no recipe uses it; README "Scissors-leap chain 4").
"""

from __future__ import annotations

import argparse
from pathlib import Path

import mujoco
import numpy as np

from stages.common.artifacts import provenance, read_npz, write_npz
from stages.common.models.scene import WRIST_JOINTS


def wrist_lead(m: mujoco.MjModel, qpos: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(T, nu) target offsets: (kv / kp) dq/dt on the wrist joints' actuators (WRIST_JOINTS), else 0."""
    off = np.zeros((len(qpos), m.nu))
    for a in range(m.nu):
        j = int(m.actuator_trnid[a, 0])
        if m.joint(j).name not in WRIST_JOINTS:
            continue
        kp, kv = float(m.actuator_gainprm[a, 0]), -float(m.actuator_biasprm[a, 2])
        off[:, a] = kv / kp * np.gradient(qpos[:, m.jnt_qposadr[j]], t)
    return off


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path, help="runs/<pair>/ with reference.npz and scene.xml")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    src = args.run / "reference.npz"
    ref = read_npz(src, "reference")
    m = mujoco.MjModel.from_xml_path(str(args.run / "scene.xml"))
    off = wrist_lead(m, np.asarray(ref.data["qpos"], np.float64), np.asarray(ref.data["t"], np.float64))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    meta = {**ref.meta, "target_offset": {"source": "benchmarks/wrist_lead.py"}}
    write_npz(args.out, "reference", {**ref.data, "target_offset": off.astype(np.float32)},
              provenance("wrist_lead", {}, [src, args.run / "scene.xml"]), meta, force=True)
    print(f"wrote {args.out}: wrist leads up to {1e3 * np.abs(off[:, :3]).max():.0f} mm, "
          f"{np.abs(off[:, 3:6]).max():.2f} rad")


if __name__ == "__main__":
    main()
