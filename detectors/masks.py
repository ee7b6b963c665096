"""Small helpers on binary masks shared by the detectors."""

from __future__ import annotations

import numpy as np

__all__ = ["window"]


def window(mask: np.ndarray, pad: int) -> tuple[slice, slice]:
    """The bounding box of ``mask``'s pixels, ``pad`` px larger on every side, clipped to the
    image: the crop that local image operations on a small object need.

    Raises:
        ValueError: the mask is empty (it has no bounding box).
    """
    rows, cols = np.any(mask, axis=1), np.any(mask, axis=0)
    if not rows.any():
        raise ValueError("window of an empty mask")
    y0, y1 = np.argmax(rows), len(rows) - np.argmax(rows[::-1])
    x0, x1 = np.argmax(cols), len(cols) - np.argmax(cols[::-1])
    h, w = mask.shape
    return slice(max(y0 - pad, 0), min(y1 + pad, h)), slice(max(x0 - pad, 0), min(x1 + pad, w))
