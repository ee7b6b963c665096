"""The run's own threads: chunked work in order, and the BLAS pools held at one thread and restored."""

import threading

import numpy as np
import pytest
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


def test_per_view_waits_for_every_view_when_the_first_fails():
    """The first view runs in the caller; when it raises, the others still end before the error
    is raised (they may be writing what the caller owns)."""
    from detectors.parallel import per_view

    ended = []

    def view(name):
        if name == "a":
            raise ValueError("view a is broken")
        threading.Event().wait(0.2)
        ended.append(name)

    try:
        per_view(view, ("a",), ("b",))
    except ValueError as exc:
        assert str(exc) == "view a is broken"
    else:
        raise AssertionError("the exception was lost")
    assert ended == ["b"]


def test_nested_per_view_runs_inline_and_never_waits_for_itself():
    """A view thread that splits its own work runs it in order in its own thread: more per_view
    calls at once than the pool has threads still end."""
    from detectors.parallel import per_view

    def inner(k):
        return per_view(lambda j: (k, j, threading.current_thread().name), (0,), (1,))

    outer = [in_thread(per_view, inner, *((k,) for k in range(3))) for _ in range(6)]
    for future in outer:
        results = future.result(timeout=30)
        assert [[r[:2] for r in row] for row in results] == [[(k, 0), (k, 1)] for k in range(3)]
        for row in results[1:]:  # views after the first ran in view threads, each inline
            assert row[0][2] == row[1][2]


def test_view_threads_work_in_a_forked_child():
    """pipeline.batch forks worker processes after the parent's threads exist: the child
    starts threads of its own instead of waiting on the parent's."""
    import multiprocessing

    from detectors.parallel import per_view

    assert per_view(lambda x: x, (1,), (2,)) == (1, 2)  # the parent's threads exist
    with multiprocessing.get_context("fork").Pool(1) as pool:
        assert pool.apply_async(per_view, (abs, (-1,), (-2,))).get(timeout=30) == (1, 2)


def test_work_nested_across_the_pools_always_ends():
    """No pool thread waits for a full pool (the two deadlocks nested calls can make): threads beside that
    start threads beside, and view threads that start threads beside which split by view,
    more of each than the pools have threads."""
    from concurrent.futures import wait as wait_all

    from detectors.parallel import per_view

    beside = [in_thread(lambda k=k: in_thread(lambda: k + 1).result()) for k in range(6)]
    done, pending = wait_all(beside, timeout=30)
    assert not pending and [f.result() for f in beside] == list(range(1, 7))

    def view(k):  # as find_planes in a view thread: markers beside, split by view
        return in_thread(per_view, lambda j: (k, j), (0,), (1,)).result(timeout=30)

    assert per_view(view, *((k,) for k in range(6))) == tuple(((k, 0), (k, 1)) for k in range(6))


def test_in_thread_from_a_pool_thread_runs_there_and_keeps_its_exception():
    def fail():
        raise ValueError("inner")

    future = in_thread(lambda: in_thread(fail)).result(timeout=30)
    assert future.done()
    with pytest.raises(ValueError, match="inner"):
        future.result()


def test_beside_notes_its_threads_error_on_the_blocks():
    """When both fail, the block's exception is the one raised, and the thread's is not lost."""
    from detectors.parallel import beside

    def broken():
        raise RuntimeError("the thread failed")

    with pytest.raises(ValueError, match="block") as info:
        with beside(broken):
            threading.Event().wait(0.05)
            raise ValueError("the block failed")
    assert any("RuntimeError: the thread failed" in note for note in info.value.__notes__)


def test_beside_joins_its_thread_when_the_block_raises():
    from detectors.parallel import beside

    ended = []

    def slow():
        threading.Event().wait(0.2)
        ended.append(True)
        return 5

    with pytest.raises(ValueError, match="block"):
        with beside(slow):
            raise ValueError("the block failed")
    assert ended == [True]  # joined before the error left the block
    with beside(slow) as future:
        pass
    assert future.done() and future.result() == 5
