"""Run independent jobs in this process, a local process pool, or on a Ray cluster.

The one dispatcher for collection sweeps and benchmark grids. It is deliberately thin: the
scheduling is the process pool's or Ray's; a job is a picklable argument to a module-level function.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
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


@dataclass(frozen=True)
class JobResources:
    """What one job asks of a Ray cluster, and how often Ray reruns a job whose worker died."""

    num_cpus: float = 1.0
    num_gpus: float = 0.0
    """Fractional values share a GPU: 0.25 lets four jobs run on one."""
    max_retries: int = 1
    """Reruns of a job whose worker process crashed or was killed (Ray's ``max_retries``)."""

    def __post_init__(self) -> None:
        if not self.num_cpus > 0:
            raise ValueError(f"num_cpus must be > 0, got {self.num_cpus}")
        if not self.num_gpus >= 0:
            raise ValueError(f"num_gpus must be >= 0, got {self.num_gpus}")
        if self.max_retries < 0:
            raise ValueError(f"max_retries must be >= 0, got {self.max_retries}")


def run_jobs(function: Callable[[Any], Any], jobs: Sequence[Any], workers: int = 1, backend: str = "local",
             ray_address: str | None = None, resources: JobResources | None = None,
             on_error: Callable[[Any, BaseException], Any] | None = None) -> list[Any]:
    """``[function(job) for job in jobs]``, run serially, in ``workers`` processes, or on Ray.

    Results come back in job order. With one worker (or one job) everything runs in this process,
    so progress bars and debuggers behave as usual. ``resources`` are Ray's per-job requests.
    ``on_error(job, error)``, if given, stands in for the result of a job that raised or whose worker
    died (after Ray's retries), so that one job cannot stop the others; without it the error propagates.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    resources = resources or JobResources()

    def outcome(job, get):
        if on_error is None:
            return get()
        try:
            return get()
        except Exception as error:  # noqa: BLE001 - handed to on_error, which records it
            return on_error(job, error)

    if backend == "ray":
        ray = _ray()
        if not ray.is_initialized():
            ray.init(address=ray_address)
        remote = ray.remote(num_cpus=resources.num_cpus, num_gpus=resources.num_gpus,
                            max_retries=resources.max_retries)(function)
        refs = [remote.remote(job) for job in jobs]
        return [outcome(job, lambda ref=ref: ray.get(ref)) for job, ref in zip(jobs, refs, strict=True)]
    if workers <= 1 or len(jobs) <= 1:
        return [outcome(job, lambda job=job: function(job)) for job in jobs]
    results: list[Any] = [None] * len(jobs)
    # spawn, not fork: a forked child would inherit torch's thread pool and the parent's MuJoCo state.
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                             initializer=die_with_parent) as pool:
        futures = {pool.submit(function, job): k for k, job in enumerate(jobs)}
        for future in as_completed(futures):
            k = futures[future]
            results[k] = outcome(jobs[k], future.result)
    return results
