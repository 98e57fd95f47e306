"""The env's success check: the JAX toolkit a task's hooks are given, and the generic dispatch.

Each task module (`stages/tasks/<task>.py`) owns its criterion: ``env_success_init(kit, z0)`` gives
the state at an episode's start and ``env_success_update(kit, state, pos, quat, theta, scale,
params)`` the state after one step with the success so far (`stages.common.task_spec.Task`). The
env passes this module as ``kit``, so a task module reaches JAX through ``kit.jax``, ``kit.jnp``
and ``kit.jmath`` and imports none itself (the registry stays light); its numpy
``trajectory_success`` (deploy's verdict) applies the same rule.

    from stages.env import success
    s = success.init(task, z0)                                # an episode's start
    s, ok = success.update(task, s, pos, quat, theta, scale, params)
    ok = success.trajectory_success(task, pos, quat, theta, scale)   # a whole (T, ...) trajectory
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp

from stages.common import jmath, pairs
from stages.common.task_success import success_params

__all__ = ("jax", "jnp", "jmath", "init", "update", "trajectory_success")

KIT = sys.modules[__name__]  # what the hooks get as ``kit`` (the env's tracking passes the module itself)


def init(task: str, z0):
    """The task's state at an episode's start (z0: the reference's first object height)."""
    return pairs.task(task, "task").env_success_init(KIT, z0)


def update(task: str, state, pos, quat, theta, scale: float, success_params: Mapping[str, Any]):
    """(state, success so far) after one step with the object at pos, quat (wxyz), hinge theta."""
    return pairs.task(task, "task").env_success_update(KIT, state, pos, quat, theta, scale, success_params)


def trajectory_success(task: str, pos, quat, theta, scale: float, overrides: Mapping[str, Any] | None = None,
                       z0=None):
    """The streaming check stepped over a whole trajectory (pos (T, 3), quat wxyz (T, 4), theta
    (T,)), as the env steps it: a JAX bool, the success after the last step. z0 defaults to the
    first frame's height."""
    pos, quat, theta = jnp.asarray(pos), jnp.asarray(quat), jnp.asarray(theta)
    p = success_params(task, overrides)
    s0 = init(task, pos[0, 2] if z0 is None else z0)

    def step(carry, x):
        return update(task, carry[0], *x, scale, p), None

    (_, ok), _ = jax.lax.scan(step, (s0, jnp.zeros((), bool)), (pos, quat, theta))
    return ok
