"""The two views in parallel threads.

Most of the automatic run does the same work on view A and on view B, and the views
do not depend on each other until they are matched. OpenCV's functions and numpy's
large array operations release the GIL, so two threads run the two views on two
cores, and the results come back the same as when run one after the other
(``cv2.grabCut`` is reseeded in its own thread, since OpenCV's RNG is per thread).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable

__all__ = ["per_view"]


def per_view(fn: Callable[..., Any], *views: tuple) -> tuple:
    """``(fn(*views[0]), fn(*views[1]), ...)``, each call in its own thread; an exception in
    any call is raised here."""
    if len(views) < 2:
        return tuple(fn(*v) for v in views)
    with ThreadPoolExecutor(max_workers=len(views)) as pool:
        return tuple(pool.map(lambda args: fn(*args), views))
