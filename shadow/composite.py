"""Compositing a visibility map into a photo."""

from __future__ import annotations

import numpy as np

__all__ = ["darken"]


def darken(image: np.ndarray, visibility: np.ndarray, strength: float) -> np.ndarray:
    """Multiply each pixel by ``1 - strength (1 - visibility)``; returns a new float64 image.

    Pixels off the receiving planes have visibility 1 and are left untouched, so
    objects keep their colours. An alpha channel (the 4th of 4) is not darkened.

    Args:
        image: (H, W) or (H, W, C) linear or display values, any numeric dtype.
        visibility: (H, W) in [0, 1].
        strength: in [0, 1]; 1 makes fully shadowed pixels black.
    """
    if not 0.0 <= strength <= 1.0:
        raise ValueError(f"strength must be in [0, 1], got {strength}")
    visibility = np.asarray(visibility, dtype=np.float64)
    if visibility.shape != image.shape[:2]:
        raise ValueError(f"visibility {visibility.shape} does not match image {image.shape[:2]}")
    factor = 1.0 - strength * (1.0 - np.clip(visibility, 0.0, 1.0))
    out = image.astype(np.float64)
    if out.ndim == 2:
        return out * factor
    colour = slice(0, 3) if out.shape[2] == 4 else slice(None)
    out[..., colour] *= factor[..., None]
    return out
