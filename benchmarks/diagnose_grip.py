"""Does an open-loop grip hold the object? Plain MuJoCo (C, float64) replays of a reference's PD
targets, with the contacting fingertips' targets pushed into the object.

    python benchmarks/diagnose_grip.py runs/scissors-leap runs/screwdriver-leap [--depths 0 5 10] [--search 12]

For each run folder (reference.npz + scene.xml from ``make all``), each squeeze depth d [mm]: at every
frame the reference has a keypoint in contact (``contact_mask``, robot site from
``meta.keypoint_sites``), the finger joints' targets move that site d past the object's surface along
the direction to its closest object point (damped least squares on the site Jacobian, computed on
the reference's own kinematics, smoothed over 0.1 s): an open-loop squeeze, the most a residual
policy could do without feedback. The wrist targets optionally lead by ``--wrist-lead`` frames
(velocity feed-forward: the wrist servo's kv/kp is 40 ms).

``--search N`` adds N iterations of a cross-entropy search over constant offsets of every finger
joint target (+-0.3 rad) and the wrist position (+-1 cm), ramped in before the pickup: is there any
fixed posture change that lifts the object?

Reported per replay: the object's height gain over its rest height at its best, the frame at which
its position error first exceeds 3 cm (against the pickup frame), the error at pickup + 0.5 s,
the hand-object and object-table normal forces just before the pickup, and the finger servos'
largest force. Writes ``benchmarks/results/diagnose_grip.json`` (``--out`` elsewhere).
``--finger-kp-scale K`` multiplies the finger servos' kp and kd by K (force limits as they are).
``--cone elliptic`` (and ``--impratio R``) replays with MuJoCo's elliptic friction cones (and that
ratio of frictional to normal impedance) instead of the scene's pyramidal cones.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import mujoco
import numpy as np
from results_files import write_json

from stages.common.grip import squeeze_offsets
from stages.common.scene_layout import scene_layout

RESULTS = Path(__file__).resolve().parent / "results"
WRIST = 6  # the floating wrist's actuators come first


def object_normal_forces(m: mujoco.MjModel, d: mujoco.MjData, object_bodies) -> dict[str, float]:
    """[N] normal force on the object (``object_bodies``) per body touching it, summed over its
    contacts and rounded to 0.01 N (the table as 'world')."""
    bodies = set(int(b) for b in object_bodies)
    f6 = np.zeros(6)
    out: dict[str, float] = {}
    for c in range(d.ncon):
        con = d.contact[c]
        b1, b2 = int(m.geom_bodyid[con.geom1]), int(m.geom_bodyid[con.geom2])
        if (b1 in bodies) == (b2 in bodies):
            continue
        other = m.body(b2 if b1 in bodies else b1).name
        mujoco.mj_contactForce(m, d, c, f6)
        out[other] = round(out.get(other, 0.0) + float(f6[0]), 2)
    return out


class Replay:
    """One scene and reference, replayed through the position servos."""

    def __init__(self, run: Path, finger_kp_scale: float = 1.0, cone: str = "pyramidal", impratio: float = 1.0):
        with np.load(run / "reference.npz") as z:
            self.arrays = {k: z[k] for k in z.files}
        self.meta = json.loads(str(self.arrays.pop("__header__")))["meta"]
        self.m = mujoco.MjModel.from_xml_path(str(run / "scene.xml"))
        self.d = mujoco.MjData(self.m)
        m = self.m
        self.qref = self.arrays["qpos"]
        self.T = len(self.qref)
        self.pickup = int(self.meta["pickup_index"])
        self.act_q = np.array([m.jnt_qposadr[m.actuator_trnid[a, 0]] for a in range(m.nu)])
        self.act_dof = np.array([m.jnt_dofadr[m.actuator_trnid[a, 0]] for a in range(m.nu)])
        free = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE][-1]
        self.obj_q = int(m.jnt_qposadr[free])
        root = int(m.jnt_bodyid[free])
        self.obj_bodies = {b for b in range(m.nbody) if m.body_rootid[b] == root}
        collides = lambda g: bool(m.geom_contype[g] or m.geom_conaffinity[g])  # noqa: E731
        self.obj_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] in self.obj_bodies and collides(g)]
        self.mask = self.arrays["contact_mask"]
        # the fingertips' colliding geoms as the env finds them in a scene file (its fingertip sites'
        # bodies): LEAP's are named *_tip, WUJI's *_distal_col
        self.tip_geoms = [int(g) for g in scene_layout(m).fingertip_geoms]
        # the finger servos' kp and kd times finger_kp_scale (gainprm[0] = kp, biasprm[1] = -kp,
        # biasprm[2] = -kd), force limits unchanged: how a stiffer servo than the scene's would grip
        for prm, col in ((m.actuator_gainprm, 0), (m.actuator_biasprm, 1), (m.actuator_biasprm, 2)):
            prm[WRIST:, col] *= finger_kp_scale
        m.opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC if cone == "elliptic" else mujoco.mjtCone.mjCONE_PYRAMIDAL
        m.opt.impratio = impratio

    # ---------------------------------------------------------------- squeeze targets
    def squeeze_offsets(self, depth: float) -> np.ndarray:
        """(T, nu) finger target offsets pushing each contacting site ``depth`` past the surface
        (`stages.common.grip.squeeze_offsets`, what a recipe's ``action.squeeze`` adds)."""
        return squeeze_offsets(self.m, self.qref, self.mask, self.meta["keypoint_sites"], sorted(self.obj_bodies), depth)

    # ---------------------------------------------------------------- replay
    def run(self, offsets: np.ndarray, wrist_lead: int = 0, start: int = 0, stop: int | None = None,
            probe: int | None = None) -> dict:
        m, d = self.m, self.d
        stop = self.T if stop is None else stop
        mujoco.mj_resetData(m, d)
        d.qpos[:] = self.qref[start]
        mujoco.mj_forward(m, d)
        oq = self.obj_q
        rest_z = float(self.qref[0, oq + 2])
        err = np.zeros(stop - start)
        gain, servo, forces, pose = 0.0, 0.0, {}, {}
        for j, i in enumerate(range(start, stop)):
            d.ctrl[:] = self.qref[i, self.act_q] + offsets[i]
            d.ctrl[:WRIST] = self.qref[min(i + wrist_lead, self.T - 1), self.act_q[:WRIST]] + offsets[i, :WRIST]
            mujoco.mj_step(m, d)
            err[j] = np.linalg.norm(d.qpos[oq:oq + 3] - self.qref[i, oq:oq + 3])
            gain = max(gain, float(d.qpos[oq + 2]) - rest_z)
            servo = max(servo, float(np.abs(d.actuator_force[WRIST:]).max()))
            if probe is not None and i == probe:
                forces = self.object_forces()
                pose = self.pose_at(i)
        late = np.flatnonzero(err > 0.03)
        return {"height_gain_mm": round(1e3 * gain, 1),
                "first_error_over_3cm_frame": int(start + late[0]) if len(late) else None,
                "error_at_pickup_plus_0.5s_mm": round(1e3 * float(err[min(self.pickup + 60, stop - 1) - start]), 1),
                "forces_before_pickup_N": forces, **pose, "finger_servo_max_Nm": round(servo, 3), "_err": err}

    def pose_at(self, i: int) -> dict:
        """How far the object has turned from the reference's pose at frame ``i`` [deg], and each
        fingertip geom's gap to it [mm] (negative: penetrating): a squeeze that pushes the lying
        tool away before the lift shows here."""
        m, d, oq = self.m, self.d, self.obj_q
        q, qr = d.qpos[oq + 3:oq + 7], self.qref[i, oq + 3:oq + 7]
        angle = 2.0 * np.degrees(np.arccos(min(1.0, abs(float(np.dot(q, qr)) / np.linalg.norm(q)))))
        fromto = np.zeros(6)
        gaps = {m.geom(t).name: round(1e3 * min(mujoco.mj_geomDistance(m, d, t, g, 0.1, fromto) for g in self.obj_geoms), 1)
                for t in self.tip_geoms}
        return {"object_turned_before_pickup_deg": round(angle, 1), "tip_gaps_before_pickup_mm": gaps}

    def object_forces(self) -> dict:
        """Normal force on the object per touching body (the table as 'world')."""
        return object_normal_forces(self.m, self.d, self.obj_bodies)

    # ---------------------------------------------------------------- search
    def search(self, iterations: int, seed: int = 0, horizon: int = 200, finger_bound: float = 0.3,
               wrist_bound: float = 0.04) -> dict:
        """Cross-entropy search over constant finger-target offsets (within +-``finger_bound`` rad:
        what the residual policy can reach, alpha_finger) and a wrist position offset (within
        +-``wrist_bound`` m, alpha_wrist_pos), ramped in over 0.25 s from 0.75 s before the pickup;
        cost = mean object position error (capped at 10 cm per frame) from the pickup to
        ``horizon`` frames after it."""
        m, rng = self.m, np.random.default_rng(seed)
        nf = m.nu - WRIST
        start, stop = max(0, self.pickup - 90), min(self.T, self.pickup + horizon)
        ramp = np.clip((np.arange(self.T) - start) / 30.0, 0.0, 1.0)[:, None]

        def offsets(p):
            o = np.zeros(m.nu)
            o[WRIST:] = np.clip(p[:nf], -finger_bound, finger_bound)
            o[:3] = np.clip(0.01 * p[nf:], -wrist_bound, wrist_bound)
            return ramp * o

        def cost(p):
            e = self.run(offsets(p), start=start, stop=stop)["_err"][self.pickup - start:]
            return float(np.minimum(e, 0.1).mean())

        mu, sd = np.zeros(nf + 3), np.r_[np.full(nf, 0.3), np.full(3, 1.0)]
        history = [round(1e3 * cost(mu), 1)]
        for _ in range(iterations):
            P = mu + sd * rng.standard_normal((48, len(mu)))
            P[0] = mu
            c = np.array([cost(p) for p in P])
            elite = P[np.argsort(c)[:8]]
            mu, sd = 0.3 * mu + 0.7 * elite.mean(0), 0.3 * sd + 0.7 * elite.std(0) + 0.02
            history.append(round(1e3 * float(c.min()), 1))
        best = self.run(offsets(mu), start=start, probe=self.pickup - 1)  # to the demo's end
        err = best.pop("_err")
        best["error_mean_after_pickup_mm"] = round(1e3 * float(err[self.pickup - start:].mean()), 1)
        return {"iterations": iterations, "samples_per_iteration": 48, "horizon_frames": horizon,
                "finger_bound_rad": finger_bound, "wrist_bound_m": wrist_bound,
                "best_cost_mm_per_iteration": history, "best_to_the_end": best,
                "finger_offsets_rad": np.round(offsets(mu)[-1, WRIST:], 3).tolist(),
                "wrist_offset_m": np.round(offsets(mu)[-1, :3], 4).tolist()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--depths", nargs="+", type=float, default=[0.0, 5.0, 10.0], help="squeeze depths [mm]")
    ap.add_argument("--wrist-lead", type=int, default=5, help="frames the wrist targets lead by (0: none)")
    ap.add_argument("--search", type=int, default=0, help="cross-entropy iterations (0: no search)")
    ap.add_argument("--horizon", type=int, default=200, help="frames after the pickup the search scores")
    ap.add_argument("--finger-bound", type=float, default=0.3, help="search bound on finger offsets [rad]")
    ap.add_argument("--wrist-bound", type=float, default=0.04, help="search bound on the wrist offset [m]")
    ap.add_argument("--finger-kp-scale", type=float, default=1.0,
                    help="finger servos' kp and kd times this (force limits unchanged)")
    ap.add_argument("--cone", choices=["pyramidal", "elliptic"], default="pyramidal", help="friction cone")
    ap.add_argument("--impratio", type=float, default=1.0, help="frictional to normal constraint impedance")
    ap.add_argument("--seed", type=int, default=0, help="the search's seed")
    ap.add_argument("--out", type=Path, default=RESULTS / "diagnose_grip.json")
    args = ap.parse_args()
    doc = {"benchmark": "open-loop grip replays in plain MuJoCo (float64), reference PD targets + squeeze",
           "machine": platform.machine(), "mujoco": mujoco.__version__, "pairs": {}}
    if args.finger_kp_scale != 1.0:
        doc["finger_kp_scale"] = args.finger_kp_scale
    if args.cone != "pyramidal" or args.impratio != 1.0:
        doc.update(cone=args.cone, impratio=args.impratio)
    if args.search:
        doc["search_seed"] = args.seed
    print(f"{'pair':18s} {'squeeze':>8s} {'lead':>5s} {'gain mm':>8s} {'>3cm at':>8s} {'pickup':>7s} "
          f"{'err +0.5s mm':>12s}  forces before pickup [N]")
    for run in args.runs:
        r = Replay(run, args.finger_kp_scale, args.cone, args.impratio)
        rows = []
        for depth in args.depths:
            for lead in sorted({0, args.wrist_lead}):
                t0 = time.perf_counter()
                row = r.run(r.squeeze_offsets(1e-3 * depth), wrist_lead=lead, probe=r.pickup - 1)
                row.pop("_err")
                row.update(squeeze_mm=depth, wrist_lead_frames=lead, seconds=round(time.perf_counter() - t0, 1))
                rows.append(row)
                print(f"{run.name:18s} {depth:8.0f} {lead:5d} {row['height_gain_mm']:8.1f} "
                      f"{row['first_error_over_3cm_frame']!s:>8s} {r.pickup:7d} {row['error_at_pickup_plus_0.5s_mm']:12.1f}  "
                      f"{row['forces_before_pickup_N']}", flush=True)
        entry = {"pickup_index": r.pickup, "rest_height_m": float(r.qref[0, r.obj_q + 2]),
                 "object_mass_kg": round(float(sum(r.m.body_mass[b] for b in r.obj_bodies)), 4), "replays": rows}
        if args.search:
            entry["search"] = r.search(args.search, seed=args.seed, horizon=args.horizon, finger_bound=args.finger_bound,
                                       wrist_bound=args.wrist_bound)
            s = entry["search"]
            b = s["best_to_the_end"]
            print(f"{run.name:18s} search: best cost per iteration {s['best_cost_mm_per_iteration']} mm; the best "
                  f"lifts {b['height_gain_mm']} mm, error > 3 cm from frame {b['first_error_over_3cm_frame']}, mean "
                  f"{b['error_mean_after_pickup_mm']} mm after the pickup", flush=True)
        doc["pairs"][run.name] = entry
    write_json(args.out, doc)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
