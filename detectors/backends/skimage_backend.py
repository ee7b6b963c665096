"""scikit-image ORB and SIFT: independent implementations, useful as cross-checks.

scikit-image reports ``(row, col)``; this module converts to ``(x, y)`` once, here.
Both are slow next to OpenCV (SIFT especially); use them on small images.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import skimage.feature

from ..features import FeatureOptions, check_mask, keep_in_mask, preprocess, top_k
from ..types import Keypoints

__all__ = ["SkimageORB", "SkimageSIFT"]


def _xy(rc: np.ndarray) -> np.ndarray:
    """(N, 2) (x, y) from scikit-image's (N, 2) (row, col)."""
    return np.asarray(rc, dtype=np.float64)[:, ::-1].copy()


def _masked(kp: Keypoints, mask: np.ndarray | None, k: int) -> Keypoints:
    keep = keep_in_mask(kp.xy, mask)
    kp = Keypoints(kp.xy[keep], kp.descriptors[keep], kp.scores[keep], kp.scales[keep])
    return top_k(kp, k)


@dataclass(frozen=True)
class SkimageORB:
    """``skimage.feature.ORB``; descriptors packed to 32 bytes. ``contrast_threshold`` is FAST's
    threshold on [0, 1] intensities, times 2 (0.04 -> 0.08, scikit-image's default). The mask filters
    keypoints after detection."""

    name: str = "skimage_orb"

    def detect(self, image: np.ndarray, options: FeatureOptions = FeatureOptions(),
               mask: np.ndarray | None = None) -> Keypoints:
        """Keypoints of a (H, W) or (H, W, 3) uint8 image, only where the (H, W) ``mask`` is True."""
        gray = preprocess(image, options)
        mask = check_mask(mask, gray.shape)
        orb = skimage.feature.ORB(n_keypoints=options.max_keypoints, fast_threshold=2 * options.contrast_threshold)
        try:
            orb.detect_and_extract(gray.astype(np.float64) / 255.0)
        except RuntimeError:  # scikit-image raises when no keypoint survives
            return Keypoints.empty(32, np.uint8)
        if len(orb.keypoints) == 0:
            return Keypoints.empty(32, np.uint8)
        desc = np.packbits(orb.descriptors.astype(bool), axis=1)
        kp = Keypoints(_xy(orb.keypoints), desc, np.asarray(orb.responses, np.float64),
                       np.asarray(orb.scales, np.float64) * 31.0)
        return _masked(kp, mask, options.max_keypoints)


@dataclass(frozen=True)
class SkimageSIFT:
    """``skimage.feature.SIFT``; descriptors as float32. ``contrast_threshold`` is ``c_dog``
    scaled as scikit-image does (``c_dog = contrast_threshold / 3``, 0.04 -> 0.0133); ``sigma`` is its
    ``sigma_min``."""

    name: str = "skimage_sift"

    def detect(self, image: np.ndarray, options: FeatureOptions = FeatureOptions(),
               mask: np.ndarray | None = None) -> Keypoints:
        """Keypoints of a (H, W) or (H, W, 3) uint8 image, only where the (H, W) ``mask`` is True."""
        gray = preprocess(image, options)
        mask = check_mask(mask, gray.shape)
        sift = skimage.feature.SIFT(c_dog=options.contrast_threshold / 3.0, sigma_min=options.sigma)
        try:
            sift.detect_and_extract(gray.astype(np.float64) / 255.0)
        except RuntimeError:
            return Keypoints.empty(128, np.float32)
        if len(sift.keypoints) == 0:
            return Keypoints.empty(128, np.float32)
        # scikit-image's SIFT has no response; rank by scale-normalised sigma (coarser first is
        # arbitrary), so use a constant score and keep detection order.
        n = len(sift.keypoints)
        kp = Keypoints(_xy(sift.positions), sift.descriptors.astype(np.float32),
                       np.linspace(1.0, 0.0, n), np.asarray(sift.sigmas, np.float64) * 2.0)
        return _masked(kp, mask, options.max_keypoints)
