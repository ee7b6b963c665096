"""Small frozen dataclasses of arrays that the detectors return.

Points are ``(x, y)`` pixels with pixel centres at integers, in every type here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Keypoints", "Matches", "Markers", "PlaneFit", "PlaneSet", "EpipoleFit", "Polygon"]


def _check_rows(name: str, array: np.ndarray, n: int, tail: tuple[int, ...]) -> None:
    if array.shape != (n, *tail):
        raise ValueError(f"{name} must have shape {(n, *tail)}, got {array.shape}")


@dataclass(frozen=True)
class Keypoints:
    """Detected keypoints of one image.

    Attributes:
        xy: (N, 2) float64 pixel positions.
        descriptors: (N, D) descriptors (float32 for SIFT-like, uint8 for binary).
        scores: (N,) float64 detector responses (larger is stronger).
        scales: (N,) float64 keypoint size in pixels (diameter), NaN where unknown.
    """

    xy: np.ndarray
    descriptors: np.ndarray
    scores: np.ndarray
    scales: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.xy)
        _check_rows("xy", self.xy, n, (2,))
        if self.descriptors.ndim != 2 or len(self.descriptors) != n:
            raise ValueError(f"descriptors must be ({n}, D), got {self.descriptors.shape}")
        _check_rows("scores", self.scores, n, ())
        _check_rows("scales", self.scales, n, ())

    def __len__(self) -> int:
        return len(self.xy)

    @property
    def binary(self) -> bool:
        """True for packed binary descriptors (compared by Hamming distance)."""
        return self.descriptors.dtype == np.uint8

    @staticmethod
    def empty(dim: int = 128, dtype: type = np.float32) -> Keypoints:
        """No keypoints, with ``dim``-wide descriptors of ``dtype``."""
        return Keypoints(np.zeros((0, 2)), np.zeros((0, dim), dtype), np.zeros(0), np.zeros(0))


@dataclass(frozen=True)
class Matches:
    """Putative or verified correspondences between views A and B.

    Attributes:
        xy_a: (N, 2) pixels in A.
        xy_b: (N, 2) pixels in B.
        score: (N,) match quality in [0, 1], larger is better (1 - ratio for ratio tests).
        idx_a: (N,) int64 index into A's keypoints (-1 when not from keypoints).
        idx_b: (N,) int64 index into B's keypoints.
    """

    xy_a: np.ndarray
    xy_b: np.ndarray
    score: np.ndarray
    idx_a: np.ndarray
    idx_b: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.xy_a)
        _check_rows("xy_a", self.xy_a, n, (2,))
        _check_rows("xy_b", self.xy_b, n, (2,))
        for name in ("score", "idx_a", "idx_b"):
            _check_rows(name, getattr(self, name), n, ())

    def __len__(self) -> int:
        return len(self.xy_a)

    def subset(self, keep: np.ndarray) -> Matches:
        """The matches selected by a boolean mask or index array ``keep``."""
        return Matches(self.xy_a[keep], self.xy_b[keep], self.score[keep], self.idx_a[keep], self.idx_b[keep])


@dataclass(frozen=True)
class Markers:
    """Square fiducial markers found in one image.

    Attributes:
        ids: (M,) int64 marker ids.
        corners: (M, 4, 2) float64 corner pixels in the dictionary's order (clockwise
            in the image from the marker's top-left corner).
        dictionary: the dictionary name, e.g. ``"DICT_4X4_50"``.
    """

    ids: np.ndarray
    corners: np.ndarray
    dictionary: str

    def __post_init__(self) -> None:
        _check_rows("ids", self.ids, len(self.ids), ())
        _check_rows("corners", self.corners, len(self.ids), (4, 2))

    def __len__(self) -> int:
        return len(self.ids)

    def point_ids(self) -> tuple[str, ...]:
        """Corner names ``m{id}_{k}``, (4M,) in the order of ``corners.reshape(-1, 2)``."""
        return tuple(f"m{i}_{k}" for i in self.ids for k in range(4))


@dataclass(frozen=True)
class PlaneFit:
    """A robustly fitted plane homography.

    Attributes:
        H_ab: (3, 3) homography A -> B, unit Frobenius norm, oriented (w > 0 on inliers).
        inliers: (N,) bool over the matches it was fitted to.
        residuals_px: (N,) transfer error ``|H_ab x_a - x_b|`` in B pixels for all matches.
    """

    H_ab: np.ndarray
    inliers: np.ndarray
    residuals_px: np.ndarray

    @property
    def n_inliers(self) -> int:
        return int(np.count_nonzero(self.inliers))

    @property
    def spread_px(self) -> float:
        """Median residual of its inliers: the noise level for a plane, wider for a layer."""
        return float(np.median(self.residuals_px[self.inliers])) if self.inliers.any() else float("inf")


@dataclass(frozen=True)
class PlaneSet:
    """Planes found one after another in the same matches (a sequence of :class:`PlaneFit`).

    Attributes:
        planes: the planes, in the order found (largest support first).
        repeated: (N,) bool, matches of sets rejected as a plane matched to a shifted copy
            of its repeated texture (an elation of a plane found, not a second plane).
    """

    planes: tuple[PlaneFit, ...]
    repeated: np.ndarray

    def __len__(self) -> int:
        return len(self.planes)

    def __getitem__(self, k: int) -> PlaneFit:
        return self.planes[k]

    def __iter__(self):
        return iter(self.planes)

    @property
    def off_plane(self) -> np.ndarray:
        """(N,) bool: matches claimed by no plane and not a repeated-texture copy."""
        claimed = self.repeated.copy()
        for p in self.planes:
            claimed |= p.inliers
        return ~claimed


@dataclass(frozen=True)
class EpipoleFit:
    """A robust epipole in view B.

    Attributes:
        e_b: (3,) homogeneous epipole, unit norm (may be at infinity: ``e_b[2] ~ 0``).
        inliers: (N,) bool over the off-plane matches.
        residuals_px: (N,) distance of each ``x_b`` from the line through ``H_ab x_a`` and ``e_b``.
    """

    e_b: np.ndarray
    inliers: np.ndarray
    residuals_px: np.ndarray


@dataclass(frozen=True)
class Polygon:
    """A simple polygon fitted to a binary silhouette.

    Attributes:
        vertices: (V, 2) float64 pixels, in contour order.
        hausdorff_px: symmetric Hausdorff distance between polygon outline and mask contour.
    """

    vertices: np.ndarray
    hausdorff_px: float
