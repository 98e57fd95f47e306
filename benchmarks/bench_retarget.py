"""Retargeting benchmark: interaction-mesh frames/s on one core with every constraint active
(joint limits, velocity bounds, trust region, non-penetration against object and table within
0.1 m; contact term on), and the time split (kinematics, distances, QP, Delaunay). Prints a table; writes
benchmarks/results/retarget.json.

    .venv/bin/python benchmarks/bench_retarget.py [--task scissors] [--hands leap,wuji] [--seconds 2] [--demo DEMO.mcap]

Without --demo the synthetic ground-truth demo of `stages.synth.tasks` is used, sliced from the
grasp on (the contact-rich part: grasp, lift and use).
"""

# ruff: noqa: I001  (one_core must be imported before numpy: it sets one BLAS thread)
from one_core import pin_one_core

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

RESULTS = ROOT / "benchmarks" / "results"
TARGET_FPS = 100.0



def synthetic_demo(task: str):
    from stages.common.demo import Demo
    from stages.synth.tasks import make_motion

    m = make_motion(task)
    return Demo(t=m.t, object_pos=m.object_pos, object_quat=m.object_quat, rate_hz=m.rate_hz, source="synth",
                hand_keypoints=m.keypoints, object_joint=m.object_joint, task=task), m.phases


def slice_demo(demo, t0: float, t1: float):
    k = (demo.t >= t0 - 1e-9) & (demo.t <= t1 + 1e-9)
    return replace(demo, t=demo.t[k], object_pos=demo.object_pos[k], object_quat=demo.object_quat[k],
                   hand_keypoints=demo.hand_keypoints[k],
                   object_joint=None if demo.object_joint is None else demo.object_joint[k])


def bench_pair(task: str, hand: str, demo, seconds: float, qp_solver: str = "osqp", methods=None, **cfg_kw) -> dict:
    from stages.common.models.scene import build_scene
    from stages.retarget.model import SceneModel
    from stages.retarget.pipeline import prepare_inputs, retarget_config, run_method

    scene = build_scene(task, hand)
    model = SceneModel.from_scene(scene)
    cfg = retarget_config(task, scene.cfg, qp_solver=qp_solver, **cfg_kw)  # the task's defaults, as `make all` uses
    inp = prepare_inputs(demo, scene.obj, scene.cfg, scene.obj.scale, cfg.rate_hz)
    rows = {}
    methods = methods or (("interaction-mesh", "ik", "ik-project") if qp_solver == "osqp" else ("interaction-mesh",))
    for method in methods:
        c0, w0 = time.process_time(), time.perf_counter()
        res = run_method(method, model, scene.cfg, inp, cfg)
        cpu, wall = time.process_time() - c0, time.perf_counter() - w0
        T = len(inp.t)
        row = {"frames": T, "fps_wall": T / wall, "fps_cpu": T / cpu, "wall_s": wall, "cpu_s": cpu,
               "penetration_max_mm": 1e3 * float(res.penetration.max()),
               "laplacian_energy_mean": float(np.mean(res.energy)),
               "iterations_mean": float(res.iterations.mean()), "flagged": int(res.flagged.sum()),
               "object_distance_median_mm": 1e3 * float(np.median(res.object_distance))
               if res.object_distance is not None else None}
        if res.contact_mask is not None and res.contact_mask.any():
            row["contact_distance_median_mm"] = 1e3 * float(np.median(res.contact_distance[res.contact_mask]))
            row["contact_keypoint_frames"] = int(res.contact_mask.sum())
        if method == "interaction-mesh":
            tm = res.timers.as_dict()
            row["split_s"] = {k: tm[k] for k in ("kinematics", "distances", "qp", "delaunay")}
            row["split_s"]["other"] = tm["total"] - sum(row["split_s"].values())
            row["split_ms_per_frame"] = {k: 1e3 * v / T for k, v in row["split_s"].items()}
            row["rejected_steps_per_frame"] = tm["rejected"] / T
            row["lazy_resolves_per_frame"] = tm["lazy_resolves"] / T
            model.forward(res.q[len(res.q) // 2])
            row["contact_pairs_mid_frame"] = int(len(model.contacts().phi))
            row["eager_pairs_mid_frame"] = int(len(model.contacts(eager=cfg.eager_margin).phi))
            row["qp_solver"] = qp_solver
        rows[method] = row
    return rows


def main() -> None:
    from stages.common import pairs
    from stages.common.rates import REFERENCE_RATE_HZ

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default=pairs.tasks()[0], choices=pairs.tasks())
    ap.add_argument("--hands", default=",".join(pairs.hands()), help="comma-separated (default: every registered hand)")
    ap.add_argument("--seconds", type=float, default=2.0, help=f"demo seconds retargeted (at {REFERENCE_RATE_HZ:g} Hz)")
    ap.add_argument("--demo", default=None, help="a demo MCAP instead of the synthetic one")
    ap.add_argument("--out", default=str(RESULTS / "retarget.json"))
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    core = pin_one_core()

    from stages.common.demo import read_demo

    if args.demo:
        demo = read_demo(args.demo)
        t0 = float(demo.t[0])
    else:
        demo, phases = synthetic_demo(args.task)
        t0 = float(phases.get("approach", (0.0, 0.0))[1]) - 0.2
    demo = slice_demo(demo, t0, t0 + args.seconds)
    results, ok = {}, True
    for hand in args.hands.split(","):
        rows = bench_pair(args.task, hand, demo, args.seconds)
        rows["interaction-mesh (daqp)"] = bench_pair(args.task, hand, demo, args.seconds, "daqp")["interaction-mesh"]
        rows["interaction-mesh (no contact term)"] = bench_pair(args.task, hand, demo, args.seconds,
                                                                methods=("interaction-mesh",),
                                                                contact=False)["interaction-mesh"]
        rows["interaction-mesh (all pairs eager)"] = bench_pair(args.task, hand, demo, args.seconds,
                                                                methods=("interaction-mesh",),
                                                                eager_margin=None)["interaction-mesh"]
        results[hand] = rows
        im = rows["interaction-mesh"]
        ok = ok and im["fps_cpu"] >= TARGET_FPS
        print(f"retarget {args.task}/{hand}: {im['frames']} frames at {REFERENCE_RATE_HZ:g} Hz, one core (cpu {core})")
        print(f"{'method':24s} {'fps(cpu)':>9s} {'fps(wall)':>9s} {'pen max mm':>11s} {'energy':>10s} {'iters':>6s}")
        for k, r in rows.items():
            print(f"{k:24s} {r['fps_cpu']:9.1f} {r['fps_wall']:9.1f} {r['penetration_max_mm']:11.3f} "
                  f"{r['laplacian_energy_mean']:10.3e} {r['iterations_mean']:6.2f}")
        for k in ("interaction-mesh", "interaction-mesh (daqp)", "interaction-mesh (no contact term)"):
            print(f"{k} time split [ms/frame]: "
                  + ", ".join(f"{n} {v:.2f}" for n, v in rows[k]["split_ms_per_frame"].items())
                  + f"; contact pairs {rows[k]['contact_pairs_mid_frame']} ({rows[k]['eager_pairs_mid_frame']} eager)"
                  + (f"; contact distance median {rows[k]['contact_distance_median_mm']:.2f} mm"
                     if "contact_distance_median_mm" in rows[k] else ""))
    print(f"target >= {TARGET_FPS:.0f} frames/s (CPU time, OSQP) on every hand: {'met' if ok else 'NOT met'}")
    out = {"benchmark": "retarget", "task": args.task, "seconds": args.seconds, "target_fps": TARGET_FPS,
           "target_met": bool(ok), "machine": {"platform": platform.platform(), "python": platform.python_version(),
                                               "cpu_pinned": core, "threads": 1},
           "note": "fps_cpu = frames / process CPU time (the machine is shared, so wall time includes waiting)",
           "hands": results}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2, sort_keys=True) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
