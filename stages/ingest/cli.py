"""regrind-ingest: a demonstration from any supported source -> demo artifact (MCAP)."""

from __future__ import annotations

from pathlib import Path

import click

from ..common import pairs
from ..common.artifacts import check_output, provenance
from ..common.cli import Group, force_option, run_cli
from ..common.demo import Demo, read_demo, write_demo
from ..common.errors import InputError
from .resample import retime


def _common(fn):
    fn = click.option("--task", type=str, default=None,
                      help=f"Task name recorded in the demo ({', '.join(pairs.tasks())}).")(fn)
    fn = click.option("--rate", type=float, default=None,
                      help="Resample to this rate [Hz] (linear + slerp); default: keep the source rate.")(fn)
    fn = force_option(fn)
    fn = click.option("--out", required=True, type=click.Path(dir_okay=False, path_type=Path),
                      help="Output demo artifact (.mcap).")(fn)
    return fn


def _finish(demo: Demo, out: Path, force: bool, rate: float | None, inputs: list[Path], config: dict,
            drop_detections: bool = False) -> None:
    demo = retime(demo, rate, drop_detections, source=inputs[0])
    prov = provenance("ingest", dict(config, rate=rate, task=demo.task), inputs)
    write_demo(out, demo, prov, force=force)
    parts = [f"{demo.num_frames} frames at {demo.rate_hz:g} Hz"]
    if demo.hand_keypoints is not None:
        parts.append("hand keypoints")
    if demo.detections_uvc is not None:
        parts.append(f"2D detections from {demo.detections_uvc.shape[1]} cameras")
    if demo.object_joint is not None:
        parts.append("object joint")
    click.echo(f"wrote {out}: {', '.join(parts)} (source {demo.source})")


def _start(out: Path, force: bool, task: str | None = None, source: Path | None = None) -> None:
    if out.suffix.lower() != ".mcap":
        raise InputError(out, None, "output must be a .mcap file (a demo artifact)")
    if task is not None:
        pairs.check_task(task)
    check_output(out, force, inputs=[source] if source is not None else (), kind="demo")


@click.group(cls=Group)
def main():
    """Turn a human demonstration into a demo artifact (schema `demo`, MCAP)."""


@main.command()
@click.argument("seq", type=click.Path(path_type=Path))
@click.option("--hand", type=click.Choice(["right", "left"]), default="right", show_default=True)
@click.option("--source-rate", type=float, default=30.0, show_default=True, help="ARCTIC frame rate [Hz].")
@_common
@run_cli
def arctic(seq: Path, hand: str, source_rate: float, out: Path, force: bool, rate: float | None, task: str | None):
    """ARCTIC processed sequence (processed/seqs/<subject>/<seq>.npy, or a flat .npz)."""
    from .arctic import load_arctic

    _start(out, force, task, seq)
    demo = load_arctic(seq, hand=hand, rate_hz=source_rate, task=task)
    _finish(demo, out, force, rate, [seq], {"source": "arctic", "hand": hand, "source_rate": source_rate})


@main.command()
@click.argument("file", type=click.Path(path_type=Path))
@click.option("--source-rate", type=float, default=30.0, show_default=True,
              help="Frame rate [Hz] when the file has no rate attribute and no timestamps.")
@click.option("--group", type=str, default=None, help="HDF5 group holding the datasets (default: the root).")
@click.option("--joint-order", type=click.Choice(["mano", "openpose"]), default="mano", show_default=True,
              help="Joint order of mano_joint_coord.")
@_common
@run_cli
def hdf5(file: Path, source_rate: float, group: str | None, joint_order: str, out: Path, force: bool,
         rate: float | None, task: str | None):
    """REGRIND-style demo HDF5 (mano_joint_coord (T,21,3), qpos (T,30))."""
    from .hdf5 import load_hdf5

    _start(out, force, task, file)
    demo = load_hdf5(file, source_rate=source_rate, group=group, joint_order=joint_order, task=task)
    _finish(demo, out, force, rate, [file],
            {"source": "regrind-hdf5", "source_rate": source_rate, "group": group, "joint_order": joint_order})


@main.command()
@click.argument("folder", type=click.Path(path_type=Path))
@click.option("--max-mocap-gap", type=float, default=0.25, show_default=True,
              help="Longest untracked mocap stretch [s] to interpolate over.")
@_common
@run_cli
def capture(folder: Path, max_mocap_gap: float, out: Path, force: bool, rate: float | None, task: str | None):
    """Raw capture folder (capture.json, calibration, per-camera detections, Motive CSV)."""
    from .capture import load_capture

    _start(out, force, task, folder)
    demo = load_capture(folder, task=task, max_mocap_gap_s=max_mocap_gap)
    _finish(demo, out, force, rate, [folder], {"source": "capture", "max_mocap_gap": max_mocap_gap})


@main.command()
@click.argument("file", type=click.Path(path_type=Path))
@click.option("--drop-detections", is_flag=True,
              help="Leave out the 2D detections (and their calibration) of a triangulated demo, so that "
                   "--rate can resample its hand keypoints.")
@_common
@run_cli
def demo(file: Path, drop_detections: bool, out: Path, force: bool, rate: float | None, task: str | None):
    """An existing demo artifact: resample it and/or set its task.

    \b
    regrind-ingest demo runs/TASK-HAND/demo3d.mcap --rate 120 --drop-detections --out demo120.mcap
    """
    _start(out, force, task, file)
    d = read_demo(file)
    if task is not None:
        d.task = task
    _finish(d, out, force, rate, [file], {"source": "demo", "drop_detections": drop_detections}, drop_detections)
