"""How fast the automatic run would be if some of its steps cost nothing: what a speed target needs.

The same 800x600 ``box_markers`` pair as ``bench/auto_speed.py``. In one process,
alternating, it times (median of ``--repeats``) the baseline (SIFT + matching +
MAGSAC), the real run, and the run with these steps made free:

- ``cuts``: every ``cv2.grabCut`` of the run (the object step's colour models and
  cut, and the foot recut);
- ``polygons``: every ``detectors.corners.fit_polygon`` (faces and silhouettes);
- ``markers``: ``detectors.markers.detect_markers`` (ArUco and the edge-line corners).

A free step is a lookup: its result is kept from an earlier run, keyed by the bytes
of its inputs (the images are decoded again each run, to the same bytes), so
everything downstream is exactly the real run's. What is left is what the rest of
the run costs with that step removed (and the lookups' hashing and copying): a lower
bound for any cheaper version of it. The script stops without a report if any call
misses its lookup after the first run, or if a run with free steps draws another
shadow than the real runs.

    python bench/auto_whatif.py [--repeats 5] [--free cuts polygons markers ...]
"""

from __future__ import annotations

import argparse
import copy
import functools
import hashlib
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

# Sibling scripts: run as ``python bench/<script>.py``, bench/ is sys.path[0].
from auto_speed import baseline, write_pair

import detectors.corners
import detectors.markers
import detectors.regions
from pipeline.api import run_and_save
from pipeline.config import resolve

STEPS = ("cuts", "polygons", "markers")


def digest(*values: Any) -> str:
    """A key for the exact values: arrays by dtype, shape and bytes (also inside tuples and
    lists), the rest by repr (which would abbreviate an array: none is passed that way here)."""
    h = hashlib.blake2b(digest_size=16)

    def feed(v: Any) -> None:
        if isinstance(v, np.ndarray):
            h.update(f"{v.dtype}{v.shape}".encode())
            h.update(np.ascontiguousarray(v).tobytes())
        elif isinstance(v, (tuple, list)):
            h.update(f"{type(v).__name__}{len(v)}".encode())
            for item in v:
                feed(item)
        else:
            h.update(repr(v).encode())

    for v in values:
        feed(v)
    return h.hexdigest()


# Calls that missed their lookup, after the lookups were filled: each one is real work
# inside a "free" time, so the script refuses to report when there are any.
MISSES = {"count": 0}


def free_grabcut(real: Callable) -> Callable:
    """``cv2.grabCut`` (which writes its mask and models in place) as a lookup after its first call."""
    memo: dict[str, tuple] = {}

    def grabcut(img, mask, rect, bgd, fgd, iterations, mode):
        key = digest(img, mask, rect, bgd, fgd, iterations, mode)
        if key not in memo:
            MISSES["count"] += 1
            real(img, mask, rect, bgd, fgd, iterations, mode)
            memo[key] = (mask.copy(), bgd.copy(), fgd.copy())
        else:
            mask[...], bgd[...], fgd[...] = memo[key]
        return mask, bgd, fgd

    return grabcut


def free_function(real: Callable) -> Callable:
    """``real`` as a lookup after its first call with the same arguments (a copy of its result)."""
    memo: dict[str, Any] = {}

    @functools.wraps(real)
    def call(*args, **kwargs):
        key = digest(*args, *sorted(kwargs.items()))
        if key not in memo:
            MISSES["count"] += 1
            memo[key] = real(*args, **kwargs)
        return copy.deepcopy(memo[key])

    return call


class Patches:
    """Module attributes swapped for the free versions, and back."""

    def __init__(self, free: tuple[str, ...]) -> None:
        self.swaps: list[tuple[Any, str, Any, Any]] = []
        if "cuts" in free:
            self.swaps.append((detectors.regions.cv2, "grabCut", cv2.grabCut, free_grabcut(cv2.grabCut)))
        for step, real in (("polygons", detectors.corners.fit_polygon), ("markers", detectors.markers.detect_markers)):
            if step in free:
                fake = free_function(real)
                # every module that imported the function by name
                for module in list(sys.modules.values()):
                    if getattr(module, real.__name__, None) is real:
                        self.swaps.append((module, real.__name__, real, fake))

    def on(self) -> None:
        for module, name, _, fake in self.swaps:
            setattr(module, name, fake)

    def off(self) -> None:
        for module, name, real, _ in self.swaps:
            setattr(module, name, real)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--free", nargs="+", choices=STEPS, default=["cuts"],
                    help="the steps made free together (default: cuts)")
    args = ap.parse_args()
    free = tuple(args.free)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        paths = write_pair(tmp)
        imgs = [cv2.imread(str(p)) for p in paths]
        config = resolve("balanced")
        patches = Patches(free)
        run_and_save(paths[0], paths[1], tmp / "warm", config=config)
        patches.on()
        run_and_save(paths[0], paths[1], tmp / "warm_free", config=config)  # fills the lookups
        patches.off()
        MISSES["count"] = 0
        times: dict[str, list[float]] = {"baseline": [], "run": [], "free": []}
        try:
            for k in range(args.repeats):
                t = time.perf_counter()
                baseline(*imgs)
                times["baseline"].append(time.perf_counter() - t)
                for variant in ("run", "free") if k % 2 == 0 else ("free", "run"):
                    (patches.on if variant == "free" else patches.off)()
                    t = time.perf_counter()
                    run_and_save(paths[0], paths[1], tmp / f"{variant}{k}", config=config)
                    times[variant].append(time.perf_counter() - t)
        finally:
            patches.off()
        same = all(np.array_equal(np.load(tmp / f"run{k}" / name), np.load(tmp / f"free{k}" / name))
                   for k in range(args.repeats) for name in ("visibility_a.npy", "visibility_b.npy"))
    if MISSES["count"]:
        sys.exit(f"{MISSES['count']} calls of the free steps missed their lookups: the free times include real work")
    if not same:
        sys.exit("the run with free steps drew another shadow: a lookup returned another call's result")
    b, r, f = (statistics.median(times[v]) for v in ("baseline", "run", "free"))
    print(f"800x600 box_markers, preset balanced, median of {args.repeats}, alternating")
    print(f"baseline SIFT + match + MAGSAC: {b:.3f} s")
    print(f"run_and_save:                   {r:.3f} s  ({r / b:.2f}x the baseline)")
    print(f"run_and_save, free {' + '.join(free)}: {f:.3f} s  ({f / b:.2f}x the baseline; the same shadows)")


if __name__ == "__main__":
    main()
