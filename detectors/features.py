"""Natural keypoints: the backend protocol, shared options and preprocessing, and matching.

Each backend (``detectors/backends/*``) turns one grey image into :class:`Keypoints`;
:func:`match_keypoints` turns two sets into :class:`Matches` with Lowe's ratio test
(Lowe 2004, §7.1), mutual nearest neighbours, or both.

Low-texture floors (the concrete of Middlebury's motorcycle pair) need their own
settings: a lower ``contrast_threshold``, ``clahe=True``, and a detection ``mask``
restricted to the candidate plane region, so that the keypoint budget is not spent
on the textured objects.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import cv2
import numpy as np

from .checks import check, number, one_of
from .options import FeatureOptions
from .parallel import per_chunks
from .types import Keypoints, Matches

__all__ = [
    "FeatureOptions",
    "MatchOptions",
    "FeatureBackend",
    "MATCH_METHODS",
    "to_gray",
    "preprocess",
    "check_mask",
    "keep_in_mask",
    "top_k",
    "descriptor_distances",
    "match_keypoints",
]

MATCH_METHODS: tuple[str, ...] = ("ratio", "mutual", "ratio_mutual")


@dataclass(frozen=True)
class MatchOptions:
    """How descriptors are matched.

    Attributes:
        method: one of ``MATCH_METHODS``: ``"ratio"`` (Lowe's test A -> B),
            ``"mutual"`` (mutual nearest neighbours), ``"ratio_mutual"`` (both).
        ratio: Lowe's ratio of nearest to second-nearest distance, in (0, 1].
        max_distance: reject matches whose descriptor distance exceeds this (None: no limit).
    """

    method: str = "ratio_mutual"
    ratio: float = 0.8
    max_distance: float | None = None

    def __post_init__(self) -> None:
        check(self, method=one_of(MATCH_METHODS), ratio=number(0, 1, "(]"))
        if self.max_distance is not None:
            check(self, max_distance=number(0, ends="()"))


@runtime_checkable
class FeatureBackend(Protocol):
    """A keypoint detector + descriptor."""

    name: str

    def detect(self, image: np.ndarray, options: FeatureOptions = FeatureOptions(),
               mask: np.ndarray | None = None) -> Keypoints:
        """Keypoints of one image.

        Args:
            image: (H, W) or (H, W, 3) uint8 image (3 channels read as BGR).
            options: detection options.
            mask: optional (H, W) bool; keypoints are detected only where True.
        """
        ...


def to_gray(image: np.ndarray) -> np.ndarray:
    """(H, W) uint8 grey image from (H, W) or (H, W, 3) uint8 BGR."""
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise ValueError(f"expected a uint8 image, got dtype {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.ndim != 2:
        raise ValueError(f"expected an (H, W) or (H, W, 3) image, got shape {image.shape}")
    return image


def preprocess(image: np.ndarray, options: FeatureOptions) -> np.ndarray:
    """(H, W) uint8 grey image, CLAHE-equalised when ``options.clahe``."""
    gray = to_gray(image)
    if options.clahe:
        tiles = (options.clahe_tiles, options.clahe_tiles)
        gray = cv2.createCLAHE(clipLimit=options.clahe_clip, tileGridSize=tiles).apply(gray)
    return gray


def check_mask(mask: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray | None:
    """The mask as (H, W) bool, or None; ValueError if its shape is not the image's ``shape``."""
    if mask is None:
        return None
    mask = np.asarray(mask)
    if mask.shape != tuple(shape):
        raise ValueError(f"mask shape {mask.shape} differs from the image's {tuple(shape)}")
    return mask.astype(bool)


def keep_in_mask(xy: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    """(N,) bool: which of the (N, 2) pixels fall on True pixels of the (H, W) mask."""
    if mask is None:
        return np.ones(len(xy), dtype=bool)
    ij = np.rint(xy).astype(np.int64)
    h, w = mask.shape
    inside = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
    keep = np.zeros(len(xy), dtype=bool)
    keep[inside] = mask[ij[inside, 1], ij[inside, 0]]
    return keep


def top_k(kp: Keypoints, k: int) -> Keypoints:
    """The ``k`` highest-scoring keypoints (all of them if there are fewer)."""
    if len(kp) <= k:
        return kp
    order = np.argsort(-kp.scores, kind="stable")[:k]
    return Keypoints(kp.xy[order], kp.descriptors[order], kp.scores[order], kp.scales[order])


def _cost_inputs(desc_a: np.ndarray, desc_b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """``(a, b, |a|^2, |b|^2, binary)``: float32 rows whose costs ``|a|^2 + |b|^2 - 2 a.b`` order
    like the distances (unpacked bits for uint8 descriptors, whose costs are then the Hamming distances)."""
    if desc_a.shape[1:] != desc_b.shape[1:] or desc_a.dtype != desc_b.dtype:
        raise ValueError(f"descriptors differ: {desc_a.shape} {desc_a.dtype} vs {desc_b.shape} {desc_b.dtype}")
    binary = desc_a.dtype == np.uint8
    if binary:
        a = np.unpackbits(desc_a, axis=1).astype(np.float32)
        b = np.unpackbits(desc_b, axis=1).astype(np.float32)
    else:
        a = np.asarray(desc_a, dtype=np.float32)
        b = np.asarray(desc_b, dtype=np.float32)
    return a, b, (a * a).sum(1), (b * b).sum(1), binary


def _fill_costs(out: np.ndarray, a: np.ndarray, b: np.ndarray, norm_a: np.ndarray, norm_b: np.ndarray) -> None:
    """``out[:] = (|a|^2 + |b|^2) - 2 a.b`` in place. Hamming costs are exact in float32 (below 2^24 bits)."""
    np.matmul(a, b.T, out=out)
    out *= -2.0
    out += norm_a[:, None] + norm_b[None]


def _to_distance(cost: np.ndarray, binary: bool) -> np.ndarray:
    """Costs as distances: Hamming costs already are; L2 costs are squared distances."""
    return cost if binary else np.sqrt(np.maximum(cost, 0.0))


def descriptor_distances(desc_a: np.ndarray, desc_b: np.ndarray) -> np.ndarray:
    """(Na, Nb) float32 distances: Hamming bits for uint8 (packed binary), else L2.

    Args:
        desc_a: (Na, D) descriptors of A.
        desc_b: (Nb, D) descriptors of B, same dtype and width.
    """
    a, b, na, nb, binary = _cost_inputs(desc_a, desc_b)
    cost = np.empty((len(a), len(b)), np.float32)
    _fill_costs(cost, a, b, na, nb)
    return _to_distance(cost, binary)


@dataclass
class _Nearest:
    """What matching needs from the cost matrix: each row's nearest column ``nn`` and its cost
    ``c1``, the second-nearest cost ``c2``, and each column's minimum ``low`` and how many rows
    reach it (``at_low``)."""

    nn: np.ndarray
    c1: np.ndarray
    c2: np.ndarray
    low: np.ndarray
    at_low: np.ndarray


def _nearest_rows(cost: np.ndarray) -> _Nearest:
    """:class:`_Nearest` of a block of rows (``cost`` is restored after its second-nearest search)."""
    rows = np.arange(len(cost))
    nn = np.argmin(cost, axis=1)
    c1 = cost[rows, nn]
    if cost.shape[1] > 1:
        cost[rows, nn] = np.inf  # the second nearest is the nearest of the rest
        c2 = cost.min(axis=1)
        cost[rows, nn] = c1
    else:
        c2 = np.full(len(cost), np.inf, np.float32)
    low = cost.min(axis=0)
    return _Nearest(nn, c1, c2, low, (cost == low[None]).sum(axis=0, dtype=np.int32))


def _joined(blocks: list[_Nearest]) -> _Nearest:
    """The row blocks' :class:`_Nearest` as one: rows concatenated, column minima and their counts combined."""
    low = np.min([b.low for b in blocks], axis=0)
    at_low = np.sum([np.where(b.low == low, b.at_low, 0) for b in blocks], axis=0)
    return _Nearest(*(np.concatenate([getattr(b, k) for b in blocks]) for k in ("nn", "c1", "c2")), low, at_low)


# Rows of the cost matrix computed at once: 256 x 4000 SIFT costs are 4 MB. The whole
# matrix (64 MB) is never made: arrays that large are fresh pages on every call, and on
# the shared machines first touching them cost 0.2-0.9 s at times (BENCHMARKS.md §7e).
BLOCK_ROWS = 256


def _row_blocks(n: int) -> list[tuple[slice, int]]:
    """``(rows, first new row)`` per block: every block has :data:`BLOCK_ROWS` rows (one block
    of ``n`` when there are fewer), the last one starting ``BLOCK_ROWS`` before the end and
    keeping only the rows the others left, so that one buffer serves every block. Equal
    descriptors in different blocks may still get costs an ulp apart (the BLAS kernel's
    rounding depends on a row's place in its tile); the mutual check then keeps the one
    of lower cost, and of equal costs the first, either way one of the twins."""
    if n <= BLOCK_ROWS:
        return [(slice(0, n), 0)]
    starts = list(range(0, n - BLOCK_ROWS + 1, BLOCK_ROWS))
    blocks = [(slice(s, s + BLOCK_ROWS), 0) for s in starts]
    done = starts[-1] + BLOCK_ROWS
    if done < n:
        blocks.append((slice(n - BLOCK_ROWS, n), done - (n - BLOCK_ROWS)))
    return blocks


class _Costs:
    """The (Na, Nb) float32 cost matrix of two descriptor sets, computed block by block.

    Costs are squared distances for L2 (Hamming distances for binary descriptors): the
    nearest neighbours are found on them, and only the few kept pay the square root.
    The blocks are split over two threads (``detectors.parallel.per_chunks``: numpy's
    products and reductions release the GIL). A block is always the same rows computed
    by the same call, so a second pass (:meth:`columns`) sees bit-identical costs.
    """

    def __init__(self, desc_a: np.ndarray, desc_b: np.ndarray) -> None:
        self.a, self.b, self.norm_a, self.norm_b, self.binary = _cost_inputs(desc_a, desc_b)
        self.blocks = _row_blocks(len(self.a))

    def _scan(self, fn: Callable[[np.ndarray], Any]) -> list:
        """``[fn(costs of the block's new rows) for each block]``."""
        def run(blocks: list[tuple[slice, int]]) -> list:
            out = []
            cost = np.empty((blocks[0][0].stop - blocks[0][0].start, len(self.b)), np.float32)
            for rows, new in blocks:  # every block has the same shape: one buffer
                _fill_costs(cost, self.a[rows], self.b, self.norm_a[rows], self.norm_b)
                out.append(fn(cost[new:]))
            return out

        return per_chunks(run, self.blocks)

    def nearest(self) -> _Nearest:
        """Every row's nearest and second nearest, and every column's minimum (exact across blocks)."""
        return _joined(self._scan(_nearest_rows))

    def columns(self, cols: np.ndarray) -> np.ndarray:
        """(Na, len(cols)) costs of the given columns."""
        return np.concatenate(self._scan(lambda cost: cost[:, cols]))


def _mutual(cost: np.ndarray | Callable[[np.ndarray], np.ndarray], nn_ab: np.ndarray, c1: np.ndarray,
            low: np.ndarray | None = None, at_low: np.ndarray | None = None) -> np.ndarray:
    """(Na,) bool: A's keypoint ``i`` is also the nearest of ``nn_ab[i]`` among A's keypoints,
    as ``np.argmin(cost, axis=0)[nn_ab] == arange(Na)``: where several rows tie for a
    column's minimum, only the first is its nearest.

    By the columns' minima ``low`` (a row-wise reduction) rather than their argmin, which
    numpy computes across the rows, 4x slower on 4000 x 4000; only the columns whose
    minimum is tied (``at_low`` > 1 rows reach it; integer Hamming distances tie often)
    look up their first row. ``cost`` is the matrix, or the map from column indices to
    its columns (:meth:`_Costs.columns`); ``low`` and ``at_low`` are computed from the
    matrix when not given.
    """
    if low is None:
        low = cost.min(axis=0)
        at_low = np.count_nonzero(cost == low[None], axis=0)
    out = c1 <= low[nn_ab]
    tied = np.flatnonzero(out & (at_low[nn_ab] > 1))
    if len(tied):
        cols = np.unique(nn_ab[tied])
        values = cost(cols) if callable(cost) else cost[:, cols]
        # the first row at each minimum, found on the recomputed columns themselves (argmin
        # breaks ties by index): nothing here needs them bit-identical to the first pass
        first = np.argmin(values, axis=0)
        out[tied] = first[np.searchsorted(cols, nn_ab[tied])] == tied
    return out


def match_keypoints(kp_a: Keypoints, kp_b: Keypoints, options: MatchOptions = MatchOptions()) -> Matches:
    """Putative matches between two keypoint sets.

    The score is ``1 - d1 / d2`` (the ratio test's margin; 1 when B has one keypoint).

    Args:
        kp_a, kp_b: keypoints of A and B from the same backend.
        options: see :class:`MatchOptions`.

    Returns:
        :class:`Matches` with ``idx_a`` ascending; empty if either set is empty.
    """
    if len(kp_a) == 0 or len(kp_b) == 0:
        return _empty_matches()
    costs = _Costs(kp_a.descriptors, kp_b.descriptors)
    near = costs.nearest()
    rows = np.arange(len(kp_a))
    d1, d2 = _to_distance(near.c1, costs.binary), _to_distance(near.c2, costs.binary)
    ratio = np.where(d2 > 0, d1 / np.where(d2 > 0, d2, 1.0), 1.0)
    keep = np.ones(len(kp_a), dtype=bool)
    if options.method in ("ratio", "ratio_mutual"):
        keep &= ratio <= options.ratio
    if options.method in ("mutual", "ratio_mutual"):
        keep &= _mutual(costs.columns, near.nn, near.c1, near.low, near.at_low)
    if options.max_distance is not None:
        keep &= d1 <= options.max_distance
    ia, ib = rows[keep], near.nn[keep]
    return Matches(kp_a.xy[ia], kp_b.xy[ib], (1.0 - ratio[keep]).astype(np.float64), ia.astype(np.int64), ib.astype(np.int64))


def _empty_matches() -> Matches:
    z = np.zeros((0, 2))
    e = np.zeros(0, dtype=np.int64)
    return Matches(z, z.copy(), np.zeros(0), e, e.copy())
