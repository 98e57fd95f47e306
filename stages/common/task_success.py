"""The tasks' success criteria over a whole trajectory, in numpy (the evaluation's criteria).

Each task module's ``trajectory_success`` hook (`stages.common.task_spec.Task`) applies the same rule
as its training env's streaming check (``env_success_update``; a test checks both on the same
trajectories), for judging logged runs without JAX; ``judge`` dispatches on the task's name.
``success_params`` is what both paths judge with (stages/env/success.py steps the JAX hooks).
"""

from __future__ import annotations

from typing import Any, Mapping

from stages.common import pairs


def success_params(task: str, overrides: Mapping[str, Any] | None = None) -> dict:
    """The criterion's parameters: the task module's defaults with ``overrides`` (an env config's
    ``success`` section) over them."""
    return dict(pairs.task(task, "task").success, **(overrides or {}))


def judge(task: str, pos, quat, theta, object_scale: float, success_cfg: Mapping[str, Any] | None = None,
          z0: float | None = None) -> bool:
    """Success of one trajectory of object poses under the env config's ``success`` section (over the
    task module's defaults)."""
    spec = pairs.task(task, "task")
    if spec.trajectory_success is None:
        raise ValueError(f"task {task!r} defines no trajectory_success: its success cannot be judged in numpy")
    return bool(spec.trajectory_success(pos, quat, theta, object_scale, success_params(task, success_cfg), z0))
