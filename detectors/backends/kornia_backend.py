"""kornia keypoints from handcrafted, differentiable parts only (no learned weights).

``kornia_dog`` is kornia's SIFT: a DoG scale-space detector, dominant-gradient
orientation and the SIFT descriptor (RootSIFT). ``kornia_harris`` swaps the
response for multi-scale Harris corners, which fire on the corners of boxes and
slabs that DoG blobs miss. kornia keypoints (LAF centres) use pixel centres at
integers. The mask filters keypoints after detection.
"""

from __future__ import annotations

from dataclasses import dataclass

import kornia.feature as KF
import numpy as np
import torch

from ..features import FeatureOptions, check_mask, keep_in_mask, preprocess, top_k
from ..types import Keypoints

__all__ = ["KorniaDoG", "KorniaHarris"]

PATCH_SIZE = 32


def _tensor(gray: np.ndarray) -> torch.Tensor:
    """(1, 1, H, W) float32 tensor in [0, 1] from an (H, W) uint8 image."""
    return torch.from_numpy(gray.astype(np.float32) / 255.0)[None, None]


def _to_keypoints(lafs: torch.Tensor, responses: torch.Tensor, descs: torch.Tensor, threshold: float,
                  mask: np.ndarray | None, k: int, relative: bool = False) -> Keypoints:
    """Keypoints from kornia's (1, N, 2, 3) LAFs, (1, N) responses and (1, N, D) descriptors.

    Keeps responses above ``threshold`` (times the largest response when ``relative``)
    and never zero responses (kornia pads with them).
    """
    xy = KF.get_laf_center(lafs)[0].detach().double().numpy()
    scales = KF.get_laf_scale(lafs)[0, :, 0, 0].detach().double().numpy()
    scores = responses[0].detach().double().numpy()
    desc = descs[0].detach().float().numpy()
    floor = threshold * (np.abs(scores).max(initial=0.0) if relative else 1.0)
    keep = keep_in_mask(xy, mask) & (np.abs(scores) >= floor) & (scores != 0)
    kp = Keypoints(xy[keep], desc[keep], np.abs(scores[keep]), scales[keep])
    return top_k(kp, k)


@dataclass(frozen=True)
class KorniaDoG:
    """kornia ``SIFTFeature`` (DoG + RootSIFT). ``contrast_threshold`` is a DoG response floor,
    scaled by 1/10 (0.04 -> 0.004 on kornia's scale-normalised responses)."""

    name: str = "kornia_dog"

    def detect(self, image: np.ndarray, options: FeatureOptions = FeatureOptions(),
               mask: np.ndarray | None = None) -> Keypoints:
        """Keypoints of a (H, W) or (H, W, 3) uint8 image, only where the (H, W) ``mask`` is True."""
        gray = preprocess(image, options)
        mask = check_mask(mask, gray.shape)
        feature = KF.SIFTFeature(num_features=options.max_keypoints if mask is None else 2 * options.max_keypoints,
                                 upright=False, rootsift=True)
        with torch.no_grad():
            lafs, responses, descs = feature(_tensor(gray))
        return _to_keypoints(lafs, responses, descs, options.contrast_threshold / 10.0, mask, options.max_keypoints)


@dataclass(frozen=True)
class KorniaHarris:
    """Multi-scale Harris (``CornerHarris``) + orientation + ``SIFTDescriptor`` through ``LAFDescriptor``.
    Harris responses scale with the fourth power of contrast, so ``contrast_threshold``
    is a floor relative to the strongest response: ``c / 40`` of it (0.04 -> 1e-3)."""

    name: str = "kornia_harris"

    def detect(self, image: np.ndarray, options: FeatureOptions = FeatureOptions(),
               mask: np.ndarray | None = None) -> Keypoints:
        """Keypoints of a (H, W) or (H, W, 3) uint8 image, only where the (H, W) ``mask`` is True."""
        gray = preprocess(image, options)
        mask = check_mask(mask, gray.shape)
        n = options.max_keypoints if mask is None else 2 * options.max_keypoints
        detector = KF.ScaleSpaceDetector(num_features=n, resp_module=KF.CornerHarris(0.04),
                                         ori_module=KF.LAFOrienter(PATCH_SIZE), mr_size=6.0)
        descriptor = KF.LAFDescriptor(KF.SIFTDescriptor(PATCH_SIZE, rootsift=True), patch_size=PATCH_SIZE)
        with torch.no_grad():
            img = _tensor(gray)
            lafs, responses = detector(img)
            descs = descriptor(img, lafs)
        return _to_keypoints(lafs, responses, descs, options.contrast_threshold / 40.0, mask, options.max_keypoints,
                             relative=True)
