"""What sysid reads from a hand that is stepped finer than the model it fits: deploy's sim backend
replays an excitation with its physics at dt / K (``--substeps K``, nearer a real, continuous
hand), and `regrind-sysid fit` identifies it on the scene at the training step, as it does a log
from the robot.

    python benchmarks/sysid_step_bias.py runs/screwdriver-leap [--substeps 1 4 8] [--seed 0]

Per step and hidden gap (none; the Makefile's delay 2 and gains x0.8): the identified delay, the
per-joint kp and kd scales against the scene's own gains (so x0.8 where a gains-x0.8 hand is read
right), and the joint and effort RMS before and after the fit. At K = 1 the fit recovers the hidden system exactly (`tests/test_sysid.py`); at K > 1
what it finds beyond the gap is the gains under which the coarse step best reproduces the finer
one: the training step's equivalents, which a fine-tune in the identified scene should use, not
the servos' datasheet values. Writes ``benchmarks/results/sysid_step_bias_<pair>.json``.
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
from results_files import write_json

from stages.common.hand_sim import hand_actuators, load_model
from stages.deploy.deploy import replay
from stages.deploy.sim import SimGaps
from stages.sysid.fit import fit, read_logs

RESULTS = Path(__file__).resolve().parent / "results"
# the Makefile's GAP without its friction factor, which a replay in free air cannot see
GAPS = {"none": {}, "delay 2, gains x0.8": {"delay": 2, "kp": 0.8, "kd": 0.8}}


def identify_at(run: Path, substeps: int, gap: dict, seed: int, tmp: Path) -> dict:
    """One replay of ``run``'s reference under ``gap`` at dt / substeps, fitted at the scene's dt."""
    scene = run / "scene.xml"
    log = tmp / f"replay_{substeps}_{len(gap)}.mcap"
    replay(run / "reference.npz", scene, log, gaps=SimGaps(**gap, substeps=substeps), seed=seed, force=True)
    logs, m = read_logs([log], scene)
    t0 = time.perf_counter()
    res = fit(logs, m)
    dyn, nom = res.dynamics, res.nominal
    return {"substeps": substeps, "physics_step_s": logs[0].dt / substeps,
            "hidden": {"delay": gap.get("delay", 0), "kp_scale": gap.get("kp", 1.0), "kd_scale": gap.get("kd", 1.0)},
            "delay_steps": int(dyn.delay),
            # against the scene's own gains: 1 where the fit found the scene's value
            "kp_scale": np.round(dyn.kp_scale / nom.kp_scale, 4).tolist(),
            "kd_scale": np.round(dyn.kd_scale / nom.kd_scale, 4).tolist(),
            "rms": {k: float(v) for k, v in res.rms.items()}, "fit_s": round(time.perf_counter() - t0, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path, help="runs/<pair> with reference.npz and scene.xml")
    ap.add_argument("--substeps", type=int, nargs="+", default=[1, 4, 8])
    ap.add_argument("--seed", type=int, default=0, help="the excitation's seed")
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in a.substeps:
            for name, gap in GAPS.items():
                row = dict(gap=name, **identify_at(a.run, k, gap, a.seed, Path(tmp)))
                rows.append(row)
                kp, kd = np.array(row["kp_scale"]), np.array(row["kd_scale"])
                print(f"K={k:<2d} ({row['physics_step_s'] * 1e3:.1f} ms)  {name:<20s} delay {row['delay_steps']}  "
                      f"kp {kp.min():.3f}..{kp.max():.3f}  kd {kd.min():.3f}..{kd.max():.3f}  joint rms "
                      f"{row['rms']['q_before_rad'] * 1e3:.2f} -> {row['rms']['q_after_rad'] * 1e3:.3f} mrad  "
                      f"effort rms {row['rms']['effort_before_nm'] * 1e3:.2f} -> "
                      f"{row['rms']['effort_after_nm'] * 1e3:.3f} mN m")
    m = load_model(a.run / "scene.xml", free_air=True)
    out = RESULTS / f"sysid_step_bias_{a.run.name.replace('-', '_')}.json"
    write_json(out, {"benchmark": "sysid of a hand stepped at dt / K, fitted at the training step",
                     "pair": a.run.name, "seed": a.seed, "machine": platform.machine(),
                     "joint_names": [m.actuator(i).name for i in hand_actuators(m)], "results": rows})
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
