"""regrind-render: look at a retargeted reference in its scene (offscreen MuJoCo, no display needed).

\b
    regrind-render runs/TASK-HAND/reference.npz --out runs/TASK-HAND/reference.mp4 --force
    regrind-render reference.npz --out ref.gif --width 320 --height 240 --stride 8 --no-markers
    regrind-render reference.npz --out ref.mp4 --track --azimuth 90 --elevation -20 --distance 0.6
    regrind-render rollouts.npz --episode 3 --out episode3.mp4 --scene runs/TASK-HAND/scene.xml

Writes the video (.mp4 H.264, or .gif) and a PNG contact sheet of a few frames beside it
(--sheet). Markers: object keypoints yellow, robot keypoints red, human keypoints cyan. REFERENCE
may also be a rollouts.npz of regrind-evaluate --rollouts: one episode (--episode) as simulated,
with the reference's object keypoints it tracked as the yellow markers.
Headless OpenGL: MUJOCO_GL if set, else EGL, else OSMesa (see stages/common/gl.py).
"""

from __future__ import annotations

from pathlib import Path

import click

from stages.common.cli import Command, FiniteFloat, force_option, run_cli
from stages.common.errors import InputError


def _floats3(ctx, param, value):
    if value is None:
        return None
    try:
        v = tuple(float(x) for x in value.split(","))
    except ValueError:
        v = ()
    if len(v) != 3:
        raise click.BadParameter("expected x,y,z in metres, e.g. 0,0,0.05")
    return v


_POSITIVE = FiniteFloat(0.0, None, min_open=True)


@click.command(cls=Command, help=__doc__)
@click.argument("reference", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True, help="Video to write (.mp4 or .gif).")
@click.option("--sheet", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="PNG contact sheet (default: the video path with .png).")
@click.option("--no-sheet", is_flag=True, help="Write no contact sheet.")
@click.option("--sheet-frames", type=click.IntRange(min=1), default=6, show_default=True, help="Frames on the contact sheet.")
@click.option("--scene", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Scene MJCF (e.g. runs/<task>-<hand>/scene.xml; default: built from the reference's task and hand).")
@click.option("--width", type=click.IntRange(min=1), default=640, show_default=True)
@click.option("--height", type=click.IntRange(min=1), default=480, show_default=True)
@click.option("--fps", type=_POSITIVE, default=30.0, show_default=True, help="Video frame rate.")
@click.option("--stride", type=click.IntRange(min=1), default=None, help="Render every N-th reference frame (default: rate_hz / fps, real time).")
@click.option("--start", type=float, default=None, help="First time to render [s].")
@click.option("--end", type=float, default=None, help="Last time to render [s].")
@click.option("--azimuth", type=FiniteFloat(), default=125.0, show_default=True, help="Camera azimuth [deg].")
@click.option("--elevation", type=FiniteFloat(), default=-30.0, show_default=True, help="Camera elevation [deg] (negative looks down).")
@click.option("--distance", type=_POSITIVE, default=None, help="Camera distance [m] (default: fits the hand and object).")
@click.option("--lookat", callback=_floats3, default=None, help="Camera target x,y,z [m] (default: the object's mean position).")
@click.option("--track", is_flag=True, help="Follow the object (lookat = its position each frame).")
@click.option("--markers", default="object,robot,human", show_default=True,
              help="Keypoint markers to draw: comma list of object, robot, human.")
@click.option("--no-markers", is_flag=True, help="Draw no keypoint markers.")
@click.option("--collision/--no-collision", default=None,
              help="Draw the collision geoms too (default: only for a scene without visual geoms).")
@click.option("--marker-radius", type=_POSITIVE, default=0.004, show_default=True, help="Marker sphere radius [m].")
@click.option("--episode", type=int, default=0, show_default=True, help="Which episode of a rollouts.npz to render.")
@force_option
@run_cli
def main(reference, out, sheet, no_sheet, sheet_frames, scene, width, height, fps, stride, start, end, azimuth,
         elevation, distance, lookat, track, markers, no_markers, collision, marker_radius, episode, force):
    from stages.common.gl import choose_backend

    backend = choose_backend()  # before mujoco is imported: MUJOCO_GL / PYOPENGL_PLATFORM agree
    import numpy as np

    from stages.common.artifacts import check_output, written_together
    from stages.render.render import (
        CameraSpec,
        contact_sheet,
        frame_indices,
        load_reference,
        load_rollout,
        render_reference,
        sheet_indices,
        write_png,
        write_video,
    )

    if out.suffix.lower() not in (".mp4", ".gif"):
        raise InputError(out, None, "video must end in .mp4 or .gif")
    sheet = None if no_sheet else (sheet or out.with_suffix(".png"))
    # the inputs are never an output, even with --force (a --sheet naming the reference once
    # replaced it with a PNG), and the sheet is a PNG of its own
    inputs = [p for p in (reference, scene) if p is not None]
    check_output(out, force, inputs=inputs)
    if sheet is not None:
        if sheet.absolute() == out.absolute():
            raise InputError(sheet, None, "--sheet is the --out video's path; give the contact sheet its own .png")
        check_output(sheet, force, suffix=".png", inputs=inputs, kind="png")
    from stages.common.artifacts import read_artifact

    if reference.suffix == ".npz" and read_artifact(reference).kind == "rollouts":
        reference = load_rollout(reference, episode)
    elif episode != 0:
        raise InputError(reference, None, f"--episode {episode} picks an episode of a rollouts.npz; this is "
                         "not one (it has one motion: leave --episode out)")
    arrays, meta, source = load_reference(reference)
    t = np.asarray(arrays["t"], float) if "t" in arrays else np.arange(len(arrays["qpos"])) / meta.get("rate_hz", fps)
    idx = frame_indices(len(t), meta.get("rate_hz"), fps, stride)
    keep = np.ones(len(idx), bool)
    if start is not None:
        keep &= t[idx] >= start
    if end is not None:
        keep &= t[idx] <= end
    idx = idx[keep]
    if len(idx) == 0:
        raise InputError(source, "t", f"no frames between --start {start} and --end {end} (t spans "
                         f"{t[0]:.3f}..{t[-1]:.3f} s)")
    names = () if no_markers else tuple(s.strip() for s in markers.split(",") if s.strip())
    cam = CameraSpec(lookat=lookat, distance=distance, azimuth=azimuth, elevation=elevation, track=track)
    frames = render_reference(reference, str(scene) if scene else None, width=width, height=height, frames=idx,
                              camera=cam, markers=names, marker_radius=marker_radius, collision=collision)
    with written_together():  # the video and its contact sheet: both previous or both new
        write_video(out, frames, fps=fps, force=force)
        if sheet is not None:
            k = sheet_indices(len(frames), sheet_frames)
            write_png(sheet, contact_sheet(frames[k], labels=[f"t = {t[idx[i]]:.2f} s" for i in k]), force=force)
    click.echo(f"wrote {out} ({len(frames)} frames {width}x{height} at {fps:g} fps, GL {backend})")
    if sheet is not None:
        click.echo(f"wrote {sheet}")


if __name__ == "__main__":
    main()
