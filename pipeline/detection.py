"""What the automatic run found, and the images it looks at.

:class:`Detection` collects every step's findings for the report and the overlays;
:func:`detection_image` makes the 8-bit BGR copy the detectors work on (downscaled to
``detect.max_side``), and :func:`to_original` maps its pixels back.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from shadow.homography import focal_from_squares

from .imageio import to_dtype
from .points_io import InputError

__all__ = ["AutoFailure", "Detection", "detection_image", "to_original", "check_pair", "square_focal", "plane_order"]


class AutoFailure(RuntimeError):
    """A detection step cannot succeed (one line: what was found, what was needed)."""


@dataclass
class Detection:
    """What detection found, for the report and the overlays (detection-image pixels)."""

    scale: float = 1.0
    counts: dict = field(default_factory=dict)
    planes: list = field(default_factory=list)
    markers: dict = field(default_factory=dict)
    inliers: list = field(default_factory=list)       # per plane (x_a, x_b)
    matches: object = None                             # the planes' putative matches (detectors.types.Matches)
    region_matches: tuple | None = None                # (x_a, x_b) the objects' regions matched to each other
    labels: tuple | None = None                        # object labels (A, B)
    plane_labels: tuple | None = None                  # best-explaining plane per pixel (A, B)
    base_plane: int = 0                                # the index in plane_labels of the base plane
    confirmed_labels: tuple | None = None              # the same where a plane confirms the pixel, else -1
    epipole: dict = field(default_factory=dict)
    layers: list = field(default_factory=list)         # homographies that fit an object, not a plane
    modelled: tuple = ((), ())                         # object labels (A, B) that the shadow core models
    polyhedra: tuple = ((), ())                        # those of them modelled as polyhedra, from corners or gamma (A, B)
    parallax_objects: tuple = ((), ())                 # silhouettes (A, B) of the objects found by the parallax
    objects: list = field(default_factory=list)        # per object dicts with polygons
    undecided: tuple | None = None                     # neither confirmed, unexplained nor object (A, B)
    squares: tuple = (np.zeros((0, 4, 2)), np.zeros((0, 4, 2)))  # marker corners per view (A, B)
    focal: dict = field(default_factory=dict)          # per view, the focal length the squares give
    exposure: dict = field(default_factory=dict)       # B's per-channel gains onto A, and whether applied
    warnings: list = field(default_factory=list)

    def report(self) -> dict:
        return {"scale": self.scale, "counts": self.counts, "planes": self.planes, "layers": self.layers,
                "markers": self.markers, "focal_px": self.focal, "exposure": self.exposure,
                "epipole": self.epipole, "objects": [{k: v for k, v in o.items() if not k.startswith("_")}
                                                     for o in self.objects]}


def plane_order(base: int, n: int) -> list[int]:
    """The found planes in the correspondences' order: the base plane first, the others as found."""
    return [base] + [k for k in range(n) if k != base]


def detection_image(image: np.ndarray, max_side: int) -> tuple[np.ndarray, float]:
    """An 8-bit BGR copy for detection (grey, BGRA and 16-bit accepted), downscaled to ``max_side``.

    Returns:
        ``(image, scale)`` with detection pixel = scale * (original pixel + 0.5) - 0.5.
    """
    img = image
    if img.dtype == np.uint16:
        img = to_dtype(img.astype(np.float64) / 257.0, np.uint8)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    elif img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    scale = 1.0
    side = max(img.shape[:2])
    if max_side and side > max_side:
        scale = max_side / side
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(img), scale


def to_original(xy: np.ndarray, scale: float) -> np.ndarray:
    """Detection pixels back to original pixels (pixel centres at integers)."""
    return (np.asarray(xy, float) + 0.5) / scale - 0.5


# An image whose values' standard deviation is below this is blank.
BLANK_STD = 1.0


def _mean_std(img: np.ndarray) -> tuple[float, float]:
    """The mean and standard deviation of all of an image's values, as ``img.mean()`` and
    ``img.std()`` give them where it matters.

    For 8- and 16-bit images of at most 4 channels they come from ``cv2.meanStdDev`` per
    channel (numpy's make float64 copies of the whole image first). That rounds
    differently, so within 1e-6 of :data:`BLANK_STD` numpy's own values decide, and the
    blank check keeps its verdicts; other images use numpy's.
    """
    fast = img.dtype in (np.uint8, np.uint16) and img.size and (img.ndim == 2 or img.ndim == 3 and img.shape[2] <= 4)
    if fast:
        mean, std = (v.ravel() for v in cv2.meanStdDev(img))
        mean, std = float(mean.mean()), float(np.sqrt(np.mean(std ** 2) + np.var(mean)))
        if abs(std - BLANK_STD) >= 1e-6:
            return mean, std
    return float(img.mean()), float(img.std())


def check_pair(img_a: np.ndarray, img_b: np.ndarray) -> None:
    """Reject pairs no detection can use: blank images, or the same image twice."""
    for name, img in (("A", img_a), ("B", img_b)):
        mean, std = _mean_std(img)
        if std < BLANK_STD:
            raise InputError(f"image {name} is blank (all pixels within one level of {mean:.0f}); expected a photo")
    if img_a.shape == img_b.shape and np.array_equal(img_a, img_b):
        raise InputError("images A and B are identical; expected two photos from different viewpoints")


# A view's focal length from its marker squares is used when it lies within these multiples
# of the image's longer side, and its squares agree to this relative spread (interquartile
# range over median; 0.11-0.22 on the bundled scenes, BENCHMARKS.md §7b).
FOCAL_RANGE = (0.2, 10.0)
MAX_FOCAL_SPREAD = 0.35


def square_focal(squares: np.ndarray, shape: tuple) -> tuple[float, float, bool]:
    """``(f, spread, usable)``: the focal length the marker squares (N, 4, 2) of a view of
    ``shape`` give (:func:`shadow.homography.focal_from_squares`, principal point at the
    image centre), its squares' relative spread, and whether it is plausible
    (:data:`FOCAL_RANGE`, :data:`MAX_FOCAL_SPREAD`)."""
    h, w = shape[:2]
    f, spread = focal_from_squares(squares, np.array([(w - 1) / 2, (h - 1) / 2]))
    usable = FOCAL_RANGE[0] * max(h, w) <= f <= FOCAL_RANGE[1] * max(h, w) and spread <= MAX_FOCAL_SPREAD
    return f, spread, bool(usable)
