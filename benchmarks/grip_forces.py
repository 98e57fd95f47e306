"""Does a balanced squeeze hold the object where a squeeze along the contact normals rolls it away?
Plain MuJoCo (C, float64) replays of a reference's PD targets plus grip offsets that press the
contacting fingertips with normal forces balanced on the object.

    python benchmarks/grip_forces.py runs/screwdriver-leap [--forces 0.5 1 2] [--ramp-start 200 240]

A push along each contact's normal (benchmarks/diagnose_grip.py) turns the lying screwdriver 24-56
degrees before the pickup: the index presses harder than anything opposes it, and a round handle
rolls. Here, per reference frame from the first frame with every fingertip of the grasp in contact:
the fingertip geoms' witness points and normals on the object (mj_geomDistance), normal forces
f_k >= f_min that leave the least net force and torque about the object's centre of mass
(bounded least squares, scipy), the finger joint torques tau = sum_k J_k^T f_k n_k that press
them, and the target offsets tau / kp of the position servos (plus the joint motion that closes
each tip's gap, damped least squares), clipped to the servos' force limits. The offsets are ramped
in over ``--ramp`` frames from the ramp start and smoothed over 0.1 s.

Reported per replay: the object's turn before the pickup, the fingertip gaps then, the forces on
the object, its height gain, the first frame its position is 3 cm off the reference's, and its mean
position error from the pickup to the demo's end. Writes ``benchmarks/results/grip_forces.json``.
"""

from __future__ import annotations

import argparse
import platform
from pathlib import Path

import mujoco
import numpy as np
from diagnose_grip import WRIST, Replay
from results_files import write_json
from scipy.optimize import lsq_linear

from stages.common.grip import closest_point

RESULTS = Path(__file__).resolve().parent / "results"


def contact_frames(r: Replay, i: int, d: mujoco.MjData):
    """Per fingertip geom at reference frame ``i``: (geom, witness point on the tip, unit normal
    from the tip towards the object, gap [m]) (`stages.common.grip.closest_point`)."""
    d.qpos[:] = r.qref[i]
    mujoco.mj_kinematics(r.m, d)
    mujoco.mj_comPos(r.m, d)
    out = []
    for t in r.tip_geoms:
        dist, point, _, n = closest_point(r.m, d, [t], r.obj_geoms)
        if point is not None:
            out.append((t, point, n, dist))
    return out


def balanced_forces(points, normals, com, f_min: float, f_max: float):
    """Normal force magnitudes in [f_min, f_max] with the least net force and torque about ``com``
    (torque arms in metres, weighted by 1 / 0.05 m so 5 cm of arm counts as a unit force)."""
    A = np.vstack([np.asarray(normals).T, np.cross(np.asarray(points) - com, normals).T / 0.05])
    res = lsq_linear(A, np.zeros(6), bounds=(np.full(len(points), f_min), np.full(len(points), f_max)))
    return res.x, float(np.linalg.norm(A[:3] @ res.x)), float(np.linalg.norm(A[3:] @ res.x) * 0.05)


def grip_offsets(r: Replay, f_min: float, f_max: float, ramp_start: int, ramp: int, contact_gap: float = 0.003):
    """(T, nu) finger target offsets pressing the tips with balanced forces from ``ramp_start``;
    and per frame the residual net force [N] and torque [N m] of the normal forces."""
    m = r.m
    d = mujoco.MjData(m)
    kp = m.actuator_gainprm[:, 0]
    lim = np.abs(m.actuator_forcerange[:, 1])
    root = min(r.obj_bodies)  # the object's free body: its subtree is the whole object
    out = np.zeros((r.T, m.nu))
    resid = np.zeros((r.T, 2))
    jac = np.zeros((3, m.nv))
    for i in range(ramp_start, r.T):
        cf = [c for c in contact_frames(r, i, d) if c[3] < contact_gap]
        if len(cf) < 2:
            continue
        pts, nrm = [c[1] for c in cf], [c[2] for c in cf]
        com = d.subtree_com[root]
        f, rf, rt = balanced_forces(pts, nrm, com, f_min, f_max)
        resid[i] = rf, rt
        tau = np.zeros(m.nv)
        close = np.zeros(m.nu)
        for (t, p, n, gap), fk in zip(cf, f, strict=True):
            mujoco.mj_jac(m, d, jac, None, p, int(m.geom_bodyid[t]))
            tau += jac.T @ (fk * n)
            cols = [a for a in range(WRIST, m.nu) if np.abs(jac[:, r.act_dof[a]]).sum() > 1e-9]
            J = jac[:, r.act_dof[cols]]
            close[cols] += J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(3), n * max(gap, 0.0))
        for a in range(WRIST, m.nu):
            out[i, a] = np.clip(tau[r.act_dof[a]], -lim[a], lim[a]) / kp[a] + close[a]
    w = np.clip((np.arange(r.T) - ramp_start) / max(ramp, 1), 0.0, 1.0)[:, None]
    out *= w
    box = 12  # 0.1 s
    pad = np.pad(out, ((box // 2, box - box // 2 - 1), (0, 0)), mode="edge")
    out = np.stack([np.convolve(pad[:, a], np.ones(box) / box, "valid") for a in range(m.nu)], 1)
    return out, resid


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--forces", nargs="+", type=float, default=[0.5, 1.0, 2.0], help="f_min per tip [N]")
    ap.add_argument("--f-max", type=float, default=4.0, help="largest normal force per tip [N]")
    ap.add_argument("--ramp-start", nargs="+", type=int, default=None,
                    help="frames the squeeze starts ramping in (default: the grasp's first full contact, the pickup - 30)")
    ap.add_argument("--ramp", type=int, default=24, help="frames of the ramp")
    ap.add_argument("--cone", choices=["pyramidal", "elliptic"], default="pyramidal")
    ap.add_argument("--wrist-lead", type=int, default=5)
    ap.add_argument("--out", type=Path, default=RESULTS / "grip_forces.json")
    args = ap.parse_args()
    doc = {"benchmark": "open-loop replays with a balanced fingertip squeeze (plain MuJoCo, float64)",
           "machine": platform.machine(), "mujoco": mujoco.__version__, "cone": args.cone,
           "f_max_N": args.f_max, "ramp_frames": args.ramp, "pairs": {}}
    for run in args.runs:
        r = Replay(run, cone=args.cone)
        tips_mask = [k for k, s in enumerate(r.meta["keypoint_sites"]) if s.endswith("_tip")]
        full = np.flatnonzero(r.mask[:, tips_mask].all(axis=1))
        starts = args.ramp_start or sorted({int(full[0]) if len(full) else r.pickup - 30, r.pickup - 30})
        rows = []
        plain = r.run(np.zeros((r.T, r.m.nu)), wrist_lead=args.wrist_lead, probe=r.pickup - 1)
        for f_min in [0.0] + list(args.forces):
            for start in starts if f_min > 0 else [starts[0]]:
                off, resid = grip_offsets(r, f_min, args.f_max, start, args.ramp) if f_min > 0 else (np.zeros((r.T, r.m.nu)), np.zeros((r.T, 2)))
                row = plain if f_min == 0 else r.run(off, wrist_lead=args.wrist_lead, probe=r.pickup - 1)
                err = row.pop("_err", None)
                if err is None:
                    err = r.run(off, wrist_lead=args.wrist_lead)["_err"]
                row = dict(row, f_min_N=f_min, ramp_start_frame=start,
                           error_mean_after_pickup_mm=round(1e3 * float(err[r.pickup:].mean()), 1),
                           residual_force_N=round(float(resid[r.pickup - 1, 0]), 3),
                           residual_torque_Nm=round(float(resid[r.pickup - 1, 1]), 4),
                           finger_offset_max_rad=round(float(np.abs(off[:, WRIST:]).max()), 3))
                rows.append(row)
                print(f"{run.name} f_min {f_min:.1f} N from frame {start}: turned {row['object_turned_before_pickup_deg']} deg, "
                      f"gaps {row['tip_gaps_before_pickup_mm']}, forces {row['forces_before_pickup_N']}, "
                      f"gain {row['height_gain_mm']} mm, >3 cm at {row['first_error_over_3cm_frame']} "
                      f"(pickup {r.pickup}), mean after pickup {row['error_mean_after_pickup_mm']} mm, "
                      f"offsets up to {row['finger_offset_max_rad']} rad", flush=True)
        doc["pairs"][run.name] = {"pickup_index": r.pickup, "replays": rows}
    write_json(args.out, doc)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
