"""Single-core measurement for the CPU benchmarks. Import it before numpy: importing sets the BLAS
and OpenMP thread counts to 1; `pin_one_core()` then pins the process to one core."""

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS"):
    os.environ[_v] = "1"


def pin_one_core() -> int | None:
    """Pin this process to its first allowed core; returns the core (None where unsupported)."""
    try:
        core = sorted(os.sched_getaffinity(0))[0]
        os.sched_setaffinity(0, {core})
        return core
    except (AttributeError, OSError):
        return None
