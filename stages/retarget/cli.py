"""regrind-retarget: a demo -> a robot reference (interaction mesh, or the ik / ik-project baselines);
`compare` quality metrics of several references; `plot` one reference."""

from __future__ import annotations

import sys
from pathlib import Path

import click
import numpy as np

from stages.common import pairs
from stages.common.artifacts import provenance, read_npz, write_npz, written_together
from stages.common.cli import Group, force_option, progress, run_cli, seed_option
from stages.common.errors import InputError
from stages.common.rates import REFERENCE_RATE_HZ

from .pipeline import METHODS

KIND = "reference"


def load_scene_model(task: str, hand_name: str, scene_path: str | None):
    """(SceneModel, hand config, object model, scene sha256) for a task-hand pair."""

    from stages.common.models.hand_config import load_hand_config
    from stages.common.models.objects import load_object
    from stages.common.scene_source import load_scene

    from .model import SceneModel

    hand = load_hand_config(hand_name)
    # the scene's object (its masses too: where it rests depends on them, rest.py)
    obj = load_object(task, float(hand.object_scale[task]), density=hand.object_density.get(task))
    scene = load_scene(task, hand, scene_path, visual=True)
    if scene.path is not None:
        from stages.common.scene_check import check_scene_for_pair

        check_scene_for_pair(scene.path, scene.model, task, hand.name, hand.joints,
                             13 + len(hand.joints) + int(obj.hinge is not None), "--task/--hand")
    return SceneModel(scene.model, hand, xml=scene.xml), hand, obj, scene.sha256


def retarget_demo(demo_path: str, task: str, hand_name: str, method: str, frames: int | None = None,
                  scene_path: str | None = None, cfg=None, show_progress: bool | None = None,
                  overrides: dict | None = None):
    """Load, retarget and return (arrays, meta, result, config dict). ``cfg`` None: the pair's
    settings (`pipeline.retarget_config`) with ``overrides`` (a command's options)."""
    from dataclasses import asdict

    from stages.common.demo import read_demo

    from .pipeline import detect_phases, prepare_inputs, reference_arrays, reference_meta, retarget_config, run_method

    demo = read_demo(demo_path)
    if demo.task is not None and demo.task != task:
        raise InputError(demo_path, "meta.task", f"the demo is a {demo.task!r} demo, not {task!r}")
    check_hand_near_object(demo, demo_path)
    model, hand, obj, sha = load_scene_model(task, hand_name, scene_path)
    cfg = cfg or retarget_config(task, hand, **(overrides or {}))
    inp = prepare_inputs(demo, obj, hand, obj.scale, cfg.rate_hz, frames, source=demo_path)
    prog = None if show_progress is False else (lambda it: progress(it, total=len(inp.t), desc=f"retarget {method}"))
    res = run_method(method, model, hand, inp, cfg, progress=prog)
    pickup, use = detect_phases(task, inp.t, inp.object_qpos[:, :3], inp.object_qpos[:, 3:7], inp.object_joint,
                                inp.scale)
    arrays = reference_arrays(res, inp, model, hand)
    meta = reference_meta(task, hand, method, inp, model, res, cfg, pickup, use, sha)
    if cfg.hang_every > 0:
        arrays, meta["hang_compensation"] = hang_compensation(model.m, arrays, meta, hand, cfg.hang_every, prog)
    return arrays, meta, res, asdict(cfg)


def hang_compensation(m, arrays: dict, meta: dict, hand, every: int, prog=None) -> tuple[dict, dict]:
    """The reference's hand moved to hold the hanging object at the demo's pose (hang.py), and the
    meta record of its key frames (per key frame: the held object's error before and after, and
    whether it was kept)."""
    from .hang import HangConfig, compensate

    sites = {k: meta[n] for k, n in (("fingertip_pos", "fingertip_sites"), ("robot_keypoints", "keypoint_sites"))
             if k in arrays and meta.get(n)}
    progress_fn = None if prog is None else (lambda it: progress(it, total=len(it), desc="hang compensation"))
    cfg = HangConfig(every=every)
    out, keys = compensate(m, arrays, int(meta["pickup_index"]), hand.palm_body, sites, cfg, progress=progress_fn)
    record = {"every": every, "clearance_m": cfg.clearance, "max_error_m": cfg.max_error,
              "key_frames": [{"frame": k.frame, "kept": k.kept,
                              "error_before_m": round(k.error_before[0], 5),
                              "error_before_deg": round(float(np.degrees(k.error_before[1])), 2),
                              "error_after_m": round(k.error_after[0], 5),
                              "error_after_deg": round(float(np.degrees(k.error_after[1])), 2)} for k in keys]}
    return out, record


MAX_WRIST_OBJECT_M = 1.0  # [m] a demo's wrist must come this close to the object (a hand manipulates it)


def check_hand_near_object(demo, source) -> None:
    """A demo whose hand never comes within MAX_WRIST_OBJECT_M of the object is refused before
    the solve: keypoints and object pose in different frames or units, not a manipulation."""
    if demo.hand_keypoints is None:
        return  # (prepare_inputs names the missing channel)
    d = np.linalg.norm(np.asarray(demo.hand_keypoints)[:, 0] - np.asarray(demo.object_pos), axis=-1)
    if np.isfinite(d).any() and np.nanmin(d) > MAX_WRIST_OBJECT_M:
        k = int(np.nanargmin(d))
        raise InputError(source, "/hand/keypoints", f"the wrist is never closer than {d[k]:.2f} m to the object "
                         f"(frame {k}); expected it within {MAX_WRIST_OBJECT_M:g} m (keypoints and object pose in "
                         "different frames or units?)")


def _check_pngs(out_dir: str, names: list[str], force: bool, inputs) -> None:
    """Refuse (before any work) an OUT that is a file, or PNGs in it that exist, unless --force."""
    from stages.common.artifacts import check_output

    check_output(out_dir, True, folder=True)
    for n in names:
        check_output(Path(out_dir) / n, force, ".png", inputs=inputs)


@click.group(cls=Group)
def main():
    """Retarget a human demo to a robot hand, compare references, plot one."""


@main.command("run")
@click.argument("demo", type=click.Path())
@click.option("--task", required=True, type=click.Choice(pairs.tasks()),
              help="Task (object); must match the demo's meta.task.")
@click.option("--hand", "hand_name", required=True, help=f"Hand name ({', '.join(pairs.hands())}) or a path to a hand.yaml.")
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="reference.npz to write.")
@click.option("--method", type=click.Choice(METHODS), default="interaction-mesh", show_default=True,
              help="interaction-mesh (Laplacian SQP with non-penetration), or the ik / ik-project baselines.")
@click.option("--frames", type=int, default=None, help=f"Only the first N frames at {REFERENCE_RATE_HZ:g} Hz (quick runs).")
@click.option("--scene", "scene_path", type=click.Path(), default=None,
              help="Scene MJCF (default: built from the task and hand).")
@click.option("--strict", is_flag=True, help="Exit 1 when any frame is flagged.")
@click.option("--qp-solver", type=click.Choice(["osqp", "daqp"]), default="osqp", show_default=True,
              help="qpsolvers backend of the SQP's QPs (daqp: dense active set, faster on small QPs).")
@click.option("--depth-weight", type=float, default=None,
              help="Weight of the fingertip depth term [cost/m^2] (0: off; default: the hand.yaml's "
                   "retarget.<task>.depth_weight, else 0).")
@click.option("--wall-weight", type=float, default=None,
              help="Weight of the fingertip wall term [cost/m^2] (0: off; default: the hand.yaml's "
                   "retarget.<task>.wall_weight, else 0).")
@click.option("--hang-every", type=int, default=None,
              help="Hang compensation's key-frame spacing [frames] (0: off; default: the hand.yaml's "
                   "retarget.<task>.hang_every, else 0; README 'Holding the hanging object').")
@click.option("--wall-ramp-from-on/--wall-ramp-from-open", "wall_ramp_from_on", default=None,
              help="The wall term approached from where the tip is when its weight turns on, or from where it "
                   "was when the contact's window opened (default: the hand.yaml's retarget.<task>."
                   "wall_ramp_from_on, else the latter; README 'Fingertip walls').")
@force_option
@run_cli
def run_cmd(demo, task, hand_name, out, method, frames, scene_path, strict, qp_solver, depth_weight, wall_weight,
            hang_every, wall_ramp_from_on, force):
    """Retarget DEMO (a demo MCAP with /hand/keypoints, e.g. from regrind-triangulate) into a
    reference NPZ (schema `reference`): the demo resampled to the reference rate (120 Hz) and scaled by the hand's
    object_scale, scene qpos per frame (wrist xyz [m] and rotations [rad], hand joints [rad],
    object pose), robot/human/object keypoints [m], penetration [m], pickup/use phases. A progress
    bar shows on a terminal; exits 2 on bad input. Reruns give the same arrays except solve_time [s]."""
    from stages.common.artifacts import check_output

    check_output(out, force, ".npz", inputs=[demo] + ([scene_path] if scene_path else []), kind=KIND)
    if frames is not None and frames < 1:
        raise InputError(None, "--frames", f"must be >= 1, got {frames}")
    for name, w in (("--depth-weight", depth_weight), ("--wall-weight", wall_weight)):
        if w is not None and not w >= 0:
            raise InputError(None, name, f"must be >= 0, got {w}")
    if hang_every is not None and hang_every < 0:
        raise InputError(None, "--hang-every", f"must be >= 0, got {hang_every}")
    if scene_path is not None and not Path(scene_path).is_file():
        raise InputError(scene_path, "--scene", "does not exist or is not a file (a scene MJCF .xml)")
    arrays, meta, res, cfgd = retarget_demo(demo, task, hand_name, method, frames, scene_path,
                                            overrides={"qp_solver": qp_solver, "depth_weight": depth_weight,
                                                       "wall_weight": wall_weight, "hang_every": hang_every,
                                                       "wall_ramp_from_on": wall_ramp_from_on})
    config = {"task": task, "hand": hand_name, "method": method, "frames": frames, **cfgd}
    inputs = [demo] + ([scene_path] if scene_path else [])
    write_npz(out, KIND, arrays, provenance("retarget", config, inputs), meta, force=force)
    T = len(arrays["t"])
    flagged = meta["flagged_frames"]
    click.echo(f"{out}: {T} frames, method {method}, max penetration {1e3 * float(arrays['max_penetration'].max()):.2f} mm, "
               f"pickup {meta['pickup_index']}, use {meta['use_index']}, {res.timers.total:.1f} s", err=True)
    hang = meta.get("hang_compensation")
    if hang:
        kept = [k for k in hang["key_frames"] if k["kept"]]
        held = (f", the held object {1e3 * min(k['error_after_m'] for k in kept):.1f}-"
                f"{1e3 * max(k['error_after_m'] for k in kept):.1f} mm off the demo's pose") if kept else ""
        click.echo(f"hang compensation: {len(kept)} of {len(hang['key_frames'])} key frames kept{held}", err=True)
    if flagged:
        shown = ", ".join(str(i) for i in flagged[:10]) + (" ..." if len(flagged) > 10 else "")
        click.echo(f"warning: {len(flagged)} flagged frame(s) (QP failed or penetration > 2 mm): {shown}", err=True)
        if strict:
            sys.exit(1)


@main.command("feedforward")
@click.argument("reference", type=click.Path(dir_okay=False))
@click.option("--out", required=True, type=click.Path(dir_okay=False),
              help="reference.npz to write: REFERENCE with target_offset (and a PNG of the search beside it).")
@click.option("--scene", "scene_path", type=click.Path(), default=None,
              help="Scene MJCF (default: scene.xml beside the reference, else built from its task and hand).")
@click.option("--env-config", type=click.Path(dir_okay=False), default=None,
              help="YAML env overrides after the pair's recipe (its physics and control are searched in).")
@click.option("--knot", type=int, default=None, help="Policy steps between knots (default: the recipe's feedforward.knot).")
@click.option("--horizon", type=int, default=None, help="Knots each stage searches (default: the recipe's).")
@click.option("--samples", type=int, default=None, help="Samples per iteration (default: the recipe's).")
@click.option("--iters", type=int, default=None, help="Refits per stage (default: the recipe's).")
@seed_option
@force_option
@run_cli
def feedforward_cmd(reference, out, scene_path, env_config, knot, horizon, samples, iters, seed, force):
    """Search an open-loop feedforward for REFERENCE (a reference without one, from `run`): target
    offsets, within the residual's range, that carry the object along the demo in the tracking
    env's physics (plain MuJoCo, nominal, no policy). Writes OUT, REFERENCE's arrays plus
    `target_offset` (frames x actuators [rad, m]), which the env and deploy add to the targets,
    and OUT's .png (the keypoint error with and without it, the offsets). Settings: the pair's
    env recipe's `feedforward` section. Same inputs and seed, same offsets."""
    from stages.common.jax_compat import prepare_jax

    prepare_jax()  # (before the env, which imports mjx: it prints its optional warp backend's absence)
    from stages.common.artifacts import check_output
    from stages.common.cli import scene_for_reference
    from stages.env.config import load_config
    from stages.env.plain import PlainEnv

    from . import feedforward as fwd
    from .plots import plot_feedforward

    out = Path(out)
    check_output(out, force, ".npz", inputs=[reference] + ([scene_path] if scene_path else []), kind=KIND)
    png = out.with_suffix(".png")
    check_output(png, force)
    for name, v in (("--knot", knot), ("--horizon", horizon), ("--samples", samples), ("--iters", iters)):
        if v is not None and v < 1:
            raise InputError(None, name, f"must be >= 1, got {v}")
    art = read_npz(reference, KIND)
    if "target_offset" in art.data:
        raise InputError(reference, "target_offset", "is already there; expected a reference without a "
                         "feedforward (regrind-retarget run's output) to search one for")
    task, hand = art.meta.get("task"), art.meta.get("hand")
    if not task or not hand:
        raise InputError(reference, "meta.task/meta.hand", "missing; expected the pair the reference was retargeted for")
    scene = scene_for_reference(reference, scene_path)
    if scene is not None:  # another pair's scene is one line here, as in the other stages
        from stages.common.scene_check import reference_scene_model

        reference_scene_model(reference, art.meta, np.shape(art.data["qpos"])[1], scene)
    env_cfg = load_config(task, hand, env_config)
    cfg = fwd.FeedforwardConfig.from_env_config(env_cfg.get("feedforward"), knot=knot, horizon=horizon,
                                                samples=samples, iters=iters, seed=seed)
    env = PlainEnv(task, hand, scene, reference, env_cfg)
    with progress(None, total=env.steps, desc="feedforward") as bar:
        ff = fwd.search(env, cfg, lambda n, _: bar.update(n - bar.n))
    record = fwd.summary(env, ff, cfg)
    data = {**art.data, "target_offset": fwd.per_frame(ff.offsets, ff.start_step, env.dec, env.T)}
    inputs = [reference] + [p for p in (scene, env_config) if p is not None]
    config = {k: v for k, v in record.items() if k in fwd.FeedforwardConfig.__dataclass_fields__}
    with written_together():  # the reference and its plot: both previous or both new
        write_npz(out, KIND, data, provenance("retarget.feedforward", {**config, "env_config": env_config}, inputs,
                                              seed=cfg.seed), {**art.meta, "target_offset": record}, force=force)
        # (an existing PNG was refused above unless --force)
        plot_feedforward(ff, env.env.dt, env.pickup_step, env.kp_term, env.alpha,
                         [env.m.actuator(a).name for a in range(env.m.nu)], png, force=True)
    click.echo(f"{out}: the feedforward keeps the object within {env.kp_term * 1e3:.0f} mm to policy step "
               f"{record['within_termination_to_step']} of {env.steps} ({record['refined_mean_error_mm']} mm mean; "
               f"without it to step {record['zero_offsets_within_termination_to_step']}); wrote {png}", err=True)


@main.command("compare")
@click.argument("refs", nargs=-1, required=True, type=click.Path())
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None, help="Folder for compare.png.")
@click.option("--json", "as_json", is_flag=True, help="Print the metrics as JSON.")
@force_option
@run_cli
def compare_cmd(refs, out_dir, as_json, force):
    """Quality metrics of several references side by side (and OUT/compare.png with --out)."""
    import json

    from .metrics import format_table, reference_metrics
    from .plots import COMPARE_PNG

    if out_dir:
        _check_pngs(out_dir, [COMPARE_PNG], force, refs)

    arts = [read_npz(r, KIND) for r in refs]
    names = [f"{Path(r).stem}:{a.meta['method']}" for r, a in zip(refs, arts, strict=False)]
    rows = [reference_metrics(a.data, a.meta) for a in arts]
    if as_json:
        click.echo(json.dumps(dict(zip(names, rows, strict=False)), indent=2))
    else:
        click.echo(format_table(names, rows))
    if out_dir:
        from .plots import plot_compare

        click.echo(f"wrote {plot_compare(names, [a.data for a in arts], out_dir, force=force)}", err=True)


@main.command("plot")
@click.argument("ref", type=click.Path())
@click.option("--frame", type=int, default=0, show_default=True, help="Frame whose interaction mesh is drawn.")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False), help="Folder for the PNGs.")
@force_option
@run_cli
def plot_cmd(ref, frame, out_dir, force):
    """Per-frame penetration, energy and joint plots, and one frame's interaction mesh (PNG):
    OUT/trajectories.png and OUT/mesh_frameNNNNN.png."""
    from .plots import plot_reference, reference_pngs

    _check_pngs(out_dir, reference_pngs(frame), force, [ref])
    art = read_npz(ref, KIND)
    if not 0 <= frame < len(np.asarray(art.data["t"])):
        raise InputError(ref, "--frame", f"expected 0..{len(art.data['t']) - 1}, got {frame}")
    with written_together():  # the trajectories and the mesh frame: both previous or both new
        paths = plot_reference(art.data, art.meta, frame, out_dir, force=force)
    for p in paths:
        click.echo(f"wrote {p}", err=True)
