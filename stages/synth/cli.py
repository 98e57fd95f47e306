"""regrind-synth: a synthetic raw capture (4 cameras, mocap CSV, ground truth) of a scripted
human hand performing a task with the project's object."""

from __future__ import annotations

import time

import click

from ..common import pairs
from ..common.cli import Command, force_option, run_cli, seed_option
from ..common.errors import InputError
from .render import NoiseModel, render_capture
from .tasks import make_motion


@click.command(cls=Command, help=__doc__)
@click.option("--task", type=click.Choice(pairs.tasks()), required=True, help="Scripted task.")
@seed_option
@click.option("--out", type=click.Path(), required=True, help="Capture folder to write (e.g. runs/TASK-HAND/capture).")
@force_option
@click.option("--noise-px", type=float, default=2.0, show_default=True, help="Pixel noise sigma of inlier detections [px].")
@click.option("--outlier-rate", type=float, default=0.10, show_default=True, help="Fraction of keypoint detections replaced by outliers.")
@click.option("--drop-rate", type=float, default=0.05, show_default=True, help="Fraction of camera frames without a detection.")
@click.option("--low-conf-rate", type=float, default=0.10, show_default=True, help="Fraction of inliers with a low confidence.")
@click.option("--duration", type=float, default=None, help="Length of the script [s] (default 8; phases scale with it).")
@click.option("--cameras", "n_cameras", type=int, default=4, show_default=True, help="Number of cameras in the rig.")
@click.option("--distance", type=float, default=0.8, show_default=True, help="Camera distance to the workspace [m].")
@click.option("--no-preview", is_flag=True, help="Skip preview.png.")
@click.option("--quiet", is_flag=True, help="No progress output.")
@click.option("--task-option", "task_option", multiple=True, metavar="KEY=VALUE",
              help="An option of the task's script, a number (e.g. scissors: roll=1.75 [rad]); repeatable.")
@run_cli
def main(task, seed, out, force, noise_px, outlier_rate, drop_rate, low_conf_rate, duration, n_cameras, distance,
         no_preview, quiet, task_option):
    from ..common.artifacts import check_output
    from ..common.cameras import make_rig

    check_output(out, force, folder=True, kind="capture")
    if duration is not None and not 2.0 <= duration <= 60.0:
        raise InputError(None, "--duration", f"must be within [2, 60] s, got {duration}")
    if not distance > 0:
        raise InputError(None, "--distance", f"must be > 0 m, got {distance}")
    if n_cameras < 2:
        raise InputError(None, "--cameras", f"must be >= 2, got {n_cameras}")
    options = parse_task_options(task_option)
    noise = NoiseModel(pixel_sigma=noise_px, outlier_rate=outlier_rate, drop_rate=drop_rate, low_conf_rate=low_conf_rate)
    noise.check()
    t0 = time.time()

    def log(msg: str) -> None:
        if not quiet:
            click.echo(f"[{time.time() - t0:6.1f} s] {msg}", err=True)

    log(f"scripting the {task} motion (grasp IK, finger placement on the object surface)")
    motion = make_motion(task, duration=duration, verbose=not quiet, options=options)
    calib = make_rig(n=n_cameras, distance=distance, image_size=(1280, 720))
    config = {"cameras": n_cameras, "camera_distance_m": distance}
    if options:
        config["task_options"] = options
    render_capture(motion, out, seed=seed, noise=noise, calibration=calib, force=force, preview=not no_preview,
                   config=config, log=log)
    log(f"wrote {out} ({len(motion.t)} frames at {motion.rate_hz:g} Hz, {n_cameras} cameras)")


def parse_task_options(items) -> dict[str, float]:
    """``KEY=VALUE`` strings -> {key: float}; a malformed one is an `InputError`."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        try:
            if not sep or not key.strip():
                raise ValueError
            out[key.strip()] = float(value)
        except ValueError:
            raise InputError(None, "--task-option", f"is {item!r}; expected KEY=NUMBER (e.g. roll=1.75)") from None
    return out

