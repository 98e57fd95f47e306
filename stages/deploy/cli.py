"""regrind-deploy run POLICY --reference REF --out LOG.mcap [--backend sim|<hand driver>] [...]
regrind-deploy replay SOURCE --scene SCENE --out LOG.mcap [...]      (open loop, for regrind-sysid)
regrind-deploy recover LOG.mcap.partial --out LOG.mcap                (a killed run's log)"""

from __future__ import annotations

from pathlib import Path

import click

from stages.common.cli import FiniteFloat, Group, force_option, run_cli, scene_for_reference, seed_option

from . import hands
from .deploy import ARMS, BACKENDS, MOCAPS

# the sim gaps: factors must be > 0 (a zero kp or friction, or NaN, makes MuJoCo unstable),
# noises, latencies and added damping >= 0
_POSITIVE = FiniteFloat(0.0, None, min_open=True)
_NON_NEGATIVE = FiniteFloat(0.0, None)


def backend_options(f):
    """Backend choice, the sim backend's gaps and the hardware settings (shared by run and replay)."""
    opts = [
        click.option("--backend", type=click.Choice(BACKENDS), default="sim", show_default=True),
        click.option("--realtime/--no-realtime", default=True, show_default=True,
                     help="sim: pace the loop by the wall clock (--no-realtime: as fast as it computes)"),
        click.option("--dry-run", is_flag=True, help="compute and log everything, send nothing"),
        click.option("--delay", type=click.IntRange(0, 20), default=0, help="sim: actuation delay [control steps]"),
        click.option("--substeps", type=click.IntRange(1, 32), default=1, show_default=True,
                     help="sim: physics steps per training physics step (a finer step; the control period stays)"),
        click.option("--kp-scale", type=_POSITIVE, default=1.0, help="sim: hand kp factor"),
        click.option("--kd-scale", type=_NON_NEGATIVE, default=1.0, help="sim: hand kv factor"),
        click.option("--damping-scale", type=_NON_NEGATIVE, default=1.0, help="sim: joint damping factor"),
        click.option("--armature-scale", type=_NON_NEGATIVE, default=1.0, help="sim: joint armature factor"),
        click.option("--frictionloss-scale", type=_NON_NEGATIVE, default=1.0, help="sim: joint friction loss factor"),
        click.option("--friction-scale", type=_POSITIVE, default=1.0, help="sim: contact (sliding) friction factor"),
        click.option("--object-mass-scale", type=_POSITIVE, default=1.0, help="sim: object mass factor"),
        click.option("--mocap-pos-noise", type=_NON_NEGATIVE, default=0.0, help="sim: mocap position noise std [m]"),
        click.option("--mocap-rot-noise", type=_NON_NEGATIVE, default=0.0, help="sim: mocap rotation noise std [rad]"),
        click.option("--mocap-latency", type=_NON_NEGATIVE, default=0.0, help="sim: mocap latency [s]"),
        click.option("--mocap-stop-at", type=_NON_NEGATIVE, default=None, help="sim: the mocap stream stops at this time [s]"),
        click.option("--joint-noise", type=_NON_NEGATIVE, default=0.0, help="sim: encoder noise std [rad]"),
        click.option("--effort-noise", type=_NON_NEGATIVE, default=0.0, help="sim: torque reading noise std [N m]"),
        click.option("--arm", type=click.Choice(ARMS), default="none", show_default=True, help="hardware: the arm"),
        click.option("--mocap", type=click.Choice(MOCAPS), default="natnet", show_default=True,
                     help="hardware: object pose source"),
        *(click.option(o.flag, o.key, **o.kwargs) for o in hands.options()),  # each hand driver's own
        click.option("--natnet-server", default="127.0.0.1", show_default=True, help="natnet: Motive's address"),
        click.option("--natnet-port", type=int, default=1511, show_default=True,
                     help="natnet: data port listened on (the one Motive reports wins; unused with --natnet-unicast)"),
        click.option("--natnet-command-port", type=int, default=1510, show_default=True,
                     help="natnet: Motive's command port (asked for the stream's version and clock)"),
        click.option("--natnet-unicast", is_flag=True,
                     help="natnet: Motive streams unicast (Transmission Type Unicast): connect, receive the frames "
                          "on the connecting socket and send keep-alives (1 s)"),
        click.option("--rigid-body", type=int, default=1, show_default=True, help="natnet: the object's rigid body id"),
        click.option("--mocap-log", type=click.Path(path_type=Path), default=None, help="replay mocap: a demo/deploy MCAP"),
        click.option("--ur-host", default="192.168.1.10", show_default=True, help="ur5e: the controller's address"),
        click.option("--ur-base", default=None, help="ur5e: the arm base's pose in the world, 'x y z qw qx qy qz'"),
        click.option("--ur-mount", default=None,
                     help="ur5e: the wrist frame's pose in the tool flange frame, 'x y z qw qx qy qz'"),
        click.option("--ur-speed-limit", type=float, default=None,
                     help="ur5e: joint speed limit [rad/s] (default and maximum: the UR5e's pi)"),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


def _gaps(kw):
    from .sim import SimGaps

    return SimGaps(delay=kw["delay"], kp=kw["kp_scale"], kd=kw["kd_scale"], damping=kw["damping_scale"],
                   armature=kw["armature_scale"], frictionloss=kw["frictionloss_scale"], friction=kw["friction_scale"],
                   object_mass=kw["object_mass_scale"], mocap_pos_noise=kw["mocap_pos_noise"],
                   mocap_rot_noise=kw["mocap_rot_noise"], mocap_latency=kw["mocap_latency"],
                   mocap_stop_at=kw["mocap_stop_at"], joint_noise=kw["joint_noise"], effort_noise=kw["effort_noise"],
                   substeps=kw["substeps"])


def _pose7(text: str | None, option: str):
    from stages.common.errors import InputError

    if text is None:
        return None
    try:
        vals = [float(v) for v in text.replace(",", " ").split()]
    except ValueError:
        vals = []
    if len(vals) != 7:
        raise InputError(None, option, f"is '{text}'; expected 7 numbers: x y z [m] qw qx qy qz")
    return vals


def _hardware(kw):
    keys = ("arm", "mocap", "natnet_server", "natnet_port", "natnet_command_port", "natnet_unicast", "rigid_body",
            "mocap_log", "ur_host", "ur_speed_limit", *(o.key for o in hands.options()))
    return {**{k: kw[k] for k in keys}, "ur_base": _pose7(kw["ur_base"], "--ur-base"),
            "ur_mount": _pose7(kw["ur_mount"], "--ur-mount")}


def _report(path: Path, summary: dict) -> None:
    parts = [f"{summary['ticks']} ticks", f"overruns {summary['overruns']} ({100 * summary['overrun_rate']:.2f} %)",
             f"held {summary['hold_ticks']}", f"clamped {summary['clamped_ticks']}", f"stop: {summary['stop_reason']}"]
    if "success" in summary:
        parts.append(f"success {summary['success']}")
    click.echo(", ".join(parts))
    click.echo(f"wrote {path}")


@click.group(cls=Group)
def main():
    """Run a policy bundle on a robot (or the sim stand-in), replay targets open loop, recover logs."""


@main.command("run")
@click.argument("policy", type=click.Path(path_type=Path))
@click.option("--reference", type=click.Path(path_type=Path), required=True, help="reference.npz the policy tracks")
@click.option("--scene", type=click.Path(path_type=Path), default=None, help="scene MJCF (default: beside the reference)")
@click.option("--out", type=click.Path(path_type=Path), required=True, help="the run's log (.mcap)")
@click.option("--steps", type=click.IntRange(1), default=None, help="stop after this many ticks")
@backend_options
@seed_option
@force_option
@run_cli
def run_cmd(policy, reference, scene, out, steps, seed, force, **kw):
    """Run POLICY for one episode along REFERENCE at the control rate (30 Hz)."""
    from .deploy import run_policy

    scene = _scene(reference, scene)
    path, summary = run_policy(policy, reference, scene, out, backend=kw["backend"], gaps=_gaps(kw), seed=seed,
                               realtime=kw["realtime"], dry_run=kw["dry_run"], steps=steps, force=force,
                               hardware=_hardware(kw))
    _report(path, summary)


@main.command("replay")
@click.argument("source", type=click.Path(path_type=Path))
@click.option("--scene", type=click.Path(path_type=Path), default=None,
              help="scene MJCF (default: beside SOURCE)")
@click.option("--out", type=click.Path(path_type=Path), required=True, help="the replay's log (.mcap)")
@click.option("--duration", type=FiniteFloat(0.0, 3600.0, min_open=True), default=6.0, show_default=True,
              help="excitation length [s] (SOURCE a reference; sysid's gain errors under sensor noise shrink with it)")
@click.option("--amplitude", type=FiniteFloat(0.0, 3.1416, min_open=True), default=0.3, show_default=True, help="excitation peak [rad]")
@click.option("--force-fraction", type=FiniteFloat(0.0, None, min_open=True), default=0.5, show_default=True,
              help="excitation: each servo's peak force, simulated with the scene's dynamics, at most this "
                   "fraction of its limit (a servo at its limit makes sysid's cost jump)")
@backend_options
@seed_option
@force_option
@run_cli
def replay_cmd(source, scene, out, duration, amplitude, force_fraction, seed, force, **kw):
    """Send SOURCE's targets open loop (a deploy log's, or an excitation around a reference's first
    pose) with the hand in free air, and log the responses for regrind-sysid."""
    from .deploy import replay

    scene = _scene(source, scene)
    path, summary = replay(source, scene, out, backend=kw["backend"], gaps=_gaps(kw), seed=seed, realtime=kw["realtime"],
                           dry_run=kw["dry_run"], force=force, duration=duration, amplitude=amplitude,
                           force_fraction=force_fraction, hardware=_hardware(kw))
    _report(path, summary)


@main.command("recover")
@click.argument("partial", type=click.Path(path_type=Path))
@click.option("--out", type=click.Path(path_type=Path), default=None, help="default: PARTIAL without .partial")
@force_option
@run_cli
def recover_cmd(partial, out, force):
    """Turn the .partial stream of a killed run into a complete log."""
    from .log import recover

    if out is None:
        if not partial.name.endswith(".partial"):
            from stages.common.errors import InputError

            raise InputError(partial, None, "is not a .partial log stream (a killed run leaves LOG.mcap.partial); "
                             "pass --out to recover it anyway")
        out = partial.with_name(partial.name.removesuffix(".partial"))
    path, n = recover(partial, out, force)
    click.echo(f"recovered {n} ticks; wrote {path}")


def _scene(source: Path, scene: Path | None) -> Path:
    from stages.common.errors import InputError

    found = scene_for_reference(source, scene)
    if found is None:
        raise InputError(source, None, "no scene.xml beside it; pass --scene")
    return found


if __name__ == "__main__":
    main()
