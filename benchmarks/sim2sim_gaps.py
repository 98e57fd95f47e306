"""A policy through deploy's sim backend (plain MuJoCo, C, float64) with no gap, each element of
the Makefile's hidden sim-to-sim gap alone, and the whole gap: how far the policy transfers out
of MJX and what breaks it.

    python benchmarks/sim2sim_gaps.py checkpoints/screwdriver-leap/policy.npz runs/screwdriver-leap [--seeds 2] [--label L]
        [--reference REF.npz]   # the reference the policy trained on (default: the pair's training reference in RUN)

        [--integrator euler]    # the scene with another integrator than its own (implicitfast)
        [--substeps 4]          # physics steps per training step (deploy --substeps: a finer step)

Writes ``benchmarks/results/sim2sim_gaps_<pair>[_<label>].json`` (per gap: successes over the
seeds, ticks whose targets the safety layer clamped); a label names the
policy (``before``, ``after`` the sysid-informed retraining); ``--integrator`` adds
``_<integrator>`` and ``--substeps`` ``_substeps<K>``: numerics checks, whether a policy's transfer
hangs on the integrator or the step (at the training step it does, README "The physics step").
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
from pathlib import Path

import mujoco
from results_files import write_json

from stages.common.policy import read_policy
from stages.deploy.deploy import run_policy
from stages.deploy.sim import SimGaps
from stages.env.config import training_reference

RESULTS = Path(__file__).resolve().parent / "results"
INTEGRATORS = {"euler": mujoco.mjtIntegrator.mjINT_EULER, "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
               "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT, "rk4": mujoco.mjtIntegrator.mjINT_RK4}
# the Makefile's GAP (--delay 2 --kp-scale 0.8 --kd-scale 0.8 --friction-scale 0.7), whole and by element
# (and how much less friction the policy holds on with: sysid's replays in free air cannot see it)
GAPS = {"none": {}, "delay 1": {"delay": 1}, "delay 2": {"delay": 2}, "gains x0.8": {"kp": 0.8, "kd": 0.8},
        "friction x0.9": {"friction": 0.9}, "friction x0.8": {"friction": 0.8}, "friction x0.7": {"friction": 0.7},
        "delay 2, gains x0.8": {"delay": 2, "kp": 0.8, "kd": 0.8},
        "the whole gap": {"delay": 2, "kp": 0.8, "kd": 0.8, "friction": 0.7}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("policy", type=Path)
    ap.add_argument("run", type=Path, help="runs/<pair> with reference.npz and scene.xml")
    ap.add_argument("--reference", type=Path, default=None,
                    help="the reference the policy trained on (default: the pair's in RUN, reference_ff.npz "
                         "where its recipe trains on the feedforward, else reference.npz)")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--label", default=None, help="names the output (sim2sim_gaps_<pair>_<label>.json)")
    ap.add_argument("--integrator", choices=sorted(INTEGRATORS), default=None,
                    help="run the scene with this integrator instead of its own")
    ap.add_argument("--substeps", type=int, default=1, help="physics steps per training physics step")
    args = ap.parse_args()
    meta = read_policy(args.policy).meta
    reference = args.reference or training_reference(args.run, meta["task"], meta["hand"])
    scene = args.run / "scene.xml"
    if args.integrator:  # a copy beside the scene (its mesh paths are relative to it), removed after
        spec = mujoco.MjSpec.from_file(str(scene))
        spec.option.integrator = INTEGRATORS[args.integrator]
        scene = args.run / f".scene_{args.integrator}.{os.getpid()}.xml"
        scene.write_text(spec.to_xml())
    try:
        rows = _run_gaps(args.policy, reference, scene, args.seeds, args.substeps)
    finally:
        if args.integrator:
            scene.unlink(missing_ok=True)
    label = "".join(f"_{x}" for x in (args.label, args.integrator, args.substeps > 1 and f"substeps{args.substeps}")
                    if x)
    out = RESULTS / f"sim2sim_gaps_{args.run.name.replace('-', '_')}{label}.json"
    write_json(out, {"benchmark": "a policy in deploy's sim backend under the sim-to-sim gap's elements",
                     "policy": str(args.policy), "reference": str(reference), "pair": args.run.name,
                     "integrator": args.integrator or "the scene's", "substeps": args.substeps, "machine": platform.machine(), "results": rows})
    print(f"wrote {out}")


def _run_gaps(policy: Path, reference: Path, scene: Path, seeds: int, substeps: int = 1) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, gap in GAPS.items():
            wins, clamped = 0, []
            for seed in range(seeds):
                _, s = run_policy(policy, reference, scene, Path(tmp) / f"{seed}.mcap", gaps=SimGaps(**gap, substeps=substeps),
                                  seed=seed, force=True)
                wins += bool(s["success"])
                clamped.append(int(s["clamped_ticks"]))
            rows.append({"gap": name, "sim_gaps": gap, "successes": wins, "episodes": seeds,
                         "clamped_ticks": clamped})
            print(f"{name:20s} success {wins}/{seeds}  clamped ticks {clamped}", flush=True)
    return rows


if __name__ == "__main__":
    main()
