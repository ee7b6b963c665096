"""Object corners inside a mask, and the fewest-vertex polygon that fits a silhouette.

docs/geometry.md §6: model no more than the scene needs, a polygon with the fewest vertices
that fits the silhouette to about a pixel. :func:`fit_polygon` searches the
Douglas–Peucker tolerance (``cv2.approxPolyDP``) for the fewest vertices whose
outline stays within ``tol_px`` (symmetric Hausdorff distance) of the mask's
sub-pixel boundary, then refines each vertex as the meet of lines fitted to the
boundary runs on either side.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import skimage.measure
from scipy.spatial import cKDTree

from shadow.failure import Failed

from .checks import check, integer, number
from .features import check_mask, to_gray
from .masks import window
from .types import Polygon

__all__ = ["nearest_edge", "CornerOptions", "detect_corners", "mask_boundary", "hausdorff_to_polygon", "fit_polygon",
           "outline_distance"]


@dataclass(frozen=True)
class CornerOptions:
    """Shi–Tomasi / Harris corner options (``cv2.goodFeaturesToTrack`` + ``cv2.cornerSubPix``).

    Attributes:
        max_corners: at most this many corners (>= 1).
        quality_level: minimum eigenvalue (or Harris response) relative to the best, in (0, 1).
        min_distance_px: minimum spacing between corners (>= 0).
        block_size: structure-tensor window (odd, >= 3).
        harris: use the Harris response instead of Shi–Tomasi's minimum eigenvalue.
        harris_k: Harris ``k`` in (0, 0.25).
        subpix_radius: ``cornerSubPix`` half window (>= 1); 0 disables sub-pixel refinement.
    """

    max_corners: int = 200
    quality_level: float = 0.01
    min_distance_px: float = 5.0
    block_size: int = 5
    harris: bool = False
    harris_k: float = 0.04
    subpix_radius: int = 4

    def __post_init__(self) -> None:
        check(self, max_corners=integer(1), quality_level=number(0, 1, "()"), min_distance_px=number(0),
              block_size=integer(3, odd=True), harris_k=number(0, 0.25, "()"), subpix_radius=integer(0))


def detect_corners(image: np.ndarray, mask: np.ndarray | None = None,
                   options: CornerOptions = CornerOptions()) -> np.ndarray:
    """Corners (Shi & Tomasi 1994, or Harris & Stephens 1988), optionally sub-pixel.

    Args:
        image: (H, W) or (H, W, 3) uint8 image.
        mask: optional (H, W) bool; corners only where True.
        options: see :class:`CornerOptions`.

    Returns:
        (N, 2) float64 corner pixels, strongest first; (0, 2) if none.
    """
    gray = to_gray(image)
    mask = check_mask(mask, gray.shape)
    cv_mask = None if mask is None else mask.astype(np.uint8) * 255
    pts = cv2.goodFeaturesToTrack(gray, options.max_corners, options.quality_level, options.min_distance_px,
                                  mask=cv_mask, blockSize=options.block_size,
                                  useHarrisDetector=options.harris, k=options.harris_k)
    if pts is None:
        return np.zeros((0, 2))
    pts = pts.reshape(-1, 2).astype(np.float32)
    if options.subpix_radius > 0:
        win = (options.subpix_radius, options.subpix_radius)
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 1e-3)
        pts = cv2.cornerSubPix(gray, pts.reshape(-1, 1, 2), win, (-1, -1), crit).reshape(-1, 2)
    return pts.astype(np.float64)


def mask_boundary(mask: np.ndarray) -> np.ndarray | Failed:
    """Sub-pixel outer boundary of the largest region of a binary mask.

    The boundary is the 0.5 iso-line between pixel centres (``skimage.measure.find_contours``),
    i.e. half a pixel outside the outermost True pixel centres: the region's area outline.

    Args:
        mask: (H, W) bool.

    Returns:
        (K, 2) (x, y) closed boundary (first point not repeated), or :class:`Failed` if empty.
    """
    mask = np.asarray(mask).astype(bool)
    if mask.ndim != 2:
        raise ValueError(f"mask must be (H, W), got shape {mask.shape}")
    if not mask.any():
        return Failed("mask is empty: no silhouette to fit")
    rows, cols = window(mask, 0)  # the iso-line of the mask's bounding box alone (same contours, less work)
    padded = np.pad(mask[rows, cols], 1).astype(np.float64)
    contours = skimage.measure.find_contours(padded, 0.5)
    # largest area region's outer contour (shoelace area)
    def area(c: np.ndarray) -> float:
        return 0.5 * abs(np.dot(c[:, 0], np.roll(c[:, 1], 1)) - np.dot(c[:, 1], np.roll(c[:, 0], 1)))
    rc = max(contours, key=area)
    xy = rc[:, ::-1] + np.array([cols.start - 1.0, rows.start - 1.0])  # (row, col) -> (x, y), undo pad and crop
    if np.allclose(xy[0], xy[-1]):
        xy = xy[:-1]
    return xy


@dataclass(frozen=True)
class _Polygons:
    """Closed polygons side by side, so that one array operation serves them all: their
    vertices concatenated (E, 2), each vertex's next and previous vertex in its own
    polygon, and each polygon's first vertex and vertex count. Every per-vertex and
    per-edge value is computed as it would be for one polygon alone (the same
    operations on the same numbers), and sums run along rows as they would there."""

    vertices: np.ndarray
    nxt: np.ndarray
    prv: np.ndarray
    first: np.ndarray
    sizes: np.ndarray

    @classmethod
    def of(cls, polys: list[np.ndarray]) -> _Polygons:
        sizes = np.array([len(q) for q in polys])
        if not len(sizes) or sizes.min() < 1:
            raise ValueError("polygons side by side need at least one polygon, each of at least one vertex")
        first = np.cumsum(sizes) - sizes
        last = first + sizes - 1
        idx = np.arange(int(sizes.sum()))
        nxt, prv = idx + 1, idx - 1
        nxt[last], prv[first] = first, last
        return cls(np.concatenate(polys).astype(np.float64), nxt, prv, first, sizes)

    def split(self, values: np.ndarray) -> list[np.ndarray]:
        """Per polygon, its rows of ``values`` (one per vertex or edge)."""
        return _split(values, self.sizes)

    def edges_of(self, which: np.ndarray) -> np.ndarray:
        """The vertex (edge start) indices of the polygons ``which``, in order."""
        return np.flatnonzero(np.repeat(np.isin(np.arange(len(self.sizes)), which), self.sizes))

    def any(self, flags: np.ndarray) -> np.ndarray:
        """(P,) bool: does any of each polygon's vertices have the (E,) flag?"""
        return np.logical_or.reduceat(flags, self.first)


def _split(values: np.ndarray, sizes) -> list[np.ndarray]:
    """``values`` cut into consecutive runs of ``sizes`` rows."""
    return np.split(values, np.cumsum(sizes)[:-1])


def _densify(poly: np.ndarray, step_px: float) -> np.ndarray:
    """Points every ``step_px`` or closer along the closed (V, 2) polyline, (M, 2)."""
    return _densify_edges(poly, np.roll(poly, -1, axis=0), step_px)[0]


def _densify_edges(a: np.ndarray, b: np.ndarray, step_px: float) -> tuple[np.ndarray, np.ndarray]:
    """(M, 2) points every ``step_px`` or closer along the (E, 2) edges ``a -> b`` (each from its
    start, in edge order), and (E,) how many each edge has."""
    counts = np.maximum(1, np.ceil(np.linalg.norm(b - a, axis=1) / step_px).astype(int))
    edge = np.repeat(np.arange(len(a)), counts)
    k = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    return a[edge] + (k / counts[edge])[:, None] * (b - a)[edge], counts


def _edge_distances_sq(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """(N, V) squared distance of (N, 2) points to each edge ``k -> k+1`` of the closed (V, 2) polygon."""
    return _segment_distances_sq(points, poly, np.roll(poly, -1, axis=0))


def _segment_distances_sq(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, E) squared distance of (N, 2) points to each (E, 2) segment ``a -> b``."""
    abx, aby = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    # per coordinate, (N, V): a polygon fit asks this ~100 times per mask
    px, py = points[:, 0, None] - a[None, :, 0], points[:, 1, None] - a[None, :, 1]
    t = np.clip((px * abx + py * aby) / np.maximum(abx * abx + aby * aby, 1e-12), 0, 1)
    dx, dy = px - t * abx, py - t * aby
    return dx * dx + dy * dy


def outline_distance(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """(N,) exact distance of (N, 2) points to the closed (V, 2) polygon outline."""
    return np.sqrt(_edge_distances_sq(points, poly).min(axis=1))


def nearest_edge(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """(N,) index ``k`` of the edge ``k -> k+1`` of the closed (V, 2) polygon nearest each (N, 2) point."""
    return np.argmin(_edge_distances_sq(points, poly), axis=1)


class _Boundary:
    """A closed boundary with a KD-tree of its densified samples, for repeated distance queries."""

    def __init__(self, boundary: np.ndarray, step_px: float = 0.1) -> None:
        self.points = boundary
        self.tree = cKDTree(_densify(boundary, step_px))
        self.step_px = step_px

    def hausdorff(self, poly: np.ndarray, limit: float = np.inf) -> float:
        """The distance, or any value over ``limit`` once it is known to exceed it: the
        exact boundary-to-outline half first, and the outline's samples searched only
        within ``limit`` (a fit search needs only pass or fail above its tolerance)."""
        return self.hausdorff_many(_Polygons.of([np.asarray(poly, dtype=np.float64)]), limit)[0]

    def hausdorff_many(self, polys: _Polygons, limit: float = np.inf) -> list[float]:
        """:meth:`hausdorff` of each polygon, all of them in each array operation and KD-tree query."""
        a = polys.vertices
        d2 = _segment_distances_sq(self.points, a, a[polys.nxt])
        forward = np.sqrt(np.minimum.reduceat(d2, polys.first, axis=1)).max(axis=0)
        out = [float(f) for f in forward]
        near = np.flatnonzero(~(forward > limit))
        if not len(near):
            return out
        bound = limit * (1 + 1e-9) + 1e-12 if np.isfinite(limit) else np.inf
        edges = polys.edges_of(near)
        samples, per_edge = _densify_edges(a[edges], a[polys.nxt[edges]], self.step_px)
        counts = np.add.reduceat(per_edge, np.cumsum(polys.sizes[near]) - polys.sizes[near])  # samples per polygon
        for i, known in zip(near, self._backward(_split(samples, counts), forward[near], bound)):
            out[i] = float(max(forward[i], known))
        return out

    def _backward(self, samples: list[np.ndarray], floors: np.ndarray, bound: float) -> list[float]:
        """Per outline, ``max(floor, the largest distance of its samples to the boundary)``, exactly,
        searching most samples coarsely.

        Every :data:`COARSE`-th sample is searched first. The distance is 1-Lipschitz
        along the outline and the samples are at most ``step_px`` apart, which bounds
        the distance of the samples between two searched ones: only the runs where
        that bound could beat the largest distance known so far are searched in full.
        The outlines' searches are made together, two KD-tree queries in all.
        """
        ends = [np.arange(0, len(s), COARSE) for s in samples]
        found = self.tree.query(np.concatenate([s[e] for s, e in zip(samples, ends)]), distance_upper_bound=bound)[0]
        coarse = _split(found, [len(e) for e in ends])
        known = [max(float(f), float(c.max())) for f, c in zip(floors, coarse)]
        fine = []
        for j, (s, e, c) in enumerate(zip(samples, ends, coarse)):
            idx = np.zeros(0, int)
            if np.isfinite(known[j]):
                # run r: the samples after e[r] and before e[r + 1]; the one i steps past e[r]
                # is within min(d_r + i s, d_r+1 + (COARSE - i) s) <= (d_r + d_r+1 + COARSE s) / 2
                upper = 0.5 * (c + np.roll(c, -1) + COARSE * self.step_px)
                runs = np.flatnonzero(upper > known[j])
                idx = (e[runs, None] + np.arange(1, COARSE)[None]).ravel()
                idx = idx[idx < len(s)]
            fine.append(s[idx])
        sizes = [len(f) for f in fine]
        if sum(sizes):
            found = self.tree.query(np.concatenate(fine), distance_upper_bound=bound)[0]
            for j, d in enumerate(_split(found, sizes)):
                if len(d):
                    known[j] = max(known[j], float(d.max()))
        return known


# _Boundary._backward searches every COARSE-th outline sample first.
COARSE = 4


def hausdorff_to_polygon(boundary: np.ndarray, poly: np.ndarray, step_px: float = 0.1) -> float:
    """Symmetric Hausdorff distance (px) between a (K, 2) closed boundary and a (V, 2) polygon outline.

    Boundary points to the outline are exact; outline to boundary uses samples every
    ``step_px`` (overestimates by at most ``step_px / 2``).
    """
    return _Boundary(np.asarray(boundary, dtype=np.float64), step_px).hausdorff(np.asarray(poly, dtype=np.float64))


def _dp(boundary: np.ndarray, eps: float, start: int) -> np.ndarray:
    """Douglas–Peucker on the closed boundary rotated to begin at index ``start``."""
    rolled = np.roll(boundary, -start, axis=0).astype(np.float32).reshape(-1, 1, 2)
    return cv2.approxPolyDP(rolled, eps, True).reshape(-1, 2).astype(np.float64)


def _refine_vertices(boundary: np.ndarray, poly: np.ndarray, trim_px: float = 1.5) -> np.ndarray:
    """Vertices as meets of total-least-squares lines fitted to each edge's boundary run.

    Boundary points within ``trim_px`` of a vertex (the rounded corner) are left out.
    Each edge's line is through its run's mean, normal to the run's principal direction:
    all edges at once, from the runs' 2x2 scatter matrices (the closed-form eigenvector
    of the larger eigenvalue), which is the SVD's line without a loop over the edges.
    A polygon with an edge of fewer than 3 run points, or two parallel neighbouring
    lines, is returned as it is.
    """
    return _refine_many(boundary, _Polygons.of([poly]), [poly], trim_px)[0]


def _refine_many(boundary: np.ndarray, polys: _Polygons, originals: list[np.ndarray],
                 trim_px: float = 1.5) -> list[np.ndarray]:
    """:func:`_refine_vertices` of each polygon (``originals``, as ``polys``), all in each array operation.

    A polygon with an edge of fewer than 3 run points gives up before its lines are
    fitted, as it does alone: at a fit's smallest tolerances those are the polygons of
    hundreds of vertices, where the line fits would be most of the work.
    """
    a = polys.vertices
    ab = a[polys.nxt] - a
    length = np.maximum(np.hypot(ab[:, 0], ab[:, 1]), 1e-12)
    relx, rely = boundary[None, :, 0] - a[:, None, 0], boundary[None, :, 1] - a[:, None, 1]  # (E, K)
    along = (relx * ab[:, 0, None] + rely * ab[:, 1, None]) / length[:, None]
    across = np.abs(ab[:, 0, None] * rely - ab[:, 1, None] * relx) / length[:, None]
    runs = ((along > trim_px) & (length[:, None] - along > trim_px) & (across < 2.0)).astype(np.float64)
    count = runs.sum(axis=1)
    enough = ~polys.any(count < 3)
    out = list(originals)
    if not enough.any():
        return out
    if not enough.all():
        rows = np.repeat(enough, polys.sizes)
        polys = _Polygons.of([q for q, ok in zip(polys.split(a), enough) if ok])
        a, relx, rely, runs, count = a[rows], relx[rows], rely[rows], runs[rows], count[rows]
    # moments about each edge's start vertex (the runs lie within the edge's length of it)
    mx, my = (runs * relx).sum(axis=1) / count, (runs * rely).sum(axis=1) / count
    dx, dy = relx - mx[:, None], rely - my[:, None]
    sxx, syy, sxy = (runs * dx * dx).sum(axis=1), (runs * dy * dy).sum(axis=1), (runs * dx * dy).sum(axis=1)
    theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # the principal direction of each run
    normal = np.stack([-np.sin(theta), np.cos(theta)], axis=1)
    mean = a + np.stack([mx, my], axis=1)
    lines = np.concatenate([normal, -(normal * mean).sum(axis=1, keepdims=True)], axis=1)
    meets = np.cross(lines[polys.prv], lines)  # vertex k on edges k - 1 and k
    meet = ~polys.any(np.abs(meets[:, 2]) < 1e-9)  # no two neighbouring lines parallel
    with np.errstate(divide="ignore", invalid="ignore"):  # the rows of a polygon with parallel lines, not kept
        fitted = polys.split(meets[:, :2] / meets[:, 2:])
    for i, f, ok in zip(np.flatnonzero(enough), fitted, meet):
        if ok:
            out[i] = f
    return out


# Polygons scored together make (vertices x boundary points) arrays of at most about this
# many elements (2 MB of float64). Larger ones leave the caches and are each a fresh
# allocation: the first step of a fit to a 1600 px silhouette has 4 polygons of 300-400
# vertices on 4000-5000 boundary points, which together ran 2-4x slower than one at a time.
BATCH_ELEMENTS = 1 << 18


def _batches(polys: dict[bytes, np.ndarray], boundary_points: int) -> list[list[bytes]]:
    """The keys of ``polys`` in order, in runs whose vertices times ``boundary_points`` stay within
    :data:`BATCH_ELEMENTS` (a polygon larger than that alone)."""
    out: list[list[bytes]] = []
    size = 0
    for key, q in polys.items():
        if not out or (size + len(q)) * boundary_points > BATCH_ELEMENTS:
            out.append([])
            size = 0
        out[-1].append(key)
        size += len(q)
    return out


def fit_polygon(mask: np.ndarray, tol_px: float = 1.0, max_vertices: int = 64, starts: int = 4,
                refine: bool = True) -> Polygon | Failed:
    """The polygon with the fewest vertices within ``tol_px`` (Hausdorff) of the mask's boundary.

    Binary search on the Douglas–Peucker tolerance for the largest one whose polygon
    (after vertex refinement, if ``refine``) still fits, from ``starts`` evenly spaced
    starting points of the closed boundary (DP on a closed curve depends on where it
    starts); the fewest vertices win, then the smaller distance.

    Args:
        mask: (H, W) bool silhouette (its largest region is used).
        tol_px: fit tolerance in pixels (> 0).
        max_vertices: a fit needing more vertices is a failure (>= 3).
        starts: number of starting points tried (>= 1).
        refine: move the vertices to the meets of lines fitted to the edges' boundary runs.

    Returns:
        :class:`Polygon` (vertices in boundary order), or :class:`Failed`.
    """
    if not tol_px > 0:
        raise ValueError(f"tol_px {tol_px!r} must be > 0")
    if max_vertices < 3 or starts < 1:
        raise ValueError(f"max_vertices {max_vertices!r} must be >= 3 and starts {starts!r} >= 1")
    boundary = mask_boundary(mask)
    if isinstance(boundary, Failed):
        return boundary
    index = _Boundary(boundary, step_px=0.25)  # outline-to-boundary overestimates by <= 0.125 px
    span = float(np.ptp(boundary, axis=0).max())

    scored: dict[bytes, tuple[np.ndarray, float]] = {}  # the binary search meets one DP polygon many times

    def attempts(eps: list[float], firsts: np.ndarray) -> list[tuple[np.ndarray, float] | None]:
        """Per start, its DP polygon at its ``eps`` refined and scored, or None if it does not fit;
        the polygons not met before are scored together (in batches of :data:`BATCH_ELEMENTS`)."""
        polys = [_dp(boundary, e, f) for e, f in zip(eps, firsts)]
        new = {q.tobytes(): q for q in polys if len(q) >= 3 and q.tobytes() not in scored}
        for keys in _batches(new, len(boundary)):
            chunk = [new[key] for key in keys]
            fitted = _refine_many(boundary, _Polygons.of(chunk), chunk) if refine else chunk
            scored.update(zip(keys, zip(fitted, index.hausdorff_many(_Polygons.of(fitted), tol_px))))
        out = []
        for q in polys:
            fit = scored.get(q.tobytes()) if len(q) >= 3 else None
            out.append(fit if fit is not None and fit[1] <= tol_px else None)
        return out

    # the starts' binary searches run side by side, one step of each at a time
    firsts = np.linspace(0, len(boundary), starts, endpoint=False).astype(int)
    lo, hi = [0.0] * starts, [max(2.0 * tol_px, 0.25 * span)] * starts
    found = attempts([0.5 * tol_px] * starts, firsts)
    for _ in range(9):  # eps to 1/512 of its range
        mids = [0.5 * (low + high) for low, high in zip(lo, hi)]
        for j, fit in enumerate(attempts(mids, firsts)):
            if fit is not None:
                lo[j], found[j] = mids[j], fit
            else:
                hi[j] = mids[j]
    best: tuple[np.ndarray, float] | None = None
    for fit in found:
        if fit is not None and (best is None or (len(fit[0]), fit[1]) < (len(best[0]), best[1])):
            best = fit
    if best is None or len(best[0]) > max_vertices:
        return Failed(f"no polygon with at most {max_vertices} vertices fits the silhouette within {tol_px} px")
    return Polygon(vertices=best[0], hausdorff_px=best[1])
