"""Does the reference's grasp carry the object at all? Plain MuJoCo (C, float64): robot and object
put exactly at a reference frame's state (at rest), the frame's targets held (plus a squeeze,
`stages.common.grip`), and 2 s of full gravity with the wrist's targets fixed.

    python benchmarks/hold_at_frames.py runs/scissors-leap [--frames 240 300 360 600] [--squeeze 0 0.003 0.006] \
        [--finger-kp-scale 400] [--render DIR]

Unlike a replay (`grip_slip.py`, `diagnose_grip.py`), nothing before the frame can have lost the
grasp: a grasp that carries the object keeps it within millimetres; one that carries nothing drops
it in free fall (49 mm in the first 0.1 s). Per frame and squeeze: the object's root body's height
change and pitch change (its x axis against the horizontal) at 0.1, 0.5, 1 and 2 s, and the normal
force on the object per touching body at 2 s; per frame, how well the robot geoms near the object
oppose each other along their normals (`opposition`). Writes ``benchmarks/results/hold_at_frames_<pair>[_kp<scale>].json``;
with ``--render DIR``, also ``DIR/hold_<frame>_<squeeze mm>.png`` per row: the held state at the
start (left) and after 2 s (right), from the side (`regrind-render`'s renderer).
"""

from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path

import mujoco
import numpy as np
from diagnose_grip import WRIST, object_normal_forces
from ml_collections import ConfigDict
from results_files import write_json

from stages.common.grip import closest_point, object_body_ids, reference_target_offsets

RESULTS = Path(__file__).resolve().parent / "results"
TIMES = (0.1, 0.5, 1.0, 2.0)  # [s]


def pitch(R: np.ndarray) -> float:
    """[deg] of the body x axis above the horizontal."""
    return float(np.degrees(np.arcsin(np.clip(R[2, 0], -1.0, 1.0))))


def hold(m: mujoco.MjModel, qpos: np.ndarray, ctrl: np.ndarray, root: int, objects: set[int]) -> tuple[dict, np.ndarray]:
    """The row of one held state, and the qpos at the end."""
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    p0, a0 = d.xpos[root].copy(), pitch(d.xmat[root].reshape(3, 3))
    marks = {int(round(t / m.opt.timestep)): t for t in TIMES}
    rows = []
    for i in range(1, max(marks) + 1):
        d.ctrl[:] = ctrl
        mujoco.mj_step(m, d)
        if i in marks:
            rows.append({"t_s": marks[i], "dz_mm": round(1000 * float(d.xpos[root][2] - p0[2]), 1),
                         "dpitch_deg": round(pitch(d.xmat[root].reshape(3, 3)) - a0, 1)})
    return {"trace": rows, "normal_forces_N": object_normal_forces(m, d, objects)}, d.qpos.copy()


def opposition(m: mujoco.MjModel, qpos: np.ndarray, objects: set[int], within: float = 0.005) -> dict:
    """How well the robot's collision geoms within ``within`` of the object can push against each
    other along their contact normals: the least |sum f_k n_k| over f_k >= 0 with sum f_k = 1
    (non-negative least squares; 0: some pushes cancel exactly, a squeeze that holds without
    friction; 1: every push is the same way). Friction can still hold a grasp whose value is above 0."""
    from scipy.optimize import nnls

    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    collides = lambda g: bool(m.geom_contype[g] or m.geom_conaffinity[g])  # noqa: E731
    obj_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] in objects and collides(g)]
    names, normals = [], []
    for g in range(m.ngeom):
        if m.geom_bodyid[g] in objects or m.geom_bodyid[g] == 0 or not collides(g):
            continue
        dist, point, _, n = closest_point(m, d, [g], obj_geoms)
        if point is not None and dist < within:
            names.append(m.geom(g).name)
            normals.append(n)
    if not normals:
        return {"geoms": [], "residual": None}
    N = np.array(normals).T
    w = 10.0  # the sum-to-one row's weight: enforced to ~1e-3
    f, _ = nnls(np.vstack([N, w * np.ones(N.shape[1])]), np.r_[0.0, 0.0, 0.0, w])
    return {"geoms": names, "residual": round(float(np.linalg.norm(N @ f)), 3)}


def render_pair(scene: Path, meta: dict, start: np.ndarray, end: np.ndarray, out: Path) -> None:
    """The start and end states side by side, the camera on the object at its start."""
    import imageio.v3 as iio

    from stages.render.render import CameraSpec, render_reference

    imgs = render_reference({"qpos": np.stack([start, end]), "meta": meta}, scene, frames=[0, 1], markers=(),
                            camera=CameraSpec(distance=0.7, azimuth=90.0, elevation=-10.0))
    out.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(out, np.concatenate(list(imgs), axis=1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path, help="runs/<pair> with reference.npz and scene.xml")
    ap.add_argument("--frames", nargs="+", type=int, default=None, help="reference frames (default: 4 after the pickup)")
    ap.add_argument("--squeeze", nargs="+", type=float, default=[0.0, 0.003, 0.006], help="[m]")
    ap.add_argument("--render", type=Path, default=None, help="a folder for a picture per row (start, after 2 s)")
    ap.add_argument("--finger-kp-scale", type=float, default=1.0,
                    help="the finger servos' kp and kd times this (force limits as they are; diagnose_grip.py's)")
    a = ap.parse_args()
    m = mujoco.MjModel.from_xml_path(str(a.run / "scene.xml"))
    for prm, col in ((m.actuator_gainprm, 0), (m.actuator_biasprm, 1), (m.actuator_biasprm, 2)):
        prm[WRIST:, col] *= a.finger_kp_scale  # (gainprm[0] = kp, biasprm[1] = -kp, biasprm[2] = -kd)
    z = np.load(a.run / "reference.npz")
    meta = json.loads(str(z["__header__"]))["meta"]
    arrays = {k: z[k] for k in z.files if k != "__header__"}
    n = len(arrays["qpos"])
    pick = int(meta.get("pickup_index", n // 4))
    frames = a.frames or [min(pick + k * (n - pick) // 4, n - 1) for k in range(1, 5)]
    act_q = np.array([m.jnt_qposadr[m.actuator_trnid[i, 0]] for i in range(m.nu)])
    objects = object_body_ids(m)
    root, objects = objects[0], set(objects)
    rows = []
    opposed = {f: opposition(m, arrays["qpos"][f], objects) for f in frames}
    for f, o in opposed.items():
        print(f"frame {f:4d}: {len(o['geoms'])} robot geoms within 5 mm, opposition residual {o['residual']}")
    for sq in a.squeeze:
        off = reference_target_offsets(m, arrays, meta, ConfigDict({"squeeze": sq}))
        for f in frames:
            ctrl = arrays["qpos"][f][act_q] + (off[f] if off is not None else 0.0)
            row, end = hold(m, arrays["qpos"][f], ctrl, root, objects)
            r = {"frame": f, "squeeze_m": sq, "reference_height_m": round(float(arrays["object_pos"][f][2]), 3),
                 "opposition": opposed[f], **row}
            rows.append(r)
            if a.render is not None:
                render_pair(a.run / "scene.xml", meta, arrays["qpos"][f], end,
                            a.render / f"hold_{f}_{1000 * sq:.0f}mm.png")
            trace = "  ".join(f"{x['t_s']:.1f}s {x['dz_mm']:7.1f} mm {x['dpitch_deg']:5.1f} deg" for x in r["trace"])
            print(f"squeeze {1000 * sq:3.0f} mm  frame {f:4d} (z {r['reference_height_m']:.3f} m): {trace}  "
                  f"forces {r['normal_forces_N']}", flush=True)
    kp = f"_kp{a.finger_kp_scale:g}" if a.finger_kp_scale != 1.0 else ""
    out = RESULTS / f"hold_at_frames_{a.run.name.replace('-', '_')}{kp}.json"
    write_json(out, {"benchmark": "the reference's grasp held at its own frames under gravity (plain MuJoCo)",
                     "run": str(a.run), "machine": platform.machine(), "mujoco": mujoco.__version__,
                     "object_mass_kg": round(float(m.body_subtreemass[root]), 4),
                     "finger_kp_scale": a.finger_kp_scale, "rows": rows})
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
