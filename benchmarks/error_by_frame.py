"""Where along the demo a policy's object keypoint error is: a `regrind-evaluate --rollouts` file's
per-step error, grouped by the reference frame each step tracked, in equal bins of frames and by
phase (before the pickup, from the pickup to the use, the use), with, per bin, the object's pose
error split into its origin's distance, its vertical offset (a tool slipping down in the hand)
and its rotation, and the reference's object height. A policy with a low median and a high mean error shows here which part of the
demo carries the tail.

    regrind-evaluate runs/PAIR/reference.npz --policy POLICY --num-episodes 8 --seed 1 \
        --out /tmp/e.json --rollouts /tmp/rollouts.npz
    python benchmarks/error_by_frame.py /tmp/rollouts.npz [--reference runs/PAIR/reference.npz]
        [--bins 12] [--out benchmarks/results/error_by_frame_<pair>.json]

The reference defaults to the one the rollouts' meta names. Pure numpy on the saved arrays: no
simulation, a second or two.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from results_files import write_json

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
RESULTS = ROOT / "benchmarks" / "results"


def _mm(summary: dict) -> dict:
    """`stages.evaluate.phases.error_summary` in millimetres, rounded for the table."""
    mm = lambda x: None if x is None else round(1e3 * x, 2)  # noqa: E731
    return {"steps": summary["steps"], "mean_mm": mm(summary["mean_m"]), "median_mm": mm(summary["median_m"]),
            "p95_mm": mm(summary["p95_m"])}


def _bins(edges: np.ndarray) -> dict[int, tuple[int, int]]:
    """Bins of reference frames [edges[i], edges[i+1]) as the phases `keypoint_error_by_phase` takes."""
    return {i: (int(a), int(b)) for i, (a, b) in enumerate(zip(edges[:-1], edges[1:], strict=True))}


def error_by_frame(keypoint_error: np.ndarray, ref_index: np.ndarray, edges: np.ndarray) -> list[dict]:
    """Per bin [edges[i], edges[i+1]) of reference frames, the steps that tracked a frame in it
    (``ref_index`` -1 after an episode's end is in none) and their error's mean, median and p95."""
    from stages.evaluate.phases import keypoint_error_by_phase

    bins = _bins(edges)
    return [{"frames": v["frames"], **_mm(v)} for v in keypoint_error_by_phase(keypoint_error, ref_index, bins).values()]


def pose_error(object_pos, object_quat, ref_pos, ref_quat) -> dict[str, np.ndarray]:
    """Per step, the object's pose against the reference frame it tracked: the origin's distance
    and its vertical offset [m] (negative: below the reference, the tool slipping down in the
    hand), and the rotation between the two [rad] (wxyz quaternions)."""
    from stages.common.geometry import quat_conj, quat_mul, quat_to_axis_angle

    d = np.asarray(object_pos) - np.asarray(ref_pos)
    rel = quat_mul(np.asarray(object_quat), quat_conj(np.asarray(ref_quat)))
    return {"pos": np.linalg.norm(d, axis=-1), "dz": d[..., 2], "rot": np.linalg.norm(quat_to_axis_angle(rel), axis=-1)}


def pose_by_frame(pose: dict[str, np.ndarray], ref_index: np.ndarray, edges: np.ndarray) -> list[dict]:
    """Per bin of reference frames, the mean of `pose_error`'s parts over the steps in it
    (millimetres and degrees; None where no step tracked a frame in it)."""
    from stages.evaluate.phases import keypoint_error_by_phase

    bins = _bins(edges)
    parts = {name: keypoint_error_by_phase(pose[k], ref_index, bins) for name, k in
             (("object_pos_error_mm", "pos"), ("object_dz_mm", "dz"), ("object_rot_error_deg", "rot"))}
    scale = {"object_pos_error_mm": 1e3, "object_dz_mm": 1e3, "object_rot_error_deg": 180 / np.pi}
    return [{name: None if parts[name][i]["mean_m"] is None else round(scale[name] * parts[name][i]["mean_m"], 2)
             for name in parts} for i in bins]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rollouts", type=Path)
    ap.add_argument("--reference", type=Path, default=None)
    ap.add_argument("--bins", type=int, default=12)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    from stages.common.artifacts import provenance, read_npz
    from stages.common.errors import InputError

    if args.bins < 1:
        sys.exit("error: --bins: must be >= 1")
    try:
        ro = read_npz(args.rollouts, "rollouts")
        ref_path = args.reference or Path(ro.meta["reference"])
        ref = read_npz(ref_path, "reference")
    except InputError as e:
        sys.exit(f"error: {e}")
    err, ri = np.asarray(ro.data["keypoint_error"], float), np.asarray(ro.data["ref_index"])
    n = len(ref.data["t"])
    edges = np.linspace(0, n, args.bins + 1).round().astype(int)
    z = np.asarray(ref.data["object_pos"])[:, 2]
    bins = error_by_frame(err, ri, edges)
    safe = np.clip(ri, 0, n - 1)  # (steps after an episode's end: NaN poses, left out by pose_by_frame)
    pose = pose_error(ro.data["object_pos"], ro.data["object_quat"], np.asarray(ref.data["object_pos"])[safe],
                      np.asarray(ref.data["object_quat"])[safe])
    for b, p in zip(bins, pose_by_frame(pose, ri, edges), strict=True):
        b["reference_object_z_m"] = round(float(z[b["frames"][0]:b["frames"][1]].mean()), 4)
        b.update(p)
    from stages.evaluate.phases import keypoint_error_by_phase, phase_frames

    phases = {k: {"frames": v["frames"], **_mm(v)} for k, v in keypoint_error_by_phase(
        err, ri, phase_frames(n, ref.meta["pickup_index"], ref.meta.get("use_index"))).items()}
    pair = f"{ro.meta['task']}-{ro.meta['hand']}"
    print(f"{pair}: {err.shape[0]} episodes of {ro.meta['policy']}, keypoint error by reference frame")
    print(f"{'frames':>11} {'steps':>6} {'mean':>6} {'median':>6} {'p95':>6}  {'origin':>6} {'dz':>6} {'rot':>6}"
          f"  {'ref z':>6}   (keypoint error, the object origin's distance and vertical offset [mm], "
          "rotation [deg], the reference object's height [m])")
    fmt = lambda x: "     -" if x is None else f"{x:6.1f}"  # noqa: E731
    for b in bins:
        print(f"{b['frames'][0]:5d}-{b['frames'][1]:<5d} {b['steps']:6d} {fmt(b['mean_mm'])} {fmt(b['median_mm'])} "
              f"{fmt(b['p95_mm'])}  {fmt(b['object_pos_error_mm'])} {fmt(b['object_dz_mm'])} "
              f"{fmt(b['object_rot_error_deg'])}  {b['reference_object_z_m']:6.3f}")
    for k, p in phases.items():
        print(f"{k:>15}: frames {p['frames'][0]}-{p['frames'][1]}, {p['steps']} steps, mean {fmt(p['mean_mm'])} mm, "
              f"p95 {fmt(p['p95_mm'])} mm")
    out = args.out or RESULTS / f"error_by_frame_{pair.replace('-', '_')}.json"
    write_json(out, {"benchmark": "object keypoint error by reference frame (benchmarks/error_by_frame.py)",
                     "rollouts": str(args.rollouts), "reference": str(ref_path), "policy": ro.meta["policy"],
                     "episodes": int(err.shape[0]), "units": "mm; frames are reference frame indices",
                     "provenance": provenance("error_by_frame", {"bins": args.bins}, [args.rollouts, ref_path], 0),
                     "bins": bins, "phases": phases})
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
