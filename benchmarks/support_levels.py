"""Where does the object support's fade begin to matter? The zero-residual replay (the first
policy's actions) at fixed support levels, in plain MuJoCo on the env's model and control rule
(``stages.env.plain.PlainEnv``: the pair's recipe, nominal physics, the demo's start).

    python benchmarks/support_levels.py runs/scissors-leap runs/screwdriver-leap [--out FILE]

Per level: how far the episode runs (policy steps, the keypoint-error termination as in the env)
and its mean and largest object keypoint error. The support's success gate (mean error below
``support.success_error``) lowers the level wherever the replay alone passes it, so the levels
that pass are the ones the curriculum falls through with nothing learned. Writes
``benchmarks/results/support_levels.json``.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import mujoco
import numpy as np
from results_files import write_json

from stages.env.plain import PlainEnv

RESULTS = Path(__file__).resolve().parent / "results"
LEVELS = (1.0, 0.5, 0.3, 0.2, 0.15, 0.1, 0.05, 0.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--levels", nargs="+", type=float, default=list(LEVELS))
    ap.add_argument("--out", type=Path, default=RESULTS / "support_levels.json")
    args = ap.parse_args()
    doc = {"benchmark": "zero-residual replay at fixed object-support levels, plain MuJoCo on the env's model",
           "machine": platform.machine(), "mujoco": mujoco.__version__, "pairs": {}}
    print(f"{'pair':18s} {'level':>6s} {'steps':>9s} {'mean mm':>8s} {'max mm':>7s} {'gate':>5s}")
    for run in args.runs:
        env = PlainEnv.from_run(run)
        gate = float(env.cfg.support.success_error)
        rows = []
        for level in args.levels:
            t0 = time.perf_counter()
            snap = env.reset()
            err = env.rollout(snap, 0, np.zeros((env.steps, env.m.nu)), support_level=level)
            full = len(err) == env.steps and err[-1] <= env.kp_term
            row = {"level": level, "steps": len(err), "of_steps": env.steps, "to_the_end": bool(full),
                   "mean_keypoint_error_mm": round(1e3 * float(err.mean()), 1),
                   "max_keypoint_error_mm": round(1e3 * float(err.max()), 1),
                   "passes_success_gate": bool(full and err.mean() < gate),
                   "seconds": round(time.perf_counter() - t0, 1)}
            rows.append(row)
            print(f"{run.name:18s} {level:6.2f} {len(err):4d}/{env.steps:<4d} {row['mean_keypoint_error_mm']:8.1f} "
                  f"{row['max_keypoint_error_mm']:7.1f} {'yes' if row['passes_success_gate'] else 'no':>5s}", flush=True)
        doc["pairs"][run.name] = {"pickup_step": env.pickup_step, "success_error_m": gate,
                                  "keypoint_termination_m": env.kp_term, "support_start": float(env.cfg.support.start),
                                  "levels": rows}
    write_json(args.out, doc)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
