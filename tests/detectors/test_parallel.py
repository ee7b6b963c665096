"""The run's own threads: chunked work in order, and the BLAS pools held at one thread and restored."""

import threading

import numpy as np
from threadpoolctl import threadpool_info

from detectors.parallel import in_thread, own_threads, per_chunks


def _blas_threads() -> list[int]:
    return [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]


def test_per_chunks_keeps_the_order_and_every_item():
    items = list(range(11))
    assert per_chunks(lambda group: [x * x for x in group], items) == [x * x for x in items]
    assert per_chunks(lambda group: [x + 1 for x in group], [3]) == [4]
    assert per_chunks(lambda group: list(group), []) == []


def test_own_threads_holds_blas_at_one_thread_and_restores_it():
    np.ones((4, 4)) @ np.ones((4, 4))  # numpy's BLAS is loaded
    before = _blas_threads()
    with own_threads():
        assert set(_blas_threads()) == {1}
        assert in_thread(_blas_threads).result() == [1] * len(before)  # the limit is process-wide
    assert _blas_threads() == before


def test_in_thread_raises_what_its_function_raised():
    def fail():
        raise ValueError("no")

    future = in_thread(fail)
    try:
        future.result()
    except ValueError as exc:
        assert str(exc) == "no"
    else:
        raise AssertionError("the exception was lost")


def test_a_run_in_another_thread_leaves_the_pools_alone():
    """Only the main thread limits the pools (OpenBLAS takes a raise back only from the thread
    that lowered it): a run in a worker thread, overlapping the main thread's, changes nothing,
    and the main thread's limit is undone when it leaves."""
    np.ones((4, 4)) @ np.ones((4, 4))
    before = _blas_threads()
    inside, leave = threading.Event(), threading.Event()
    seen = []

    def worker():
        with own_threads():
            inside.set()
            leave.wait(5)
            seen.append(_blas_threads())

    t = threading.Thread(target=worker)
    t.start()
    inside.wait(5)
    assert _blas_threads() == before  # the worker's block set nothing
    with own_threads():
        assert set(_blas_threads()) == {1}
        with own_threads():  # nested: the outer block restores
            pass
        assert set(_blas_threads()) == {1}
    assert _blas_threads() == before
    leave.set()
    t.join(5)
    assert seen == [before] and _blas_threads() == before
