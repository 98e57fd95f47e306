"""regrind-triangulate: multi-view 2D hand detections -> 3D hand keypoints (a demo artifact)."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import click
from click.core import ParameterSource

from stages.common.artifacts import check_output, provenance, write_json, written_together
from stages.common.cli import Command, FiniteFloat, force_option, run_cli, seed_option
from stages.common.demo import read_demo, write_demo
from stages.common.errors import InputError

from .core import SMOOTHERS, TriangulationConfig
from .stage import plot_report, triangulate_demo


@click.command(cls=Command, help="Triangulate a demo's multi-view 2D hand detections (/views/detections + "
               "meta.calibration) into 3D hand keypoints: undistortion, confidence-weighted DLT, "
               "RANSAC over views, Levenberg-Marquardt refinement, gap filling, optional smoothing. "
               "Writes the demo with /hand/keypoints (keypoints, confidence, flags 0 observed / 1 filled / "
               "2 missing), a JSON quality report and a PNG plot of it.")
@click.argument("demo", type=click.Path(path_type=Path))
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Output demo (.mcap).")
@click.option("--report", "report_path", type=click.Path(path_type=Path), default=None,
              help="Quality report JSON [default: <out stem>_report.json beside --out].")
@click.option("--plot/--no-plot", default=True, show_default=True, help="Also write <report stem>.png.")
@click.option("--max-gap", type=click.IntRange(min=0), default=5, show_default=True,
              help="Longest gap [frames] (keypoint seen by < 2 views) filled by interpolation (flag 1); longer gaps stay NaN (flag 2).")
@click.option("--smooth", type=click.Choice(SMOOTHERS), default="none", show_default=True,
              help="Temporal smoothing of the 3D keypoints.")
@click.option("--smooth-window", type=click.IntRange(min=3), default=7, show_default=True,
              help="Savitzky-Golay window [frames] (order 2).")
@click.option("--oneeuro-min-cutoff", type=FiniteFloat(min=0, min_open=True), default=1.0, show_default=True, help="One-euro minimum cutoff [Hz].")
@click.option("--oneeuro-beta", type=FiniteFloat(min=0), default=5.0, show_default=True, help="One-euro speed coefficient [s/m].")
@click.option("--inlier-px", type=FiniteFloat(min=0, min_open=True), default=12.0, show_default=True,
              help="RANSAC inlier threshold on the reprojection error [px].")
@click.option("--min-confidence", type=FiniteFloat(0, 1), default=0.05, show_default=True,
              help="Detections below this confidence are ignored.")
@click.option("--robust", type=click.Choice(["huber", "none"]), default="huber", show_default=True,
              help="Loss of the nonlinear refinement.")
@click.option("--temporal-check/--no-temporal-check", default=True, show_default=True,
              help="Re-check points seen by only two views against their neighbouring frames.")
@seed_option
@force_option
@run_cli
def main(demo, out, report_path, plot, max_gap, smooth, smooth_window, oneeuro_min_cutoff, oneeuro_beta,
         inlier_px, min_confidence, robust, temporal_check, seed, force):
    report_path = report_path or out.with_name(f"{out.stem}_report.json")
    plot_path = report_path.with_suffix(".png")
    check_output(out, force, ".mcap", inputs=[demo], kind="demo")
    check_output(report_path, force, ".json", kind="triangulation")
    if plot:
        check_output(plot_path, force, ".png")
    config = TriangulationConfig(
        inlier_px=inlier_px, min_confidence=min_confidence, robust=robust, max_gap=max_gap, smooth=smooth,
        smooth_window=smooth_window, oneeuro_min_cutoff=oneeuro_min_cutoff, oneeuro_beta=oneeuro_beta,
        temporal_check=temporal_check, seed=seed,
    )
    # checked whenever given: it is savgol's window, so with another smoother it is refused, not ignored
    if smooth != "savgol" and click.get_current_context().get_parameter_source("smooth_window") \
            is not ParameterSource.DEFAULT:
        raise InputError(None, "--smooth-window", f"is {smooth_window}, the Savitzky-Golay window; it needs "
                                                  f"--smooth savgol (--smooth is {smooth!r})")
    if smooth == "savgol" and smooth_window % 2 == 0:
        raise InputError(None, "--smooth-window", f"is {smooth_window}; expected an odd number of frames")
    src = read_demo(demo)
    if smooth == "savgol" and smooth_window > src.num_frames:
        raise InputError(None, "--smooth-window", f"is {smooth_window} frames; expected at most the demo's "
                         f"{src.num_frames} frames ({demo})")
    out_demo, res = triangulate_demo(src, config, source=demo)
    prov = provenance("triangulate", asdict(config), inputs=[demo], seed=seed)
    with written_together():  # the demo, its report and plot: all previous or all new
        write_demo(out, out_demo, prov, force=force)
        write_json(report_path, "triangulation", res.report, prov, meta={"demo": str(out)}, force=force)
        if plot:
            plot_report(res.report, plot_path, force=force)
    s = res.report["summary"]
    rp = s["reprojection_px"]
    click.echo(
        f"{out}: {res.report['num_frames']} frames x {res.report['num_cameras']} cameras; keypoints observed "
        f"{100 * s['observed_fraction']:.1f} %, filled {100 * s['filled_fraction']:.1f} %, missing "
        f"{100 * s['missing_fraction']:.1f} %; outliers rejected {100 * s['outlier_fraction']:.1f} %; reprojection "
        f"median {rp['median'] or float('nan'):.2f} px, p95 {rp['p95'] or float('nan'):.2f} px; bone cv median "
        f"{s['bone_cv_median'] or float('nan'):.3f}; report {report_path}"
    )
