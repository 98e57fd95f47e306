"""Triangulation benchmark: throughput on one core (21 keypoints x 4 views) and 3D error against
pixel noise. Prints a table; writes benchmarks/results/triangulate.json and triangulate_noise.png.

    .venv/bin/python benchmarks/bench_triangulate.py [--quick]
"""

# ruff: noqa: I001  (one_core must be imported before numpy: it sets one BLAS thread)
from one_core import pin_one_core

import os  # noqa: E402
import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from stages.common.cameras import cameras_from_calibration, make_rig  # noqa: E402
from stages.triangulate.core import TriangulationConfig, triangulate  # noqa: E402
from stages.triangulate.simulate import simulate_detections, toy_hand_trajectory  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
SIGMAS = (0.5, 1.0, 2.0, 4.0, 8.0)
TARGET_FPS = 2000.0



def throughput(cal, cams, frames: int, repeats: int, **noise) -> dict:
    gt = toy_hand_trajectory(frames)
    uvc = simulate_detections(gt, cal, np.random.default_rng(0), **noise)
    triangulate(uvc[:50], cams)  # warm-up
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        triangulate(uvc, cams, TriangulationConfig(seed=0))
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    # CPU time of this (single-threaded, pinned) process: what one core delivers, independent of
    # other processes competing for that core; wall time is reported beside it
    return {"frames": frames, "repeats": repeats, "cpu_s_best": min(cpu), "cpu_s_median": float(np.median(cpu)),
            "wall_s_best": min(wall), "wall_s_median": float(np.median(wall)),
            "fps_best": frames / min(cpu), "fps_median": frames / float(np.median(cpu)),
            "fps_wall_best": frames / min(wall)}


def error_vs_noise(cal, cams, frames: int, seeds: int) -> list[dict]:
    rows = []
    for sigma in SIGMAS:
        errs = {"outliers": [], "clean": [], "savgol": []}
        for seed in range(seeds):
            gt = toy_hand_trajectory(frames, phase=1.7 * seed)
            uvc = simulate_detections(gt, cal, np.random.default_rng(100 + seed), sigma_px=sigma,
                                      outlier_frac=0.10, drop_frac=0.05, low_conf_frac=0.10)
            clean = simulate_detections(gt, cal, np.random.default_rng(200 + seed), sigma_px=sigma,
                                        outlier_frac=0.0, drop_frac=0.0, low_conf_frac=0.0)
            for name, det, cfg in (("outliers", uvc, TriangulationConfig()), ("clean", clean, TriangulationConfig()),
                                   ("savgol", uvc, TriangulationConfig(smooth="savgol", smooth_window=7))):
                res = triangulate(det, cams, cfg)
                e = np.linalg.norm(res.keypoints - gt, axis=-1) * 1e3
                errs[name].append(e.ravel())
        row = {"sigma_px": sigma}
        for name, lst in errs.items():
            e = np.concatenate(lst)
            row[name] = {"median_mm": float(np.nanmedian(e)), "p95_mm": float(np.nanpercentile(e, 95)),
                         "max_mm": float(np.nanmax(e)), "nan_fraction": float(np.isnan(e).mean())}
        rows.append(row)
    return rows


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = [r["sigma_px"] for r in rows]
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, style in (("outliers", "o-"), ("savgol", "s--"), ("clean", "^:")):
        label = {"outliers": "10 % outliers, 5 % dropped", "savgol": "same + Savitzky-Golay (7)",
                 "clean": "no outliers, none dropped"}[name]
        line, = ax.plot(s, [r[name]["median_mm"] for r in rows], style, label=f"{label}: median")
        if name == "outliers":
            ax.plot(s, [r[name]["p95_mm"] for r in rows], "o-", color=line.get_color(), alpha=0.4, label=f"{label}: p95")
    ax.axhline(3.0, color="k", lw=0.6, ls=":")
    ax.axhline(8.0, color="k", lw=0.6, ls=":")
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xticks(s, [f"{x:g}" for x in s])
    ax.set_xlabel("pixel noise sigma [px]")
    ax.set_ylabel("3D keypoint error [mm]")
    ax.set_title("triangulation error vs noise (4 cameras 1280x720, 0.8 m)", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100, metadata={"Software": None})
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="small sizes (a smoke run)")
    args = ap.parse_args()
    core = pin_one_core()
    cal = make_rig(n=4, distance=0.8, image_size=(1280, 720))
    cams = cameras_from_calibration(cal)
    frames, repeats = (500, 2) if args.quick else (3000, 7)
    tp = {
        "sigma 2 px, 10 % outliers, 5 % dropped": throughput(cal, cams, frames, repeats),
        "noiseless": throughput(cal, cams, frames, repeats, sigma_px=0.0, outlier_frac=0.0, drop_frac=0.0, low_conf_frac=0.0),
    }
    rows = error_vs_noise(cal, cams, 100 if args.quick else 300, 1 if args.quick else 3)

    print(f"throughput, one core (pinned to cpu {core}), 21 keypoints x 4 views:")
    for name, r in tp.items():
        print(f"  {name:40s} {r['fps_median']:7.0f} frames/s (CPU time, median of {r['repeats']}; best "
              f"{r['fps_best']:.0f}; wall best {r['fps_wall_best']:.0f}; {r['frames']} frames)  target >= {TARGET_FPS:.0f}")
    print("\n3D error [mm] vs pixel noise (4 cameras 1280x720 at 0.8 m; 10 % outliers, 5 % dropped, 10 % low confidence)")
    print(f"  {'sigma px':>8} | {'median':>7} {'p95':>7} {'max':>7} {'NaN %':>6} | {'savgol med':>10} {'p95':>7} | {'clean med':>9} {'p95':>7}")
    for r in rows:
        o, sg, c = r["outliers"], r["savgol"], r["clean"]
        print(f"  {r['sigma_px']:8g} | {o['median_mm']:7.2f} {o['p95_mm']:7.2f} {o['max_mm']:7.1f} {100 * o['nan_fraction']:6.2f} | "
              f"{sg['median_mm']:10.2f} {sg['p95_mm']:7.2f} | {c['median_mm']:9.2f} {c['p95_mm']:7.2f}")

    out = {
        "benchmark": "triangulate",
        "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                    "python": platform.python_version(), "numpy": np.__version__, "cpu_pinned": core,
                    "threads": 1, "cpu_count": os.cpu_count()},
        "setup": {"cameras": 4, "image_size": [1280, 720], "distance_m": 0.8, "keypoints": 21,
                  "trajectory": "stages.triangulate.simulate.toy_hand_trajectory",
                  "detections": "stages.triangulate.simulate.simulate_detections"},
        "throughput": tp,
        "target_fps": TARGET_FPS,
        "error_vs_noise": rows,
        "quick": bool(args.quick),
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "triangulate.json").write_text(json.dumps(out, indent=1) + "\n")
    plot(rows, RESULTS / "triangulate_noise.png")
    print(f"\nwrote {RESULTS / 'triangulate.json'} and {RESULTS / 'triangulate_noise.png'}")


if __name__ == "__main__":
    main()
