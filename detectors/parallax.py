"""Dense planar parallax: each pixel's relative affine structure gamma, from block matching.

docs/geometry.md §2, §6b: with the base plane's homography ``H`` (own -> other) and the
other view's epipole ``e_other``, a scene point seen at ``x`` in the own view is seen at
``x_other ~ H x + gamma e_other``. Warp the other view onto the own one through ``H``
(``W(x) = other(H x)``): the point then appears at ``w ~ x - gamma e_own`` with
``e_own = -H^-1 e_other``. Every plane point stays put (gamma = 0), and every point off
the plane moves along its epipolar line, the line through ``e_own``, by an amount that
grows with its height over the plane (Irani & Anandan 1996, Sawhney 1994). So the
residual motion is one-dimensional, and a stereo matcher measures it:

1. both the own image and the warped other are resampled along the epipolar lines
   (:func:`epipolar_rectification`: rows are lines, columns the position along a line;
   polar about a finite epipole, parallel lines for one at infinity), with
   ``cv2.remap``;
2. ``cv2.StereoSGBM`` matches the rows both ways (the right-hand disparity from the
   mirrored pair), and a left-right check keeps the pixels whose two disparities agree;
3. each consistent disparity is a position ``w`` on the pixel's epipolar line, and
   ``gamma`` follows in closed form from ``w ~ x - gamma e_own``.

Dense flow was tried on these pairs and measured worse (a prototype on held-back scenes:
1-36 % forward-backward consistent on objects, smooth flow over occluded ground), so
the search is kept on the epipolar lines, where the geometry puts it.

The map has no value where the two views do not both see a surface (occlusions fail
the left-right check), where there is no texture to match, and near the epipole, where
parallax vanishes. :class:`GammaMap` carries a confidence with every value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from shadow.epipolar import parallax_px, relative_affine_structure
from shadow.failure import Failed
from shadow.projective import homogeneous, resampling
from shadow.sheet import EpipolarGrid, epipolar_grid, with_parallax_columns

from .options import DenseParallaxOptions

__all__ = ["DenseParallaxOptions", "GammaMap", "gamma_map",
           "gamma_from_positions", "orient_epipole", "GammaFace", "gamma_faces", "gamma_at_points", "inner_samples"]


@dataclass(frozen=True)
class GammaMap:
    """One view's dense plane parallax.

    Attributes:
        gamma: (H, W) float32 relative affine structure in the frame of the ``H`` and
            ``e_other`` given (positive on the side of the plane the oriented epipole
            says), NaN where nothing was measured.
        parallax_px: (H, W) float32 signed plane parallax along the epipolar line, pixels of
            the input (positive for gamma > 0), NaN where nothing was measured.
        confidence: (H, W) float32 in [0, 1]: left-right agreement times texture.
        e_other: (3,) the epipole the map was measured with (oriented as given).
        max_parallax_px: the largest parallax searched, input pixels.
        grid: the epipolar grid it was matched on (pixels of the input scaled by ``scale``).
        grid_gamma, grid_parallax_px, grid_confidence: the same per grid cell (parallax in
            grid pixels).
        scale: grid pixel = scale * (input pixel + 0.5) - 0.5.
    """

    gamma: np.ndarray
    parallax_px: np.ndarray
    confidence: np.ndarray
    e_other: np.ndarray
    max_parallax_px: float
    grid: EpipolarGrid
    grid_gamma: np.ndarray
    grid_parallax_px: np.ndarray
    grid_confidence: np.ndarray
    scale: float

    def pixel_maps(self, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """``(col, row)``: (H, W) float32 grid coordinates of each input pixel of an image of
        ``shape``, for ``cv2.remap`` from the grid. Kept per shape after the first call: the
        sheet reads several grids back into the image, and each call would take an
        ``arctan2`` and a ``hypot`` over every pixel (0.15 s at 1.3 MP)."""
        cache = self.__dict__.setdefault("_pixel_maps", {})  # a memo, not a field: no effect on equality
        key = tuple(int(n) for n in shape)
        if key not in cache:
            h, w = key
            ys, xs = np.mgrid[0:h, 0:w]
            xy = (np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float64) + 0.5) * self.scale - 0.5
            row, col = self.grid.coordinates(xy)
            cache[key] = (col.reshape(h, w).astype(np.float32), row.reshape(h, w).astype(np.float32))
        return cache[key]

    def off_plane(self, min_parallax_px: float, min_confidence: float = 0.5) -> np.ndarray:
        """(H, W) bool: confidently above the plane by at least ``min_parallax_px``."""
        with np.errstate(invalid="ignore"):
            return (self.parallax_px >= min_parallax_px) & (self.confidence >= min_confidence)



def gamma_from_positions(xy: np.ndarray, w: np.ndarray, e_own: np.ndarray) -> np.ndarray:
    """``gamma`` with ``w ~ x - gamma e_own`` for own pixels ``xy`` and their warped positions ``w`` (N, 2).

    ``w (1 - gamma e3) = x - gamma e12`` is linear in gamma: ``w - x = gamma (w e3 - e12)``,
    solved in least squares (exact on the epipolar line).
    """
    e = np.asarray(e_own, np.float64)
    a = w * e[2] - e[:2]
    aa = (a * a).sum(axis=1)
    return ((w - xy) * a).sum(axis=1) / np.where(aa > 0, aa, np.inf)


# Pixels this close to a silhouette's outline are not sampled by :func:`gamma_faces`:
# the matcher fattens outlines by about its window and its smoothness.
OUTLINE_MARGIN_PX = 2
# A sample is on a face when its gamma is within this many pixels of parallax of the
# face's plane (block matching at a block size of 1 is good to about half a pixel).
FACE_RESIDUAL_PX = 1.0
# A face holds at least this many samples, and this part of the object's.
FACE_MIN_SAMPLES = 30
FACE_MIN_FRACTION = 0.04
MAX_FACES = 6
# A point's face is the one whose samples come nearest it, measured to its this-many-th
# nearest sample (a stray inlier of a plane is not its face).
FACE_NEAREST_RANK = 5
# RANSAC draws its face hypotheses from at most this many of an object's samples.
RANSAC_SAMPLES = 4000


@dataclass(frozen=True)
class GammaFace:
    """A planar piece of a view's gamma map: ``gamma = coef . (x, y, 1)`` on ``xy`` (N, 2)."""

    coef: np.ndarray
    xy: np.ndarray

    def at(self, points: np.ndarray) -> np.ndarray:
        return np.c_[points, np.ones(len(points))] @ self.coef


def _plane_fit(data: np.ndarray) -> np.ndarray | None:
    """``(a, b, c)`` of ``gamma = a x + b y + c`` by least squares on rows ``(x, y, gamma)``; None
    when the points are collinear."""
    coef, _, rank, _ = np.linalg.lstsq(np.c_[data[:, :2], np.ones(len(data))], data[:, 2], rcond=None)
    return coef if rank == 3 and np.all(np.isfinite(coef)) else None


def _ransac_plane(data: np.ndarray, threshold: float) -> np.ndarray | None:
    """The affine ``gamma(x, y)`` most samples agree with, within ``threshold``.

    OpenCV's RANSAC for 2D affine maps (``cv2.estimateAffine2D``, minimal samples of
    three) does it: the map ``(x, y) -> (gamma / threshold, y)`` is affine, its second row
    is exact for every sample, so its reprojection error is the gamma residual in units
    of the threshold. Returns the samples' inlier mask, or None.
    """
    src = np.ascontiguousarray(data[:, :2])
    dst = np.ascontiguousarray(np.c_[data[:, 2] / threshold, data[:, 1]])
    M, inliers = cv2.estimateAffine2D(src, dst, method=cv2.RANSAC, ransacReprojThreshold=1.0, maxIters=2000,
                                      confidence=0.999, refineIters=0)
    if M is None or inliers is None:
        return None
    return inliers.ravel() > 0


def inner_samples(gmap: GammaMap, mask: np.ndarray, min_confidence: float = 0.5) -> np.ndarray:
    """(H, W) bool: the confident gamma samples of ``mask`` eroded by :data:`OUTLINE_MARGIN_PX`."""
    k = 2 * OUTLINE_MARGIN_PX + 1
    inner = cv2.erode(mask.astype(np.uint8), np.ones((k, k), np.uint8)) > 0
    with np.errstate(invalid="ignore"):
        return inner & (gmap.confidence >= min_confidence) & np.isfinite(gmap.gamma)


def gamma_faces(gmap: GammaMap, mask: np.ndarray, min_confidence: float = 0.5) -> list[GammaFace]:
    """The planar pieces of the gamma map over an object's silhouette ``mask``, largest first.

    On any plane in space gamma is an affine function of the pixel (docs/geometry.md
    §6b: ``gamma = v . (x, y, 1)``), so each flat face a view sees is one affine piece.
    They are found one after the other by RANSAC (:func:`_ransac_plane`) on the confident
    samples of the mask, eroded by :data:`OUTLINE_MARGIN_PX`; a sample is on a face within
    :data:`FACE_RESIDUAL_PX` of parallax (converted to gamma by the samples' own ratio of
    gamma to parallax), and each face is refitted by least squares on its samples.
    """
    ok = inner_samples(gmap, mask, min_confidence)
    with np.errstate(invalid="ignore"):
        big = ok & (np.abs(gmap.parallax_px) >= 2.0)
    if big.sum() < FACE_MIN_SAMPLES:
        return []
    threshold = FACE_RESIDUAL_PX * float(np.median(np.abs(gmap.gamma[big] / gmap.parallax_px[big])))
    ys, xs = np.nonzero(ok)
    centre = np.array([xs.mean(), ys.mean()])
    data = np.c_[xs - centre[0], ys - centre[1], gmap.gamma[ys, xs].astype(np.float64)]
    need = max(FACE_MIN_SAMPLES, int(FACE_MIN_FRACTION * len(data)))
    faces = []
    rng = np.random.default_rng(0)
    while len(data) >= need and len(faces) < MAX_FACES:
        # hypotheses from a subsample (a face needs few samples to be told from another);
        # the face is then every sample its refitted plane explains
        sub = data[rng.choice(len(data), RANSAC_SAMPLES, replace=False)] if len(data) > RANSAC_SAMPLES else data
        inliers = _ransac_plane(sub, threshold)
        if inliers is None or inliers.sum() < need * len(sub) / len(data):
            break
        coef = _plane_fit(sub[inliers])
        if coef is None:
            break
        inliers = np.abs(data[:, :2] @ coef[:2] + coef[2] - data[:, 2]) < threshold
        if inliers.sum() < need:
            break
        a, b, c = coef
        faces.append(GammaFace(np.array([a, b, c - a * centre[0] - b * centre[1]]), data[inliers, :2] + centre))
        data = data[~inliers]
    return faces


def gamma_at_points(faces: list[GammaFace], points: np.ndarray, radius_px: float,
                    min_samples: int = 15) -> np.ndarray:
    """(N,) each point's gamma on its own face: the one of ``faces`` (:func:`gamma_faces`) whose
    samples come nearest the point (:data:`FACE_NEAREST_RANK`), with at least ``min_samples``
    of them within ``radius_px``; NaN where none does.

    A silhouette vertex is where the matcher has nothing reliable (the outline), but it
    is a point of the faces around it, so its face's plane gives its gamma. A single
    local fit over several faces would cut off the convex corner it is asked about.
    """
    points = np.asarray(points, np.float64).reshape(-1, 2)
    out = np.full(len(points), np.nan)
    for i, p in enumerate(points):
        best, best_d = None, np.inf
        for face in faces:
            d = np.hypot(*(face.xy - p).T)
            if (d < radius_px).sum() < min_samples:
                continue
            rank = np.partition(d, FACE_NEAREST_RANK - 1)[FACE_NEAREST_RANK - 1]
            if rank < best_d:
                best, best_d = face, rank
        if best is not None:
            out[i] = best.at(p[None])[0]
    return out


def orient_epipole(H_ab: np.ndarray, e_b: np.ndarray, x_a: np.ndarray, x_b: np.ndarray,
                   min_parallax_px: float = 2.0) -> np.ndarray | None:
    """``e_b`` or ``-e_b``: the sign that gives the off-plane matches a positive median gamma
    (points stand on the cameras' side of the plane), or None without such matches."""
    x_a, x_b = np.asarray(x_a, float).reshape(-1, 2), np.asarray(x_b, float).reshape(-1, 2)
    if not len(x_a):
        return None
    off = parallax_px(H_ab, x_a, x_b) >= min_parallax_px
    if not off.any():
        return None
    gamma = relative_affine_structure(H_ab, e_b, x_a[off], x_b[off])
    return np.asarray(e_b, float) * (1.0 if np.median(gamma) >= 0 else -1.0)


def _search_range(H: np.ndarray, e_own: np.ndarray, rect: EpipolarGrid, x_own: np.ndarray, x_other: np.ndarray,
                  shape: tuple[int, int], options: DenseParallaxOptions) -> float:
    """The largest parallax to search, pixels of the matched images."""
    if options.max_parallax_px > 0:
        return float(options.max_parallax_px)
    if len(x_own):
        wh = homogeneous(x_other) @ np.linalg.inv(H).T
        ok = np.abs(wh[:, 2]) > 1e-12
        if ok.sum() >= 3:
            _, c_x = rect.coordinates(x_own[ok])
            _, c_w = rect.coordinates(wh[ok, :2] / wh[ok, 2:3])
            d = c_x - c_w
            if (d > 1).sum() >= 3:
                return float(np.percentile(d[d > 1], 99) * 1.25 + 8)
    return 0.25 * max(shape)


def _sgbm(n_disp: int, min_disp: int, options: DenseParallaxOptions, channels: int):
    bs = options.block_size
    return cv2.StereoSGBM.create(minDisparity=min_disp, numDisparities=n_disp, blockSize=bs,
                                 P1=8 * channels * bs * bs, P2=32 * channels * bs * bs, disp12MaxDiff=-1,
                                 uniquenessRatio=options.uniqueness, speckleWindowSize=100, speckleRange=2,
                                 mode=cv2.StereoSGBM_MODE_SGBM_3WAY)


def _consistent_disparity(left: np.ndarray, right: np.ndarray, n_disp: int, min_disp: int,
                          options: DenseParallaxOptions) -> tuple[np.ndarray, np.ndarray]:
    """Left disparity (float32, NaN where unmatched) and its left-right disagreement (pixels)."""
    matcher = _sgbm(n_disp, min_disp, options, 1 if left.ndim == 2 else left.shape[2])
    d_left = matcher.compute(left, right).astype(np.float32) / 16.0
    # the right view's disparity from the mirrored pair: for the mirrored right image as
    # the left, a match at column c' - d' is the original right pixel's match at c + d'
    d_right = matcher.compute(np.ascontiguousarray(right[:, ::-1]), np.ascontiguousarray(left[:, ::-1]))
    d_right = d_right[:, ::-1].astype(np.float32) / 16.0
    invalid = min_disp - 1
    d_left[d_left < invalid + 0.5] = np.nan
    d_right[d_right < invalid + 0.5] = np.nan
    rows, cols = d_left.shape
    c = np.arange(cols, dtype=np.float32)[None, :] - np.nan_to_num(d_left, nan=0.0)
    ci = np.clip(np.rint(c), 0, cols - 1).astype(np.int64)
    back = np.take_along_axis(d_right, ci, axis=1)
    disagreement = np.abs(d_left - back)
    disagreement[(c < 0) | (c > cols - 1)] = np.nan
    return d_left, disagreement


def _match_inside(inside: np.ndarray, disp: np.ndarray) -> np.ndarray:
    """Whether each cell's match (``disparity`` columns to the left in the other view) is inside it."""
    rows, cols = disp.shape
    c = np.rint(np.arange(cols)[None, :] - np.nan_to_num(disp, nan=0.0)).astype(np.int64)
    ok = (c >= 0) & (c < cols)
    return ok & np.take_along_axis(inside, np.clip(c, 0, cols - 1), axis=1)


def _texture(rect_gray: np.ndarray, block: int) -> np.ndarray:
    gx = np.abs(cv2.Sobel(rect_gray, cv2.CV_32F, 1, 0, ksize=3))
    k = max(block, 3)
    return cv2.blur(gx, (k, k))


def gamma_map(own: np.ndarray, other: np.ndarray, H: np.ndarray, e_other: np.ndarray,
              options: DenseParallaxOptions = DenseParallaxOptions(),
              matches: tuple[np.ndarray, np.ndarray] | None = None) -> GammaMap | Failed:
    """The own view's dense plane parallax (see the module docstring).

    Args:
        own, other: 8-bit images (grey or BGR) of the two views.
        H: (3, 3) the plane's homography own -> other.
        e_other: (3,) the other view's epipole (image of the own camera), oriented so
            that objects standing on the plane have gamma > 0 (:func:`orient_epipole`).
        matches: optional ``(x_own, x_other)`` matches (N, 2) that set the search range.

    Returns:
        The :class:`GammaMap` at ``own``'s size, or Failed with the reason.
    """
    H = np.asarray(H, np.float64)
    e_other = np.asarray(e_other, np.float64)
    h0, w0 = own.shape[:2]
    s = min(1.0, options.max_side / max(h0, w0))
    S = resampling(s)
    Hs = S @ H @ np.linalg.inv(S)
    es = S @ e_other  # no renormalisation: gamma keeps its value at the matching scale
    if s < 1.0:
        own_s = cv2.resize(own, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
        hs, ws = own_s.shape[:2]
        other_s = cv2.resize(other, (int(round(other.shape[1] * s)), int(round(other.shape[0] * s))),
                             interpolation=cv2.INTER_AREA)
    else:
        own_s, other_s, (hs, ws) = own, other, (h0, w0)
    e_own = -np.linalg.solve(Hs, es)
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    warped = cv2.warpPerspective(other_s, Hs, (ws, hs), flags=flags, borderMode=cv2.BORDER_CONSTANT)
    x_own, x_other = (np.empty((0, 2)), np.empty((0, 2))) if matches is None else matches
    x_own = (np.asarray(x_own, float).reshape(-1, 2) + 0.5) * s - 0.5
    x_other = (np.asarray(x_other, float).reshape(-1, 2) + 0.5) * s - 0.5
    probe = epipolar_grid((hs, ws), e_own, 0.0)
    if isinstance(probe, Failed):
        return probe
    probe = with_parallax_columns(probe, (hs, ws), e_own)
    reach = min(_search_range(Hs, e_own, probe, x_own, x_other, (hs, ws), options), 0.5 * max(hs, ws))
    n_disp = int(math.ceil((reach + options.below_px) / 16.0)) * 16
    min_disp = -int(math.ceil(options.below_px))
    rect = epipolar_grid((hs, ws), e_own, float(n_disp))
    if isinstance(rect, Failed):
        return rect
    rect = with_parallax_columns(rect, (hs, ws), e_own)
    r_own = cv2.remap(own_s, rect.map_x, rect.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    r_other = cv2.remap(warped, rect.map_x, rect.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    seen = cv2.warpPerspective(np.full(other_s.shape[:2], 255, np.uint8), Hs, (ws, hs),
                               flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP) == 255
    inside = cv2.remap(np.where(seen, 255, 0).astype(np.uint8), rect.map_x, rect.map_y, cv2.INTER_NEAREST,
                       borderMode=cv2.BORDER_CONSTANT) == 255
    disp, disagreement = _consistent_disparity(r_own, r_other, n_disp, min_disp, options)
    gray = r_own if r_own.ndim == 2 else cv2.cvtColor(r_own, cv2.COLOR_BGR2GRAY)
    texture = _texture(gray, options.block_size)
    with np.errstate(invalid="ignore"):
        conf = np.exp(-np.square(disagreement / options.lr_tolerance_px))
        conf = np.where(disagreement <= options.lr_tolerance_px, conf, 0.0)
        conf *= np.clip(texture / max(options.min_texture, 1e-6) - 0.5, 0.0, 1.0)
    conf = np.nan_to_num(conf, nan=0.0).astype(np.float32)
    conf[~inside | ~_match_inside(inside, disp)] = 0.0  # off either image: the matcher saw padding
    grid_gamma = _grid_gamma(rect, disp, e_own)
    gamma_s, par_s, conf_s = _back_to_image(rect, disp, conf, (hs, ws), e_own)
    if s < 1.0:
        size = (w0, h0)
        gamma = cv2.resize(gamma_s, size, interpolation=cv2.INTER_NEAREST)
        par = cv2.resize(par_s, size, interpolation=cv2.INTER_NEAREST) / s
        conf_full = cv2.resize(conf_s, size, interpolation=cv2.INTER_NEAREST)
    else:
        gamma, par, conf_full = gamma_s, par_s, conf_s
    return GammaMap(gamma, par, conf_full, e_other, reach / s, rect, grid_gamma, disp, conf, s)


def _grid_gamma(grid: EpipolarGrid, disp: np.ndarray, e_own: np.ndarray) -> np.ndarray:
    """Gamma of each grid cell from its disparity (NaN where none)."""
    rows, cols = disp.shape
    xy = np.stack([grid.map_x.ravel(), grid.map_y.ravel()], axis=1).astype(np.float64)
    col = np.broadcast_to(np.arange(cols, dtype=np.float64), (rows, cols)).ravel()
    d = disp.ravel().astype(np.float64)
    ok = np.isfinite(d)
    out = np.full(rows * cols, np.nan)
    out[ok] = gamma_from_positions(xy[ok], grid.positions(xy[ok], col[ok] - d[ok]), e_own)
    return out.reshape(rows, cols).astype(np.float32)


def _back_to_image(rect: EpipolarGrid, disp: np.ndarray, conf: np.ndarray, shape: tuple[int, int],
                   e_own: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gamma, parallax and confidence per image pixel from the rectified disparity (nearest sample)."""
    h, w = shape
    ys, xs = np.mgrid[0:h, 0:w]
    xy = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float64)
    row, col = rect.coordinates(xy)
    ri, ci = np.rint(row).astype(np.int64), np.rint(col).astype(np.int64)
    inside = (ri >= 0) & (ri < disp.shape[0]) & (ci >= 0) & (ci < disp.shape[1])
    d = np.full(len(xy), np.nan)
    c = np.zeros(len(xy))
    d[inside] = disp[ri[inside], ci[inside]]
    c[inside] = conf[ri[inside], ci[inside]]
    ok = np.isfinite(d)
    gamma = np.full(len(xy), np.nan)
    wpos = rect.positions(xy[ok], col[ok] - d[ok])
    gamma[ok] = gamma_from_positions(xy[ok], wpos, e_own)
    c[~ok] = 0.0
    return (gamma.reshape(h, w).astype(np.float32), d.reshape(h, w).astype(np.float32),
            c.reshape(h, w).astype(np.float32))


def occluder_sheet(gmap: GammaMap, min_parallax_px: float, max_gap_px: float, min_area_px: int = 40,
                   min_confidence: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """The grid cells that stand off the plane, with gamma: ``(occluder, gamma)`` (grid-shaped).

    A cell is an occluder when its match is confident and its parallax is at least
    ``min_parallax_px`` (grid pixels). Between two occluder cells of a row at most
    ``max_gap_px`` apart, cells without a confident match (a textureless face, a
    specularity) are filled by linear interpolation of gamma along the row, unless their
    own disparity puts them on the plane: a gap of the plane seen between two parts of
    an object stays a gap. Specks (an opening by 3 x 3, then components of fewer than
    ``min_area_px`` cells) are matching noise, not objects: each would cast a shadow.
    Holes of a few lines are closed (:func:`_closed_across_lines`).
    """
    par, conf, gamma = gmap.grid_parallax_px, gmap.grid_confidence, gmap.grid_gamma
    with np.errstate(invalid="ignore"):
        occ = (conf >= min_confidence) & (par >= min_parallax_px) & np.isfinite(gamma)
        plane_like = np.abs(par) < min_parallax_px
    rows, cols = occ.shape
    idx = np.broadcast_to(np.arange(cols), (rows, cols))
    last = np.maximum.accumulate(np.where(occ, idx, -1), axis=1)        # previous occluder column
    nxt = np.minimum.accumulate(np.where(occ, idx, cols)[:, ::-1], axis=1)[:, ::-1]  # next one
    gap = (~occ) & (last >= 0) & (nxt < cols) & (nxt - last <= max_gap_px) & ~plane_like
    out = np.where(occ, gamma, np.nan).astype(np.float32)
    r, c = np.nonzero(gap)
    if len(r):
        a, b = last[r, c], nxt[r, c]
        t = (c - a) / np.maximum(b - a, 1)
        out[r, c] = (1 - t) * gamma[r, a] + t * gamma[r, b]
    keep = _without_specks(occ | gap, min_area_px)
    out[~keep] = np.nan
    return _closed_across_lines(keep, out)


# Cells of one surface left unmatched between neighbouring lines (a row the matcher lost)
# are closed over this many lines (rows) and cells (columns); their gamma is the mean of
# the sheet's cells around them.
CLOSE_ROWS, CLOSE_COLS = 5, 3


def _closed_across_lines(occ: np.ndarray, gamma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The sheet with holes of a few lines closed (``cv2.morphologyEx``), gamma filled by the
    mean of the known cells in the closing's window. Each line is matched on its own, so a
    line whose match failed leaves a streak of light through a solid surface."""
    kernel = np.ones((CLOSE_ROWS, CLOSE_COLS), np.uint8)
    closed = cv2.morphologyEx(occ.astype(np.uint8), cv2.MORPH_CLOSE, kernel) > 0
    new = closed & ~occ
    if not new.any():
        return occ, gamma
    known = np.where(occ, gamma, 0.0).astype(np.float32)
    total = cv2.blur(known, (CLOSE_COLS, CLOSE_ROWS))
    count = cv2.blur(occ.astype(np.float32), (CLOSE_COLS, CLOSE_ROWS))
    fill = new & (count > 0)
    out = gamma.copy()
    out[fill] = total[fill] / count[fill]
    return occ | fill, out


def _without_specks(mask: np.ndarray, min_area_px: int) -> np.ndarray:
    opened = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(opened, connectivity=8)
    big = np.zeros(n, bool)
    big[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_area_px
    return big[labels] & mask
