"""Can open-loop target offsets alone track the demo? The feedforward search of
`regrind-retarget feedforward` (stages/retarget/feedforward.py: a receding-horizon cross-entropy
search over the actuators' target offsets within the residual's +-alpha, plain MuJoCo on the env's
model and control rule, nominal physics, the demo's start, no support), run on several pairs with
its result as a table instead of a reference:

    python benchmarks/refine_targets.py runs/scissors-leap runs/screwdriver-leap [--out FILE]

Reported per pair: how far the searched offsets keep the object within the env's keypoint-error
termination, the mean error until then (a bound on what a policy without feedback gets), and the
per-step error. `regrind-retarget feedforward` writes the offsets into a reference instead.
"""

from __future__ import annotations

import argparse
import platform
import time
from dataclasses import asdict
from pathlib import Path

import mujoco
from results_files import write_json

from stages.env.plain import PlainEnv
from stages.retarget import feedforward as fwd

RESULTS = Path(__file__).resolve().parent / "results"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    defaults = fwd.FeedforwardConfig()
    ap.add_argument("--knot", type=int, default=defaults.knot, help="policy steps between knots")
    ap.add_argument("--horizon", type=int, default=defaults.horizon, help="knots each stage searches")
    ap.add_argument("--samples", type=int, default=defaults.samples)
    ap.add_argument("--iters", type=int, default=defaults.iters)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=RESULTS / "refine_targets.json")
    args = ap.parse_args()
    cfg = fwd.FeedforwardConfig(knot=args.knot, horizon=args.horizon, samples=args.samples, iters=args.iters,
                                seed=args.seed)
    doc = {"benchmark": "receding-horizon open-loop target offsets, plain MuJoCo on the env's model",
           "machine": platform.machine(), "mujoco": mujoco.__version__, "settings": asdict(cfg), "pairs": {}}
    for run in args.runs:
        env = PlainEnv.from_run(run)
        t0 = time.perf_counter()
        ff = fwd.search(env, cfg)
        rec = fwd.summary(env, ff, cfg)
        # the steps the zero offsets' episode lasts, the terminating one included
        zero_steps = min(fwd.steps_within(ff.zero_error, env.kp_term) + 1, len(ff.zero_error))
        row = {"pickup_step": env.pickup_step, "start_step": ff.start_step, "of_steps": env.steps,
               "zero_residual_steps": zero_steps,
               "refined_within_termination_to_step": rec["within_termination_to_step"],
               "refined_mean_error_until_then_mm": rec["refined_mean_error_mm"],
               "searched_to_step": ff.start_step + len(ff.error), "seconds": round(time.perf_counter() - t0, 1),
               # per policy step from start_step: where along the demo the error is
               "error_mm": [round(1e3 * float(e), 1) for e in ff.error]}
        doc["pairs"][run.name] = row
        print(f"{run.name}: zero offsets end at step {row['zero_residual_steps']} (pickup {env.pickup_step}); the "
              f"searched offsets keep the object within {env.kp_term} m to step {rec['within_termination_to_step']} "
              f"of {env.steps} ({rec['refined_mean_error_mm']} mm mean), {row['seconds']} s", flush=True)
    write_json(args.out, doc)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
