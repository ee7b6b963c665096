"""Plane regions and object silhouettes from the photometric consistency of plane warps.

A pixel ``x`` of A on plane k shows the same scene point as ``H_k x`` in B, so A and B
warped by ``H_k`` agree there (:func:`plane_evidence`). Where no plane explains A,
the pixel is either

* on an object in A (its parallax moves it off ``H_k x`` in B), or
* plane in A that an object hides in B (an occlusion region).

The two cases come in pairs: ``x`` is an occlusion region of A exactly when ``H x``
is object in B, and ``x`` is object in A with ``H x`` plane in B otherwise. So each
unexplained pixel is decided by asking which of the two pixels, ``x`` in A or ``H x``
in B, looks more like the plane (:func:`plane_likeness`: a colour-and-texture
histogram of the confirmed plane pixels against the unexplained ones). The decided
object pixels then seed ``cv2.grabCut`` (Rother et al. 2004), which fills object
parts whose colour agrees in both views, so the warps cannot see them, and the
confirmed, textured plane pixels are its certain background.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.ndimage import binary_fill_holes

from .masks import window
from .options import RegionOptions
from .parallel import per_view

__all__ = ["RegionOptions", "PlaneEvidence", "warp_into", "plane_evidence", "plane_likeness", "layer_seeds", "object_masks",
           "recut_outline", "local_texture", "dilated", "closed", "ring_around", "plane_around", "exposure_gains",
           "with_gains", "saturated_fraction"]


@dataclass(frozen=True)
class PlaneEvidence:
    """How well the planes explain each pixel of A.

    Attributes:
        diff: (H, W) float32, the smallest blurred colour difference over the planes
            (max over channels, levels); inf where no plane maps the pixel into B.
        label: (H, W) int8, the plane with that smallest difference (-1: none maps it).
        confirmed: (H, W) bool, textured pixels that a plane explains (diff, NCC).
        unexplained: (H, W) bool, pixels no plane explains.
    """

    diff: np.ndarray
    label: np.ndarray
    confirmed: np.ndarray
    unexplained: np.ndarray


def warp_into(image_b: np.ndarray, H_ab: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """B resampled at ``H_ab x`` for every pixel x of A, and where that lies inside B.

    Returns:
        ``(warped, valid)``: like ``image_b`` but of A's ``shape``; (H, W) bool.
    """
    h, w = shape
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    warped = cv2.warpPerspective(image_b, H_ab, (w, h), flags=flags, borderMode=cv2.BORDER_REPLICATE)
    ones = np.full(image_b.shape[:2], 255, np.uint8)
    valid = cv2.warpPerspective(ones, H_ab, (w, h), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP) == 255
    return warped, valid


# Pixels darker or brighter than these levels (in either view) say little about the
# exposure: noise and clipping. Fewer usable pixels than MIN_EXPOSURE_PIXELS give no estimate.
EXPOSURE_LEVELS = (20, 235)
MIN_EXPOSURE_PIXELS = 1000
# The gains are measured on images reduced to about this many pixels: they are global.
EXPOSURE_PIXELS = 40_000


def exposure_gains(image_a: np.ndarray, image_b: np.ndarray, H_ab: np.ndarray) -> np.ndarray:
    """(C,) per-channel gains ``g`` with ``A(x) ~ g * B(H x)``: how much brighter A was exposed.

    Two photos of a pair rarely share their exposure and white balance: a phone sets
    both per shot, and a gain of 1.1 on B alone made the plane-consistency test reject
    the floor and the run fail. A camera's exposure and white balance scale each
    channel's linear intensity, and a power-law encoding keeps them gains on the 8-bit
    values. Each channel's gain is the median of ``log A(x) / B(Hx)`` over the pixels
    that the plane ``H_ab`` maps into B and that are neither dark nor saturated in any
    channel (:data:`EXPOSURE_LEVELS`), on both images shrunk to about
    :data:`EXPOSURE_PIXELS` pixels (``cv2.INTER_AREA``, which averages the noise too):
    the plane's own pixels agree up to the gain, and the objects' pixels, displaced by
    their parallax, are a minority. Ones when fewer than :data:`MIN_EXPOSURE_PIXELS`
    pixels are usable.
    """
    if image_a.shape[2:] != image_b.shape[2:]:
        raise ValueError(f"images of {image_a.shape[2:] or 1} and {image_b.shape[2:] or 1} channels have no common gains")
    a_small, b_small = (_reduced(im, EXPOSURE_PIXELS) for im in (image_a, image_b))
    H_small = _rescaling(image_b, b_small) @ H_ab @ np.linalg.inv(_rescaling(image_a, a_small))
    warped, valid = warp_into(b_small, H_small, a_small.shape[:2])
    lo, hi = EXPOSURE_LEVELS
    channels = _channels(a_small)
    within = [cv2.inRange(x, (lo + 1,) * channels, (hi - 1,) * channels) > 0 for x in (a_small, warped)]  # every channel
    usable = valid & within[0] & within[1]
    if usable.sum() < MIN_EXPOSURE_PIXELS:
        return np.ones(channels)
    a, b = (x.reshape(x.shape[0], x.shape[1], channels).astype(np.float32) for x in (a_small, warped))
    return np.exp(np.median(np.log(a[usable] / b[usable]), axis=0)).astype(np.float64)


def _channels(image: np.ndarray) -> int:
    return 1 if image.ndim == 2 else image.shape[2]


def _reduced(image: np.ndarray, pixels: int) -> np.ndarray:
    """``image`` shrunk by area by the whole factor that leaves about ``pixels`` pixels (a whole
    factor averages whole blocks, 3x faster than any other), or itself when it has no more."""
    h, w = image.shape[:2]
    f = max(1, round(float(np.sqrt(h * w / pixels))))
    if f == 1:
        return image
    return cv2.resize(image, (max(1, w // f), max(1, h // f)), interpolation=cv2.INTER_AREA)


def _rescaling(image: np.ndarray, resized: np.ndarray) -> np.ndarray:
    """The 3x3 map from ``image``'s pixels to ``resized``'s (pixel centres at integers)."""
    sx, sy = resized.shape[1] / image.shape[1], resized.shape[0] / image.shape[0]
    return np.array([[sx, 0, 0.5 * sx - 0.5], [0, sy, 0.5 * sy - 0.5], [0, 0, 1.0]])


def with_gains(image: np.ndarray, gains: np.ndarray) -> np.ndarray:
    """A uint8 ``image`` with each channel scaled by its gain (rounded, clipped at 255), by lookup tables."""
    channels = _channels(image)
    if image.dtype != np.uint8 or len(gains) != channels:
        raise ValueError(f"with_gains needs a uint8 image and one gain per channel, got {image.dtype} with "
                         f"{channels} channel(s) and {len(gains)} gain(s)")
    lut = np.clip(np.rint(np.arange(256.0)[:, None] * np.asarray(gains, np.float64)[None]), 0, 255).astype(np.uint8)
    return cv2.LUT(image, lut[:, 0] if image.ndim == 2 else lut.reshape(1, 256, channels))


def saturated_fraction(image: np.ndarray) -> float:
    """The fraction of a uint8 image's pixels with some channel at 255."""
    below = cv2.inRange(image, (0,) * _channels(image), (254,) * _channels(image))
    return 1.0 - float(np.count_nonzero(below)) / below.size


def _box(x: np.ndarray, r: int) -> np.ndarray:
    return cv2.boxFilter(x, -1, (2 * r + 1, 2 * r + 1), borderType=cv2.BORDER_REFLECT)


def _window_stats(gray: np.ndarray, r: int) -> tuple[np.ndarray, np.ndarray]:
    mean = _box(gray, r)
    return mean, np.maximum(_box(gray * gray, r) - mean * mean, 0.0)


def local_texture(image: np.ndarray, radius: int = 3) -> np.ndarray:
    """(H, W) float32: the standard deviation of the grey levels in each pixel's (2r+1)^2 window."""
    return np.sqrt(_window_stats(_gray(image), radius)[1])


def _gray(image: np.ndarray) -> np.ndarray:
    return (cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image).astype(np.float32)


def plane_evidence(image_a: np.ndarray, image_b: np.ndarray, homographies: list[np.ndarray],
                   options: RegionOptions = RegionOptions()) -> PlaneEvidence:
    """Which plane, if any, explains each pixel of A (module docstring).

    Args:
        image_a, image_b: (H, W, 3) or (H, W) uint8 images (any sizes).
        homographies: per plane, (3, 3) A -> B.
        options: see :class:`RegionOptions`.
    """
    shape = image_a.shape[:2]
    r = options.ncc_radius
    gray_a = _gray(image_a)
    mean_a, var_a = _window_stats(gray_a, r)
    blur_a = cv2.GaussianBlur(image_a.astype(np.float32), (0, 0), options.blur_sigma)
    diff = np.full(shape, np.inf, np.float32)
    ncc = np.full(shape, -1.0, np.float32)
    label = np.full(shape, -1, np.int8)
    for k, H in enumerate(homographies):
        warped, valid = warp_into(image_b, H, shape)
        d = cv2.absdiff(blur_a, cv2.GaussianBlur(warped.astype(np.float32), (0, 0), options.blur_sigma))
        d = _channel_max(d)
        d[~valid] = np.inf
        gray_b = _gray(warped)
        mean_b, var_b = _window_stats(gray_b, r)
        c = (_box(gray_a * gray_b, r) - mean_a * mean_b) / np.sqrt(np.maximum(var_a * var_b, 1e-6))
        c[~valid] = -1.0
        better = d < diff
        np.copyto(diff, d, where=better)
        np.copyto(label, np.int8(k), where=better)
        np.maximum(ncc, c, out=ncc)
    texture = np.sqrt(var_a)
    confirmed = (ncc > options.min_ncc) & (texture > options.min_texture) & (diff < options.plane_diff)
    unexplained = np.isfinite(diff) & (diff > options.diff_threshold)
    return PlaneEvidence(diff, label, confirmed, unexplained)


def _channel_max(values: np.ndarray) -> np.ndarray:
    """(H, W) the largest of each pixel's channels; numpy's ``max(axis=2)`` over 3 strided
    channels took 20 ms on an 800x600 image, this 1 ms."""
    if values.ndim == 2:
        return values
    out = values[..., 0].copy()
    for c in range(1, values.shape[2]):
        np.maximum(out, values[..., c], out=out)
    return out


# The appearance histogram: bins per Lab channel, and texture levels (local deviation
# below 2, 5, 10 grey levels, and above).
APPEARANCE_BINS = 12
TEXTURE_LEVELS = 4


def _appearance_cells(bins: int = APPEARANCE_BINS) -> int:
    """How many cells :func:`_appearance_index` has with ``bins`` per colour channel."""
    return bins ** 3 * TEXTURE_LEVELS


def _appearance_index(image: np.ndarray, bins: int = APPEARANCE_BINS) -> np.ndarray:
    """(H, W) histogram cell of each pixel (uint16, or uint32 for more than 25 bins): quantised
    Lab colour and local texture."""
    colour = image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    lab = cv2.cvtColor(cv2.GaussianBlur(colour, (0, 0), 1.0), cv2.COLOR_BGR2LAB)
    cell = np.uint16 if _appearance_cells(bins) <= 1 << 16 else np.uint32  # room for every cell (bins <= 25 in uint16)
    q = cv2.LUT(lab, _bin_lut(bins)).astype(cell)  # each channel's bin, level * bins // 256
    deviation = np.sqrt(_window_stats(_gray(colour), 2)[1])
    tex = (deviation >= 2.0).astype(cell) + (deviation >= 5.0) + (deviation >= 10.0)
    return ((q[..., 0] * bins + q[..., 1]) * bins + q[..., 2]) * TEXTURE_LEVELS + tex


def _bin_lut(bins: int) -> np.ndarray:
    return (np.arange(256) * bins // 256).astype(np.uint8)


def plane_likeness(image: np.ndarray, plane: np.ndarray, other: np.ndarray) -> np.ndarray:
    """(H, W) float32 log-ratio of how often each pixel's appearance occurs on the plane vs elsewhere.

    Args:
        image: the image.
        plane: (H, W) bool, confirmed plane pixels.
        other: (H, W) bool, pixels no plane explains (objects and occlusion regions).
    """
    idx = _appearance_index(image)
    n = _appearance_cells()
    hp = np.bincount(idx[plane], minlength=n) + 1.0
    ho = np.bincount(idx[other], minlength=n) + 1.0
    ratio = np.log(hp / hp.sum()) - np.log(ho / ho.sum())
    return ratio.astype(np.float32)[idx]


def _seeded_grabcut(colour: np.ndarray, mask: np.ndarray, iterations: int) -> tuple[np.ndarray, np.ndarray]:
    """``cv2.grabCut`` from a label mask (updated in place), independent of what ran before.

    grabCut seeds its colour models by k-means on OpenCV's global RNG, so every cut
    reseeds it first. Returns the learned background and object colour models.
    """
    bgd, fgd = np.zeros((1, 65)), np.zeros((1, 65))
    cv2.setRNGSeed(0)
    cv2.grabCut(np.ascontiguousarray(colour), mask, None, bgd, fgd, iterations, cv2.GC_INIT_WITH_MASK)
    return bgd, fgd


def _colour_models(colour: np.ndarray, mask: np.ndarray, iterations: int,
                   scale: float) -> tuple[np.ndarray, np.ndarray] | None:
    """grabCut's background and object colour models, learned on the whole image resized by ``scale``.

    ``iterations`` rounds of grabCut at that size (colour models and cut, alternately);
    None if the resized labels lose every object or every background pixel.
    """
    h, w = mask.shape
    small = (max(1, int(round(w * scale))), max(1, int(round(h * scale))))
    labels = cv2.resize(mask, small, interpolation=cv2.INTER_NEAREST) if scale < 1.0 else mask.copy()
    fg_like = (labels == cv2.GC_FGD) | (labels == cv2.GC_PR_FGD)
    if fg_like.all() or not fg_like.any():
        return None
    image = cv2.resize(colour, small, interpolation=cv2.INTER_AREA) if scale < 1.0 else colour
    return _seeded_grabcut(image, labels, iterations)


def _grabcut(image: np.ndarray, sure_fg: np.ndarray, sure_bg: np.ndarray, iterations: int,
             reach_px: int, scale: float = 1.0, model_scale: float = 0.35) -> np.ndarray:
    """Objects grown from ``sure_fg``: the pixels within ``reach_px`` of it are probably object,
    the others undecided (probably background) unless ``sure_bg``.

    At ``scale`` 1 the colour models are learned over the whole image resized by
    ``model_scale`` (:func:`_colour_models`), and one graph cut with those models
    frozen (``cv2.GC_EVAL_FREEZE_MODEL``) then labels the full-resolution pixels in
    the window ``reach_px`` beyond the probable-object band: the outline is cut at
    full resolution, but learning runs on ``model_scale**2`` of the pixels and the
    cut on the objects' window only. On the bundled scenes this is 3x faster than
    grabCut on the whole full-size image, and its masks differ from that by 5-100 px
    per view (BENCHMARKS.md §7e). Nothing beyond the window (about ``2 * reach_px``
    from the seeds) can join an object.

    With ``scale`` < 1 the whole cut runs on a resized copy (``cv2.INTER_AREA``), its
    result is resized back and its outline recut at full resolution
    (:func:`_refine_band`); the seeds keep their full-resolution pixels.
    """
    colour = image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    mask = np.full(sure_fg.shape, cv2.GC_PR_BGD, np.uint8)
    near = dilated(sure_fg, reach_px)
    mask[near] = cv2.GC_PR_FGD
    mask[sure_bg] = cv2.GC_BGD
    mask[sure_fg] = cv2.GC_FGD
    if not (mask == cv2.GC_FGD).any() or not (mask == cv2.GC_BGD).any():
        return sure_fg.copy()
    h, w = sure_fg.shape
    if scale < 1.0:
        small = (max(1, int(round(w * scale))), max(1, int(round(h * scale))))
        mask = cv2.resize(mask, small, interpolation=cv2.INTER_NEAREST)
        _seeded_grabcut(cv2.resize(colour, small, interpolation=cv2.INTER_AREA), mask, iterations)
        fg = (mask == cv2.GC_FGD) | (mask == cv2.GC_PR_FGD)
        fg = cv2.resize(fg.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR) > 0.5
        fg = _refine_band(colour, fg, sure_fg, sure_bg, band_px=int(np.ceil(2.0 / scale)))
        return (fg | sure_fg) & ~sure_bg
    models = _colour_models(colour, mask, iterations, model_scale)
    if models is None:  # the seeds vanish at the models' size: learn at full size
        models = _colour_models(colour, mask, iterations, 1.0)
    rows, cols = window(near, reach_px)
    labels = np.ascontiguousarray(mask[rows, cols])
    cv2.grabCut(np.ascontiguousarray(colour[rows, cols]), labels, None, *models, 1, cv2.GC_EVAL_FREEZE_MODEL)
    fg = np.zeros((h, w), bool)
    fg[rows, cols] = (labels == cv2.GC_FGD) | (labels == cv2.GC_PR_FGD)
    return (fg | sure_fg) & ~sure_bg


def _refine_band(colour: np.ndarray, fg: np.ndarray, sure_fg: np.ndarray, sure_bg: np.ndarray,
                 band_px: int, iterations: int = 2) -> np.ndarray:
    """A coarse mask's outline recut at full resolution, in a band of ``band_px`` about it.

    The cut runs on the crop around the band only, with the mask's inside as certain
    object and the outside beyond the band as certain background: its colour models
    are local to the objects, which is what an outline needs.
    """
    k = np.ones((2 * band_px + 1, 2 * band_px + 1), np.uint8)
    inside = cv2.erode(fg.astype(np.uint8), k) > 0
    outside = ~(cv2.dilate(fg.astype(np.uint8), k) > 0)
    if not inside.any() or outside.all():
        return fg
    mask = np.where(fg, cv2.GC_PR_FGD, cv2.GC_PR_BGD).astype(np.uint8)
    mask[inside | sure_fg] = cv2.GC_FGD
    mask[outside | sure_bg] = cv2.GC_BGD
    rows, cols = window(~outside, 4 * band_px)
    crop = np.ascontiguousarray(mask[rows, cols])
    if not (crop == cv2.GC_BGD).any() or not (crop == cv2.GC_FGD).any():
        return fg
    _seeded_grabcut(colour[rows, cols], crop, iterations)
    out = fg.copy()
    out[rows, cols] = (crop == cv2.GC_FGD) | (crop == cv2.GC_PR_FGD)
    return out


def recut_outline(image: np.ndarray, mask: np.ndarray, band_px: int, iterations: int = 2) -> np.ndarray:
    """(H, W) bool: one object's silhouette ``mask`` recut by colour alone within ``band_px`` of its outline.

    The object step takes the plane-confirmed pixels as certain background, but an
    object's foot has too little parallax for the warp to tell it from its plane: the
    masks stop 4-9 px above the contact (BENCHMARKS.md §7b). In a band about the
    outline nothing is certain here, and the cut's colour models are learned on the
    crop around this one object (:func:`_refine_band`), so the foot is decided by the
    object's colour against the floor's right beside it. Pixels more than ``band_px``
    outside the mask stay background, so the outline moves by at most that.
    """
    if band_px < 1 or not mask.any():
        return mask.copy()
    colour = image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    none = np.zeros(mask.shape, bool)
    return _refine_band(colour, mask, none, none, band_px, iterations)


def _components(mask: np.ndarray, min_area: float) -> np.ndarray:
    """(H, W) int32 labels 1..K of the hole-filled components of at least ``min_area`` px."""
    opened = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, np.ones((5, 5), np.uint8))
    n, lab, stats, _ = cv2.connectedComponentsWithStats(opened, connectivity=8)
    out = np.zeros(mask.shape, np.int32)
    order = sorted((i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] >= min_area),
                   key=lambda i: -stats[i, cv2.CC_STAT_AREA])
    for k, i in enumerate(order, start=1):
        x, y, w, h = stats[i, :4]
        # Holes are what the outside cannot reach: on the component's box padded by a free
        # pixel, the same as on the whole image, and objects are small beside it.
        box = np.s_[y:y + h, x:x + w]
        filled = binary_fill_holes(np.pad(lab[box] == i, 1))[1:-1, 1:-1]
        out[box][filled & (out[box] == 0)] = k
    return out


def layer_seeds(image_a: np.ndarray, image_b: np.ndarray, layers: list[np.ndarray], planes: PlaneEvidence,
                options: RegionOptions = RegionOptions()) -> np.ndarray:
    """(H, W) int8: the object layer that explains each pixel of A better than every plane, else -1.

    A layer is a homography fitted to an object seen over a small range of depths
    (``pipeline.planes.split_layers``): where it warps B onto A (confirmed, textured) and
    no plane does as well, the pixel is on that object, even where the planes'
    differences alone leave it undecided.
    """
    if not len(layers):
        return np.full(image_a.shape[:2], -1, np.int8)
    ev = plane_evidence(image_a, image_b, list(layers), options)
    return np.where(ev.confirmed & (ev.diff < planes.diff) & ~planes.confirmed, ev.label, -1).astype(np.int8)


# A component of a layer's cut is part of that layer's object when at least this fraction
# of it is the layer's seeds (0.34-0.53 for the three pieces of Middlebury's motorcycle,
# 0.13-0.14 for shelf boxes behind it); all such components are one object.
LAYER_FRACTION = 0.25


# A layer's seeds cover its object densely but in strands (each is where the layer's depth
# is within a pixel of the object's); closing joins them into the object's silhouette.
LAYER_CLOSE_PX = 15


def dilated(mask: np.ndarray, radius: int) -> np.ndarray:
    """``mask`` grown by ``radius`` px (an ellipse, ``cv2.dilate``).

    Only the window ``radius`` px about the mask's pixels can change, so the dilation
    runs on that crop: the same pixels, and objects are small beside the image.
    """
    out = np.zeros(mask.shape, bool)
    if not mask.any():
        return out
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    rows, cols = window(mask, radius)
    out[rows, cols] = cv2.dilate(mask[rows, cols].astype(np.uint8), kernel) > 0
    return out


def closed(mask: np.ndarray, size: int) -> np.ndarray:
    """``mask`` closed with a ``size`` px ellipse (``cv2.morphologyEx``)."""
    if not mask.any():
        return mask
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
    return cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, kernel) > 0


def object_masks(image_a: np.ndarray, image_b: np.ndarray, homographies: list[np.ndarray],
                 options: RegionOptions = RegionOptions(),
                 layers: list[np.ndarray] = ()) -> tuple[np.ndarray, np.ndarray, PlaneEvidence, PlaneEvidence]:
    """Object silhouettes in both views: what no plane explains, less the occlusion regions.

    Args:
        image_a, image_b: uint8 images.
        homographies: per plane, (3, 3) A -> B.
        options: see :class:`RegionOptions`.
        layers: per object layer, (3, 3) A -> B: its pixels seed objects too (:func:`layer_seeds`).

    Returns:
        ``(labels_a, labels_b, evidence_a, evidence_b)``: (H, W) int32 object labels
        (0: none, 1..K largest first, per view and not matched across views), and
        each view's :class:`PlaneEvidence`.
    """
    inverse = [np.linalg.inv(H) for H in homographies]

    def evidence(image, other, Hs, layer_Hs):
        ev = plane_evidence(image, other, Hs, options)
        return ev, plane_likeness(image, ev.confirmed, ev.unexplained), layer_seeds(image, other, layer_Hs, ev, options)

    # the views are independent until each needs the other's likeness: each runs in its own thread
    (ev_a, like_a, layer_a), (ev_b, like_b, layer_b) = per_view(
        evidence, (image_a, image_b, homographies, list(layers)),
        (image_b, image_a, inverse, [np.linalg.inv(L) for L in layers]))
    labels = per_view(lambda *v: _view_objects(*v, options, len(layers)),
                      (image_a, ev_a, like_a, like_b, layer_a, homographies),
                      (image_b, ev_b, like_b, like_a, layer_b, inverse))
    return labels[0], labels[1], ev_a, ev_b


def _view_objects(image: np.ndarray, ev: PlaneEvidence, like: np.ndarray, other_like: np.ndarray, layer: np.ndarray,
                  Hs: list[np.ndarray], options: RegionOptions, n_layers: int) -> np.ndarray:
    """(H, W) int32 object labels of one view (:func:`object_masks`): its seeds, certain
    background and graph cut, and its layers' objects."""
    shape = image.shape[:2]
    seed = layer >= 0
    occluded = np.zeros(shape, bool)
    for k, H in enumerate(Hs):
        mine = ev.unexplained & (ev.label == k)
        there, valid = warp_into(other_like, H, shape)
        obj = mine & valid & (like < there)
        seed |= obj
        occluded |= mine & valid & ~obj
    seed = cv2.erode(seed.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    near = dilated(seed, options.grow_px)
    unlike = near & ~ev.confirmed & ~occluded & (cv2.GaussianBlur(like, (0, 0), 2.0) < options.unlike_below)
    seed |= cv2.erode(unlike.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    sure_bg = (ev.confirmed | occluded) & ~seed
    if options.bg_margin_px:
        sure_bg &= ~dilated(seed, options.bg_margin_px)
    fg = _grabcut(image, seed, sure_bg, options.grabcut_iterations, options.grow_px, options.grabcut_scale,
                  options.grabcut_model_scale)
    min_area = options.min_object_fraction * shape[0] * shape[1]
    if not n_layers:
        return _components(fg, min_area)
    own = [_layer_object(image, layer, k, sure_bg, options, min_area) for k in range(n_layers)]
    return _with_layer_objects(_components(fg & ~np.any(own, axis=0), min_area), own)


def _layer_object(image: np.ndarray, layer: np.ndarray, k: int, sure_bg: np.ndarray, options: RegionOptions,
                  min_area: float) -> np.ndarray:
    """(H, W) bool: layer ``k``'s object, cut from its own seeds with every other layer's as background.

    A motorcycle and the shelves behind it are both layers and touch in the image; one
    graph cut grown from both joins them. Cut separately, each keeps to its own seeds: the
    components of the cut (and of the closed seeds) of which at least :data:`LAYER_FRACTION`
    is this layer's seeds.
    """
    mine = layer == k
    others = (layer >= 0) & ~mine
    if not mine.any():
        return np.zeros(layer.shape, bool)
    seed = cv2.erode(mine.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    fg = _grabcut(image, seed, sure_bg | others, options.grabcut_iterations, options.grow_px,
                  options.grabcut_scale, options.grabcut_model_scale) | (closed(mine, LAYER_CLOSE_PX) & ~others)
    parts = _components(fg, min_area)
    seeds = np.bincount(parts[mine].ravel(), minlength=parts.max() + 1)
    size = np.bincount(parts.ravel(), minlength=parts.max() + 1)
    keep = np.flatnonzero(seeds[1:] >= LAYER_FRACTION * np.maximum(size[1:], 1)) + 1
    return np.isin(parts, keep)


def _with_layer_objects(labels: np.ndarray, objects: list[np.ndarray]) -> np.ndarray:
    """``labels`` with each non-empty layer object added as one label over them; renumbered 1..K,
    largest first."""
    out = labels.copy()
    for mask in objects:
        if mask.any():
            out[mask] = out.max() + 1
    ids, counts = np.unique(out[out > 0], return_counts=True)
    lut = np.zeros(out.max() + 1, np.int32)
    lut[ids[np.argsort(-counts, kind="stable")]] = np.arange(1, len(ids) + 1)
    return lut[out]


def ring_around(region: np.ndarray, ring_px: int) -> np.ndarray:
    """(H, W) bool: the pixels within ``ring_px`` (a square) of ``region`` but not in it."""
    return (cv2.dilate(region.astype(np.uint8), np.ones((2 * ring_px + 1,) * 2, np.uint8)) > 0) & ~region


def plane_around(region: np.ndarray, confirmed_labels: np.ndarray, ring_px: int = 9) -> int:
    """The commonest confirmed plane label in a ``ring_px`` ring around ``region`` (-1: none)."""
    ring = ring_around(region, ring_px)
    labels = confirmed_labels[ring & (confirmed_labels >= 0)].astype(np.int64)
    return int(np.bincount(labels).argmax()) if len(labels) else -1
