"""Names -> feature backends. ``get_backend("opencv_sift")`` is the default."""

from __future__ import annotations

from types import MappingProxyType
from typing import Mapping

from .backends.kornia_backend import KorniaDoG, KorniaHarris
from .backends.opencv import OpenCVORB, OpenCVSIFT
from .backends.skimage_backend import SkimageORB, SkimageSIFT
from .features import FeatureBackend

__all__ = ["FEATURE_BACKENDS", "DEFAULT_BACKEND", "get_backend"]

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
