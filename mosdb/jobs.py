"""Run independent jobs in this process, a local process pool, or on a Ray cluster.

The one dispatcher for collection sweeps and benchmark grids. It is deliberately thin: the
scheduling is the process pool's or Ray's; a job is a picklable argument to a module-level function.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from typing import Any

RAY_MISSING = ("the Ray backend needs the 'ray' extra: pip install 'mosdb[ray]' "
               "(or use --backend local)")
BACKENDS = ("local", "ray")


def _ray():
    try:
        import ray
    except ImportError as exc:
        raise RuntimeError(RAY_MISSING) from exc
    return ray


def die_with_parent() -> None:
    """Pool-worker initializer: on Linux, ask the kernel to SIGTERM this worker when its parent dies.

    Without it, a ``kill -9`` of ``mosdb collect --workers 2`` left both workers writing and then
    asleep as orphans. Elsewhere this is a no-op (the pool's own shutdown still applies).
    """
    import ctypes
    import signal
    import sys

    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
    except OSError:
        return
    pr_set_pdeathsig = 1
    libc.prctl(pr_set_pdeathsig, int(signal.SIGTERM), 0, 0, 0)


def run_jobs(function: Callable[[Any], Any], jobs: Sequence[Any], workers: int = 1, backend: str = "local",
             ray_address: str | None = None) -> list[Any]:
    """``[function(job) for job in jobs]``, run serially, in ``workers`` processes, or on Ray.

    Results come back in job order. With one worker (or one job) everything runs in this process,
    so progress bars and debuggers behave as usual.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "ray":
        ray = _ray()
        if not ray.is_initialized():
            ray.init(address=ray_address)
        remote = ray.remote(num_cpus=1)(function)
        return list(ray.get([remote.remote(job) for job in jobs]))
    if workers <= 1 or len(jobs) <= 1:
        return [function(job) for job in jobs]
    results: list[Any] = [None] * len(jobs)
    # spawn, not fork: a forked child would inherit torch's thread pool and the parent's MuJoCo state.
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                             initializer=die_with_parent) as pool:
        futures = {pool.submit(function, job): k for k, job in enumerate(jobs)}
        for future in as_completed(futures):
            results[futures[future]] = future.result()
    return results
