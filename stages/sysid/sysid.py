"""regrind-sysid's library: fit, write the ``sysid`` artifact and its plot, and hand the result to
training (a scene with the identified dynamics and env overrides with the lag range)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import mujoco
import numpy as np

from stages.common.artifacts import (
    Artifact,
    atomic_path,
    check_output,
    provenance,
    read_json,
    read_mcap,
    write_json,
    written_together,
)
from stages.common.errors import InputError
from stages.common.hand_sim import PARAMS, HandDynamics, hand_actuators, load_model
from stages.common.models.scene import header_comment, portable_path
from stages.common.scene_check import scene_pair

from .fit import Fit, fit, read_logs, simulate_both


def identify(logs: Sequence[str | Path], scene: str | Path, out: str | Path, max_delay: int = 4, seed: int = 0,
             force: bool = False, plot: bool = True, max_nfev: int = 60) -> tuple[Path, Fit]:
    """Fit the logs, write ``out`` (sysid JSON) and, with ``plot``, ``out`` with .png beside it."""
    logs = [Path(p) for p in logs]
    if not logs:
        raise InputError(None, "LOGS", "give at least one deploy log (.mcap)")
    check_output(out, force, ".json", inputs=[*logs, scene])
    png = Path(out).with_suffix(".png")
    if plot:
        check_output(png, force)
    data, m = read_logs(logs, scene)
    meta0 = read_mcap(logs[0], "deploy_log").meta
    res = fit(data, m, max_delay=max_delay, max_nfev=max_nfev)
    names = [m.actuator(a).name for a in hand_actuators(m)]
    period = data[0].dt * data[0].decimation
    dyn = res.dynamics
    doc = dict(dyn.to_dict(), joint_names=names, delay_steps=int(dyn.delay), delay_s=float(dyn.delay * period),
               std={k: v.tolist() for k, v in res.std.items()}, nominal=res.nominal.to_dict(), cost=res.cost,
               cost_nominal=res.cost_nominal, delay_costs={str(k): v for k, v in res.delay_costs.items()},
               rms=res.rms, function_evaluations=int(res.nfev), restarted_joints=[names[j] for j in res.restarted],
               train={"env_overrides": env_overrides(dyn.delay)})
    doc.pop("delay")
    prov = provenance("sysid", {"max_delay": max_delay, "max_nfev": max_nfev}, [*logs, scene], seed)
    meta = {"task": meta0["task"], "hand": meta0["hand"], "scene": str(scene), "period_s": period,
            "logs": [str(p) for p in logs], **({"plot": png.name} if plot else {})}
    with written_together():  # the fit and its plot: both previous or both new
        write_json(out, "sysid", doc, prov, meta, force=force)
        if plot:
            plot_fit(data, m, res, names, png)
    return Path(out), res


def env_overrides(delay: int) -> dict:
    """Env config overrides for training with the identified delay: observation lag 0..delay
    control steps (at least the env's default of 2)."""
    return {"obs": {"max_lag": int(max(delay, 2))}}


# the most delay a fit may report: the deploy sim backend's --delay bound (0.67 s at 30 Hz)
MAX_DELAY_STEPS = 20


def read_sysid(path: str | Path) -> tuple[HandDynamics, Artifact]:
    """The identified dynamics, checked beyond the schema (whose bounds refuse NaN and inf in
    every parameter): one value per joint for each parameter, a delay deploy can simulate."""
    art = read_json(path, "sysid")
    data = art.data
    n = len(data["joint_names"])
    for k in PARAMS:
        if len(data[k]) != n:
            raise InputError(path, f"data.{k}", f"has {len(data[k])} values, expected {n} (one per data.joint_names)")
    if data["delay_steps"] > MAX_DELAY_STEPS:
        raise InputError(path, "data.delay_steps", f"is {data['delay_steps']}, expected 0..{MAX_DELAY_STEPS} control steps")
    d = dict(data, delay=data["delay_steps"])
    return HandDynamics.from_dict(d), art


def apply_to_scene(sysid: str | Path, scene: str | Path, out: str | Path, overrides: str | Path | None = None,
                   force: bool = False) -> Path:
    """A copy of ``scene`` with the identified actuator gains and joint dynamics (what
    ``regrind-train --scene`` takes) and, with ``overrides``, the env override YAML with the lag
    range (``regrind-train --env-config``)."""
    check_output(out, force, ".xml", inputs=[scene, sysid])
    if overrides is not None:
        check_output(overrides, force, (".yaml", ".yml"), inputs=[scene, sysid])
        _check_overrides_replaceable(Path(overrides))
    dyn, art = read_sysid(sysid)
    data = art.data
    # a scene without a header: the pair the fit was made for
    task, hand = scene_pair(scene) or (art.meta["task"], art.meta["hand"])
    m = load_model(scene)
    names = [m.actuator(a).name for a in hand_actuators(m)]
    if names != list(data["joint_names"]):
        raise InputError(sysid, "data.joint_names", f"are {data['joint_names']}; the scene's hand actuators are {names}")
    spec = mujoco.MjSpec.from_file(str(scene))
    for j, name in enumerate(names):
        act = spec.actuator(name)
        a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
        kp = float(m.actuator_gainprm[a, 0]) * float(dyn.kp_scale[j])
        kv = float(-m.actuator_biasprm[a, 2]) * float(dyn.kd_scale[j])
        gain = list(act.gainprm)
        gain[0] = kp
        act.gainprm = gain
        bias = list(act.biasprm)
        bias[1], bias[2] = -kp, -kv
        act.biasprm = bias
        jnt = spec.joint(m.joint(m.actuator_trnid[a, 0]).name)
        for attr, v in (("damping", dyn.damping[j]), ("armature", dyn.armature[j]), ("frictionloss", dyn.frictionloss[j])):
            _set_first(jnt, attr, float(v))
    spec.compile()
    # the written scene keeps a scene header (its pair, for the other stages' checks; provenance:
    # the scene and the fit it was made from)
    prov = provenance("sysid", {"task": task, "hand": hand, "apply": str(sysid)}, [scene, sysid])
    # paths as the scene's own header records them (repository-relative where they can be), so
    # regrind-inspect finds them from any working folder
    prov["inputs"] = [dict(rec, path=portable_path(p)) for rec, p in zip(prov["inputs"], (scene, sysid), strict=True)]
    header = header_comment(f"task={task} hand={hand} nq={m.nq} nu={m.nu}; the hand dynamics identified in "
                            f"{Path(sysid).name}, applied by regrind-sysid apply", prov)
    with written_together():  # the scene and its env overrides: both previous or both new
        with atomic_path(out, force=force) as tmp:
            tmp.write_text(header + spec.to_xml())
        if overrides is not None:
            import yaml

            with atomic_path(overrides, force=force) as tmp:
                tmp.write_text(f"{OVERRIDES_MARKER}\n# from {sysid}: identified delay {dyn.delay} control steps\n"
                               "# (only what was identified: regrind-train --env-config <recipe> --env-config this)\n"
                               + yaml.safe_dump(env_overrides(dyn.delay), sort_keys=True))
    return Path(out)


OVERRIDES_MARKER = "# regrind-sysid env overrides"


def _check_overrides_replaceable(path: Path) -> None:
    """--force replaces an env overrides file this command wrote, never another YAML (a recipe
    under stages/env/configs/ given by mistake would be lost)."""
    if not path.is_file() or path.stat().st_size == 0:
        return
    with open(path, encoding="utf-8", errors="replace") as f:
        first = f.readline().rstrip("\n")
    # files written before the marker start with their "# from <sysid>: identified delay" line
    if first == OVERRIDES_MARKER or (first.startswith("# from ") and ": identified delay " in first):
        return
    raise InputError(path, None, "exists and is not an env overrides file written by regrind-sysid apply; "
                     "--force replaces only one (move it away or choose another --overrides path)")


def _set_first(obj, attr: str, value: float) -> None:
    """Set a spec attribute that is a scalar, or the first coefficient where it is a vector."""
    cur = getattr(obj, attr)
    if np.ndim(cur):
        cur = np.array(cur, np.float64)
        cur[0] = value
        setattr(obj, attr, cur)
    else:
        setattr(obj, attr, value)


def plot_fit(data, m, res: Fit, names: list[str], path: str | Path) -> Path:
    """Per joint: desired (sent), measured, simulated with the nominal and with the fitted dynamics."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    log = data[0]
    q_nom, q_fit = simulate_both(data, m, res, 0)
    t = np.arange(len(log.targets)) * log.dt * log.decimation
    J = len(names)
    cols = 4
    rows = int(np.ceil(J / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 2.2 * rows), sharex=True, squeeze=False)
    for j in range(J):
        ax = axes[j // cols, j % cols]
        ax.plot(t, log.targets[:, 6 + j], color="0.6", lw=1.0, drawstyle="steps-post", label="desired")
        ax.plot(t, log.q[:, 6 + j], color="k", lw=1.2, label="measured")
        ax.plot(t, q_nom[:, 6 + j], color="C3", lw=0.9, ls="--", label="sim before")
        ax.plot(t, q_fit[:, 6 + j], color="C0", lw=0.9, label="sim after")
        ax.set_title(names[j], fontsize=9)
        ax.tick_params(labelsize=7)
    for j in range(J, rows * cols):
        axes[j // cols, j % cols].axis("off")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"sysid: delay {res.dynamics.delay} steps; rms {1000 * res.rms['q_before_rad']:.1f} -> "
                 f"{1000 * res.rms['q_after_rad']:.2f} mrad ({Path(log.path).name})", fontsize=10)
    fig.supxlabel("time [s]", fontsize=9)
    fig.supylabel("joint angle [rad]", fontsize=9)
    fig.tight_layout()
    with atomic_path(path, force=True) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
    return Path(path)
