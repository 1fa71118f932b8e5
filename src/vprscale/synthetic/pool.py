"""The process pool the synthetic generators render with (webcam cameras, route traverses)."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor


def render_pool(workers: int, n_jobs: int):
    """A process pool of ``min(workers, n_jobs)`` forked processes, or a serial stand-in for one
    worker or one job; either has ``map(fn, jobs, chunksize=1)``, results in the jobs' order.
    Each job's arguments are pickled to its process, as for any ``ProcessPoolExecutor``."""
    if workers <= 1 or n_jobs <= 1:
        return _SerialPool()
    import multiprocessing

    return ProcessPoolExecutor(min(workers, n_jobs), mp_context=multiprocessing.get_context("fork"))


class _SerialPool:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def map(self, fn, jobs, chunksize=1):
        return map(fn, jobs)
