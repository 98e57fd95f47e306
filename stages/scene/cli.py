"""regrind-scene: build the task-hand scene and write it as one MJCF file.

\b
    regrind-scene --task TASK --hand HAND --out runs/TASK-HAND/scene.xml --force   # HAND: a name or a hand.yaml
    regrind-scene --all --out-dir runs --force               # every registered pair: runs/<task>-<hand>/scene.xml
    regrind-scene --all --out-dir runs --no-visual --force   # physics only (no mesh files needed to load)
    regrind-scene --check --hand path/to/hand.yaml --out hand_check.png   # a new hand's report + picture

--check prints the hand's joints and limits, fingertip and keypoint sites, collision geoms and
masses as the scene sees them (--json: as JSON), lists the problems that would break retargeting
or training (exit 1 when there are any) and, with --out PNG, writes pictures of the hand.
"""

from __future__ import annotations

from pathlib import Path

import click

from stages.common import pairs
from stages.common.cli import Command, force_option, run_cli
from stages.common.errors import InputError


def write_scene(task: str, hand: str, out: Path, force: bool = False, visual: bool = True) -> Path:
    """Build the scene for (task, hand) and write it to ``out``; returns the path."""
    from stages.common.artifacts import check_output
    from stages.common.models.scene import build_scene

    check_output(out, force, ".xml")
    scene = build_scene(task, hand, visual=visual)
    return scene.write(out, force=force)


@click.command(cls=Command, help=__doc__)
@click.option("--task", type=click.Choice(pairs.tasks()), help="Task (object).")
@click.option("--hand", help="Hand name (assets/hands/<hand>) or a hand.yaml path.")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), help="Output MJCF file.")
@click.option("--all", "all_pairs", is_flag=True, help="Write every task-hand pair under --out-dir.")
@click.option("--out-dir", type=click.Path(file_okay=False, path_type=Path), default=Path("runs"), show_default=True,
              help="With --all: folder receiving <task>-<hand>/scene.xml.")
@click.option("--no-visual", is_flag=True, help="Leave out mesh visuals (a physics-only file).")
@click.option("--check", is_flag=True, help="Report on --hand (in --task's scene, default the first task) instead; "
              "--out: a PNG picture of the hand.")
@click.option("--json", "as_json", is_flag=True, help="With --check: print the report as JSON.")
@force_option
@run_cli
def main(task, hand, out, all_pairs, out_dir, no_visual, check, as_json, force):
    if check:
        return check_hand_cli(task, hand, out, as_json, force)
    if as_json and not check:
        raise InputError(None, "--json", "goes with --check (the report as JSON)")
    if all_pairs:
        given = [name for name, v in (("--task", task), ("--hand", hand), ("--out", out)) if v is not None]
        if given:  # --all writes every pair under --out-dir: a pair or a file given too would be ignored
            raise InputError(None, "--all", f"writes every pair under --out-dir; leave out {', '.join(given)}")
        todo = [(t, h, out_dir / f"{t}-{h}" / "scene.xml") for t, h in pairs.pairs()]
    else:
        for name, v in (("--task", task), ("--hand", hand), ("--out", out)):
            if v is None:
                raise InputError(None, name, "required (or pass --all)")
        pairs.check_pair(task, hand)
        todo = [(task, hand, out)]
    for t, h, o in todo:
        p = write_scene(t, h, o, force=force, visual=not no_visual)
        click.echo(f"wrote {p}")


def check_hand_cli(task: str | None, hand: str | None, out: Path | None, as_json: bool, force: bool) -> None:
    """regrind-scene --check: the hand's report on stdout, its picture at ``out``; exit 1 on problems."""
    import json
    import sys

    from stages.common.artifacts import check_output

    if hand is None:
        raise InputError(None, "--hand", "required with --check")
    task = task or pairs.tasks()[0]
    pairs.check_pair(task, hand)
    if out is not None:
        check_output(out, force, ".png")
    from stages.common.models.scene import build_scene
    from stages.scene.check import check_hand, format_report

    scene = build_scene(task, hand)
    report = check_hand(task, hand, scene)
    if out is not None:
        from stages.common.gl import choose_backend

        choose_backend()
        from stages.common.offscreen import contact_sheet, write_png
        from stages.scene.check import hand_picture

        frames, labels, _ = hand_picture(scene)
        report["picture"] = str(write_png(out, contact_sheet(frames, labels, cols=len(frames)), force=force))
    click.echo(json.dumps(report, indent=1) if as_json else format_report(report))
    if out is not None and not as_json:
        click.echo(f"wrote {out}")
    if report["problems"]:
        sys.exit(1)


if __name__ == "__main__":
    main()
