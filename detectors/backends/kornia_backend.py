"""kornia keypoints from handcrafted, differentiable parts only (no learned weights).

``kornia_dog`` is kornia's scale-space SIFT: DoG extrema, dominant-gradient
orientation and the SIFT descriptor (RootSIFT). ``kornia_harris`` swaps the
response for multi-scale Harris corners, which fire on the corners of boxes and
slabs that DoG blobs miss. kornia keypoints (LAF centres) use pixel centres at
integers. The mask filters keypoints after detection.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..features import FeatureOptions, check_mask, keep_in_mask, preprocess, top_k
from ..types import Keypoints

__all__ = ["KorniaDoG", "KorniaHarris"]

if TYPE_CHECKING:
    import torch

PATCH_SIZE = 32


def _kornia():
    """``(torch, kornia.feature)``, imported on first use (torch takes seconds to import)."""
    import kornia.feature as KF
    import torch

    return torch, KF


def _tensor(gray: np.ndarray) -> torch.Tensor:
    """(1, 1, H, W) float32 tensor in [0, 1] from an (H, W) uint8 image."""
    torch, _ = _kornia()
    return torch.from_numpy(gray.astype(np.float32) / 255.0)[None, None]


def _to_keypoints(lafs: torch.Tensor, responses: torch.Tensor, descs: torch.Tensor, threshold: float,
                  mask: np.ndarray | None, k: int) -> Keypoints:
    """Keypoints from kornia's (1, N, 2, 3) LAFs, (1, N) responses and (1, N, D) descriptors.

    Keeps the ``k`` strongest with non-zero response magnitude at least ``threshold``, inside ``mask``.
    """
    _, KF = _kornia()
    xy = KF.get_laf_center(lafs)[0].detach().double().numpy()
    scales = KF.get_laf_scale(lafs)[0, :, 0, 0].detach().double().numpy()
    scores = responses[0].detach().double().numpy()
    desc = descs[0].detach().float().numpy()
    keep = keep_in_mask(xy, mask) & (np.abs(scores) >= threshold) & (scores != 0)
    kp = Keypoints(xy[keep], desc[keep], np.abs(scores[keep]), scales[keep])
    return top_k(kp, k)


def _prepare(image: np.ndarray, options: FeatureOptions, mask: np.ndarray | None):
    """kornia modules, the preprocessed grey image, the checked mask, and how many
    frames to ask for (twice as many when a mask will drop some)."""
    torch, KF = _kornia()
    gray = preprocess(image, options)
    mask = check_mask(mask, gray.shape)
    slots = options.max_keypoints if mask is None else 2 * options.max_keypoints
    return torch, KF, gray, mask, slots


@dataclass(frozen=True)
class KorniaDoG:
    """kornia ``SIFTFeatureScaleSpace`` (DoG scale-space extrema with sub-pixel refinement, RootSIFT
    from the gradient pyramid). ``contrast_threshold`` is a DoG response floor scaled by 1/10
    (0.04 -> 0.004 on kornia's responses). About 2 s per 320x240 image on 2 CPU cores."""

    name: str = "kornia_dog"

    def detect(self, image: np.ndarray, options: FeatureOptions = FeatureOptions(),
               mask: np.ndarray | None = None) -> Keypoints:
        """Keypoints of a (H, W) or (H, W, 3) uint8 image, only where the (H, W) ``mask`` is True."""
        torch, KF, gray, mask, slots = _prepare(image, options, mask)
        feature = KF.SIFTFeatureScaleSpace(num_features=slots, upright=False, rootsift=True,
                                           descriptor_backend="pyramid")
        with torch.no_grad():
            lafs, responses, descs = feature(_tensor(gray))
        filled = KF.laf_is_filled(lafs)[0]
        return _to_keypoints(lafs[:, filled], responses[:, filled], descs[:, filled],
                             options.contrast_threshold / 10.0, mask, options.max_keypoints)


@dataclass(frozen=True)
class KorniaHarris:
    """Multi-scale Harris (``CornerHarris``) + dominant orientation + ``SIFTDescriptor`` through
    ``LAFDescriptor`` (descriptors only for the kept frames). Harris responses scale with the
    fourth power of contrast, so ``contrast_threshold`` is a floor relative to the strongest
    response: ``c / 40`` of it (0.04 -> 1e-3)."""

    name: str = "kornia_harris"

    def detect(self, image: np.ndarray, options: FeatureOptions = FeatureOptions(),
               mask: np.ndarray | None = None) -> Keypoints:
        """Keypoints of a (H, W) or (H, W, 3) uint8 image, only where the (H, W) ``mask`` is True."""
        torch, KF, gray, mask, slots = _prepare(image, options, mask)
        detector = KF.ScaleSpaceDetector(num_features=slots, resp_module=KF.CornerHarris(0.04),
                                         ori_module=KF.LAFOrienter(PATCH_SIZE), mr_size=6.0)
        descriptor = KF.LAFDescriptor(KF.SIFTDescriptor(PATCH_SIZE, rootsift=True), patch_size=PATCH_SIZE)
        with torch.no_grad():
            img = _tensor(gray)
            lafs, responses = detector(img)
            xy = KF.get_laf_center(lafs)[0].double().numpy()
            score = responses[0].abs().double().numpy()
            keep = keep_in_mask(xy, mask) & (score > 0) & (score >= options.contrast_threshold / 40.0 * score.max(initial=0.0))
            keep_t = torch.from_numpy(keep)
            lafs, responses = lafs[:, keep_t], responses[:, keep_t]
            descs = descriptor(img, lafs) if keep.any() else torch.zeros(1, 0, 128)
        return _to_keypoints(lafs, responses, descs, 0.0, None, options.max_keypoints)
