"""Keep brax 0.14's PPO running on JAX >= 0.10, which removed ``jax.device_put_replicated``
(brax calls it to copy the training state onto each local device: google/brax issue 671).

``install()`` defines it again, with JAX's documented replacement (a stack along a new leading
axis, sharded over the devices), only where JAX no longer has it, and sets `CPU_XLA_FLAGS`.

``prepare_jax()`` (first thing in the CLIs that run MJX) sets `CPU_XLA_FLAGS` and imports MJX
without its "Failed to import warp" lines.
"""

from __future__ import annotations

import os

# XLA's CPU runtime runs independent ops concurrently on its intra-op thread pool (one thread per
# CPU). jaxlib's LAPACK kernels (the Cholesky of MJX's Newton solver) split a large batch into
# tasks on that same pool and block their thread until the tasks are done: as many concurrent
# batched factorisations as CPUs (2 on a 2-core machine, with the 128 evaluation envs) leave no
# thread to run the tasks, and the process waits forever at 0 % CPU in block_until_ready. The
# sequential scheduler does not put such ops side by side. No effect on GPU programs.
CPU_XLA_FLAGS = "--xla_cpu_enable_concurrency_optimized_scheduler=false"


def _device_put_replicated(x, devices):
    import jax
    import jax.numpy as jnp
    import numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    devices = list(devices)
    sharding = NamedSharding(Mesh(np.array(devices), ("replica",)), PartitionSpec("replica"))
    return jax.tree_util.tree_map(lambda y: jax.device_put(jnp.stack([jnp.asarray(y)] * len(devices)), sharding), x)


def avoid_cpu_deadlock() -> None:
    """Add `CPU_XLA_FLAGS` to XLA_FLAGS (read when JAX creates its CPU backend: call before the first
    computation) unless the user set that flag; and `atomic_compilation_cache`."""
    flags = os.environ.get("XLA_FLAGS", "")
    if CPU_XLA_FLAGS.split("=")[0] not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {CPU_XLA_FLAGS}".strip()
    atomic_compilation_cache()


def atomic_compilation_cache() -> None:
    """Make JAX's persistent compilation cache write each entry whole: to a temporary file beside
    it, then renamed into place. JAX writes the entry's file in place, so a process killed while
    writing one (the interrupt tests kill training mid-compile), or a second process reading it
    meanwhile (the tests' two workers share one cache), could leave or read a truncated
    executable. (Not the cause of the segmentation faults in XLA's executable serialisation and
    deserialisation seen in the third training run of one test process: tests/train_helpers.py.) Only where
    eviction is off (JAX's default, which then takes no lock) and the cache is a local folder;
    elsewhere JAX's own ``put`` runs."""
    try:
        from jax._src import lru_cache
    except ImportError:  # (another JAX layout: its own behaviour)
        return
    cls = getattr(lru_cache, "LRUCache", None)
    suffix = getattr(lru_cache, "_CACHE_SUFFIX", None)
    if cls is None or suffix is None or getattr(cls.put, "_regrind_atomic", False):
        return
    jax_put = cls.put

    def put(self, key: str, value: bytes) -> None:
        if getattr(self, "eviction_enabled", True) or "://" in str(self.path):
            return jax_put(self, key, value)
        if not key:
            raise ValueError("key cannot be empty")
        path = os.path.join(str(self.path), f"{key}{suffix}")
        if os.path.exists(path):
            return
        tmp = os.path.join(str(self.path), f".{key}{suffix}.{os.getpid()}.tmp")
        with open(tmp, "wb") as f:
            f.write(value)
        os.replace(tmp, path)

    put._regrind_atomic = True
    cls.put = put


def prepare_jax() -> None:
    """`avoid_cpu_deadlock` and `import_mjx_quietly`: call first in a CLI that runs MJX."""
    avoid_cpu_deadlock()
    import_mjx_quietly()


def install() -> None:
    avoid_cpu_deadlock()
    import jax

    try:
        jax.device_put_replicated  # noqa: B018 - the lookup raises where JAX removed it
    except AttributeError:
        jax.device_put_replicated = _device_put_replicated


def import_mjx_quietly() -> None:
    """Import ``mujoco.mjx`` with its stdout silenced: without the optional ``warp`` package it
    prints "Failed to import warp / mujoco_warp" on every import (MJX runs on JAX without it).
    Call before anything imports mjx (the tracking env, brax)."""
    import contextlib
    import io
    import sys

    if "mujoco.mjx" in sys.modules:
        return
    with contextlib.redirect_stdout(io.StringIO()):
        import mujoco.mjx  # noqa: F401
