"""OpenCV SIFT (Lowe 2004) and ORB (Rublee et al. 2011) keypoints.

OpenCV keypoints already use pixel centres at integers.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..features import FeatureOptions, check_mask, preprocess, top_k
from ..types import Keypoints

__all__ = ["OpenCVSIFT", "OpenCVORB"]


def _to_keypoints(kps: tuple, desc: np.ndarray | None, dim: int, dtype: type) -> Keypoints:
    if not kps or desc is None:
        return Keypoints.empty(dim, dtype)
    xy = np.array([k.pt for k in kps], dtype=np.float64)
    scores = np.array([k.response for k in kps], dtype=np.float64)
    scales = np.array([k.size for k in kps], dtype=np.float64)
    return Keypoints(xy, np.asarray(desc, dtype=dtype), scores, scales)


def _cv_mask(mask: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray | None:
    mask = check_mask(mask, shape)
    return None if mask is None else mask.astype(np.uint8) * 255


@dataclass(frozen=True)
class OpenCVSIFT:
    """``cv2.SIFT``: DoG keypoints, 128-D float descriptors. ``contrast_threshold`` and ``sigma`` are SIFT's own.

    Attributes:
        edge_threshold: SIFT's principal-curvature ratio limit (OpenCV default 10).
    """

    name: str = "opencv_sift"
    edge_threshold: float = 10.0

    def detect(self, image: np.ndarray, options: FeatureOptions = FeatureOptions(),
               mask: np.ndarray | None = None) -> Keypoints:
        """Keypoints of a (H, W) or (H, W, 3) uint8 image, only where the (H, W) ``mask`` is True."""
        gray = preprocess(image, options)
        sift = cv2.SIFT_create(nfeatures=options.max_keypoints, contrastThreshold=options.contrast_threshold,
                               edgeThreshold=self.edge_threshold, sigma=options.sigma)
        kps, desc = sift.detectAndCompute(gray, _cv_mask(mask, gray.shape))
        return top_k(_to_keypoints(kps, desc, 128, np.float32), options.max_keypoints)


@dataclass(frozen=True)
class OpenCVORB:
    """``cv2.ORB``: oriented FAST + rotated BRIEF, 32-byte binary descriptors.

    ``contrast_threshold`` maps to FAST's intensity threshold as ``round(500 c)``
    grey levels (0.04 -> 20, ORB's default), at least 1.
    """

    name: str = "opencv_orb"
    n_levels: int = 8
    scale_factor: float = 1.2

    def detect(self, image: np.ndarray, options: FeatureOptions = FeatureOptions(),
               mask: np.ndarray | None = None) -> Keypoints:
        """Keypoints of a (H, W) or (H, W, 3) uint8 image, only where the (H, W) ``mask`` is True."""
        gray = preprocess(image, options)
        fast = max(1, int(round(500 * options.contrast_threshold)))
        orb = cv2.ORB_create(nfeatures=options.max_keypoints, scaleFactor=self.scale_factor,
                             nlevels=self.n_levels, fastThreshold=fast)
        kps, desc = orb.detectAndCompute(gray, _cv_mask(mask, gray.shape))
        return top_k(_to_keypoints(kps, desc, 32, np.uint8), options.max_keypoints)
