"""Can two fingertips placed inside the scissors' rings lift them? Plain MuJoCo (C, float64).

    python benchmarks/pinch_scissors.py runs/scissors-leap [--depths 0.024 0.013] [--pinches 0 0.012 0.022]

The hand starts at the reference's posture 150 frames before ``--rest-frame`` (scissors lying still).
Damped least squares on the scene's own kinematics then places the thumb tip in the top half's ring
hole and the middle tip in the bottom half's, centred in the holes, ``depth`` below each ring's top
face (thumb, middle) [m]; the fingers are driven there from 3 cm above, then squeezed towards the
scissors' midline by ``pinch`` [m] (the tips' targets; the servos push the rings' inner walls), and
the wrist rises 12 cm (world z) over 80 frames. The ring centres are read from the object's part frames at the
pair's scale (``object.yaml``: ring centre (-0.078, +-0.022) m at 1x, rings 8 mm thick).

Reported per (depths, pinch): the scissors' greatest and final height gain, the pitch of the bottom
half's x axis at the greatest gain, the blade tip's height then, and the fingertip normal forces
after the squeeze. Writes ``benchmarks/results/pinch_scissors.json`` (``--out`` elsewhere).
"""

from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path

import mujoco
import numpy as np
from diagnose_grip import object_normal_forces

RESULTS = Path(__file__).resolve().parent / "results"
RING = np.array([-0.078, 0.022])   # ring centre in the bottom half's frame at 1x (top half: y mirrored)
THICK = 0.008                      # ring thickness at 1x
RING_SEMI_X = 0.039                # the ring band's centre line: semi-axis along x at 1x
BLADE_TIP_X = 0.085                # blade tips at 1x


class Pinch:
    def __init__(self, run: Path, rest_frame: int):
        z = np.load(run / "reference.npz")
        self.meta = json.loads(str(z["__header__"]))["meta"]
        self.scale = float(self.meta["object_scale"])
        self.m = mujoco.MjModel.from_xml_path(str(run / "scene.xml"))
        m = self.m
        self.qref = z["qpos"]
        self.rest = int(rest_frame)
        self.act_q = np.array([m.jnt_qposadr[m.actuator_trnid[a, 0]] for a in range(m.nu)])
        self.act_dof = np.array([m.jnt_dofadr[m.actuator_trnid[a, 0]] for a in range(m.nu)])
        jnt = m.actuator_trnid[:, 0]
        self.limited = m.jnt_limited[jnt].astype(bool)
        self.range = m.jnt_range[jnt]
        self.th, self.mf, self.idx = m.site("th_tip").id, m.site("mf_tip").id, m.site("if_tip").id
        self.bot, self.top = m.body("scissors_bottom").id, m.body("scissors_top").id
        self.oq = int(m.jnt_qposadr[m.joint("object_free").id])
        from stages.common.models.scene import mount_of

        self.mount = mount_of(m)

    def targets(self, depth_t: float, depth_m: float, pinch: float, press: float | None = None) -> list[np.ndarray]:
        """World targets of the thumb and middle tips (and with ``press`` the index tip, that far
        into the top ring's far end from above), the scissors at rest (frame ``rest``)."""
        m, s = self.m, self.scale
        d = mujoco.MjData(m)
        d.qpos[:] = self.qref[self.rest]
        mujoco.mj_kinematics(m, d)
        top = np.array([s * RING[0], -s * RING[1] + pinch, s * THICK - depth_t])   # top ring: z in [0, thick]
        bot = np.array([s * RING[0], s * RING[1] - pinch, -depth_m])               # bottom ring: z in [-thick, 0]
        Rt, Rb = d.xmat[self.top].reshape(3, 3), d.xmat[self.bot].reshape(3, 3)
        out = [d.xpos[self.top] + Rt @ top, d.xpos[self.bot] + Rb @ bot]
        if press is not None:  # the band's centre line at the ring's far end, on its top face
            end = np.array([s * (RING[0] - RING_SEMI_X), -s * RING[1], s * THICK - press])
            out.append(d.xpos[self.top] + Rt @ end)
        return out

    def ik(self, q0: np.ndarray, targets: list[np.ndarray], iters: int = 200) -> tuple[np.ndarray, float]:
        """Damped least squares: thumb, middle (and index) tip sites to ``targets``."""
        m = self.m
        d = mujoco.MjData(m)
        d.qpos[:] = q0
        sites = [self.th, self.mf, self.idx][:len(targets)]
        jp = np.zeros((3, m.nv))
        J = np.zeros((3 * len(sites), m.nv))
        err = np.inf
        for _ in range(iters):
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            e = np.concatenate([t - d.site_xpos[s] for s, t in zip(sites, targets, strict=True)])
            err = float(np.linalg.norm(e))
            for k, s in enumerate(sites):
                mujoco.mj_jacSite(m, d, jp, None, s)
                J[3 * k:3 * k + 3] = jp
            Ja = J[:, self.act_dof]
            dq = Ja.T @ np.linalg.solve(Ja @ Ja.T + 1e-4 * np.eye(len(e)), e)
            d.qpos[self.act_q] += 0.5 * dq
            lim = self.act_q[self.limited]
            d.qpos[lim] = np.clip(d.qpos[lim], self.range[self.limited, 0], self.range[self.limited, 1])
        return d.qpos.copy(), err

    def run(self, depth_t: float, depth_m: float, pinch: float, press: float | None = None) -> dict:
        m = self.m
        up = np.array([0.0, 0.0, 0.03])
        placed = self.targets(depth_t, depth_m, 0.0, press)
        q_above, _ = self.ik(self.qref[self.rest], [t + up for t in placed])
        q_in, e_in = self.ik(q_above, placed)
        q_pin, e_pin = self.ik(q_in, self.targets(depth_t, depth_m, pinch, press))
        q_lift = q_pin.copy()
        # 12 cm up in the world: the chain's translations are along its mount's axes (scene.mount_of)
        q_lift[self.act_q[:3]] += self.mount.T @ np.array([0.0, 0.0, 0.12])
        start = self.rest - 150
        keys = [(0, self.qref[start]), (40, q_above), (80, q_above), (130, q_in), (150, q_in), (180, q_pin),
                (220, q_pin), (300, q_lift), (400, q_lift)]
        d = mujoco.MjData(m)
        d.qpos[:] = self.qref[start]
        mujoco.mj_forward(m, d)
        z0 = float(d.qpos[self.oq + 2])
        best = {"gain_mm": -np.inf}
        forces = {}
        for (a, qa), (b, qb) in zip(keys[:-1], keys[1:], strict=True):
            for i in range(a, b):
                x = (i - a) / (b - a)
                x = x * x * (3 - 2 * x)
                d.ctrl[:] = ((1 - x) * qa + x * qb)[self.act_q]
                mujoco.mj_step(m, d)
                gain = 1000 * (float(d.qpos[self.oq + 2]) - z0)
                if i >= 220 and gain > best["gain_mm"]:
                    R = d.xmat[self.bot].reshape(3, 3)
                    tip = d.xpos[self.bot] + R @ np.array([self.scale * BLADE_TIP_X, 0.0, 0.0])
                    best = {"gain_mm": round(gain, 1), "frame": i, "pitch_deg": round(float(np.degrees(np.arcsin(R[2, 0]))), 1),
                            "blade_tip_height_mm": round(1000 * float(tip[2]), 1)}
            if b == 220:  # after the squeeze: fingertip normal forces on the scissors
                forces = object_normal_forces(m, d, (self.bot, self.top))
        return {"depth_thumb_m": depth_t, "depth_middle_m": depth_m, "pinch_m": pinch, "index_press_m": press,
                "ik_error_mm": round(1000 * max(e_in, e_pin), 2), "forces_after_squeeze_N": forces,
                "best": best, "final_gain_mm": round(1000 * (float(d.qpos[self.oq + 2]) - z0), 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--rest-frame", type=int, default=200, help="a frame with the scissors lying still")
    ap.add_argument("--depths", nargs=2, type=float, action="append", metavar=("THUMB", "MIDDLE"),
                    help="tip depths below the rings' top faces [m] (repeatable)")
    ap.add_argument("--pinches", nargs="+", type=float, default=[0.0, 0.012, 0.022])
    ap.add_argument("--index-press", nargs="+", type=float, default=[],
                    help="also runs with the index tip pressed this far into the top ring's far end [m]")
    ap.add_argument("--out", type=Path, default=RESULTS / "pinch_scissors.json")
    a = ap.parse_args()
    depths = a.depths or [(0.008, 0.008), (0.024, 0.013)]
    p = Pinch(a.run, a.rest_frame)
    rows = []
    print(f"{'depth th/mf mm':>15} {'pinch mm':>8} {'index mm':>8} {'best gain':>9} {'pitch':>6} {'blade tip':>9} "
          f"{'final':>6}  forces")
    for dt, dm in depths:
        for pinch in a.pinches:
            for press in [None] + list(a.index_press):
                r = p.run(dt, dm, pinch, press)
                rows.append(r)
                b = r["best"]
                shown = "-" if press is None else f"{1000 * press:.0f}"
                print(f"{1000 * dt:7.0f}/{1000 * dm:<7.0f} {1000 * pinch:8.0f} {shown:>8} {b['gain_mm']:9.1f} {b['pitch_deg']:6.1f} "
                      f"{b['blade_tip_height_mm']:9.1f} {r['final_gain_mm']:6.1f}  {r['forces_after_squeeze_N']}")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({"benchmark": "scissors lift by two fingertips placed in the rings (plain MuJoCo)",
                                 "machine": platform.machine(), "mujoco": mujoco.__version__, "run": str(a.run),
                                 "object_scale": p.scale, "object_mass_kg": round(float(p.m.body_subtreemass[p.bot]), 4),
                                 "rows": rows}, indent=1) + "\n")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
