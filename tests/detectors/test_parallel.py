"""The run's own threads: chunked work in order, and the math pools held at one thread and restored."""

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
        assert in_thread(_blas_threads).result() == [1] * len(before)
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
