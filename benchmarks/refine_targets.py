"""Can open-loop target offsets alone track the demo? A receding-horizon cross-entropy search in
plain MuJoCo on the env's model and control rule (``plain_env.PlainEnv``: the pair's recipe,
nominal physics, the demo's start, no support).

    python benchmarks/refine_targets.py runs/scissors-leap runs/screwdriver-leap [--out FILE]

The offsets of every actuator's target (within the residual's +-alpha) are piecewise linear in
knots every ``--knot`` policy steps from 0.75 s before the pickup (zero there). Each stage samples
the next ``--horizon`` knots from the state the committed knots reached, scores each sample by
its mean object keypoint error over their span (capped at 10 cm per step, no termination, so a
drop still has a slope), commits the first knot of the best mean and moves on: what the best
time-varying open-loop residual could track, a bound on what a policy without feedback gets.
Reported: how far the committed offsets keep the object within the env's keypoint-error
termination, and the mean error until then. Writes ``benchmarks/results/refine_targets.json``.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import mujoco
import numpy as np
from plain_env import PlainEnv
from results_files import write_json

RESULTS = Path(__file__).resolve().parent / "results"


def refine(env: PlainEnv, start: int, knot: int, horizon: int, samples: int, iters: int, seed: int,
           cap: float = 0.1, sd0: float = 0.5, reg: float = 0.002, lost: float = 0.3):
    """(knots (K, nu) in action units, per-step keypoint error of the committed offsets from ``start``,
    the committed offsets themselves per policy step from ``start`` (N, nu) [rad, m])."""
    rng = np.random.default_rng(seed)
    nu = env.m.nu
    snap = env.reset()
    if start > 0:
        env.rollout(snap, 0, np.zeros((start, nu)), terminate=False)
        snap = env.snapshot()
    knots, errs, segs, n = [np.zeros(nu)], [], [], start
    w = np.arange(1, horizon * knot + 1) / knot  # in knots from the last committed one
    idx = np.minimum(np.floor(w).astype(int), horizon)
    frac = (w - np.floor(w))[:, None]

    def offsets(last, P, span):
        kn = np.vstack([last[None], np.clip(P, -1, 1)])
        return ((1 - frac) * kn[idx] + frac * kn[np.minimum(idx + 1, horizon)])[:span] * env.alpha

    mu = np.zeros((horizon, nu))
    while n < env.steps:
        span = min(horizon * knot, env.steps - n)
        sd = np.full((horizon, nu), sd0)
        for _ in range(iters):
            P = mu[None] + sd[None] * rng.standard_normal((samples, horizon, nu))
            P[0] = mu
            cost = [np.minimum(env.rollout(snap, n, offsets(knots[-1], p, span), terminate=False), cap).mean()
                    + reg * np.mean(np.clip(p, -1, 1) ** 2) for p in P]
            elite = P[np.argsort(cost)[:6]]
            mu, sd = 0.3 * mu + 0.7 * elite.mean(0), 0.3 * sd + 0.7 * elite.std(0) + 0.02
        seg = offsets(knots[-1], mu, span)[:knot]
        e = env.rollout(snap, n, seg, terminate=False)
        errs.extend(e.tolist())
        segs.append(seg)
        snap, n = env.snapshot(), n + len(seg)
        knots.append(np.clip(mu[0], -1, 1))
        mu = np.vstack([mu[1:], mu[-1:]])
        if e[-1] > lost:
            break
    return np.array(knots), np.array(errs), np.vstack(segs) if segs else np.zeros((0, nu))


def feedforward(env: PlainEnv, start: int, offsets: np.ndarray) -> np.ndarray:
    """The committed per-step offsets (N, nu) as per-frame target offsets (T, nu) [rad, m]: policy
    step p reads the reference at frame (p + 1) * decimation, as the env does; frames between those
    are interpolated linearly, zero up to ``start``'s frame, the last offset held after."""
    frames = np.minimum((np.arange(start, start + len(offsets)) + 1) * env.dec, env.T - 1)
    t = np.arange(env.T)
    return np.stack([np.interp(t, np.r_[start * env.dec, frames], np.r_[0.0, offsets[:, k]], left=0.0)
                     for k in range(env.m.nu)], axis=1)


def write_feedforward(run: Path, out: Path, env: PlainEnv, start: int, offsets: np.ndarray, args, row: dict) -> None:
    """``out``/reference.npz: ``run``'s reference with the searched offsets as its target_offset (and
    its scene beside it), written as the stages write a reference (validated, provenance, atomic)."""
    import shutil

    from stages.common.artifacts import provenance, read_npz, write_npz

    src = run / "reference.npz"
    ref = read_npz(src, "reference")
    settings = {k: getattr(args, k) for k in ("knot", "horizon", "samples", "iters", "seed")}
    meta = {**ref.meta, "target_offset": {"source": "benchmarks/refine_targets.py", "start_step": start, **settings,
                                          "refined_mean_error_mm": row["refined_mean_error_until_then_mm"]}}
    out.mkdir(parents=True, exist_ok=True)
    shutil.copy(run / "scene.xml", out / "scene.xml")
    write_npz(out / "reference.npz", "reference", {**ref.data, "target_offset": feedforward(env, start, offsets)},
              provenance("refine_targets", settings, [src, run / "scene.xml"], seed=args.seed), meta, force=True)
    print(f"wrote {out / 'reference.npz'} (target_offset)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--knot", type=int, default=4, help="policy steps between knots")
    ap.add_argument("--horizon", type=int, default=8, help="knots each stage searches")
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--iters", type=int, default=6)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=RESULTS / "refine_targets.json")
    ap.add_argument("--reference-out", type=Path, default=None,
                    help="a folder per run (DIR/<pair>/) for a copy of its reference and scene with the searched "
                         "offsets as the reference's target_offset (an open-loop feedforward the env adds)")
    args = ap.parse_args()
    doc = {"benchmark": "receding-horizon open-loop target offsets, plain MuJoCo on the env's model",
           "machine": platform.machine(), "mujoco": mujoco.__version__, "settings": {
               k: getattr(args, k) for k in ("knot", "horizon", "samples", "iters", "seed")}, "pairs": {}}
    for run in args.runs:
        env = PlainEnv(run)
        start = max(0, env.pickup_step - int(round(0.75 / env.env.dt)))
        t0 = time.perf_counter()
        zero = env.rollout(env.reset(), 0, np.zeros((env.steps, env.m.nu)))
        _, err, offsets = refine(env, start, args.knot, args.horizon, args.samples, args.iters, args.seed)
        over = np.flatnonzero(err > env.kp_term)
        kept = int(over[0]) if len(over) else len(err)
        row = {"pickup_step": env.pickup_step, "start_step": start, "of_steps": env.steps,
               "zero_residual_steps": len(zero),
               "refined_within_termination_to_step": start + kept,
               "refined_mean_error_until_then_mm": round(1e3 * float(err[:kept].mean()), 1) if kept else None,
               "searched_to_step": start + len(err), "seconds": round(time.perf_counter() - t0, 1),
               # per policy step from start_step: where along the demo the error is
               "error_mm": [round(1e3 * float(e), 1) for e in err]}
        doc["pairs"][run.name] = row
        if args.reference_out is not None:
            write_feedforward(run, args.reference_out / run.name, env, start, offsets, args, row)
        print(f"{run.name}: zero residual ends at step {len(zero)} (pickup {env.pickup_step}); the searched offsets keep "
              f"the object within {env.kp_term} m to step {start + kept} of {env.steps} "
              f"({row['refined_mean_error_until_then_mm']} mm mean), {row['seconds']} s", flush=True)
    write_json(args.out, doc)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
