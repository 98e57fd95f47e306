"""Scripted task motions of the synthetic hand with the project's objects (1x, object frames of
`stages.common.models.objects`), sampled at 30 Hz.

Each script defines the object's motion analytically (`ObjectScript.state(t)`, any time, so the
120 Hz mocap samples the same motion) and the hand follows it: the grasp is solved once by IK on
the object lying on the table (fingers placed on the object surface: skin gap ~1 mm, nothing
deeper than `ik.PEN_MARGIN` short of the surface), the hand approaches it from above, and after
pickup the object moves rigidly with the grasp (the wrist pose in the object frame is fixed).

The scripts themselves are the task modules' (`stages/tasks/<task>.py`, ``synth_motion``); this
module holds the machinery they use (``TOOLKIT``) and dispatches to them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ..common.geometry import mat_to_quat
from ..common.models.objects import ObjectModel, load_object
from . import hand as H
from . import ik
from .contact import ObjectField

RATE_HZ = 30.0


def minjerk(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk profile on [0, 1] (clamped): 0 -> 1 with zero velocity and acceleration at both ends."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s * s)


def phase(t, t0: float, t1: float) -> np.ndarray:
    return minjerk((np.asarray(t, dtype=np.float64) - t0) / (t1 - t0))


def _slerp_mats(R0: np.ndarray, R1: np.ndarray, s: np.ndarray) -> np.ndarray:
    rot = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([R0, R1])))
    return rot(np.clip(np.atleast_1d(s), 0, 1)).as_matrix()


def _continuous(q: np.ndarray) -> np.ndarray:
    """(T, 4) quaternions with the sign of each chosen nearest the previous one (w >= 0 first)."""
    q = np.array(q, dtype=np.float64)
    if q[0, 0] < 0:
        q[0] = -q[0]
    for i in range(1, len(q)):
        if q[i] @ q[i - 1] < 0:
            q[i] = -q[i]
    return q


def _rz(a: float) -> np.ndarray:
    return Rotation.from_euler("z", a).as_matrix()


def _rx(a: float) -> np.ndarray:
    return Rotation.from_euler("x", a).as_matrix()


# --------------------------------------------------------------------------------------------
# object scripts


@dataclass
class ObjectScript:
    """Object motion: rest pose until ``t_pick``, then about the grasp centre ``c_local`` (body
    frame) its world position ``c(t)`` and orientation ``R(t)`` (an extra spin about world z
    through c), and the joint angle ``theta(t)``."""

    p_rest: np.ndarray
    R_rest: np.ndarray
    c_local: np.ndarray
    lift: np.ndarray                    # world displacement of the grasp centre
    t_pick: float
    t_lift: tuple[float, float]
    R_final: np.ndarray
    t_turn: tuple[float, float]
    spin_turns: float = 0.0
    t_spin: tuple[float, float] = (0.0, 1.0)
    theta_max: float = 0.0
    theta_cycles: int = 0
    t_theta: tuple[float, float] = (0.0, 1.0)
    duration: float = 1.0

    def state(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Times (N,) -> body-origin position (N, 3), rotation (N, 3, 3), joint angle (N,) [rad]."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        c_rest = self.p_rest + self.R_rest @ self.c_local
        c = c_rest + phase(t, *self.t_lift)[:, None] * self.lift
        R = _slerp_mats(self.R_rest, self.R_final, phase(t, *self.t_turn))
        if self.spin_turns:
            ang = 2 * np.pi * self.spin_turns * phase(t, *self.t_spin)
            R = Rotation.from_euler("z", ang[:, None]).as_matrix() @ R
        p = c - np.einsum("nij,j->ni", R, self.c_local)
        theta = np.zeros(len(t))
        if self.theta_cycles:
            u = np.clip((t - self.t_theta[0]) / (self.t_theta[1] - self.t_theta[0]), 0, 1)
            theta = self.theta_max * 0.5 * (1 - np.cos(2 * np.pi * self.theta_cycles * u))
        return p, R, theta


# --------------------------------------------------------------------------------------------
# the motion


@dataclass
class Motion:
    """A scripted demonstration at ``rate_hz``: hand and object ground truth."""

    task: str
    t: np.ndarray                   # (T,) s
    keypoints: np.ndarray           # (T, 21, 3) m
    wrist_R: np.ndarray             # (T, 3, 3)
    wrist_p: np.ndarray             # (T, 3)
    q: np.ndarray                   # (T, 20) rad
    object_pos: np.ndarray          # (T, 3)
    object_quat: np.ndarray         # (T, 4) wxyz
    object_joint: np.ndarray | None  # (T,) rad
    contact: np.ndarray             # (T, 21) bool: keypoints meant to touch the object
    script: ObjectScript
    obj: ObjectModel
    phases: dict[str, tuple[float, float]] = field(default_factory=dict)
    rate_hz: float = RATE_HZ

    def object_state(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Object (pos (N, 3), quat wxyz (N, 4), joint (N,) or None) at any times [s]."""
        p, R, th = self.script.state(t)
        return p, mat_to_quat(R), (th if self.object_joint is not None else None)


def _frames(duration: float, rate_hz: float) -> np.ndarray:
    return np.arange(int(round(duration * rate_hz)) + 1) / rate_hz


def _approach(t: np.ndarray, t0: float, t1: float, R_g, p_g, q_from, q_to, lift: np.ndarray, close_from: float):
    """Wrist from ``p_g + lift`` down to the grasp pose over [t0, t1]; fingers from ``q_from`` to
    ``q_to`` over the last part (from fraction ``close_from``)."""
    s = phase(t, t0, t1)
    p = p_g[None] + (1 - s)[:, None] * lift[None]
    u = np.clip((np.clip((t - t0) / (t1 - t0), 0, 1) - close_from) / (1 - close_from), 0, 1)
    c = minjerk(u)
    q = q_from[None] + c[:, None] * (q_to - q_from)[None]
    return np.repeat(R_g[None], len(t), 0), p, q


def _progress(iterable, desc: str, verbose: bool):
    from ..common.cli import progress

    return progress(iterable, total=len(iterable), desc=desc, disable=None if verbose else True)


def _held(R_o: np.ndarray, p_o: np.ndarray, R_bw: np.ndarray, p_bw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Wrist (R (N, 3, 3), p (N, 3)) rigid in the object's frame: the grasp (R_bw, p_bw) carried by
    the object poses (R_o, p_o); the grasp is one pose or one per frame ((N, 3, 3), (N, 3))."""
    return R_o @ R_bw, p_o + np.einsum("nij,nj->ni", R_o, np.broadcast_to(p_bw, p_o.shape))


def _motion(task: str, t, wR, wp, q, p_o, R_o, theta, script: ObjectScript, obj: ObjectModel, held: np.ndarray,
            contact_keypoints, use_phase: tuple[str, tuple[float, float]], rate_hz: float) -> Motion:
    """The Motion of a script: keypoints from the hand pose, ``contact_keypoints`` touching while
    ``held``, phases approach / lift_turn / the task's use phase (name, span)."""
    contact = np.zeros((len(t), 21), dtype=bool)
    contact[np.ix_(held, list(contact_keypoints))] = True
    phases = {"approach": (0.0, script.t_pick), "lift_turn": script.t_lift[:1] + script.t_turn[1:],
              use_phase[0]: use_phase[1]}
    return Motion(task, t, H.forward(wR, wp, q), wR, wp, q, p_o, _continuous(mat_to_quat(R_o)), theta, contact,
                  script, obj, phases=phases, rate_hz=rate_hz)


# the task modules' scripts (stages/tasks/<task>.py, `Task.synth_motion`) get this toolkit
TOOLKIT = SimpleNamespace(ObjectScript=ObjectScript, Motion=Motion, ObjectField=ObjectField, ik=ik, hand=H,
                          load_object=load_object, frames=_frames, approach=_approach, progress=_progress,
                          held=_held, motion=_motion, rz=_rz, rx=_rx, minjerk=minjerk, slerp=_slerp_mats)


# synth_motion's own arguments: anything else in its signature is a task option (``--task-option``)
_SCRIPT_ARGS = ("kit", "duration", "rate_hz", "verbose")


def task_options(task: str) -> dict[str, Any]:
    """The options of ``task``'s script (keyword arguments of its ``synth_motion`` beyond its own)
    and their defaults."""
    import inspect

    from ..common import pairs

    sig = inspect.signature(pairs.task(task, "task").synth_motion)
    return {k: p.default for k, p in sig.parameters.items() if k not in _SCRIPT_ARGS}


def make_motion(task: str, duration: float | None = None, rate_hz: float = RATE_HZ, verbose: bool = False,
                options: Mapping[str, float] | None = None) -> Motion:
    """The scripted demonstration of ``task`` (its module's ``synth_motion``), with ``options``
    (`task_options`; an unknown one is an `InputError` naming it)."""
    from ..common import pairs
    from ..common.errors import InputError

    options = dict(options or {})
    known = task_options(task)
    for k in options:
        if k not in known:
            raise InputError(None, "--task-option", f"{k!r}: the {task} script has no such option; its options: "
                             + (", ".join(f"{n} (default {v})" for n, v in known.items()) or "none"))
    return pairs.task(task, "task").synth_motion(TOOLKIT, duration=duration, rate_hz=rate_hz, verbose=verbose,
                                                 **options)
