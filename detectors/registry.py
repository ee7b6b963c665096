"""Names -> feature backends. ``get_backend("opencv_sift")`` is the default."""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

import numpy as np

from .backends.kornia_backend import KorniaDoG, KorniaHarris
from .backends.opencv import OpenCVORB, OpenCVSIFT
from .backends.skimage_backend import SkimageORB, SkimageSIFT
from .features import FeatureBackend, FeatureOptions, MatchOptions, match_keypoints
from .types import Keypoints, Matches

__all__ = ["FEATURE_BACKENDS", "DEFAULT_BACKEND", "get_backend", "detect_and_match"]

DEFAULT_BACKEND = "opencv_sift"

FEATURE_BACKENDS: Mapping[str, FeatureBackend] = MappingProxyType({
    b.name: b for b in (OpenCVSIFT(), OpenCVORB(), KorniaDoG(), KorniaHarris(), SkimageORB(), SkimageSIFT())
})


def get_backend(name: str = DEFAULT_BACKEND) -> FeatureBackend:
    """The backend registered as ``name``; ValueError listing the valid names otherwise."""
    try:
        return FEATURE_BACKENDS[name]
    except KeyError:
        raise ValueError(f"unknown feature backend {name!r}; valid: {sorted(FEATURE_BACKENDS)}") from None


def detect_and_match(image_a: np.ndarray, image_b: np.ndarray, backend: str = DEFAULT_BACKEND,
                     features: FeatureOptions = FeatureOptions(), matching: MatchOptions = MatchOptions(),
                     mask_a: np.ndarray | None = None,
                     mask_b: np.ndarray | None = None) -> tuple[Keypoints, Keypoints, Matches]:
    """Keypoints of both images with one backend, and their putative matches.

    Args:
        image_a, image_b: (H, W) or (H, W, 3) uint8 images (BGR).
        backend: a name from ``FEATURE_BACKENDS``.
        features, matching: detection and matching options.
        mask_a, mask_b: optional (H, W) bool detection masks of each image.
    """
    be = get_backend(backend)
    kp_a, kp_b = be.detect(image_a, features, mask_a), be.detect(image_b, features, mask_b)
    return kp_a, kp_b, match_keypoints(kp_a, kp_b, matching)
