"""Square fiducial markers (ArUco and AprilTag dictionaries) through ``cv2.aruco``.

OpenCV's corner refinements are biased on 8-bit rendered or photographed images:
the marker's black border is encoded with the sRGB transfer curve, so the 50 %
crossing of the *encoded* intensity lies inside the true edge, and the corner
refiners (``SUBPIX``, ``CONTOUR``) pull corners a further fraction of a pixel into
the dark square. Measured on ``data/scenes/box_markers`` against the projected 3D
corners: ~0.5 px mean error, nearly all of it inward (0.57 px SUBPIX, 0.36 px
APRILTAG, 1.05 px CONTOUR). The ``"lines"`` refinement (0.03 px there) undoes the
sRGB curve (on the grey image: exact for the neutral black and white of markers),
locates each edge at sub-pixel precision along many
normal profiles (area-preserving: the integral of the normalised profile), fits a
line to each of the four edges, and intersects adjacent lines (the corners of a
projected square are the meets of its projected edges, H&Z §2.2).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from shadow.failure import Failed
from shadow.homography import fit_homography, transfer_error
from shadow.scene import Plane

from .checks import Domain, check, integer, one_of
from .features import to_gray
from .types import Markers

__all__ = [
    "ARUCO_DICTIONARIES",
    "APRILTAG_DICTIONARIES",
    "REFINEMENTS",
    "MarkerOptions",
    "detect_markers",
    "srgb_to_linear",
    "refine_corners_lines",
    "marker_correspondences",
    "plane_from_markers",
    "group_markers_by_plane",
]

ARUCO_DICTIONARIES: tuple[str, ...] = (
    "DICT_4X4_50", "DICT_4X4_100", "DICT_4X4_250", "DICT_4X4_1000",
    "DICT_5X5_50", "DICT_5X5_100", "DICT_5X5_250", "DICT_5X5_1000",
    "DICT_6X6_50", "DICT_6X6_100", "DICT_6X6_250", "DICT_6X6_1000",
    "DICT_7X7_50", "DICT_7X7_100", "DICT_7X7_250", "DICT_7X7_1000",
    "DICT_ARUCO_ORIGINAL", "DICT_ARUCO_MIP_36h12",
)
APRILTAG_DICTIONARIES: tuple[str, ...] = (
    "DICT_APRILTAG_16h5", "DICT_APRILTAG_25h9", "DICT_APRILTAG_36h10", "DICT_APRILTAG_36h11",
)
# Auto-detection tries the largest dictionary of each family (the small ones are
# their prefixes, so their ids are found too) and the AprilTag families.
AUTO_DICTIONARIES: tuple[str, ...] = (
    "DICT_4X4_1000", "DICT_5X5_1000", "DICT_6X6_1000", "DICT_7X7_1000",
    "DICT_ARUCO_ORIGINAL", "DICT_APRILTAG_36h11", "DICT_APRILTAG_25h9", "DICT_APRILTAG_36h10",
)
REFINEMENTS: tuple[str, ...] = ("lines", "subpix", "contour", "apriltag", "none")
_CV_REFINE = {
    "none": cv2.aruco.CORNER_REFINE_NONE,
    "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
    "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
    "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
}
# Profile extent across an edge, as fractions of the border width there: inward it must
# stay on the black border, outward on the white quiet zone (ArUco's minimum is 1 module).
# The first pass covers the detector's error (~1 px); later passes, centred on the fitted
# edges, integrate only FINE_HALFWIDTH_PX either side: the box-filtered, bilinearly
# sampled ramp is 1 px either side, and a shorter window integrates less noise. (Wider
# windows for blurred images were tried and did not help the `hard` scene.)
INNER_FRACTION = 0.6
OUTER_FRACTION = 0.6
FINE_HALFWIDTH_PX = 1.5
END_SAMPLES = 2
# CORNER_REFINE_APRILTAG reports corners with pixel *edges* at integers; shift to centres.
APRILTAG_OFFSET_PX = -0.5


@dataclass(frozen=True)
class MarkerOptions:
    """How to find and refine markers.

    Attributes:
        dictionary: a name from ``ARUCO_DICTIONARIES + APRILTAG_DICTIONARIES`` or ``"auto"``
            (try ``candidates`` and keep the one with the most detections, reported as the
            smallest standard ArUco dictionary holding the ids found, e.g. ``DICT_4X4_50``).
        candidates: dictionaries tried by ``"auto"``.
        refinement: one of ``REFINEMENTS``. ``"lines"`` starts from OpenCV's sub-pixel
            corners and refits them from the four edge lines on linear intensities.
        srgb: the image is sRGB-encoded (undo the transfer curve before edge fitting).
        edge_iterations: how often ``"lines"`` re-centres its profiles on the new edges.
    """

    dictionary: str = "auto"
    candidates: tuple[str, ...] = AUTO_DICTIONARIES
    refinement: str = "lines"
    srgb: bool = True
    edge_iterations: int = 2

    def __post_init__(self) -> None:
        valid = ARUCO_DICTIONARIES + APRILTAG_DICTIONARIES
        names = Domain(lambda v: len(v) > 0 and all(c in valid for c in v), f"non-empty names from {', '.join(valid)}")
        check(self, dictionary=one_of(("auto",) + valid), candidates=names, refinement=one_of(REFINEMENTS),
              edge_iterations=integer(1, 10))


def _srgb_curve(gray: np.ndarray) -> np.ndarray:
    c = np.asarray(gray, dtype=np.float32) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


_SRGB_LUT = _srgb_curve(np.arange(256, dtype=np.uint8))


def srgb_to_linear(gray: np.ndarray) -> np.ndarray:
    """Linear intensity in [0, 1] from an sRGB-encoded uint8 image (IEC 61966-2-1), float32.

    uint8 images look their 256 values up (the same numbers as the curve, 15x faster on
    a photo); other integer images go through the curve itself.
    """
    gray = np.asarray(gray)
    return _SRGB_LUT[gray] if gray.dtype == np.uint8 else _srgb_curve(gray)


def _median(x: np.ndarray) -> float:
    """``np.median`` of a short 1-D array, without its general machinery (the edge fits ask
    it ~8 times per marker edge): the middle value, or the mean of the middle two."""
    s = np.sort(x)
    n = len(s)
    return float(s[n // 2]) if n % 2 else float((s[n // 2 - 1] + s[n // 2]) / 2)


def _smallest_prefix(name: str, max_id: int) -> str:
    """The smallest ``DICT_NxN_K`` holding ids up to ``max_id`` (OpenCV's K = 50, 100, 250 are
    prefixes of K = 1000); other dictionaries are returned unchanged."""
    stem, _, count = name.rpartition("_")
    if not stem.startswith("DICT_") or "X" not in stem or not count.isdigit():
        return name
    for k in (50, 100, 250, 1000):
        if max_id < k and f"{stem}_{k}" in ARUCO_DICTIONARIES:
            return f"{stem}_{k}"
    return name


def _detect(gray: np.ndarray, names: tuple[str, ...], refinement: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per dictionary in ``names``: (M,) ids and (M, 4, 2) corners found with an OpenCV refinement.

    One ``detectMarkersMultiDict`` call: the candidate squares (adaptive thresholds and
    contours, most of the time) are found once and decoded against every dictionary,
    about 5x faster than a detector per dictionary and the same markers and corners
    (checked on every bundled view).
    """
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = _CV_REFINE[refinement]
    dictionaries = [cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)) for name in names]
    detector = cv2.aruco.ArucoDetector(dictionaries[0], params)
    if hasattr(detector, "detectMarkersMultiDict"):
        detector.setDictionaries(dictionaries)
        corners, ids, _, which = detector.detectMarkersMultiDict(gray)
    else:  # OpenCV before 4.12: one detector per dictionary, the same result
        corners, ids, which = [], [], []
        for k, dictionary in enumerate(dictionaries):
            found, found_ids, _ = cv2.aruco.ArucoDetector(dictionary, params).detectMarkers(gray)
            if found_ids is not None:
                corners += list(found)
                ids += list(np.ravel(found_ids))
                which += [k] * len(found)
    ids = np.zeros(0, np.int64) if ids is None else np.asarray(ids).ravel().astype(np.int64)
    which = np.zeros(0, np.int64) if which is None else np.asarray(which).ravel()
    corners = np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2)
    if refinement == "apriltag":
        corners = corners + APRILTAG_OFFSET_PX
    out = {}
    for k, name in enumerate(names):
        mine = np.nonzero(which == k)[0]
        order = mine[np.argsort(ids[mine], kind="stable")]
        out[name] = ids[order], corners[order]
    return out


def detect_markers(image: np.ndarray, options: MarkerOptions = MarkerOptions()) -> Markers | Failed:
    """Find square markers and their sub-pixel corners.

    Args:
        image: (H, W) or (H, W, 3) uint8 image (BGR or RGB: only luma is used).
        options: see :class:`MarkerOptions`.

    Returns:
        :class:`Markers` sorted by id, or :class:`Failed` when no marker is found.
    """
    gray = to_gray(image)
    names = options.candidates if options.dictionary == "auto" else (options.dictionary,)
    base = "subpix" if options.refinement == "lines" else options.refinement
    best_name, best_ids, best_corners = names[0], np.zeros(0, np.int64), np.zeros((0, 4, 2))
    for name, (ids, corners) in _detect(gray, tuple(names), base).items():
        if len(ids) > len(best_ids):
            best_name, best_ids, best_corners = name, ids, corners
    if options.dictionary == "auto":
        best_name = _smallest_prefix(best_name, int(best_ids.max(initial=0)))
    if len(best_ids) == 0:
        return Failed(f"no markers of {', '.join(names)} found in a {gray.shape[1]}x{gray.shape[0]} image")
    if options.refinement == "lines":
        linear = srgb_to_linear(gray) if options.srgb else gray.astype(np.float32) / 255.0
        bits = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, best_name)).markerSize
        # a quad with a side too short for its edge profiles resolves its border by ~1 px:
        # on photos that is a false marker (texture decoded as bits), and the line fit has nothing to fit
        keep = np.array([_refinable(c, bits) for c in best_corners], dtype=bool)
        if not keep.any():
            return Failed(f"{len(best_ids)} marker candidate(s) of {best_name} found in a {gray.shape[1]}x{gray.shape[0]} "
                          "image, all too small to be real markers (a side shorter than its edge profiles)")
        best_ids, best_corners = best_ids[keep], best_corners[keep]
        best_corners = np.stack([refine_corners_lines(linear, c, bits, options.edge_iterations) for c in best_corners])
    return Markers(best_ids, best_corners, best_name)


def _profile_extent(widths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(4,) inner and outer profile extents (px) of the first, uncentred edge fit."""
    return np.clip(INNER_FRACTION * widths, 1.0, 4.0), np.clip(OUTER_FRACTION * widths, 1.5, 4.0)


def _refinable(corners: np.ndarray, bits: int) -> bool:
    """Whether every edge of a (4, 2) quad is long enough for 3 profiles clear of its ends."""
    corners = np.asarray(corners, dtype=np.float64)
    if not np.all(np.isfinite(corners)):
        return False
    lengths = np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1)
    if lengths.min() < 1e-6:
        return False
    inner, outer = _profile_extent(_border_widths(corners, bits))
    if not np.all(np.isfinite(inner) & np.isfinite(outer)):
        return False
    return bool(np.all(lengths - 2.0 * (np.maximum(inner, outer) + 1.0) >= 1.0))


def _edge_profiles(linear: np.ndarray, p: np.ndarray, q: np.ndarray, outward: np.ndarray,
                   inner: float, outer: float, margin: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Intensity profiles across edge ``p -> q`` from ``-inner`` to ``+outer`` px along ``outward``.

    Returns (T, 2) base points every 0.5 px along the edge (``margin`` px clear of both
    ends), (S,) offsets at most 0.25 px apart, and (T, S) bilinear samples.
    """
    length = float(np.linalg.norm(q - p))
    ss = np.linspace(-inner, outer, int(np.ceil((inner + outer) / 0.25)) + 1)
    ts = np.arange(margin, length - margin + 1e-9, 0.5) if length > 2 * margin else np.zeros(0)
    if len(ts) == 0:  # an edge shorter than its margins: no profile (cv2.remap refuses an empty map)
        return np.zeros((0, 2)), ss, np.zeros((0, len(ss)), np.float32)
    u = (q - p) / length
    base = p + ts[:, None] * u
    maps = (base[:, None, :] + ss[None, :, None] * outward).astype(np.float32)
    vals = cv2.remap(linear, maps[..., 0], maps[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return base, ss, vals


def _fit_line(pts: np.ndarray) -> np.ndarray | None:
    """(3,) unit-normal line through (N, 2) points (total least squares, one MAD rejection pass)."""
    for _ in range(2):
        if len(pts) < 3:
            return None
        mean = pts.mean(axis=0)
        normal = np.linalg.svd(pts - mean, full_matrices=False)[2][1]
        dist = (pts - mean) @ normal
        mad = _median(np.abs(dist - _median(dist)))
        pts = pts[np.abs(dist) <= max(4.0 * 1.4826 * mad, 0.05)]
    if len(pts) < 3:
        return None
    mean = pts.mean(axis=0)
    normal = np.linalg.svd(pts - mean, full_matrices=False)[2][1]
    return np.array([normal[0], normal[1], -normal @ mean])


def _edge_line(linear: np.ndarray, p: np.ndarray, q: np.ndarray, centre: np.ndarray, inner: float,
               outer: float) -> np.ndarray | None:
    """(3,) line ``(a, b, c)``, ``a x + b y + c = 0`` with unit normal, of the dark-to-bright edge near ``p -> q``.

    The edge offset on each profile over ``[-inner, outer]`` is ``outer - integral(f)``
    for the profile ``f`` normalised to 0 inside (dark) and 1 outside (bright): exact for
    a step blurred by any symmetric kernel and for box-filtered pixels. ``module_px`` is
    the border's width across this edge: the inner end stays inside the black border,
    and profiles whose ends are not dark / bright (inner bits, occluders) are dropped.
    """
    length = float(np.linalg.norm(q - p))
    if not length > 2 * (max(inner, outer) + 1.0):  # too short for 3 profiles (or a degenerate quad)
        return None
    u = (q - p) / length
    outward = np.array([u[1], -u[0]])
    if np.dot(outward, (p + q) / 2 - centre) < 0:
        outward = -outward
    base, ss, vals = _edge_profiles(linear, p, q, outward, inner, outer, margin=max(inner, outer) + 1.0)
    if len(base) < 3:
        return None
    inner_end, outer_end = vals[:, :END_SAMPLES].mean(axis=1), vals[:, -END_SAMPLES:].mean(axis=1)
    # Dark and bright levels: first from percentiles (some inner ends may reach the
    # marker's white bits, some outer ends an occluder), then the medians of the ends
    # that are clearly dark / bright.
    lo, hi = np.percentile(inner_end, 10), np.percentile(outer_end, 90)
    for _ in range(2):
        if hi - lo < 0.05:
            return None
        clean = (inner_end < lo + 0.25 * (hi - lo)) & (outer_end > hi - 0.25 * (hi - lo))
        if clean.sum() < 3:
            return None
        lo, hi = _median(inner_end[clean]), _median(outer_end[clean])
    f = (vals - lo) / (hi - lo)  # no clipping: it would bias noisy profiles
    clean = (f[:, 0] < 0.25) & (f[:, -1] > 0.75)
    if clean.sum() < 3:
        return None
    offsets = outer - np.trapezoid(f[clean], ss, axis=1)
    return _fit_line(base[clean] + offsets[:, None] * outward)


def _border_widths(corners: np.ndarray, bits: int) -> np.ndarray:
    """(4,) width in px of the black border across each edge ``k -> k+1`` of a (4, 2) quad.

    The border is one module of a (bits + 2)-module square; across an edge its width is
    the distance to the opposite edge over (bits + 2), which foreshortening can make
    much smaller than the mean side over (bits + 2).
    """
    widths = np.empty(4)
    for k in range(4):
        p, q = corners[k], corners[(k + 1) % 4]
        with np.errstate(invalid="ignore", divide="ignore"):  # a zero-length edge: NaN, caught by the callers
            u = (q - p) / np.linalg.norm(q - p)
        opposite = 0.5 * (corners[(k + 2) % 4] + corners[(k + 3) % 4])
        widths[k] = abs(u[0] * (opposite - p)[1] - u[1] * (opposite - p)[0]) / (bits + 2)
    return widths


def refine_corners_lines(linear: np.ndarray, corners: np.ndarray, bits: int = 4, iterations: int = 2) -> np.ndarray:
    """Corners of one marker as the meets of its four fitted edge lines.

    Args:
        linear: (H, W) float32 linear intensity.
        corners: (4, 2) initial corners in contour order (within ~1 px).
        bits: marker grid size (4 for DICT_4X4_*); the border module is 1/(bits + 2) of a side.
        iterations: re-centre the edge profiles on the refined corners this often.

    Returns:
        (4, 2) refined corners; if an edge cannot be fitted (occluded, too small) or the
        fit moves a corner by more than half a module, the input corners are returned.
    """
    corners = np.asarray(corners, dtype=np.float64)
    start = corners
    for _ in range(iterations):
        widths = _border_widths(corners, bits)
        if not np.all(np.isfinite(widths)):  # a degenerate quad (two corners at one point)
            return start
        centre = corners.mean(axis=0)
        inner, outer = _profile_extent(widths)
        if corners is not start:  # re-centred: a short window covers the edge ramp with less noise
            inner, outer = np.minimum(inner, FINE_HALFWIDTH_PX), np.minimum(outer, FINE_HALFWIDTH_PX)
        lines = [_edge_line(linear, corners[k], corners[(k + 1) % 4], centre, inner[k], outer[k]) for k in range(4)]
        if any(line is None for line in lines):
            return start
        new = np.empty_like(corners)
        for k in range(4):
            x = np.cross(lines[k - 1], lines[k])
            if abs(x[2]) < 1e-12:
                return start
            new[k] = x[:2] / x[2]
        if np.max(np.linalg.norm(new - start, axis=1)) > max(1.5, 0.5 * widths.min()):
            return start  # a wild fit: keep the detector's corners
        corners = new
    return corners


def marker_correspondences(markers_a: Markers, markers_b: Markers) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
    """Corner correspondences from markers seen in both views.

    Args:
        markers_a, markers_b: markers of views A and B (same dictionary).

    Returns:
        (ids, xy_a, xy_b): 4K names ``m{id}_{k}`` and (4K, 2) pixels in A and B for the
        K marker ids present in both.
    """
    if markers_a.dictionary != markers_b.dictionary:
        raise ValueError(f"views use different dictionaries: {markers_a.dictionary} and {markers_b.dictionary}")
    common = np.intersect1d(markers_a.ids, markers_b.ids)
    ia = np.searchsorted(markers_a.ids, common)
    ib = np.searchsorted(markers_b.ids, common)
    names = tuple(f"m{i}_{k}" for i in common for k in range(4))
    return names, markers_a.corners[ia].reshape(-1, 2), markers_b.corners[ib].reshape(-1, 2)


def plane_from_markers(markers_a: Markers, markers_b: Markers, plane_id: str = "ground",
                       ids: tuple[int, ...] | None = None) -> Plane | Failed:
    """A :class:`shadow.scene.Plane` whose reference points are the shared marker corners.

    Args:
        markers_a, markers_b: markers of views A and B.
        plane_id: the plane's name.
        ids: use only these marker ids (the markers lying on this plane); None for all.

    Returns:
        The plane (point ids ``m{id}_{k}``, no regions), or :class:`Failed` with fewer than
        4 shared corners.
    """
    names, xy_a, xy_b = marker_correspondences(markers_a, markers_b)
    if ids is not None:
        keep = np.array([int(n[1:].split("_")[0]) in ids for n in names], dtype=bool)
        names = tuple(n for n, k in zip(names, keep) if k)
        xy_a, xy_b = xy_a[keep], xy_b[keep]
    if len(names) < 4:
        return Failed(f"{len(names)} marker corners seen in both views, a plane needs 4")
    return Plane(id=plane_id, point_ids=names, points_a=xy_a, points_b=xy_b)


def group_markers_by_plane(markers_a: Markers, markers_b: Markers, tol_px: float = 0.5) -> list[tuple[int, ...]]:
    """Marker ids seen in both views, grouped by the plane they lie on (largest group first).

    Agglomerative: start from one group per marker and repeatedly merge the two groups
    whose joint homography (normalised DLT on all their corners) has the smallest largest
    corner transfer error, while it is at most ``tol_px``. One marker's homography
    extrapolates poorly to distant markers; a joint fit does not, and markers on two
    different planes cannot share one.

    Args:
        markers_a, markers_b: markers of views A and B (same dictionary).
        tol_px: largest corner transfer error in B pixels for one plane (> 0). With the
            ``"lines"`` corners (~0.05 px) 0.5 px is generous.
    """
    if not tol_px > 0:
        raise ValueError(f"tol_px {tol_px!r} must be > 0")
    names, xy_a, xy_b = marker_correspondences(markers_a, markers_b)
    ids = [int(n[1:].split("_")[0]) for n in names[::4]]
    qa, qb = xy_a.reshape(-1, 4, 2), xy_b.reshape(-1, 4, 2)

    def residual(group: list[int]) -> float:
        H = fit_homography(qa[group].reshape(-1, 2), qb[group].reshape(-1, 2))
        if isinstance(H, Failed):
            return np.inf
        return float(transfer_error(H, qa[group].reshape(-1, 2), qb[group].reshape(-1, 2)).max())

    groups = [[k] for k in range(len(ids))]
    while len(groups) > 1:
        cost, i, j = min((residual(groups[i] + groups[j]), i, j)
                         for i in range(len(groups)) for j in range(i + 1, len(groups)))
        if cost > tol_px:
            break
        groups[i] = groups[i] + groups.pop(j)
    return sorted((tuple(sorted(ids[k] for k in g)) for g in groups), key=lambda g: (-len(g), g))
