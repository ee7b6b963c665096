"""Dense occluders: objects for the exact core from per-pixel gamma maps.

A dense planar-parallax detector gives, for each object it finds, the object's pixels in
a view with their relative affine structure in that view's frame (docs/geometry.md §2):
``x_other ~ H x_own + gamma e_other``. A sample's gamma fixes its pixel in the other view
(:func:`transfer_with_gamma`), so every sample is a vertex seen in both views, and the
exact core (:func:`shadow.scene.lift_objects`, :func:`shadow.render.view_visibility`)
shades it with no further matching: samples of A's map become vertices
``(x_a, transferred x_b)``, samples of B's map (in B's frame: ``H_ba``, ``e_a``) become
``(transferred x_a, x_b)``. For a convex object the surfaces the two cameras see cast the
whole shadow of any light on the segment (docs/geometry.md §6); one view's sheet misses
the faces only the other camera sees.

Models, cheapest first (:data:`MODELS`):

- ``convex``: one object, the convex hull of all samples of both views. Only the
  samples that are hull vertices in the chart ``(x, y, gamma)`` are handed on, so the
  core gets tens of vertices, not thousands.
- ``parts``: per view, convex pieces of the visible surface, one object each; the core
  takes the union of the light they block exactly, so a non-convex object is covered
  without filling its concavities. The samples are cut into image tiles that share their
  border rows and columns (so neighbouring parts touch), each tile into its connected
  samples (not across a gamma jump, an occluding contour, nor between samples of
  different receiving planes); a tile whose hull is not what its samples show (its
  pixels fill less than :data:`MIN_FILL` of its image, or its front stands more than
  :data:`TOLERANCE_PX` off them) is split in four, down to one step; then neighbouring
  parts are merged while their union's hull still is (``merge``). A box gives one part
  per view.
- ``mesh``: per view, the kept samples triangulated in the image (Delaunay), cut where a
  triangle leaves the object's pixels or bridges a gamma jump, as explicit faces. Thousands
  of triangles take the core's per-triangle path: the costly reference.

A tile of one face is flat and a visible surface is open, but the core's convex merge
(docs/geometry.md §3, :func:`shadow.visibility.convex_intervals`) needs a closed solid: it
keeps only the faces that face the receiving pixel, through which a segment leaves a
solid, and a flat polygon or an open surface has no outside to face (a flat part would
cast nothing). So each part and each mesh is closed by a copy of its samples a hair
behind them along the own camera's rays (gamma lowered by :data:`THICKNESS` of the map's
largest gamma): hidden from the own view, hundredths of a pixel away in the other.

Subsampling keeps every ``step``-th pixel of the image grid in x and y, and every
boundary sample (:func:`boundary_samples`), since the boundaries set the shadow's
outline. :func:`choose_model` models no more than the object needs: its convex hull when
the hull is what its samples show.

Conventions: pixel centres at integers, ``(x, y)``; views A (0) and B (1); each map's
gamma is in its own view's frame (:class:`shadow.frame.ViewFrame`: ``H`` own -> other,
``e_other``), the frame the detector measured it in.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .epipolar import relative_affine_structure
from .frame import ViewFrame
from .projective import homogeneous
from .raster import polygon_mask
from .scene import SceneObject

__all__ = [
    "MODELS",
    "THICKNESS",
    "JUMP_RATIO",
    "JUMP_FLOOR",
    "MIN_FILL",
    "TOLERANCE_PX",
    "GammaSamples",
    "gamma_samples",
    "transfer_with_gamma",
    "boundary_samples",
    "subsample",
    "dense_objects",
    "hull_fill",
    "hull_gap_px",
    "choose_model",
]

MODELS = ("convex", "parts", "mesh")
# Qhull's merge radius (px): far above round-off, far below the copies' offset (THICKNESS of the
# largest parallax: hundredths of a pixel).
MERGE_PX = 1e-4
# Gamma offset of the copies that close a part or a mesh, as a fraction of the map's largest
# |gamma|: below the core's coplanar tolerance (shadow.render.COPLANAR_TOLERANCE, of the scene's
# largest |gamma|), so that a part lying in a receiving plane (a platform's top) stays in it.
THICKNESS = 5e-4
# A step between neighbouring samples is a jump (an occluding contour) when its gamma change
# exceeds JUMP_RATIO times the steps beside it on its row or column and JUMP_FLOOR of the
# map's largest gamma (below that a step is round-off, or a curtain too small to matter).
JUMP_RATIO = 3.0
JUMP_FLOOR = 1e-3
# One convex solid may stand for samples when its image is at least MIN_FILL their pixels and
# its front surface stands at most TOLERANCE_PX off them (in the other view): a convex piece's
# pixels fill its hull's image exactly, two pieces side by side leave a gap. The tolerance is
# for exact maps; a matcher's gamma scatters by more, and its parts then stay small and many.
MIN_FILL = 0.97
TOLERANCE_PX = 1.0


@dataclass(frozen=True)
class GammaSamples:
    """One object's dense samples in one view: the pixels of a gamma map (such as
    ``detectors.parallax.gamma_map``'s) that show the object, with their gamma.

    Attributes:
        pixels: (N, 2) integer pixel centres ``(x, y)`` of the object's pixels, no repeats.
        gamma: (N,) their relative affine structure in this view's frame.
        planes: (N,) int, the receiving plane a sample lies in (a platform's top that is the
            object's face), -1 for none; None for no such sample. Such samples become vertices
            of that plane (``SceneObject.on_plane``), and no part joins them to samples off it:
            where a solid stands on a plane its concave corner is no jump in gamma.

    Raises:
        ValueError: no samples, wrong shapes, non-finite values, non-integer or repeated pixels.
    """

    pixels: np.ndarray
    gamma: np.ndarray
    planes: np.ndarray | None = None

    def __post_init__(self) -> None:
        pixels = np.asarray(self.pixels, dtype=np.float64)
        gamma = np.asarray(self.gamma, dtype=np.float64)
        if pixels.ndim != 2 or pixels.shape[1] != 2:
            raise ValueError(f"gamma samples' pixels must be (N, 2), got shape {pixels.shape}")
        if gamma.shape != (len(pixels),):
            raise ValueError(f"gamma samples need one gamma per pixel: {len(pixels)} pixels, gamma of shape {gamma.shape}")
        if not len(pixels):
            raise ValueError("gamma samples: no samples")
        if not np.isfinite(pixels).all():
            raise ValueError("gamma samples' pixels must be finite")
        bad = int(np.count_nonzero(~np.isfinite(gamma)))
        if bad:
            raise ValueError(f"{bad} of {len(gamma)} gamma values are not finite (NaN or inf)")
        if not np.array_equal(pixels, np.round(pixels)):
            raise ValueError("gamma samples' pixels must be integer pixel centres (one sample per pixel of a map)")
        if len(np.unique(pixels, axis=0)) != len(pixels):
            raise ValueError("gamma samples repeat a pixel")
        object.__setattr__(self, "pixels", pixels)
        object.__setattr__(self, "gamma", gamma)
        if self.planes is not None:
            planes = np.asarray(self.planes)
            if planes.shape != gamma.shape or not np.issubdtype(planes.dtype, np.integer) or (planes < -1).any():
                raise ValueError(f"gamma samples' planes must be ({len(gamma)},) plane indices or -1, got {planes.dtype} "
                                 f"of shape {planes.shape}")
            object.__setattr__(self, "planes", planes.astype(np.int64))

    def plane_of(self) -> np.ndarray:
        """(N,) the samples' receiving planes, -1 for none."""
        return self.planes if self.planes is not None else np.full(len(self.gamma), -1, dtype=np.int64)


def gamma_samples(gamma_image: np.ndarray, mask: np.ndarray | None = None,
                  plane_image: np.ndarray | None = None) -> GammaSamples:
    """The samples of an (H, W) gamma image: the pixels of ``mask`` (default: where gamma is finite).

    ``plane_image``: (H, W) int, the receiving plane each pixel lies in, -1 (or below) for none
    (:attr:`GammaSamples.planes`).

    Raises:
        ValueError: a shape differs, the mask selects no pixel, or a selected gamma is not finite.
    """
    gamma_image = np.asarray(gamma_image, dtype=np.float64)
    if gamma_image.ndim != 2:
        raise ValueError(f"gamma image must be (H, W), got shape {gamma_image.shape}")
    mask = np.isfinite(gamma_image) if mask is None else np.asarray(mask, dtype=bool)
    if mask.shape != gamma_image.shape:
        raise ValueError(f"mask of shape {mask.shape} does not match the gamma image's {gamma_image.shape}")
    rows, cols = np.nonzero(mask)
    planes = None
    if plane_image is not None:
        plane_image = np.asarray(plane_image)
        if plane_image.shape != gamma_image.shape:
            raise ValueError(f"plane image of shape {plane_image.shape} does not match the gamma image's {gamma_image.shape}")
        planes = np.maximum(plane_image[rows, cols].astype(np.int64), -1)
    return GammaSamples(np.stack([cols, rows], axis=1), gamma_image[rows, cols], planes)


def transfer_with_gamma(x_own: np.ndarray, gamma: np.ndarray, H_own_other: np.ndarray, e_other: np.ndarray) -> np.ndarray:
    """(N, 2) the other view's pixels ``x_other ~ H x_own + gamma e_other`` of own-view samples.

    Args:
        x_own: (N, 2) own-view pixels.
        gamma: (N,) relative affine structure in the own view's frame.
        H_own_other: (3, 3) base-plane homography own -> other, of that frame.
        e_other: (3,) epipole in the other view, of that frame (homogeneous, may be at infinity).

    Raises:
        ValueError: wrong shapes, non-finite input, a sample that maps to infinity, or samples
            mapped to both sides of the other camera (gamma or the frame is wrong).
    """
    x_own = np.asarray(x_own, dtype=np.float64)
    gamma = np.asarray(gamma, dtype=np.float64)
    H = np.asarray(H_own_other, dtype=np.float64)
    e = np.asarray(e_other, dtype=np.float64)
    if x_own.ndim != 2 or x_own.shape[1] != 2:
        raise ValueError(f"x_own must be (N, 2), got shape {x_own.shape}")
    if gamma.shape != (len(x_own),):
        raise ValueError(f"gamma must be ({len(x_own)},), got shape {gamma.shape}")
    if H.shape != (3, 3) or e.shape != (3,):
        raise ValueError(f"H must be (3, 3) and e (3,), got {H.shape} and {e.shape}")
    if not (np.isfinite(x_own).all() and np.isfinite(gamma).all() and np.isfinite(H).all() and np.isfinite(e).all()):
        raise ValueError("transfer_with_gamma needs finite pixels, gamma, H and e")
    m = homogeneous(x_own) @ H.T + gamma[:, None] * e
    w = m[:, 2]
    if not (np.abs(w) > 1e-12 * np.linalg.norm(m, axis=1)).all():
        raise ValueError("a sample maps to infinity in the other view: its gamma puts it in the other camera's focal plane")
    if (w > 0).any() and (w < 0).any():
        raise ValueError(f"{int(min((w > 0).sum(), (w < 0).sum()))} of {len(w)} samples map behind the other camera; "
                         "gamma or the frame is wrong")
    return m[:, :2] / w[:, None]


# --- the sample grid --------------------------------------------------------------------------


@dataclass(frozen=True)
class _Grid:
    """A map's samples laid out in a padded window: ``index[r, c]`` is the sample there, -1 for none."""

    index: np.ndarray
    origin: np.ndarray  # pixel (x, y) of window cell (0, 0)

    @classmethod
    def of(cls, m: GammaSamples) -> _Grid:
        origin = m.pixels.min(axis=0) - 1  # one cell of padding: every sample has four neighbour cells
        cells = (m.pixels - origin).astype(np.int64)
        size = cells.max(axis=0) + 2
        index = np.full((size[1], size[0]), -1, dtype=np.int64)
        index[cells[:, 1], cells[:, 0]] = np.arange(len(cells))
        return cls(index, origin)

    def steps(self, gamma: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every pair of 4-neighbours both in the map: (E, 2) sample indices, (E,) the step's
        |gamma change|, and (E,) the larger |gamma change| of the steps just before and after it
        on its row or column (inf where neither is in the map)."""
        pairs, change, beside = [], [], []
        for idx in (self.index, self.index.T):  # rows, then columns as rows
            a, b = idx[:, :-1], idx[:, 1:]
            ok = (a >= 0) & (b >= 0)
            d = np.where(ok, np.abs(gamma[b] - gamma[a]), np.nan)
            before, after = np.full_like(d, np.nan), np.full_like(d, np.nan)
            before[:, 1:], after[:, :-1] = d[:, :-1], d[:, 1:]
            pairs.append(np.stack([a[ok], b[ok]], axis=1))
            change.append(d[ok])
            beside.append(np.nan_to_num(np.fmax(before, after)[ok], nan=np.inf))
        return np.concatenate(pairs), np.concatenate(change), np.concatenate(beside)

    def inside(self, xy: np.ndarray) -> np.ndarray:
        """(N,) whether the pixels nearest to points ``xy`` (N, 2) are samples of the map."""
        cells = np.rint(xy - self.origin).astype(np.int64)
        h, w = self.index.shape
        ok = (cells[:, 0] >= 0) & (cells[:, 0] < w) & (cells[:, 1] >= 0) & (cells[:, 1] < h)
        out = np.zeros(len(xy), dtype=bool)
        out[ok] = self.index[cells[ok, 1], cells[ok, 0]] >= 0
        return out


@dataclass(frozen=True)
class _Steps:
    """A map's 4-neighbour pairs and where its outline runs between them.

    A step is a jump (an occluding contour) when its gamma change exceeds ``jump_ratio``
    times the larger of the steps beside it on its row or column, and :data:`JUMP_FLOOR` of
    the map's largest |gamma|. Along a face the steps change smoothly and at a crease the
    step lies between the faces' steps, however steep a face is seen; a contour between two
    surfaces stands out from both sides. A step between samples of different receiving
    planes is cut too.

    Attributes:
        pairs: (E, 2) sample indices. change: (E,) |gamma change|. cut: (E,) on the outline.
    """

    pairs: np.ndarray
    change: np.ndarray
    cut: np.ndarray

    @classmethod
    def of(cls, m: GammaSamples, jump_ratio: float) -> _Steps:
        pairs, change, beside = _Grid.of(m).steps(m.gamma)
        floor = JUMP_FLOOR * float(np.abs(m.gamma).max())
        planes = m.plane_of()
        cut = ((change > jump_ratio * beside) & (change > floor)) | (planes[pairs[:, 0]] != planes[pairs[:, 1]])
        return cls(pairs, change, cut)

    def local_slope(self, n: int) -> np.ndarray:
        """(n,) per sample, the largest gamma change to a 4-neighbour not across the outline."""
        out = np.zeros(n)
        keep = ~self.cut
        for side in (0, 1):
            np.maximum.at(out, self.pairs[keep, side], self.change[keep])
        return out


def boundary_samples(m: GammaSamples, jump_ratio: float = JUMP_RATIO) -> np.ndarray:
    """(N,) True for the samples on the map's outline: a 4-neighbour missing, across a gamma jump,
    or on another receiving plane (:attr:`GammaSamples.planes`); see :class:`_Steps` for jumps.

    A jump is an occluding contour inside the silhouette, which outlines a shadow as the
    silhouette does.
    """
    return _outline(m, _Steps.of(m, jump_ratio))


def _outline(m: GammaSamples, steps: _Steps) -> np.ndarray:
    idx = _Grid.of(m).index
    present = idx >= 0
    missing = np.zeros_like(present)
    missing[1:-1, 1:-1] = ~(present[:-2, 1:-1] & present[2:, 1:-1] & present[1:-1, :-2] & present[1:-1, 2:])
    out = np.zeros(len(m.gamma), dtype=bool)
    out[idx[present & missing]] = True
    out[steps.pairs[steps.cut].ravel()] = True
    return out


def subsample(m: GammaSamples, step: int, jump_ratio: float = JUMP_RATIO) -> np.ndarray:
    """(N,) True for the samples kept at ``step`` px: the image grid's every ``step``-th row and
    column, and every boundary sample (:func:`boundary_samples`).

    The grid is anchored at pixel (0, 0), so the maps of one image share it.
    """
    return _kept(m, _check_step(step), _Steps.of(m, jump_ratio))


def _kept(m: GammaSamples, step: int, steps: _Steps) -> np.ndarray:
    if step == 1:
        return np.ones(len(m.gamma), dtype=bool)
    return (m.pixels % step == 0).all(axis=1) | _outline(m, steps)


def _check_step(step) -> int:
    if int(step) != step or step < 1:
        raise ValueError(f"subsampling step must be a positive whole number of pixels, got {step}")
    return int(step)


# --- a view's samples as vertices -------------------------------------------------------------


@dataclass(frozen=True)
class _ViewMap:
    """One view's map, prepared: which samples are kept, its jump-free neighbour pairs, and
    every sample and its copy as a vertex.

    Point ``i < N`` is sample ``i``; point ``N + i`` is its copy a hair behind it
    (gamma lowered by the thickness), on the same own-view ray.

    Attributes:
        view: 0 (A) or 1 (B). frame: the frame the map's gamma is in.
        pixels, gamma: (N, 2), (N,) the map's samples. keep: (N,) kept by the subsampling.
        edges: (E, 2) 4-neighbour pairs not across a gamma jump nor between samples of different planes.
        slope: (N,) per sample, the largest gamma change to a 4-neighbour not across the outline.
        gamma_px: the other view's pixels per unit of gamma (median over the samples).
        chart: (2N, 3) ``(x, y, gamma)`` of the points in the own frame.
        x_a, x_b: (2N, 2) the points' pixels in A and B.
        on_plane: (2N,) the receiving plane of each point (copies: -1, they are off it).
    """

    view: int
    frame: ViewFrame
    pixels: np.ndarray
    gamma: np.ndarray
    keep: np.ndarray
    edges: np.ndarray
    slope: np.ndarray
    gamma_px: float
    chart: np.ndarray
    x_a: np.ndarray
    x_b: np.ndarray
    on_plane: np.ndarray

    @classmethod
    def of(cls, view: int, m: GammaSamples, frame: ViewFrame, step: int, jump_ratio: float, thickness: float) -> _ViewMap:
        steps = _Steps.of(m, jump_ratio)
        gamma = np.concatenate([m.gamma, m.gamma - thickness * np.abs(m.gamma).max()])
        pixels = np.concatenate([m.pixels, m.pixels])
        other = transfer_with_gamma(pixels, gamma, frame.H, frame.e_other)
        x_a, x_b = (pixels, other) if view == 0 else (other, pixels)
        return cls(view, frame, m.pixels, m.gamma, _kept(m, step, steps), steps.pairs[~steps.cut],
                   steps.local_slope(len(m.gamma)),
                   _gamma_px(frame, m.pixels, m.gamma), np.column_stack([pixels, gamma]), x_a, x_b,
                   np.concatenate([m.plane_of(), np.full(len(m.gamma), -1, dtype=np.int64)]))

    @property
    def n(self) -> int:
        return len(self.gamma)

    def with_copies(self, samples: np.ndarray) -> np.ndarray:
        """Point indices of samples and of their copies."""
        return np.concatenate([samples, samples + self.n])

    def chart_in(self, view: int, frame: ViewFrame, points: np.ndarray) -> np.ndarray:
        """(n, 3) chart ``(x, y, gamma)`` of points in view ``view``'s frame."""
        if view == self.view:
            return self.chart[points]
        own, other = (self.x_a[points], self.x_b[points]) if view == 0 else (self.x_b[points], self.x_a[points])
        return np.column_stack([own, relative_affine_structure(frame.H, frame.e_other, own, other)])

    def other_view_px(self, samples: np.ndarray, gamma: np.ndarray) -> np.ndarray:
        """(n,) how far in the other view the samples move when their gamma becomes ``gamma``."""
        moved = transfer_with_gamma(self.pixels[samples], gamma, self.frame.H, self.frame.e_other)
        at = self.x_b[samples] if self.view == 0 else self.x_a[samples]
        return np.linalg.norm(moved - at, axis=1)


def _scene_object(ident: str, plane: int, vm: _ViewMap | list[_ViewMap], points, faces=()) -> SceneObject:
    """The object of points (indices, one array per view map) of one or more views' maps."""
    vms, points = (vm, points) if isinstance(vm, list) else ([vm], [points])
    x_a = np.concatenate([v.x_a[p] for v, p in zip(vms, points)])
    x_b = np.concatenate([v.x_b[p] for v, p in zip(vms, points)])
    on_plane = np.concatenate([v.on_plane[p] for v, p in zip(vms, points)])
    n = len(x_a)
    return SceneObject(ident, plane, tuple(f"{ident}_{i}" for i in range(n)), x_a, x_b, np.zeros(n, dtype=bool),
                       tuple(faces), on_plane if (on_plane >= 0).any() else None)


@dataclass(frozen=True)
class _Hull:
    """A convex hull in a chart ``(x, y, gamma)``, found with gamma in pixels of the other view.

    Pixels and the other view's parallax are one measure, so Qhull's merge radius is a
    distance in pixels: facets within :data:`MERGE_PX` of coplanar are merged and the
    vertices inside them dropped. Samples of one face are coplanar to round-off, and
    without the merge their hull keeps slivers whose planes round-off tilts, which the
    core's convexity test (:func:`shadow.scene._is_convex`, at 1e-9) then reads as a
    non-convex solid and shades by its slower per-triangle path.

    Attributes:
        vertices: indices of the input points that are hull vertices.
        equations: (F, 4) facets ``n . s + d <= 0`` inside, in scaled coordinates ``s``.
        mean, scale: (3,) the scaling, ``s = (chart - mean) * scale``.
    """

    vertices: np.ndarray
    equations: np.ndarray
    mean: np.ndarray
    scale: np.ndarray

    @classmethod
    def of(cls, chart: np.ndarray, gamma_px: float) -> _Hull | None:
        """The hull of (N, 3) chart points, None when they span no volume.

        ``gamma_px``: pixels the other view's pixel moves per unit of gamma.
        """
        from scipy.spatial import ConvexHull, QhullError  # scipy comes with scikit-image

        if len(chart) < 4:
            return None
        mean, scale = chart.mean(axis=0), np.array([1.0, 1.0, gamma_px])
        try:
            hull = ConvexHull((chart - mean) * scale, qhull_options=f"Qt C{MERGE_PX:g}")
        except QhullError:
            return None
        return cls(hull.vertices, hull.equations, mean, scale)

    def front_gamma(self, chart: np.ndarray) -> np.ndarray:
        """(n,) the gamma of the hull's surface facing the own camera at the points' pixels.

        In the chart the own camera's rays are the lines of constant (x, y) (the camera is
        the point at infinity of the gamma axis), so that surface is the lowest of the
        facets that bound gamma from above.
        """
        s = (chart - self.mean) * self.scale
        eq = self.equations[self.equations[:, 2] > 1e-9]
        if not len(eq):
            return chart[:, 2].copy()
        top = -(eq[:, 3:4] + eq[:, 0:1] * s[:, 0] + eq[:, 1:2] * s[:, 1]) / eq[:, 2:3]
        return top.min(axis=0) / self.scale[2] + self.mean[2]


def _gamma_px(frame: ViewFrame, pixels: np.ndarray, gamma: np.ndarray) -> float:
    """Median pixels the other view's pixel moves per unit of gamma, at the samples:
    ``|d/dgamma (H x + gamma e) / w|``."""
    m = homogeneous(pixels) @ frame.H.T + gamma[:, None] * frame.e_other
    w = m[:, 2:3]
    d = (frame.e_other[:2] * w - m[:, :2] * frame.e_other[2]) / w**2
    return max(float(np.median(np.linalg.norm(d, axis=1))), 1e-12)


def _convex_hull_2d(points: np.ndarray) -> np.ndarray:
    """(M, 2) counter-clockwise convex hull of image points that do not lie in one line."""
    from scipy.spatial import ConvexHull

    return points[ConvexHull(points).vertices]


def _image_fill(own_pixels: np.ndarray, hull_points: np.ndarray) -> float:
    """Share of the pixels whose centres lie in the convex hull of ``hull_points`` that are
    ``own_pixels``, for hull points that hold the own pixels' extremes; 1 for points in one line."""
    if not _spans_area(hull_points):
        return 1.0
    # In a window of the hull's own (the other view's samples may transfer outside the image).
    lo = np.floor(np.minimum(hull_points.min(axis=0), own_pixels.min(axis=0)))
    size = (np.ceil(np.maximum(hull_points.max(axis=0), own_pixels.max(axis=0))) - lo).astype(np.int64) + 1
    mask = polygon_mask(_convex_hull_2d(hull_points) - lo, (int(size[1]), int(size[0])))
    cells = (own_pixels - lo).astype(np.int64)
    mask[cells[:, 1], cells[:, 0]] = True  # a pixel on the hull's border counts whatever the border rule says
    return len(own_pixels) / int(mask.sum())


def _front_gap_px(vm: _ViewMap, samples: np.ndarray, hull: _Hull, chart: np.ndarray) -> float:
    """How far (px, in the other view) the hull's front surface stands off the samples it models.

    ``chart``: the samples' chart in the hull's frame. A hull over a concave surface (the
    inside corner of a cube on a slab) bridges it in front of the samples there.
    """
    front = hull.front_gamma(chart)
    over = np.flatnonzero(front > chart[:, 2])
    if not len(over):
        return 0.0
    return float(vm.other_view_px(samples[over], front[over]).max())


def _spans_area(pixels: np.ndarray) -> bool:
    """Whether image points (n, 2) do not all lie in one line."""
    if len(pixels) < 3:
        return False
    s = np.linalg.svd(pixels - pixels.mean(axis=0), compute_uv=False)
    return bool(s[1] > 1e-9 * max(s[0], 1.0))


# --- convex ------------------------------------------------------------------------------------


def _joint_hull(vms: list[_ViewMap], chart_vm: _ViewMap, samples: list[np.ndarray]) -> tuple[_Hull, list[np.ndarray]]:
    """The hull of the given samples of every view, in ``chart_vm``'s chart; closed by the samples'
    copies when the samples alone are flat. Returns it with the point indices per view it was built from."""
    view, frame = chart_vm.view, chart_vm.frame
    points = samples
    hull = _Hull.of(np.concatenate([vm.chart_in(view, frame, p) for vm, p in zip(vms, points)]), chart_vm.gamma_px)
    if hull is None:
        points = [vm.with_copies(p) for vm, p in zip(vms, samples)]
        hull = _Hull.of(np.concatenate([vm.chart_in(view, frame, p) for vm, p in zip(vms, points)]), chart_vm.gamma_px)
    if hull is None:
        raise ValueError("the object's samples are too few or lie in one line; no solid to model")
    return hull, points


def _convex_object(vms: list[_ViewMap], ident: str, plane: int) -> SceneObject:
    """One object: the convex hull of every view's kept samples, as its hull vertices only.

    The hull is found in the first view's chart; a projective map that keeps every point in
    front of the camera keeps hulls, so it is the hull the core computes in either view.
    """
    hull, points = _joint_hull(vms, vms[0], [np.flatnonzero(vm.keep) for vm in vms])
    ends = np.cumsum([0] + [len(p) for p in points])
    chosen = [p[np.sort(hull.vertices[(hull.vertices >= a) & (hull.vertices < b)]) - a]
              for p, a, b in zip(points, ends[:-1], ends[1:])]
    return _scene_object(ident, plane, vms, chosen)


# --- parts: tiles split where they are not convex, merged while they stay convex -------------------


@dataclass(frozen=True)
class _Part:
    """Samples of one view modelled by one convex solid.

    Attributes:
        samples: sorted sample indices (full resolution) it stands for.
        points: point indices (samples kept, and copies) of its hull's vertices; empty for a
            sliver (its kept samples lie in one line: no hull of its own).
        box: ``(x0, y0, x1, y1)`` the tile's pixel range, inclusive.
    """

    samples: np.ndarray
    points: np.ndarray
    box: tuple[int, int, int, int]

    @property
    def sliver(self) -> bool:
        return not len(self.points)


@dataclass(frozen=True)
class _PartRule:
    """When a convex solid may stand for samples: its image is at least ``min_fill`` their pixels,
    and its front surface is within ``tol_px`` of them (in the other view)."""

    min_fill: float
    tol_px: float

    def fills_image(self, vm: _ViewMap, samples: np.ndarray, candidates: np.ndarray) -> bool:
        """The image half of the rule, which needs no hull in 3D: ``candidates`` (point indices)
        hold the samples' extreme pixels."""
        return _image_fill(vm.pixels[samples], vm.pixels[candidates % vm.n]) >= self.min_fill

    def part(self, vm: _ViewMap, samples: np.ndarray, box, candidates: np.ndarray) -> tuple[_Part, bool]:
        """The part of ``samples`` hulled from point indices ``candidates``, and whether it fits the rule."""
        kept = samples[vm.keep[samples]]
        hull = _Hull.of(vm.chart[candidates], vm.gamma_px) if _spans_area(vm.pixels[kept]) else None
        if hull is None:  # a line of samples (or a map of gamma 0 only, whose copies coincide with it)
            return _Part(samples, np.zeros(0, dtype=np.int64), box), False
        points = candidates[hull.vertices]
        fits = (self.fills_image(vm, samples, points)
                and _front_gap_px(vm, samples, hull, vm.chart[samples]) <= self.tol_px)
        return _Part(samples, points, box), fits


def _components(vm: _ViewMap, samples: np.ndarray) -> list[np.ndarray]:
    """The samples split into sets connected through 4-neighbours not across the outline
    (a gamma jump, or a change of receiving plane)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    local = np.full(vm.n, -1, dtype=np.int64)
    local[samples] = np.arange(len(samples))
    e = local[vm.edges]
    e = e[(e >= 0).all(axis=1)]
    graph = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(len(samples), len(samples)))
    count, labels = connected_components(graph, directed=False)
    order = np.argsort(labels, kind="stable")
    return np.split(samples[order], np.cumsum(np.bincount(labels, minlength=count))[:-1])


def _tile_cell(step: int, tile_px: float) -> int:
    """Tile size (px): ``tile_px`` rounded to whole sampling steps, so tile borders are sample rows."""
    if not tile_px >= 1:
        raise ValueError(f"tile size must be at least 1 px, got {tile_px}")
    return step * max(1, int(round(tile_px / step)))


def _in_box(pixels: np.ndarray, box) -> np.ndarray:
    x0, y0, x1, y1 = box
    return (pixels[:, 0] >= x0) & (pixels[:, 0] <= x1) & (pixels[:, 1] >= y0) & (pixels[:, 1] <= y1)


def _tiles(vm: _ViewMap, cell: int) -> list[tuple[tuple[int, int, int, int], np.ndarray]]:
    """``(box, samples)`` per tile of ``cell`` px holding samples; tiles share their border rows and columns."""
    cols = np.unique(np.concatenate([vm.pixels[:, 0] // cell, (vm.pixels[:, 0] - 1) // cell])).astype(np.int64)
    rows = np.unique(np.concatenate([vm.pixels[:, 1] // cell, (vm.pixels[:, 1] - 1) // cell])).astype(np.int64)
    out = []
    for c in cols:
        in_col = np.flatnonzero((vm.pixels[:, 0] >= c * cell) & (vm.pixels[:, 0] <= (c + 1) * cell))
        for r in rows:
            box = (int(c * cell), int(r * cell), int((c + 1) * cell), int((r + 1) * cell))
            samples = in_col[_in_box(vm.pixels[in_col], box)]
            if len(samples):
                out.append((box, samples))
    return out


def _halves(lo: int, hi: int, step: int) -> list[tuple[int, int]]:
    """``[lo, hi]`` cut at a sample row near its middle into two ranges sharing it, or kept whole when too short."""
    if hi - lo < 2 * step:
        return [(lo, hi)]
    mid = lo + step * ((hi - lo) // (2 * step))
    return [(lo, mid), (mid, hi)]


def _split(vm: _ViewMap, rule: _PartRule, box, samples: np.ndarray, step: int) -> list[_Part]:
    """Parts of one tile's connected samples: the tile's hull where it fits the rule, else its
    quarters' parts, down to tiles of one step."""
    stack, out = [(box, samples)], []
    while stack:
        box, samples = stack.pop()
        candidates = vm.with_copies(samples[vm.keep[samples]])
        x0, y0, x1, y1 = box
        quarters = [(a, b, c, d) for a, c in _halves(x0, x1, step) for b, d in _halves(y0, y1, step)]
        part, fits = None, False
        if len(quarters) == 1 or rule.fills_image(vm, samples, candidates):
            part, fits = rule.part(vm, samples, box, candidates)
        if part is not None and (fits or part.sliver or len(quarters) == 1):
            out.append(part)
            continue
        for q in quarters:
            inside = samples[_in_box(vm.pixels[samples], q)]
            stack += [(q, c) for c in _components(vm, inside)]
    return out


def _adjacency(vm: _ViewMap, parts: list[_Part]) -> list[set[int]]:
    """Per part, the parts that share a sample with it or hold a jump-free 4-neighbour of one of its samples."""
    from scipy.sparse import coo_matrix, identity

    rows = np.concatenate([np.full(len(p.samples), i) for i, p in enumerate(parts)])
    cols = np.concatenate([p.samples for p in parts])
    member = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(parts), vm.n)).tocsr()
    e = vm.edges
    touch = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(vm.n, vm.n))
    touch = (touch + touch.T + identity(vm.n)).tocsr()
    near = (member @ touch @ member.T).tocoo()
    out = [set() for _ in parts]
    for i, j in zip(near.row.tolist(), near.col.tolist()):
        if i != j:
            out[i].add(j)
    return out


def _merged(vm: _ViewMap, rule: _PartRule, p: _Part, q: _Part) -> tuple[_Part, bool]:
    """The union of two parts hulled from their hull vertices (the hull of a union is the hull of
    the parts' hulls), and whether it fits the rule."""
    samples = np.union1d(p.samples, q.samples)
    q_points = q.points if len(q.points) else vm.with_copies(q.samples[vm.keep[q.samples]])
    candidates = np.unique(np.concatenate([p.points, q_points]))
    box = (min(p.box[0], q.box[0]), min(p.box[1], q.box[1]), max(p.box[2], q.box[2]), max(p.box[3], q.box[3]))
    return rule.part(vm, samples, box, candidates)


def _merge(vm: _ViewMap, rule: _PartRule, parts: list[_Part], grow: bool) -> list[_Part]:
    """Slivers joined to a neighbour that stays within the rule with them (or left out), and, with
    ``grow``, every part grown greedily, largest first, by the neighbours it stays within the rule with."""
    alive = dict(enumerate(parts))
    near = dict(enumerate(_adjacency(vm, parts)))

    def absorb(i: int, j: int, union: _Part) -> None:
        alive[i] = union
        del alive[j]
        for k in near.pop(j) - {i}:
            near[k].discard(j)
            near[k].add(i)
            near[i].add(k)
        near[i].discard(j)

    for j in [j for j, p in alive.items() if p.sliver]:
        for i in sorted((i for i in near[j] if i in alive and not alive[i].sliver), key=lambda i: -len(alive[i].samples)):
            union, fits = _merged(vm, rule, alive[i], alive[j])
            if fits:
                absorb(i, j, union)
                break
        else:
            del alive[j]
            for k in near.pop(j):
                near[k].discard(j)
    if grow:
        for i in sorted(alive, key=lambda i: -len(alive[i].samples)):
            tried: set[int] = set()
            while i in alive:
                todo = sorted((j for j in near[i] - tried if j in alive), key=lambda j: -len(alive[j].samples))
                if not todo:
                    break
                j = todo[0]
                tried.add(j)
                union, fits = _merged(vm, rule, alive[i], alive[j])
                if fits:
                    absorb(i, j, union)
                    tried.clear()
    return list(alive.values())


def _part_objects(vm: _ViewMap, rule: _PartRule, cell: int, step: int, grow: bool, ident: str,
                  plane: int) -> list[SceneObject]:
    """One convex object per part of a view: tiles of ``cell`` px, cut into their connected
    samples, split while their hull does not fit the rule, then merged (:func:`_merge`)."""
    parts = [p for box, samples in _tiles(vm, cell) for c in _components(vm, samples) for p in _split(vm, rule, box, c, step)]
    parts = _merge(vm, rule, parts, grow)
    return [_scene_object(f"{ident}_{'ab'[vm.view]}{n}", plane, vm, p.points)
            for n, p in enumerate(parts)]


# --- mesh --------------------------------------------------------------------------------------


def _mesh_triangles(vm: _ViewMap, jump_ratio: float) -> np.ndarray:
    """(T, 3) Delaunay triangles of the kept samples in the own image that lie on the object's
    pixels (centroid on a sample) and bridge no gamma jump, as sample indices.

    An edge bridges a jump when its gamma change per pixel exceeds ``jump_ratio`` times the
    steepest step at either end (:attr:`_ViewMap.slope`) and :data:`JUMP_FLOOR` of the
    map's largest gamma, as :class:`_Steps` judges neighbours.
    """
    from scipy.spatial import Delaunay, QhullError

    kept = np.flatnonzero(vm.keep)
    pix = vm.pixels[kept]
    if not _spans_area(pix):
        return np.zeros((0, 3), dtype=np.int64)
    try:
        tris = Delaunay(pix).simplices
    except QhullError:
        return np.zeros((0, 3), dtype=np.int64)
    ok = _Grid.of(GammaSamples(vm.pixels, vm.gamma)).inside(pix[tris].mean(axis=1))
    gamma, slope = vm.gamma[kept], vm.slope[kept]
    floor = JUMP_FLOOR * float(np.abs(vm.gamma).max())
    for i, j in ((0, 1), (1, 2), (2, 0)):
        length = np.linalg.norm(pix[tris[:, i]] - pix[tris[:, j]], axis=1)
        change = np.abs(gamma[tris[:, i]] - gamma[tris[:, j]])
        ok &= (change <= jump_ratio * np.maximum(slope[tris[:, i]], slope[tris[:, j]]) * length) | (change <= floor)
    return kept[tris[ok]]


def _closed_shell(tris: np.ndarray, n: int) -> list[tuple[int, int, int]]:
    """Faces of a triangulated sheet of ``n`` vertices closed by its copies (vertices ``n..2n-1``):
    the sheet, the copy reversed, and two triangles per border edge between them."""
    edges = np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1)
    uniq, count = np.unique(edges, axis=0, return_counts=True)
    faces = [tuple(t) for t in tris.tolist()]
    faces += [(k + n, j + n, i + n) for i, j, k in tris.tolist()]
    for i, j in uniq[count == 1].tolist():
        faces += [(i, j, j + n), (i, j + n, i + n)]
    return faces


def _mesh_object(vm: _ViewMap, jump_ratio: float, ident: str, plane: int) -> SceneObject | None:
    """One view's kept samples as a triangulated sheet closed into a thin shell (explicit faces);
    None when no triangle survives the cuts."""
    tris = _mesh_triangles(vm, jump_ratio)
    if not len(tris):
        return None
    used, local = np.unique(tris, return_inverse=True)
    points = vm.with_copies(used)
    faces = _closed_shell(local.reshape(tris.shape), len(used))
    return _scene_object(f"{ident}_{'ab'[vm.view]}", plane, vm, points, faces)


# --- the public entry points --------------------------------------------------------------------


def _given_views(frames, samples_a: GammaSamples | None,
                 samples_b: GammaSamples | None) -> list[tuple[int, GammaSamples, ViewFrame]]:
    if samples_a is None and samples_b is None:
        raise ValueError("no samples given: pass samples_a, samples_b or both")
    if len(frames) != 2:
        raise ValueError(f"frames must be (frame of A, frame of B), got {len(frames)} items")
    out = []
    for view, m in enumerate((samples_a, samples_b)):
        if m is None:
            continue
        if not isinstance(m, GammaSamples):
            raise ValueError(f"samples_{'ab'[view]} must be GammaSamples (see gamma_samples), got {type(m).__name__}")
        if frames[view] is None:
            raise ValueError(f"samples_{'ab'[view]} are given but not the frame of view {'AB'[view]} their gamma is in")
        out.append((view, m, frames[view]))
    return out


def _view_maps(frames, samples_a, samples_b, step: int, jump_ratio: float, thickness: float) -> list[_ViewMap]:
    step = _check_step(step)
    if not 0 < thickness < 1e-3:
        raise ValueError(f"thickness must be in (0, 1e-3), below the core's coplanar tolerance; got {thickness}")
    given = _given_views(frames, samples_a, samples_b)
    return [_ViewMap.of(view, m, frame, step, jump_ratio, thickness) for view, m, frame in given]


def dense_objects(
    frames: tuple[ViewFrame | None, ViewFrame | None],
    samples_a: GammaSamples | None = None,
    samples_b: GammaSamples | None = None,
    model: str = "convex",
    step: int = 1,
    tile_px: float = 64,
    merge: bool = True,
    ident: str = "dense",
    plane: int = 0,
    tol_px: float = TOLERANCE_PX,
    min_fill: float = MIN_FILL,
    jump_ratio: float = JUMP_RATIO,
    thickness: float = THICKNESS,
) -> tuple[SceneObject, ...]:
    """``SceneObject`` s that model one object from its gamma maps in view A and/or B.

    Args:
        frames: ``(frame of A, frame of B)``, the frames the maps' gamma is in (A's: ``H_ab``,
            ``e_b``; B's: ``H_ba``, ``e_a``); the one of a view without samples may be None.
        samples_a, samples_b: the object's samples in A and in B (at least one).
        model: ``convex``, ``parts`` or ``mesh`` (module docstring).
        step: subsampling step (px) of the interior; boundary samples are all kept.
        tile_px: the starting tile size of ``parts`` (px), rounded to whole steps; tiles are split
            where needed, so with ``merge`` it sets the build's speed more than the parts.
        merge: whether ``parts`` merges neighbouring parts while their union stays convex.
        ident: name of the object (parts and meshes get suffixes).
        plane: index of the plane the object stands on (as :class:`shadow.scene.SceneObject`).
        tol_px, min_fill: when one convex part may stand for samples (:data:`TOLERANCE_PX`,
            :data:`MIN_FILL`).
        jump_ratio: a step's gamma change, over the steps beside it, that counts as a jump
            (:data:`JUMP_RATIO`).
        thickness: the closing copies' gamma offset, as a fraction of the map's largest |gamma|.

    Returns:
        The objects (one for ``convex``, one per part for ``parts``, one per view for ``mesh``);
        their vertices are seen in both views and are not base points.

    Raises:
        ValueError: an unknown model, no samples, samples without their frame, a bad step, tile size or
            thickness, or samples that span no solid.
    """
    if model not in MODELS:
        raise ValueError(f"unknown dense model '{model}': expected one of {', '.join(MODELS)}")
    vms = _view_maps(frames, samples_a, samples_b, step, jump_ratio, thickness)
    if model == "convex":
        return (_convex_object(vms, ident, plane),)
    if model == "parts":
        rule, cell = _PartRule(min_fill, tol_px), _tile_cell(int(step), tile_px)
        out = tuple(o for vm in vms for o in _part_objects(vm, rule, cell, int(step), merge, ident, plane))
    else:
        out = tuple(o for vm in vms if (o := _mesh_object(vm, jump_ratio, ident, plane)) is not None)
    if not out:
        raise ValueError(f"object '{ident}': its samples span no solid (lines of pixels, or gamma 0 throughout)")
    return out


def hull_fill(
    frames: tuple[ViewFrame | None, ViewFrame | None],
    samples_a: GammaSamples | None = None,
    samples_b: GammaSamples | None = None,
) -> dict[str, float]:
    """Per view with samples (``"a"``, ``"b"``): the share of its convex hull's image that the object's pixels fill.

    The hull's image in a view is the convex hull of the view's own samples and of the
    other view's samples transferred into it; its pixels are those whose centres lie in
    that polygon (or are samples). Near 1, a convex model covers little that is not there.
    """
    given = _given_views(frames, samples_a, samples_b)
    out = {}
    for view, m, _ in given:
        others = [transfer_with_gamma(om.pixels, om.gamma, oframe.H, oframe.e_other) for v, om, oframe in given if v != view]
        out["ab"[view]] = _image_fill(m.pixels, np.concatenate([m.pixels, *others]))
    return out


def hull_gap_px(
    frames: tuple[ViewFrame | None, ViewFrame | None],
    samples_a: GammaSamples | None = None,
    samples_b: GammaSamples | None = None,
) -> dict[str, float]:
    """Per view with samples: how far (px, in the other view) the front of the object's convex hull
    stands off its samples. Near 0, the hull bridges no concave surface (the hull of both views'
    samples, as ``convex`` models it)."""
    vms = _view_maps(frames, samples_a, samples_b, 1, JUMP_RATIO, THICKNESS)
    samples = [np.arange(vm.n) for vm in vms]
    out = {}
    for vm in vms:
        hull, _ = _joint_hull(vms, vm, samples)
        out["ab"[vm.view]] = _front_gap_px(vm, samples[vms.index(vm)], hull, vm.chart[: vm.n])
    return out


def choose_model(
    frames: tuple[ViewFrame | None, ViewFrame | None],
    samples_a: GammaSamples | None = None,
    samples_b: GammaSamples | None = None,
    min_fill: float = MIN_FILL,
    tol_px: float = TOLERANCE_PX,
) -> tuple[str, str]:
    """``(model, reason)``: ``convex`` when the object's convex hull is what its samples show in
    every view with samples (its pixels fill at least ``min_fill`` of the hull's image,
    :func:`hull_fill`, and the hull's front is within ``tol_px`` of them, :func:`hull_gap_px`),
    else ``parts``; the reason is one line for a report."""
    fills, gaps = hull_fill(frames, samples_a, samples_b), hull_gap_px(frames, samples_a, samples_b)
    said = ", ".join(f"{v.upper()} {fills[v]:.0%} filled, {gaps[v]:.1f} px off" for v in fills)
    if min(fills.values()) >= min_fill and max(gaps.values()) <= tol_px:
        return "convex", f"its convex hull is what its samples show ({said})"
    low = [v for v in fills if fills[v] < min_fill]
    if low:
        v = min(low, key=fills.get)
        why = f"its pixels fill only {fills[v]:.0%} of the hull's image in {v.upper()}"
    else:
        v = max(gaps, key=gaps.get)
        why = f"the hull's front stands {gaps[v]:.1f} px off its samples in {v.upper()} (a concave surface)"
    return "parts", f"{why} ({said})"
