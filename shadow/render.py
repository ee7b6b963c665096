"""Per-view visibility maps: which surface each pixel shows, and how much light reaches it.

Three ways to get a plane pixel's visibility of the linear light, all in one view's
frame:

- ``exact``: the analytic interval test of :mod:`shadow.visibility`;
- ``sampled``: the paper's intensity buffer over N point lights, each light's shadow
  polygons from the closed-form trajectories (clipped in the frame), rasterised
  with pixel-centre semantics;
- ``paper``: the paper's own pipeline: five-point cross-ratio transfer for the far
  light's shadow ``X'``, edge propagation for the other lights, and the same
  intensity buffer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import cross_ratio
from .frame import ViewFrame
from .plane_occluders import PlaneOccluder, plane_occluders
from .projective import cofactor4, cross2, homogeneous, line_through, right_singular
from .raster import bbox_pixels, polygon_mask
from .scene import Correspondences, LiftedObject, ViewGeometry, vertex_planes
from .trajectory import clip_polygon, project_from_light, propagate_edges, shadow_polygon, tau_from_mu
from .visibility import convex_intervals, pair_intervals, point_light_shadowed, sparse_visibility, triangle_set

__all__ = [
    "OBJECT",
    "NONE",
    "surface_labels",
    "light_samples",
    "view_visibility",
    "ViewResult",
]

OBJECT = -2  # label of pixels that show an object
NONE = -1  # label of pixels that show no receiving plane

# A triangle whose vertices lie within this fraction of the scene's gamma range of
# plane k is part of that plane (the top of a slab) and never hides it.
COPLANAR_TOLERANCE = 1e-3
# Median distance between the five-point and the all-points transfer of the vertices, over the
# median trajectory length, above which the paper's shadow is reported as unreliable (BENCHMARKS.md §8).
PENTAGON_DISAGREEMENT = 0.25


@dataclass(frozen=True)
class ViewResult:
    """Visibility of one view.

    Attributes:
        visibility: (H, W) float32 in [0, 1]; 1 off the receiving planes.
        labels: surface labels of the window that shadows can reach (call
            :func:`surface_labels` for a whole image).
        warnings: tuple of strings.
    """

    visibility: np.ndarray
    labels: LabelMap
    warnings: tuple[str, ...]


def _gamma_scale(objects: list[LiftedObject]) -> float:
    pts = np.concatenate([o.points for o in objects]) if objects else np.zeros((0, 4))
    pts = pts[np.isfinite(pts).all(axis=1)]
    return float(np.abs(pts[:, 3]).max()) if len(pts) else 1.0


def _coplanar(frame: ViewFrame, k: int, tri: np.ndarray, scale: float) -> bool:
    return bool(np.abs(tri @ frame.plane_vector(k)).max() <= COPLANAR_TOLERANCE * scale)


@dataclass(frozen=True)
class LabelMap:
    """Surface labels of a window of the own view.

    Attributes:
        labels: (h, w) int16: plane index, :data:`OBJECT` or :data:`NONE`.
        rows, cols: the window's slices in the full image.
    """

    labels: np.ndarray
    rows: slice
    cols: slice

    def full(self, shape: tuple[int, int]) -> np.ndarray:
        """(H, W) labels with :data:`NONE` outside the window."""
        out = np.full(shape, NONE, dtype=np.int16)
        out[self.rows, self.cols] = self.labels
        return out


def surface_labels(
    frame: ViewFrame,
    corr: Correspondences,
    objects: list[LiftedObject],
    shape: tuple[int, int],
    window: tuple[slice, slice] | None = None,
) -> LabelMap:
    """Which surface each pixel of the own view shows, by a z-buffer in ``gamma``.

    Along a pixel's ray, ``gamma`` grows towards the own camera, so the visible
    surface is the one with the largest ``gamma``: plane k gives ``v_k . p`` inside its
    region, an object triangle gives the ``gamma`` of its plane at ``p``. Depths are
    only evaluated where surfaces overlap.

    Args:
        shape: (H, W) of the image.
        window: rows and columns to label (default: the whole image).
    """
    rows, cols = window if window is not None else (slice(0, shape[0]), slice(0, shape[1]))
    size = (rows.stop - rows.start, cols.stop - cols.start)
    origin = np.array([cols.start, rows.start], dtype=np.float64)
    labels = np.full(size, NONE, dtype=np.int16)
    for k, plane in enumerate(corr.planes):
        inside = polygon_mask(None if plane.region_a is None else plane.region_a - origin, size)
        if k == 0:
            labels[inside] = 0
            continue
        r, c = np.nonzero(inside & (labels != NONE))
        if len(r):
            pix = homogeneous(np.stack([c, r], axis=1) + origin)
            current = np.einsum("pk,pk->p", pix, frame.plane_v[labels[r, c]])
            nearer = pix @ frame.plane_v[k] > current
            labels[r[nearer], c[nearer]] = k
        labels[inside & (labels == NONE)] = k
    object_depth = np.full(size, -np.inf)
    scale = _gamma_scale(objects)
    for obj in objects:
        if obj.convex and len(obj.triangles) and len(objects) == 1 and _in_front_of_all_planes(frame, obj, scale):
            _cover_convex_in_front(obj, labels, origin)
        elif obj.convex and len(obj.triangles):
            _cover_convex(frame, obj, labels, object_depth, origin, scale)
        else:
            for tri in obj.points[obj.triangles]:
                _cover_triangle(frame, tri, labels, object_depth, origin, scale)
    return LabelMap(labels, rows, cols)


def _in_front_of_all_planes(frame: ViewFrame, obj: LiftedObject, scale: float) -> bool:
    """Every vertex is on the cameras' side of every plane, none lying in one but its base."""
    g = obj.points[np.unique(obj.triangles)] @ np.stack([frame.plane_vector(k) for k in range(len(frame.plane_v))]).T
    return bool((g >= -COPLANAR_TOLERANCE * scale).all())


def _object_hull(obj: LiftedObject, origin: np.ndarray) -> np.ndarray:
    pts = obj.points[np.unique(obj.triangles)]
    return _convex_hull_2d(pts[:, :2] / pts[:, 2:3] - origin)


def _cover_convex_in_front(obj: LiftedObject, labels: np.ndarray, origin: np.ndarray) -> None:
    """A lone convex object in front of every plane hides them all wherever it projects.

    Its front surface's ``gamma`` minus a plane's is concave over its image, so it is
    non-negative everywhere when it is at the vertices: no per-pixel depth test.
    """
    hull = _object_hull(obj, origin)
    window = bbox_pixels(hull.min(0), hull.max(0), labels.shape) if len(hull) >= 3 else None
    if window is None:
        return
    rows, cols = window
    inside = polygon_mask(hull - [cols.start, rows.start], (rows.stop - rows.start, cols.stop - cols.start))
    labels[rows, cols][inside] = OBJECT


def _cover_convex(frame, obj: LiftedObject, labels, object_depth, origin, scale) -> None:
    """Label a convex object's pixels in one pass (in place).

    Its image is the convex hull of its projected vertices, and along a pixel's ray
    it is entered where the last front-face half-space is crossed: the smallest
    ``gamma`` among its front faces' planes at that pixel.
    """
    tris = _front_faces(obj)
    if not len(tris):
        return
    hull = _object_hull(obj, origin)
    if len(hull) < 3:
        return
    window = bbox_pixels(hull.min(0), hull.max(0), labels.shape)
    if window is None:
        return
    rows, cols = window
    r, c = np.nonzero(polygon_mask(hull - [cols.start, rows.start], (rows.stop - rows.start, cols.stop - cols.start)))
    r, c = r + rows.start, c + cols.start
    x, y = c + origin[0], r + origin[1]
    corners = obj.points[tris]
    normals = cofactor4(corners[:, 0], corners[:, 1], corners[:, 2], 3)
    usable = np.abs(normals[:, 3]) > 1e-300
    n = normals[usable] / normals[usable, 3:4]
    # Broadcast multiply-adds laid out (F, P), so the reductions below run over
    # contiguous rows (and no thin threaded GEMM is woken up).
    face_gamma = -(n[:, 0:1] * x + n[:, 1:2] * y + n[:, 2:3])
    lab = labels[r, c]
    v = frame.plane_v[np.maximum(lab, 0)]
    current = np.where(lab >= 0, v[:, 0] * x + v[:, 1] * y + v[:, 2], object_depth[r, c])
    coplanar = [(f, k) for f, tri in enumerate(corners[usable])
                for k in range(len(frame.plane_v)) if _coplanar(frame, k, tri, scale)]
    entry = np.argmin(face_gamma, axis=0) if coplanar else None
    gamma = face_gamma.min(axis=0)
    hides = gamma > current
    # A face lying in a receiving plane (a slab's top) never hides that plane.
    for f, k in coplanar:
        hides &= ~((entry == f) & (lab == k))
    labels[r[hides], c[hides]] = OBJECT
    object_depth[r[hides], c[hides]] = gamma[hides]


def _cover_triangle(frame, tri, labels, object_depth, origin, scale) -> None:
    """Label the pixels where this triangle is nearer than what they show (in place)."""
    xy = tri[:, :2] / tri[:, 2:3] - origin
    window = bbox_pixels(xy.min(0), xy.max(0), labels.shape)
    normal = cofactor4(tri[0], tri[1], tri[2], 3)
    if window is None or abs(normal[3]) < 1e-300:
        return
    rows, cols = window
    r, c = np.nonzero(polygon_mask(xy - [cols.start, rows.start], (rows.stop - rows.start, cols.stop - cols.start)))
    r, c = r + rows.start, c + cols.start
    lab = labels[r, c]
    pix_h = homogeneous(np.stack([c, r], axis=1) + origin)
    gamma = -(pix_h @ normal[:3]) / normal[3]
    on_plane = lab >= 0
    current = object_depth[r, c]
    current[on_plane] = np.einsum("pk,pk->p", pix_h[on_plane], frame.plane_v[lab[on_plane]])
    hides = gamma > current
    # A triangle lying in a receiving plane (a slab's top) never hides that plane.
    for k in range(len(frame.plane_v)):
        if _coplanar(frame, k, tri, scale):
            hides &= lab != k
    labels[r[hides], c[hides]] = OBJECT
    object_depth[r[hides], c[hides]] = gamma[hides]


def _front_faces(obj: LiftedObject) -> np.ndarray:
    """Triangles that can be visible: for a convex solid, those facing the own camera.

    Every pixel of a closed solid's back face is also covered by a nearer front
    face, so culling back faces changes no label. Non-convex objects keep all.
    """
    if not obj.convex or not len(obj.triangles):
        return obj.triangles
    pts = obj.points[obj.triangles]
    normals = cofactor4(pts[:, 0], pts[:, 1], pts[:, 2], 3)
    normals *= -np.sign(normals @ np.nanmean(obj.points, axis=0))[:, None]  # outward
    return obj.triangles[normals[:, 3] > 0]  # N . C_own > 0 with C_own = (0, 0, 0, 1)


def light_samples(mu0: float, mu1: float, n: int) -> np.ndarray:
    """Midpoints of n equal steps of [mu0, mu1] (uniform in 3D along the light)."""
    return mu0 + (np.arange(n) + 0.5) * (mu1 - mu0) / n


def _shadow_reach(frame: ViewFrame, k: int, obj: LiftedObject, mu0: float, mu1: float, shape):
    """Where on plane k the object's shadow can fall for any light in [mu0, mu1].

    Each vertex's shadow moves along a segment between its shadows under the two
    end lights, and every shadow point is a positive combination of vertex shadows,
    so the convex hull of those 2V points bounds the whole soft shadow.

    Returns:
        ``(window, hull)``: pixel slices and (M, 2) hull vertices (None when a
        vertex is above the light and the shadow is unbounded), or None when
        nothing of the object is in front of the plane.
    """
    pts = obj.points[np.unique(obj.triangles)]
    plane = frame.plane_vector(k)
    if not (pts @ plane > 0).any():
        return None
    proj = np.concatenate([project_from_light(pts, plane, frame.light(mu)) for mu in (mu0, mu1)])
    if not (proj[:, 2] > 0).all():
        h, w = shape
        return (slice(0, h), slice(0, w)), None
    xy = proj[:, :2] / proj[:, 2:3]
    window = bbox_pixels(xy.min(0), xy.max(0), shape)
    return (window, _convex_hull_2d(xy)) if window is not None else None


def _convex_hull_2d(points: np.ndarray) -> np.ndarray:
    """Monotone-chain convex hull, counter-clockwise (M, 2); a few points, so plain Python."""
    pts = sorted(map(tuple, np.round(points, 9)))
    if len(pts) < 3:
        return np.array(pts)

    def half(seq):
        out = []
        for p in seq:
            while len(out) >= 2 and cross2(np.subtract(out[-1], out[-2]), np.subtract(p, out[-2])) <= 0:
                out.pop()
            out.append(p)
        return out[:-1]

    return np.array(half(pts) + half(pts[::-1]))


def _plane_pixels(lm: LabelMap, k: int, width: int, window, hull: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of plane k in a window (and inside ``hull``): (P, 2) coordinates and flat indices into the image."""
    rows = slice(max(window[0].start, lm.rows.start), min(window[0].stop, lm.rows.stop))
    cols = slice(max(window[1].start, lm.cols.start), min(window[1].stop, lm.cols.stop))
    if rows.start >= rows.stop or cols.start >= cols.stop:
        return np.empty((0, 2)), np.empty(0, dtype=np.int64)
    mask = lm.labels[rows.start - lm.rows.start : rows.stop - lm.rows.start,
                     cols.start - lm.cols.start : cols.stop - lm.cols.start] == k
    if hull is not None and len(hull) >= 3:
        mask &= polygon_mask(hull - [cols.start, rows.start], mask.shape)
    r, c = np.nonzero(mask)
    r, c = r + rows.start, c + cols.start
    return np.stack([c, r], axis=1).astype(np.float64), r * width + c


def _casting_triangles(frame: ViewFrame, k: int, obj: LiftedObject, scale: float) -> np.ndarray:
    """(T', 3) the object's triangles that can shadow plane k: partly in front of it.

    Triangles behind the plane cannot block a segment from a light in front of it to
    a point on it, and triangles lying in the plane (a slab's top) only touch it;
    dropping them here keeps round-off from deciding the second case.
    """
    g = obj.points[obj.triangles] @ frame.plane_vector(k)
    return obj.triangles[(g > COPLANAR_TOLERANCE * scale).any(axis=1)]


def _facing_some(frame: ViewFrame, obj: LiftedObject, tris: np.ndarray, k: int, pix: np.ndarray) -> np.ndarray:
    """Of a convex object's triangles, those that face at least one of the pixels' plane points.

    A segment from a light to P that crosses a convex object leaves it through a
    face that faces P, so faces that face no pixel can be dropped without changing
    any interval union. Facing is a linear function of the pixel, so its sign over
    the pixels' bounding box is decided at the box's corners.
    """
    pts = obj.points[tris]
    normals = cofactor4(pts[:, 0], pts[:, 1], pts[:, 2], 3)
    centre = np.nanmean(obj.points, axis=0)
    normals *= -np.sign(normals @ centre)[:, None]  # outward: the centre is inside
    lo, hi = pix.min(0), pix.max(0)
    corners = homogeneous(np.array([[lo[0], lo[1]], [hi[0], lo[1]], [lo[0], hi[1]], [hi[0], hi[1]]]))
    m = np.vstack([np.eye(3), frame.plane_v[k][None, :]])
    facing = (corners @ m.T @ normals.T) > 0  # (4, T)
    return tris[facing.any(axis=0)]


def _reaches(frame: ViewFrame, n_planes: int, objects: list[LiftedObject], mu0: float, mu1: float, shape) -> dict:
    """``(k, object index) -> (triangles, window, hull)`` for every object that can shadow plane k."""
    scale = _gamma_scale(objects)
    out = {}
    for k in range(n_planes):
        for n, obj in enumerate(objects):
            tris = _casting_triangles(frame, k, obj, scale)
            reach = _shadow_reach(frame, k, obj, mu0, mu1, shape) if len(tris) else None
            if reach is not None:
                out[k, n] = (tris, *reach)
    return out


def _behind_plane(poly: np.ndarray, line: np.ndarray) -> np.ndarray:
    """The part of a convex polygon (M, 2) where ``line . (x, y, 1) <= 0``: (K, 2), K < 3 for none."""
    return clip_polygon(homogeneous(poly), -np.asarray(line, dtype=np.float64))[:, :2]


def _plane_reaches(frame: ViewFrame, n_planes: int, occluders: list[PlaneOccluder], first: int,
                   mu0: float, mu1: float, shape) -> dict:
    """:func:`_reaches` for the receiving planes as occluders, numbered from ``first``.

    Plane j hides a point of plane k from a light in front of j only when the point lies
    behind j. In the own view that is a half-plane of pixels, ``(v_k - v_j) . x < 0``
    (its edge is the image of the planes' meeting line), so each reach is cut to it.
    """
    h, w = shape
    image = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])
    out = {}
    for i, occ in enumerate(occluders):
        j = occ.plane
        light_in_front = min(frame.plane_vector(j) @ frame.light(mu) for mu in (mu0, mu1)) > 0
        for (k, _), (tris, window, hull) in _reaches(frame, n_planes, [occ.lifted], mu0, mu1, shape).items():
            if k == j:
                continue
            if light_in_front:
                hull = _behind_plane(image if hull is None else hull, frame.plane_v[k] - frame.plane_v[j])
                window = bbox_pixels(hull.min(0), hull.max(0), shape) if len(hull) >= 3 else None
            if window is not None:
                out[k, first + i] = (tris, window, hull)
    return out


def _union_window(reaches: dict, shape) -> tuple[slice, slice] | None:
    """The smallest window holding every shadow reach."""
    if not reaches:
        return None
    windows = [r[1] for r in reaches.values()]
    return (
        slice(min(w[0].start for w in windows), max(w[0].stop for w in windows)),
        slice(min(w[1].start for w in windows), max(w[1].stop for w in windows)),
    )


def _objects_on_plane(frame, k, objects, lm: LabelMap, reaches: dict, width: int):
    """Yield (triangle points (T, 3, 4), convex, pixel coordinates, flat indices) per object.

    The pixels are those of plane k that the object's shadow can reach for a light
    anywhere in the light range.
    """
    for n, obj in enumerate(objects):
        if (k, n) not in reaches:
            continue
        tris, window, hull = reaches[k, n]
        pix, flat = _plane_pixels(lm, k, width, window, hull)
        if not len(pix):
            continue
        if obj.convex:
            tris = _facing_some(frame, obj, tris, k, pix)
            if not len(tris):  # no casting triangle faces these pixels: the object shades none of them
                continue
        yield obj.points[tris], obj.convex, pix, flat


def _exact_plane(frame, k, objects, lm, reaches, mu0, mu1, out) -> None:
    parts = []
    for tris, convex, pix, flat in _objects_on_plane(frame, k, objects, lm, reaches, out.shape[1]):
        ts = triangle_set(frame, k, tris)
        if mu1 == mu0:
            hit = point_light_shadowed(ts, homogeneous(pix), mu0)
            out.reshape(-1)[flat[hit]] = 0.0
            continue
        if convex:
            parts.append((flat, *convex_intervals(ts, homogeneous(pix), mu0, mu1)))
        else:
            parts.append(_culled_intervals(frame, k, ts, tris, pix, flat, mu0, mu1))
    if parts:
        _merge_objects(parts, mu0, mu1, out)


# (triangle, pixel) candidate pairs evaluated at once by the culled exact path
PAIR_CHUNK = 1 << 20


def _triangle_reach_boxes(frame: ViewFrame, k: int, tris: np.ndarray, mu0: float, mu1: float) -> np.ndarray:
    """(T, 4) ``x0, y0, x1, y1`` bounding each triangle's shadow on plane k over the light range.

    :func:`_shadow_reach`'s bound, per triangle: its vertices' shadows move along
    segments between their shadows under the end lights, so the six end shadows'
    box holds every shadow point. A triangle with a vertex at or above a light (a
    shadow through infinity) gets an infinite box.
    """
    plane = frame.plane_vector(k)
    pts = tris.reshape(-1, 4)
    proj = np.stack([project_from_light(pts, plane, frame.light(mu)) for mu in (mu0, mu1)], axis=1)
    proj = proj.reshape(len(tris), 6, 4)
    w = proj[..., 2]
    bounded = (w > 0).all(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = proj[..., :2] / w[..., None]
    boxes = np.concatenate([xy.min(axis=1), xy.max(axis=1)], axis=1)
    boxes[~bounded] = [-np.inf, -np.inf, np.inf, np.inf]
    return boxes


def _culled_intervals(frame, k, ts, tris, pix, flat, mu0, mu1):
    """A non-convex object's occluded intervals as (flat index, lo, hi) triples, each triangle
    evaluated only on the pixels inside its shadow's box (:func:`_triangle_reach_boxes`).

    A sheet of hundreds of triangles (an object modelled from its outline) casts each
    triangle's shadow on a small part of the window; the dense (P, T) evaluation spent
    most of its time on pairs whose interval is empty. The result is the same: a pixel
    outside a triangle's box is never hidden by it.
    """
    eps = 1e-6
    boxes = _triangle_reach_boxes(frame, k, tris, mu0, mu1)
    pixels_h = homogeneous(pix)
    order = np.argsort(pix[:, 0], kind="stable")
    xs = pix[order, 0]
    out_p, out_lo, out_hi = [], [], []
    tri_idx, pix_idx, pending = [], [], 0
    for t, (x0, y0, x1, y1) in enumerate(boxes):
        a, b = np.searchsorted(xs, x0 - eps, "left"), np.searchsorted(xs, x1 + eps, "right")
        cand = order[a:b]
        cand = cand[(pix[cand, 1] >= y0 - eps) & (pix[cand, 1] <= y1 + eps)]
        if not len(cand):
            continue
        tri_idx.append(np.full(len(cand), t))
        pix_idx.append(cand)
        pending += len(cand)
        if pending >= PAIR_CHUNK or t == len(boxes) - 1:
            _flush_pairs(ts, pixels_h, tri_idx, pix_idx, mu0, mu1, out_p, out_lo, out_hi)
            tri_idx, pix_idx, pending = [], [], 0
    if tri_idx:
        _flush_pairs(ts, pixels_h, tri_idx, pix_idx, mu0, mu1, out_p, out_lo, out_hi)
    if not out_p:
        return flat[:0], np.zeros(0), np.zeros(0)
    p = np.concatenate(out_p)
    return flat[p], np.concatenate(out_lo), np.concatenate(out_hi)


def _flush_pairs(ts, pixels_h, tri_idx, pix_idx, mu0, mu1, out_p, out_lo, out_hi) -> None:
    t, p = np.concatenate(tri_idx), np.concatenate(pix_idx)
    lo, hi = pair_intervals(ts, pixels_h, t, p, mu0, mu1)
    hit = hi > lo
    out_p.append(p[hit])
    out_lo.append(lo[hit])
    out_hi.append(hi[hit])


def _merge_objects(parts, mu0, mu1, out) -> None:
    """Union the occluded intervals, given per object as (flat index, lo, hi) triples, on their pixels."""
    flat = np.concatenate([p[0] for p in parts])
    pixels, local = np.unique(flat, return_inverse=True)
    lo = np.concatenate([p[1] for p in parts])
    hi = np.concatenate([p[2] for p in parts])
    out.reshape(-1)[pixels] = sparse_visibility(local, lo, hi, len(pixels), mu0, mu1)


def _sampled_plane(frame, k, objects, lm, reaches, mus, out) -> None:
    """Closed-form trajectories: per light, rasterise each triangle's clipped shadow polygon."""
    reach = list(_objects_on_plane(frame, k, objects, lm, reaches, out.shape[1]))
    buffer = _IntensityBuffer(out)
    for mu in mus:
        for tris, _, _, _ in reach:
            for tri in tris:
                poly = shadow_polygon(frame, k, tri, mu)
                if len(poly) >= 3:
                    buffer.shade(_polygon_plane_pixels(lm, k, out.shape[1], poly))
        buffer.next_light()
    buffer.write(len(mus))


def _polygon_plane_pixels(lm: LabelMap, k: int, width: int, poly: np.ndarray) -> np.ndarray:
    """Flat image indices of the plane-k pixels whose centres lie in a convex polygon (M, 2)."""
    origin = np.array([lm.cols.start, lm.rows.start], dtype=np.float64)
    local = poly - origin
    window = bbox_pixels(local.min(0), local.max(0), lm.labels.shape)
    if window is None:
        return np.empty(0, dtype=np.int64)
    rows, cols = window
    inside = polygon_mask(local - [cols.start, rows.start], (rows.stop - rows.start, cols.stop - cols.start))
    inside &= lm.labels[rows, cols] == k
    r, c = np.nonzero(inside)
    return (r + rows.start + lm.rows.start) * width + (c + cols.start + lm.cols.start)


class _IntensityBuffer:
    """The paper's intensity buffer: counts, per pixel, the lights that do not reach it."""

    def __init__(self, out: np.ndarray) -> None:
        self._out = out.reshape(-1)
        self._count = np.zeros(self._out.size, dtype=np.int32)
        self._this_light = np.zeros(self._out.size, dtype=bool)

    def shade(self, flat: np.ndarray) -> None:
        self._this_light[flat] = True  # an OR: several objects may hide the same light

    def next_light(self) -> None:
        self._count += self._this_light
        self._this_light[:] = False

    def write(self, n: int) -> None:
        touched = self._count > 0
        self._out[touched] = 1.0 - self._count[touched] / n


def view_visibility(
    geom: ViewGeometry,
    corr: Correspondences,
    objects: list[LiftedObject],
    shape: tuple[int, int],
    mu_range: tuple[float, float],
    method: str = "exact",
    lights: int = 30,
) -> ViewResult:
    """Visibility map of the own view (view A of ``corr``).

    The objects cast shadows, and so does every plane with a region, on the other planes'
    points behind it (:mod:`shadow.plane_occluders`).

    Args:
        geom: the view's geometry from :func:`shadow.scene.solve_view`.
        corr: correspondences with this view as A.
        objects: lifted objects from :func:`shadow.scene.lift_objects`.
        shape: (H, W) of the own image.
        mu_range: light range, ``mu`` measured from the own camera (0) to the other (1).
        method: ``exact``, ``sampled`` or ``paper``.
        lights: number of point lights for the sampled methods.
    """
    frame = geom.frame
    mu0, mu1 = sorted(float(m) for m in mu_range)
    warnings = _light_warnings(frame, corr, mu0, mu1)
    if method not in ("exact", "sampled", "paper"):
        raise ValueError(f"unknown method '{method}': expected exact, sampled or paper")
    vis = np.ones(shape, dtype=np.float32)
    mus = light_samples(mu0, mu1, lights)
    span = (mu0, mu1) if method == "exact" else (float(mus.min()), float(mus.max()))
    reaches = _reaches(frame, len(corr.planes), objects, *span, shape)
    occluders = plane_occluders(geom, corr, shape)
    reaches.update(_plane_reaches(frame, len(corr.planes), occluders, len(objects), *span, shape))
    casters = objects + [o.lifted for o in occluders]
    window = _union_window(reaches, shape)
    if window is None:  # no object can shadow any plane
        return ViewResult(vis, LabelMap(np.empty((0, 0), np.int16), slice(0, 0), slice(0, 0)), tuple(warnings))
    # Only the pixels some shadow can reach need to know what surface they show.
    lm = surface_labels(frame, corr, objects, shape, window)
    for k in range(len(corr.planes)):
        if method == "exact":
            _exact_plane(frame, k, casters, lm, reaches, mu0, mu1, vis)
        elif method == "sampled":
            _sampled_plane(frame, k, casters, lm, reaches, mus, vis)
        else:
            warnings += _paper_plane(geom, corr, k, objects, lm, reaches, mus, vis)
            if any(key[0] == k and key[1] >= len(objects) for key in reaches):
                warnings.append(f"plane '{corr.planes[k].id}': the paper's method leaves out the shadows that other "
                                "receiving planes cast on it (the exact and sampled methods include them)")
    return ViewResult(vis, lm, tuple(warnings))


def _light_warnings(frame: ViewFrame, corr: Correspondences, mu0: float, mu1: float) -> list[str]:
    """Warn where part of the light is behind a receiving plane (it lights none of it)."""
    out = []
    for k, plane in enumerate(corr.planes):
        if min(frame.plane_vector(k) @ frame.light(mu) for mu in (mu0, mu1)) <= 0:
            out.append(f"plane '{plane.id}': part of the light range lies behind the plane and lights none of it")
    return out


# --- the paper's pipeline (§2, §3) -------------------------------------------------------


def _paper_far_shadows(geom: ViewGeometry, corr: Correspondences, k: int, pent) -> list[np.ndarray]:
    """Per object, (V, 2) shadows ``X'`` on plane k under the light at the other camera."""
    out = []
    for obj_in in corr.objects:
        x_own, x_other = obj_in.x_a.copy(), obj_in.x_b.copy()
        far = np.full_like(x_own, np.nan)
        planes = vertex_planes(obj_in)
        base_here = planes == k
        far[base_here] = x_own[base_here]
        # Points of another plane seen in one view: complete via their plane.
        need = ~base_here & np.isfinite(x_own).all(1) & ~np.isfinite(x_other).all(1) & (planes >= 0)
        for j in np.unique(planes[need]):
            on = need & (planes == j)
            m = homogeneous(x_own[on]) @ geom.homographies[j].T
            x_other[on] = m[:, :2] / m[:, 2:3]
        move = ~base_here & np.isfinite(x_own).all(1) & np.isfinite(x_other).all(1)
        if move.any():
            far[move] = cross_ratio.transfer_points(pent, x_other[move])
        out.append(far)
    return out


def _paper_seed(x_own: np.ndarray, far: np.ndarray, movable: np.ndarray, e_own: np.ndarray):
    """The seed vertex (longest trajectory) and its ``c`` in ``X' ~ x + c e`` for the far light."""
    length = np.where(movable, np.linalg.norm(far - x_own, axis=1), -1.0)
    seed = int(np.argmax(length))
    xh, fh = homogeneous(x_own[seed]), homogeneous(far[seed])
    u, v = np.cross(fh, xh), np.cross(fh, e_own)
    return seed, -(u @ v) / (v @ v)


def _trajectory_epipole(x_own: np.ndarray, far: np.ndarray) -> np.ndarray:
    """Property i: the trajectories ``X X'`` meet at the epipole; least squares, homogeneous."""
    lines = line_through(homogeneous(x_own), homogeneous(far))
    lines = lines / np.linalg.norm(lines[:, :2], axis=1, keepdims=True)
    return right_singular(lines)[1][-1]


def _object_edges(obj: LiftedObject) -> np.ndarray:
    t = obj.triangles
    edges = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    return np.unique(np.sort(edges, axis=1), axis=0)


def _paper_plane(geom, corr, k, objects, lm, reaches, mus, out) -> list[str]:
    plane = corr.planes[k]
    frame = geom.frame
    if len(plane.point_ids) < 5:
        return [f"plane '{plane.id}': the paper's method needs 5 reference points, has {len(plane.point_ids)}; skipped"]
    pick = cross_ratio.choose_five(plane.points_a)
    pent = cross_ratio.make_pentagon(plane.points_b[pick], plane.points_a[pick])
    if not pent:
        return [f"plane '{plane.id}': {pent.reason}; the paper's method skipped it"]
    fars = _paper_far_shadows(geom, corr, k, pent)
    warnings = _pentagon_disagreement(geom, corr, k, fars, plane.id)
    rho_k = frame.plane_height_ratio(k)
    scale = _gamma_scale(objects)
    jobs = []
    for n, (obj, obj_in, far) in enumerate(zip(objects, corr.objects, fars)):
        x_own = obj.points[:, :2] / obj.points[:, 2:3]
        placed = np.isfinite(far).all(1) & np.isfinite(x_own).all(1)
        moving = placed & (vertex_planes(obj_in) != k)
        if moving.sum() < 2 or (k, n) not in reaches:
            continue
        e_own = _trajectory_epipole(x_own[moving], far[moving])
        seed, c_seed = _paper_seed(x_own, far, moving, e_own)
        tris = [t for t in obj.triangles if _casts_on(frame, k, obj.points[t], scale)]
        jobs.append((x_own, far, ~moving & placed, _object_edges(obj), seed, c_seed, e_own, tris))
    buffer = _IntensityBuffer(out)
    unreached = 0
    for mu in mus:
        tau = tau_from_mu(mu, rho_k)
        for x_own, far, fixed, edges, seed, c_seed, e_own, tris in jobs:
            s = homogeneous(x_own[seed]) + tau * c_seed * e_own
            shadows = propagate_edges(x_own, far, fixed, edges, seed, s[:2] / s[2])
            for t in tris:
                poly = shadows[t]
                if np.isfinite(poly).all():
                    buffer.shade(_polygon_plane_pixels(lm, k, out.shape[1], poly))
                else:
                    unreached += 1
        buffer.next_light()
    buffer.write(len(mus))
    if unreached:
        warnings.append(f"plane '{plane.id}': edge propagation did not reach every face ({unreached} face-lights left out)")
    return warnings


def _pentagon_disagreement(geom: ViewGeometry, corr: Correspondences, k: int, fars, plane_id: str) -> list[str]:
    """Warn when the five points' transfer of the vertices strays from the homography of all the plane's points.

    Both transfer the other view's vertices onto plane k in this view (the shadows
    under the light at the other camera). Five points with two of them close, or
    three nearly in line, fold the pentagon's construction while a least-squares
    homography stays put: the distance between the two, over the length of the
    shadow trajectories, says how far the paper's shadow is off.
    """
    H_back = np.linalg.inv(geom.homographies[k])
    gaps, lengths = [], []
    for obj_in, far in zip(corr.objects, fars):
        move = np.isfinite(far).all(1) & np.isfinite(obj_in.x_b).all(1) & (vertex_planes(obj_in) != k)
        if not move.any():
            continue
        m = homogeneous(obj_in.x_b[move]) @ H_back.T
        far_h = m[:, :2] / m[:, 2:3]
        gaps.append(np.linalg.norm(far[move] - far_h, axis=1))
        lengths.append(np.linalg.norm(far_h - obj_in.x_a[move], axis=1))
    if not gaps:
        return []
    ratio = float(np.median(np.concatenate(gaps)) / max(np.median(np.concatenate(lengths)), 1e-9))
    if ratio > PENTAGON_DISAGREEMENT:
        return [f"plane '{plane_id}': the paper's five reference points transfer the vertices {ratio:.0%} of a shadow's "
                f"length away from the homography of all {len(corr.planes[k].point_ids)} points; its shadow is not reliable"]
    return []


def _casts_on(frame: ViewFrame, k: int, tri: np.ndarray, scale: float) -> bool:
    """A face casts on plane k when it is in front of it and not lying in it (the paper's
    "geometric relationships ... established in advance"); ``scale`` is the scene's gamma range."""
    g = tri @ frame.plane_vector(k)
    return bool((g >= -COPLANAR_TOLERANCE * scale).all() and (g > COPLANAR_TOLERANCE * scale).any())
