"""Does a squeezed grip hold, or does the object creep out of it? Plain MuJoCo (C, float64) replays
of a reference's targets plus a squeeze (`stages.common.grip.squeeze_offsets`), per friction model.

    python benchmarks/grip_slip.py runs/screwdriver-leap [--squeeze 0.003] [--frames 280 420 10]

Per friction model (pyramidal / elliptic cones, impratio 1 / 10) and every ``step``-th frame from
``start`` to ``stop``: how far the object has moved and turned in the palm's frame against the
reference (a rigid grasp keeps both at 0), its position error against the reference, and the
normal force on it per touching body. Writes ``benchmarks/results/grip_slip_<pair>.json``.
"""

from __future__ import annotations

import argparse
import platform
from pathlib import Path

import mujoco
import numpy as np
from diagnose_grip import WRIST, Replay
from results_files import write_json

RESULTS = Path(__file__).resolve().parent / "results"
MODELS = (("pyramidal", 1.0), ("elliptic", 1.0), ("elliptic", 10.0), ("pyramidal", 10.0))


def in_palm(m, d, palm: int, obj: int):
    """The object's position and rotation in the palm's frame."""
    Rp = d.xmat[palm].reshape(3, 3)
    return Rp.T @ (d.xpos[obj] - d.xpos[palm]), Rp.T @ d.xmat[obj].reshape(3, 3)


def replay(r: Replay, squeeze: float, frames, wrist_lead: int = 5) -> list[dict]:
    m, d = r.m, r.d
    off = r.squeeze_offsets(squeeze)
    palm = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "palm")
    obj = min(r.obj_bodies)
    ref = mujoco.MjData(m)
    mujoco.mj_resetData(m, d)
    d.qpos[:] = r.qref[0]
    mujoco.mj_forward(m, d)
    rows, keep, oq = [], set(frames), r.obj_q
    for i in range(max(frames) + 1):
        d.ctrl[:] = r.qref[i, r.act_q] + off[i]
        d.ctrl[:WRIST] = r.qref[min(i + wrist_lead, r.T - 1), r.act_q[:WRIST]] + off[i, :WRIST]
        mujoco.mj_step(m, d)
        if i not in keep:
            continue
        ref.qpos[:] = r.qref[i]
        mujoco.mj_kinematics(m, ref)
        (p, R), (pr, Rr) = in_palm(m, d, palm, obj), in_palm(m, ref, palm, obj)
        turn = np.degrees(np.arccos(np.clip((np.trace(Rr.T @ R) - 1) / 2, -1, 1)))
        rows.append({"frame": i, "slip_in_palm_mm": round(1e3 * float(np.linalg.norm(p - pr)), 1),
                     "turn_in_palm_deg": round(float(turn), 1),
                     "position_error_mm": round(1e3 * float(np.linalg.norm(d.qpos[oq:oq + 3] - r.qref[i, oq:oq + 3])), 1),
                     "forces_N": r.object_forces()})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--squeeze", type=float, default=0.003, help="[m]")
    ap.add_argument("--frames", nargs=3, type=int, default=[280, 420, 10], metavar=("START", "STOP", "STEP"))
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    frames = list(range(*args.frames))
    doc = {"benchmark": "grip slip in plain MuJoCo replays with a squeeze in the targets", "pair": args.run.name,
           "squeeze_m": args.squeeze, "machine": platform.machine(), "mujoco": mujoco.__version__, "models": []}
    for cone, impratio in MODELS:
        rows = replay(Replay(args.run, cone=cone, impratio=impratio), args.squeeze, frames)
        doc["models"].append({"cone": cone, "impratio": impratio, "frames": rows})
        print(f"{cone:9s} impratio {impratio:4g}: slip in the palm [mm] " +
              " ".join(f"{x['frame']}:{x['slip_in_palm_mm']}" for x in rows[::3]), flush=True)
    out = args.out or RESULTS / f"grip_slip_{args.run.name.replace('-', '_')}.json"
    write_json(out, doc)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
