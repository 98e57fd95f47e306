"""What a task plug-in provides (`stages/tasks/<task>.py` defines ``TASK = Task(...)``).

Stages dispatch through these fields instead of branching on the task's name; the registry
(`stages.common.pairs`) finds the modules. A hook that needs a stage's machinery receives it as an
argument (the synthetic motion gets synth's toolkit), so a task module imports only
`stages.common` and the stages never import one another through it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Task:
    name: str                     # = the module name = the object asset folder assets/objects/<name>/
    description: str
    # () -> (object.yaml document, {stl file name: trimesh.Trimesh}) at 1x: the asset generator
    # (`python -m stages.common.models.object_meshes --rebuild` writes what it returns)
    build_object: Callable[[], tuple[dict, dict]]
    # (t (T,), pos (T, 3), quat wxyz (T, 4), joint (T,) or None, pickup) -> first frame of the use
    # phase (>= pickup; pickup when its condition never holds); the retargeter's phase detection
    use_index: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None, int], int]
    # (toolkit, duration s or None, rate Hz, verbose) -> stages.synth Motion: the scripted human demo
    synth_motion: Callable[..., Any]
    # success criterion parameters (names as in the env's cfg.success, prefixed by the task name)
    success: Mapping[str, float] = field(default_factory=dict)
    # default domain-randomisation ranges at object scale 1 (multiply lengths by the pair's scale):
    # object_com +- [m] per body axis; object_geom_scale None or {xy: [lo, hi], z: [lo, hi]}
    randomization: Mapping[str, Any] = field(default_factory=dict)
    # the tracking env's streaming success check (the task's criterion lives here, in JAX), given
    # the env's toolkit ``kit`` (stages.env.success: kit.jax, kit.jnp, kit.jmath) as synth_motion is
    # given synth's, so the module imports no JAX: env_success_init(kit, z0) -> state at an
    # episode's start (z0: the reference's first object height); env_success_update(kit, state, pos,
    # quat wxyz, theta, object scale, params = cfg.success) -> (state, success so far)
    env_success_init: Callable[..., Any] | None = None
    env_success_update: Callable[..., Any] | None = None
    # the same criterion over a whole logged trajectory, in numpy (deploy's verdict, no JAX):
    # trajectory_success(pos (T, 3), quat wxyz (T, 4), theta (T,), object scale, params = the task's
    # success with cfg.success over it, z0 or None = the first frame's height) -> bool
    trajectory_success: Callable[..., bool] | None = None
