"""The two views in parallel threads.

Most of the automatic run does the same work on view A and on view B, and the views
do not depend on each other until they are matched. OpenCV's functions and numpy's
large array operations release the GIL, so two threads run the two views on two
cores, and the results come back the same as when run one after the other
(``cv2.grabCut`` is reseeded in its own thread, since OpenCV's RNG is per thread).

While a run parallelises its views itself, OpenBLAS's own thread pool only competes
with it: its idle threads spin after each call, and on two cores that took 5-12 % of
the automatic run's wall time (BENCHMARKS.md §7e). :func:`own_threads` holds it at one
thread for the run; the one large product (descriptor distances) is split over
:func:`per_chunks` instead.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor, wait
from contextlib import contextmanager
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

__all__ = ["per_view", "per_chunks", "in_thread", "beside", "own_threads", "THREADS"]

# Threads for the work this package splits itself: the two views, or the rows of a product.
THREADS = max(1, min(2, os.cpu_count() or 1))


def per_view(fn: Callable[..., Any], *views: tuple) -> tuple:
    """``(fn(*views[0]), fn(*views[1]), ...)``: the first call in the calling thread, the others
    in :func:`_workers`' threads; an exception in any call is raised here, after all of them
    have ended.

    A call made from one of those threads runs its views one after the other: the views of
    a view would only share the same cores, and a worker that waited for the pool could
    wait for itself.
    """
    if len(views) < 2 or _in_pool(_WORKER_PREFIX):
        return tuple(fn(*v) for v in views)
    futures = [_workers().submit(fn, *v) for v in views[1:]]
    try:
        first = fn(*views[0])
    finally:
        wait(futures)
    return (first, *(f.result() for f in futures))


# The threads are started once, not per call: a thread started while another holds the
# GIL waits for it to let go (up to the 5 ms switch interval), and a run makes some 30
# calls (BENCHMARKS.md §7e). The threads beside a run (in_thread) are a pool of their own,
# so that their per_view calls still get view threads. No pool thread ever waits for a
# thread of its own pool: a view thread runs its per_view and in_thread calls itself, a
# thread beside runs its in_thread calls itself, and so every pool's work can finish
# however many callers there are.
_WORKER_PREFIX = "shadowpair-view"
_BESIDE_PREFIX = "shadowpair-beside"


def _in_pool(*prefixes: str) -> bool:
    """Is the calling thread one of the pools' with these name prefixes?"""
    return threading.current_thread().name.startswith(prefixes)


_executors: dict[bool, ThreadPoolExecutor] = {}
_executors_lock = threading.Lock()


def _forget_workers() -> None:
    """In a forked child: the parent's threads do not exist there, so start new ones when needed
    (a program that forks after a run; ``pipeline.batch`` starts its workers from a fork
    server instead)."""
    global _executors_lock
    _executors.clear()
    _executors_lock = threading.Lock()


os.register_at_fork(after_in_child=_forget_workers)


def _workers(beside: bool = False) -> ThreadPoolExecutor:
    """The process's view threads (or, ``beside``, its threads beside a run's main thread), four
    of each: enough for the callers that may run at once in one run."""
    with _executors_lock:
        if beside not in _executors:
            prefix = _BESIDE_PREFIX if beside else _WORKER_PREFIX
            _executors[beside] = ThreadPoolExecutor(max_workers=4, thread_name_prefix=prefix)
        return _executors[beside]


def per_chunks(fn: Callable[[list], list], items: list) -> list:
    """``fn(items)`` with ``items`` split into :data:`THREADS` contiguous groups, each in its own
    thread; the groups' result lists joined in order. One group when there are fewer items."""
    k = min(THREADS, len(items))
    if k < 2:
        return list(fn(items))
    bounds = np.linspace(0, len(items), k + 1).round().astype(int)
    groups = per_view(fn, *((items[a:b],) for a, b in zip(bounds[:-1], bounds[1:])))
    return [r for group in groups for r in group]


_pools_users = 0
_pools_limit = None


@contextmanager
def own_threads() -> Iterator[None]:
    """The BLAS pools (numpy's and scipy's OpenBLAS) at one thread inside the block, restored after.

    The limit is process-wide, and OpenBLAS takes a raise of its thread count back only
    from the thread that lowered it, so only the main thread sets and restores it
    (nested blocks count: the outermost one does both). A run in another thread leaves
    the pools as they are; so do the run's own helper threads, which the main thread's
    run waits for. OpenMP (torch's CPU pool) is left alone: its limit is per thread, and
    the kornia backend's detection needs both cores (0.69 against 0.50 s per image when
    held to one).
    """
    global _pools_users, _pools_limit
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if _pools_users == 0:
        _pools_limit = threadpool_limits(limits=1, user_api="blas")
    _pools_users += 1
    try:
        yield
    finally:
        _pools_users -= 1
        if _pools_users == 0:
            _pools_limit.restore_original_limits()
            _pools_limit = None


def in_thread(fn: Callable[..., Any], *args: Any) -> Future:
    """``fn(*args)`` started in a thread beside the caller's (one of the process's, started once);
    ``.result()`` joins it and raises what it raised. The caller waits for it before it leaves
    its :func:`own_threads` block. ``fn`` may use :func:`per_view`.

    Called from one of the pools' own threads, ``fn`` runs there and then, and the future
    comes back done: a pool thread that waited for the pool beside could wait for itself.
    """
    if _in_pool(_WORKER_PREFIX, _BESIDE_PREFIX):
        return _done(fn, *args)
    return _workers(beside=True).submit(fn, *args)


@contextmanager
def beside(fn: Callable[..., Any], *args: Any) -> Iterator[Future]:
    """:func:`in_thread` for the ``with`` block: ``fn(*args)`` runs while the block does, and is
    joined when the block ends, however it ends; the block reads ``.result()`` where it needs it."""
    future = in_thread(fn, *args)
    try:
        yield future
    except BaseException as exc:
        error = future.exception()  # waits for the thread
        if error is not None:  # the block's exception is raised; the thread's is noted on it
            exc.add_note(f"meanwhile, beside it: {type(error).__name__}: {error}")
        raise
    finally:
        wait([future])


def _done(fn: Callable[..., Any], *args: Any) -> Future:
    """A finished future of ``fn(*args)``: its result, or the exception it raised."""
    future: Future = Future()
    try:
        future.set_result(fn(*args))
    except Exception as exc:  # noqa: BLE001 - handed to the caller through the future, as a thread would
        future.set_exception(exc)
    return future
