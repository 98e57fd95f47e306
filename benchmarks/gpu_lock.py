"""One benchmark at a time on the accelerator, while others compile.

Compiling MJX programs takes minutes of host CPU and no GPU; running them takes seconds of GPU.
Several benchmark processes can therefore share one card: each compiles ahead of time
(``jax.jit(f).lower(...).compile()``) outside this lock and holds it only while it executes
timed work, so no timing overlaps another process's GPU work.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import time

LOCK_PATH = os.environ.get("REGRIND_GPU_LOCK", "/tmp/regrind_gpu.lock")


@contextlib.contextmanager
def exclusive_accelerator(path: str = LOCK_PATH):
    """Hold an exclusive ``flock`` on ``path`` for the duration; yields the seconds waited."""
    t0 = time.perf_counter()
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield time.perf_counter() - t0
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def strong(tree):
    """Leaves as strongly typed arrays, so that a program compiled ahead of time for them also
    takes its own outputs (scan carries come back strongly typed)."""
    import jax
    import jax.numpy as jnp

    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=jnp.asarray(x).dtype), tree)
