"""regrind-augment reference.npz --out augment.npz --seed 0 [--num N] [--scene scene.xml] [--force]"""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from stages.common.artifacts import atomic_path, check_output, provenance, read_npz, write_npz, written_together
from stages.common.cli import Command, force_option, run_cli, scene_for_reference, seed_option
from stages.common.errors import InputError
from stages.common.scene_check import reference_scene_model

MAX_DXY = 0.3  # [m] largest planar offset accepted (the env's workspace is +-0.6 m)


@click.command(cls=Command)
@click.argument("reference", type=click.Path(path_type=Path))
@click.option("--out", type=click.Path(path_type=Path), required=True, help="augment.npz to write")
@click.option("--num", type=int, default=16, show_default=True, help="number of augmented references")
@click.option("--scene", type=click.Path(path_type=Path), default=None,
              help="scene MJCF (default: scene.xml beside the reference, else built from task/hand)")
@click.option("--max-dxy", type=float, default=0.05, show_default=True, help="max |dx|, |dy| [m]")
@click.option("--max-dpsi", type=float, default=30.0, show_default=True, help="max |dpsi| [deg]")
@seed_option
@force_option
@run_cli
def main(reference: Path, out: Path, num: int, scene: Path | None, max_dxy: float, max_dpsi: float, seed: int,
         force: bool):
    """Sample NUM augmented references (planar offset + yaw blended out between pickup and use)
    from REFERENCE; writes OUT and a PNG plot beside it."""
    from stages.common.scene_layout import scene_layout

    from .augment import augment_reference, plot_augmented

    check_output(out, force, ".npz", inputs=[reference], kind="augment")
    png = out.with_suffix(".png")
    check_output(png, force)
    if num < 1:
        raise InputError(None, "--num", f"is {num}; expected >= 1")
    # plausible ranges: an offset is a shift on the table (half-size 0.6 m), a yaw at most a half turn
    for name, v, hi, unit in (("--max-dxy", max_dxy, MAX_DXY, "m"), ("--max-dpsi", max_dpsi, 180.0, "deg")):
        if not 0 <= v <= hi:
            raise InputError(None, name, f"is {v} {unit}; expected 0 to {hi:g} {unit}")
    art = read_npz(reference, "reference")
    meta = art.meta
    scene_path = scene_for_reference(reference, scene)
    m = reference_scene_model(reference, meta, art.data["qpos"].shape[1], scene_path)
    layout = scene_layout(m)
    res = augment_reference(art.data, meta, layout.chain, layout.object_qadr, num, seed, max_dxy,
                            float(np.deg2rad(max_dpsi)))
    out_meta = {"task": meta["task"], "hand": meta["hand"], "num_samples": num, "seed": seed, "max_dxy": max_dxy,
                "max_dpsi": float(np.deg2rad(max_dpsi)), "pickup_index": int(meta["pickup_index"]),
                "use_index": int(meta["use_index"]), "rate_hz": float(meta["rate_hz"]), "plot": png.name}
    inputs = [reference] + ([scene_path] if scene_path is not None else [])
    prov = provenance("augment", {"num": num, "max_dxy": max_dxy, "max_dpsi_deg": max_dpsi}, inputs, seed)
    with written_together():  # augment.npz and its plot: both previous or both new
        write_npz(out, "augment", res, prov, out_meta, force=force)
        with atomic_path(png, force=True) as tmp:  # (refused above unless --force)
            plot_augmented(res, art.data, meta, tmp)
    click.echo(f"wrote {out} ({num} samples) and {png}")
