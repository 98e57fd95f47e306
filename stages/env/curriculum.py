"""Curricula on the env step counter (control steps per env; every env of a vectorised batch sees
the same count). Thresholds are multiplied by ``time_scale`` (< 1 ramps faster)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from stages.common.rates import PHYSICS_DT

GRAVITY_STEPS = (0, 20_000, 30_000, 40_000, 50_000, 60_000, 70_000, 80_000, 90_000, 100_000, 110_000, 120_000,
                 130_000)
GRAVITY_MIN = (0.0, 0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 9.81)
GRAVITY_MAX = (0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 9.81, 9.81, 9.81)


def gravity_range(counter, steps=GRAVITY_STEPS, g_min=GRAVITY_MIN, g_max=GRAVITY_MAX, time_scale=1.0):
    """(min, max) of the downward gravity magnitude [m/s^2] at this counter."""
    thr = jnp.asarray(steps, jnp.float32) * time_scale
    i = jnp.clip(jnp.sum(jnp.asarray(counter, jnp.float32) >= thr) - 1, 0, len(steps) - 1)
    return jnp.asarray(g_min, jnp.float32)[i], jnp.asarray(g_max, jnp.float32)[i]


def sample_gravity(rng, counter, **kw):
    """Gravity vector (0, 0, -g), g uniform in the counter's range."""
    lo, hi = gravity_range(counter, **kw)
    g = jax.random.uniform(rng, (), minval=lo, maxval=hi)
    return jnp.array([0.0, 0.0, -1.0]) * g


def push_scale(counter, start=130_000, full=170_000, time_scale=1.0):
    """0 before ``start``, ramping linearly to 1 at ``full``."""
    c = jnp.asarray(counter, jnp.float32)
    s, f = start * time_scale, full * time_scale
    return jnp.clip((c - s) / jnp.maximum(f - s, 1.0), 0.0, 1.0) * (c >= s)


def sample_push(rng, scale, v_max=0.5, w_max=1.0):
    """A velocity kick (linear (3,), angular (3,)), uniform per axis, scaled by the ramp."""
    k1, k2 = jax.random.split(rng)
    v = jax.random.uniform(k1, (3,), minval=-v_max, maxval=v_max)
    w = jax.random.uniform(k2, (3,), minval=-w_max, maxval=w_max)
    return v * scale, w * scale


def sample_push_interval(rng, interval=(1.0, 5.0), ctrl_dt=4 * PHYSICS_DT):
    """Control steps until the next push, uniform in ``interval`` seconds."""
    secs = jax.random.uniform(rng, (), minval=interval[0], maxval=interval[1])
    return jnp.maximum(jnp.round(secs / ctrl_dt), 1).astype(jnp.int32)
