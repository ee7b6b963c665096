"""Image reading and writing at the edge of the pipeline (OpenCV; BGR order stays inside)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .points_io import InputError

__all__ = ["read_image", "write_image", "to_dtype"]


# JPEG files start with an SOI marker and a segment marker.
JPEG_MAGIC = b"\xff\xd8\xff"


def read_image(path: str | Path) -> np.ndarray:
    """Read an image as stored, JPEGs turned upright: (H, W) gray or (H, W, 3|4) BGR(A), uint8 or uint16.

    A JPEG is turned as its EXIF orientation says, as viewers show it: a phone's photo
    taken upright is often stored sideways with a tag to turn it, and the shadowed
    photo written back carries no tag. ``IMREAD_UNCHANGED`` ignores the tag, and
    ``IMREAD_ANYDEPTH | IMREAD_ANYCOLOR`` applies it and otherwise gives a JPEG's
    pixels as they are (JPEGs have no alpha). Other formats are read as they are
    stored, alpha included.

    Raises:
        InputError: missing, unreadable or unsupported file, in one line.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"image '{path}' not found")
    image = cv2.imread(str(path), _read_flags(path))
    if image is None:
        raise InputError(f"cannot read image '{path}': not an image format OpenCV can decode")
    if image.ndim == 3 and image.shape[2] not in (3, 4):
        raise InputError(f"image '{path}' has {image.shape[2]} channels; expected 1, 3 or 4")
    if image.dtype not in (np.uint8, np.uint16):
        raise InputError(f"image '{path}' has {image.dtype} pixels; expected 8- or 16-bit")
    if min(image.shape[:2]) < 2:
        raise InputError(f"image '{path}' is {image.shape[1]}x{image.shape[0]}; expected at least 2x2 pixels")
    return image


def _read_flags(path: Path) -> int:
    try:
        with open(path, "rb") as f:
            jpeg = f.read(len(JPEG_MAGIC)) == JPEG_MAGIC
    except OSError:  # unreadable: imread reports it
        jpeg = False
    return cv2.IMREAD_ANYDEPTH | cv2.IMREAD_ANYCOLOR if jpeg else cv2.IMREAD_UNCHANGED


def to_dtype(values: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """Round and clip float values into an integer image dtype."""
    info = np.iinfo(dtype)
    rounded = np.rint(values)
    return np.clip(rounded, info.min, info.max, out=rounded).astype(dtype)  # one float copy, not two


# PNG: stored, not compressed, and not filtered. On an 800x600 photo it encodes in 2 ms
# against 18 ms with Huffman coding only (the fastest compressing choice; OpenCV 5.1's
# defaults take 23 ms, zlib level 1 35 ms), for a file of 1.44 MB instead of 0.97 MB; the
# run's visibility arrays beside it are 1.9 MB each. An OpenCV without IMWRITE_PNG_FILTER
# filters as it likes (14 ms). BENCHMARKS.md §7e.
PNG_PARAMS = (cv2.IMWRITE_PNG_COMPRESSION, 0) + (
    (cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE) if hasattr(cv2, "IMWRITE_PNG_FILTER") else ())


def write_image(path: str | Path, image: np.ndarray) -> None:
    """Write a PNG (:data:`PNG_PARAMS`); raise OSError when OpenCV cannot."""
    if not cv2.imwrite(str(path), image, PNG_PARAMS):
        raise OSError(f"cannot write image '{path}'")
