"""The command's own thread settings: one BLAS thread unless the user set one.

The engine's dense work is many small problems (subset eigensolves of a few
hundred to a few thousand DOF, pinned solves, Jacobians of a few hundred
rows) while XLA runs its own thread pool on the same cores: OpenBLAS's
threads then cost more in start-up and spinning than they gain, and on a
2-core box the demo's `update` took 73 s with the default threads against
31 s with one (`benchmarks/update.py` times both, `benchmarks/README.md`).
A user who sets `OPENBLAS_NUM_THREADS` (or `OMP_NUM_THREADS`,
`MKL_NUM_THREADS`, `BLIS_NUM_THREADS`) keeps that setting. The limit goes
through threadpoolctl, which reaches every BLAS loaded (numpy's and scipy's
OpenBLAS), after numpy has loaded; the library itself never changes it.
"""

from __future__ import annotations

import os

#: Environment variables by which a user sets BLAS threads; any one of them set leaves the threads alone.
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")
#: BLAS threads of the command when the user set none (the measured best on small and large models alike).
BLAS_THREADS = 1


def choose_threads(environ=os.environ) -> str:
    """Limit BLAS to `BLAS_THREADS` threads unless `environ` sets a thread count; says which applied."""
    user = [v for v in THREAD_VARIABLES if environ.get(v, "").strip()]
    if user:
        return f"BLAS threads as set by {user[0]}={environ[user[0]]}"
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=BLAS_THREADS, user_api="blas")
    return f"BLAS threads limited to {BLAS_THREADS}"
