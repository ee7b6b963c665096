"""Two-view scene geometry from plane and object correspondences.

The inputs are the paper's 2D data: reference points on each plane seen in both
views, each plane's image region, and object vertices (matched where seen in both
views; base points need one view). From them this module fits the plane
homographies, the epipoles, and each view's oriented frame (:mod:`shadow.frame`),
and lifts every object vertex into it. No 3D reconstruction and no calibration.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .epipolar import Epipole, fit_epipole, relative_affine_structure
from .failure import Failed
from .frame import ViewFrame, lift_plane_points
from .homography import fit_homography, transfer_error, transfer_leverage
from .projective import cofactor4, homogeneous

__all__ = [
    "Plane",
    "SceneObject",
    "vertex_planes",
    "Correspondences",
    "GeometryError",
    "ViewGeometry",
    "LiftedObject",
    "solve_view",
    "lift_objects",
    "check_plane_consistency",
    "base_point_warnings",
    "pooled_noise_px",
    "shrink_noise_px",
    "residual_noise_px",
    "shrunk_noise_px",
]


# Singular value ratio of the parallax lines above which the epipole is reported as poorly constrained.
EPIPOLE_CONDITIONING_WARNING = 0.6
BASE_TOLERANCE_PX = 2.0
BASE_TOLERANCE_SIGMA = 5.3
# Medians of chi-square with 2 and 1 degrees of freedom; the stated noise's weight in degrees of freedom.
CHI2_2_MEDIAN = 1.3863
CHI2_1_MEDIAN = 0.4549
PRIOR_DOF = 2
# The detectors' noise the geometry assumes when not told (px); shadowpair passes refine.sigma_px.
DEFAULT_NOISE_PX = 1.0


class GeometryError(ValueError):
    """The correspondences cannot give a trustworthy geometry (a one-line reason)."""


@dataclass(frozen=True)
class Plane:
    """A receiving plane.

    Attributes:
        id: name.
        point_ids: (N,) ids of the reference points seen in both views.
        points_a, points_b: (N, 2) reference points in views A and B.
        region_a, region_b: (M, 2) image polygon of the plane in each view, or None
            for the whole image.
    """

    id: str
    point_ids: tuple[str, ...]
    points_a: np.ndarray
    points_b: np.ndarray
    region_a: np.ndarray | None = None
    region_b: np.ndarray | None = None


@dataclass(frozen=True)
class SceneObject:
    """An occluding object as a polyhedron.

    Attributes:
        id: name.
        plane: index of the plane it stands on (its base points lie there).
        vertex_ids: (V,) names.
        x_a, x_b: (V, 2) pixels in each view; NaN rows where the vertex is not given.
        base: (V,) True for vertices on the object's plane.
        faces: planar convex faces as vertex-index tuples; empty for "convex hull of
            the vertices".
        on_plane: (V,) int, the index of another receiving plane that a vertex lies
            in (a platform's top corners lie in its top plane), -1 for none; None
            for no such vertex. A base vertex lies in ``plane`` whatever this says.
            Such a vertex is a point of that plane, as a base vertex is of its own:
            it is lifted onto it and refined as one of its points.
        solid: False for points of a dense sheet that are shaded elsewhere (the automatic
            run's ``pipeline.dense``): they take part in the geometry (epipole,
            orientation, refinement) but have no surface here, and cast nothing.
    """

    id: str
    plane: int
    vertex_ids: tuple[str, ...]
    x_a: np.ndarray
    x_b: np.ndarray
    base: np.ndarray
    faces: tuple[tuple[int, ...], ...] = ()
    on_plane: np.ndarray | None = None
    solid: bool = True


def vertex_planes(obj: SceneObject) -> np.ndarray:
    """(V,) int: the receiving plane each vertex of ``obj`` lies in, -1 for a vertex off every plane.

    A base vertex lies in the object's plane; another vertex in the plane ``obj.on_plane`` names.
    """
    out = np.full(len(obj.vertex_ids), -1, dtype=np.int64)
    if obj.on_plane is not None:
        out[:] = np.asarray(obj.on_plane, dtype=np.int64)
    out[np.asarray(obj.base, bool)] = obj.plane
    return out


@dataclass(frozen=True)
class Correspondences:
    """Everything known about a pair: planes (plane 0 is the base plane) and objects."""

    planes: tuple[Plane, ...]
    objects: tuple[SceneObject, ...]

    def swapped(self) -> Correspondences:
        """The same scene with the roles of views A and B exchanged."""
        planes = tuple(
            replace(p, points_a=p.points_b, points_b=p.points_a, region_a=p.region_b, region_b=p.region_a)
            for p in self.planes
        )
        objects = tuple(replace(o, x_a=o.x_b, x_b=o.x_a) for o in self.objects)
        return Correspondences(planes, objects)


@dataclass(frozen=True)
class ViewGeometry:
    """The geometry of one view ("own" = A of the correspondences it was solved from).

    Attributes:
        frame: the oriented frame.
        homographies: per plane, (3, 3) own -> other, oriented.
        plane_residuals_px: per plane, (N,) transfer errors of its reference points.
        epipole: the least-squares epipole fit in the other view, with residuals.
        warnings: human-readable warnings about the data.
    """

    frame: ViewFrame
    homographies: tuple[np.ndarray, ...]
    plane_residuals_px: tuple[np.ndarray, ...]
    epipole: Epipole
    warnings: tuple[str, ...] = field(default=())


@dataclass(frozen=True)
class LiftedObject:
    """An object in one view's frame.

    Attributes:
        id: name.
        points: (V, 4) oriented scene points; NaN rows for vertices that cannot be placed.
        triangles: (T, 3) vertex indices of its surface triangles.
        convex: whether the polyhedron is convex (its shadow test may merge intervals).
    """

    id: str
    points: np.ndarray
    triangles: np.ndarray
    convex: bool


def _fit_planes(corr: Correspondences) -> tuple[list[np.ndarray], list[np.ndarray]]:
    homographies, residuals = [], []
    for plane in corr.planes:
        H = fit_homography(plane.points_a, plane.points_b)
        if isinstance(H, Failed):
            raise GeometryError(f"plane '{plane.id}': {H.reason}")
        homographies.append(H)
        residuals.append(transfer_error(H, plane.points_a, plane.points_b))
    return homographies, residuals


def _both_views(x_a: np.ndarray, x_b: np.ndarray) -> np.ndarray:
    return np.isfinite(x_a).all(axis=1) & np.isfinite(x_b).all(axis=1)


def _parallax_matches(corr: Correspondences) -> tuple[np.ndarray, np.ndarray]:
    """Matches off the base plane: object vertices not on plane 0, and other planes' points."""
    xs_a, xs_b = [], []
    for obj in corr.objects:
        keep = _both_views(obj.x_a, obj.x_b) & (vertex_planes(obj) != 0)
        xs_a.append(obj.x_a[keep])
        xs_b.append(obj.x_b[keep])
    for plane in corr.planes[1:]:
        xs_a.append(plane.points_a)
        xs_b.append(plane.points_b)
    empty = np.empty((0, 2))
    return np.concatenate(xs_a or [empty]), np.concatenate(xs_b or [empty])


def _plane_vectors(corr: Correspondences, H0: np.ndarray, e_other: np.ndarray) -> np.ndarray:
    """``v_k`` per plane from its reference points: their ``gamma`` is affine in x (docs/geometry.md §5)."""
    vs = [np.zeros(3)]
    for plane in corr.planes[1:]:
        gamma = relative_affine_structure(H0, e_other, plane.points_a, plane.points_b)
        v, *_ = np.linalg.lstsq(homogeneous(plane.points_a), gamma, rcond=None)
        vs.append(v)
    return np.array(vs)


def _support_gamma(corr: Correspondences, H0: np.ndarray, e_other: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``gamma`` of non-base vertices relative to their own support plane."""
    out = []
    for obj in corr.objects:
        keep = _both_views(obj.x_a, obj.x_b) & ~obj.base
        gamma = relative_affine_structure(H0, e_other, obj.x_a[keep], obj.x_b[keep])
        out.append(gamma - homogeneous(obj.x_a[keep]) @ v[obj.plane])
    return np.concatenate(out) if out else np.empty(0)


def solve_view(corr: Correspondences, rho: float, noise_px: float = DEFAULT_NOISE_PX) -> ViewGeometry:
    """Fit the homographies, the epipole and the oriented frame of view A of ``corr``.

    For view B call it on ``corr.swapped()`` with ``1 / rho``.

    Args:
        corr: correspondences; plane 0 is the frame's base plane.
        rho: ``h_other / h_own`` measured from plane 0 (1 for equal heights).
        noise_px: the detectors' stated per-point noise, the prior of the base-point check.

    Raises:
        GeometryError: with a one-line reason when the data cannot fix the geometry.
    """
    if not rho > 0 or not np.isfinite(rho):
        raise GeometryError(f"height ratio must be a positive number, got {rho}")
    homographies, residuals = _fit_planes(corr)
    H0 = homographies[0]
    x_a, x_b = _parallax_matches(corr)
    epipole = fit_epipole(H0, x_a, x_b)
    if not epipole:
        raise GeometryError(f"no epipole: {epipole.reason}")
    e_other = epipole.e
    v = _plane_vectors(corr, H0, e_other)
    support = _support_gamma(corr, H0, e_other, v)
    if support.size == 0:
        raise GeometryError("no object vertex off its plane is seen in both views; cannot orient the geometry")
    warnings = []
    if np.median(support) < 0:
        e_other, v, support = -e_other, -v, -support
    wrong = np.count_nonzero(support < -1e-3 * np.abs(support).max())
    if wrong:
        warnings.append(f"{wrong} of {support.size} object vertices fall on the far side of their plane; "
                        "check the correspondences")
    e_own = -np.linalg.solve(H0, e_other)
    frame = ViewFrame(H=H0, e_other=e_other, e_own=e_own, plane_v=v, rho=float(rho))
    warnings += _frame_warnings(frame, corr, epipole)
    warnings += base_point_warnings(corr, homographies, shrunk_noise_px(residuals, (), noise_px))
    return ViewGeometry(frame, tuple(homographies), tuple(residuals), epipole, tuple(warnings))


def pooled_noise_px(groups) -> tuple[float, int]:
    """Per-point noise from sets of squared residuals, each ``(squares, chi2_median, components, dof)``.

    A set's squares are ``sigma^2`` times chi-square draws whose median is
    ``chi2_median``; each square sums ``components`` residual coordinates, and the
    fit left ``dof`` degrees of freedom of them. Its scale comes from its median
    square (robust: one mismatch must not read as noise), corrected by the share of
    residual freedom ``components * len / dof``, and the sets are pooled by their
    degrees of freedom. Returns the noise (0 without any degree of freedom) and the
    pooled degrees of freedom.
    """
    sq, dof = 0.0, 0
    for squares, chi2_median, components, d in groups:
        squares = np.asarray(squares, dtype=np.float64)
        if d > 0 and squares.size:
            var = float(np.median(squares)) / chi2_median * components * squares.size / d
            sq, dof = sq + d * var, dof + d
    return (float(np.sqrt(sq / dof)) if dof > 0 else 0.0), dof


def shrink_noise_px(noise_px: float, dof: int, prior_px: float) -> float:
    """A noise estimate with ``dof`` degrees of freedom shrunk towards a stated ``prior_px``.

    The posterior mean of a scaled inverse chi-square whose prior is the stated noise
    worth :data:`PRIOR_DOF` degrees of freedom: many residuals speak for themselves, a
    handful barely move the prior, none leave it.
    """
    return float(np.sqrt((dof * noise_px**2 + PRIOR_DOF * prior_px**2) / (dof + PRIOR_DOF)))


def residual_noise_px(plane_residuals, epipole_residuals=()) -> tuple[float, int]:
    """Per-point noise (px, one coordinate, one view) that the fits' residuals imply, and its degrees of freedom.

    H&Z §4.2.7: a homography fitted to n points leaves ``2n - 8`` degrees of freedom of
    residual, and a transfer residual carries the noise of both views in two
    coordinates (``|r|^2 ~ 2 sigma^2 chi2_2``); the epipole's V parallax lines leave
    ``V - 2`` (a distance to a line: ``d^2 ~ 2 sigma^2 chi2_1``). Pooled robustly by
    :func:`pooled_noise_px`.
    """
    groups = [(np.square(res), 2.0 * CHI2_2_MEDIAN, 2, 2 * len(res) - 8) for res in plane_residuals if len(res) > 4]
    epi = np.asarray(epipole_residuals, dtype=np.float64)
    if len(epi) > 2:
        groups.append((epi**2, 2.0 * CHI2_1_MEDIAN, 1, len(epi) - 2))
    return pooled_noise_px(groups)


def shrunk_noise_px(plane_residuals, epipole_residuals, prior_px: float) -> float:
    """The residuals' noise (:func:`residual_noise_px`) shrunk towards a stated ``prior_px``."""
    return shrink_noise_px(*residual_noise_px(plane_residuals, epipole_residuals), prior_px)


def _frame_warnings(frame: ViewFrame, corr: Correspondences, epipole: Epipole) -> list[str]:
    warnings = []
    # Above 0.6 the lines hardly agree on a point; lower ratios come from noise alone
    # and the stability check (shadow.uncertainty) judges their effect on the shadow.
    if epipole.conditioning > EPIPOLE_CONDITIONING_WARNING:
        warnings.append(f"epipole poorly constrained (singular value ratio {epipole.conditioning:.2f}): "
                        "parallax lines nearly parallel")
    if np.median(epipole.residuals_px) > 2.0:
        warnings.append(f"parallax lines miss the epipole by {np.median(epipole.residuals_px):.1f} px (median)")
    for k, plane in enumerate(corr.planes):
        if frame.plane_height_ratio(k) <= 0:
            warnings.append(f"plane '{plane.id}': the two cameras are on opposite sides of it")
    return warnings


def base_point_warnings(corr: Correspondences, homographies: list[np.ndarray], noise_px: float = 0.0) -> list[str]:
    """Base points seen in both views must obey their plane's homography (per plane, A -> B).

    The tolerance is :data:`BASE_TOLERANCE_PX`, or the 99.9 % prediction radius when
    that is larger: :data:`BASE_TOLERANCE_SIGMA` times the points' noise (a transfer
    error whose two coordinates each carry the noise of both views), widened by
    ``sqrt(1 + leverage)`` where the homography extrapolates from its reference points
    (:func:`shadow.homography.transfer_leverage`).
    """
    out = []
    for obj in corr.objects:
        both = _both_views(obj.x_a, obj.x_b) & obj.base
        H = homographies[obj.plane]
        if both.any() and not isinstance(H, Failed):
            err = transfer_error(H, obj.x_a[both], obj.x_b[both])
            lev = transfer_leverage(H, corr.planes[obj.plane].points_a, obj.x_a[both])
            tol_px = np.maximum(BASE_TOLERANCE_PX, BASE_TOLERANCE_SIGMA * noise_px * np.sqrt(1.0 + lev))
            worst = int(np.argmax(err / tol_px))
            if err[worst] > tol_px[worst]:
                name = np.array(obj.vertex_ids)[both][worst]
                plane = corr.planes[obj.plane].id
                out.append(f"object '{obj.id}': base vertex {name} is {err[worst]:.1f} px off plane '{plane}' in the "
                           "other view; is it really on the plane?")
    return out


def _faces_to_triangles(faces: tuple[tuple[int, ...], ...]) -> np.ndarray:
    tris = [(f[0], f[i], f[i + 1]) for f in faces for i in range(1, len(f) - 1)]
    return np.array(tris, dtype=np.int64).reshape(-1, 3)


def _hull_triangles(points: np.ndarray) -> np.ndarray:
    """Triangles of the convex hull of placed vertices, computed in the chart (x, y, gamma).

    All object points are in front of the own camera, so the chart that divides by
    the third coordinate is a projective map that keeps the object convex: its hull
    there is the hull in 3D.
    """
    from scipy.spatial import ConvexHull, QhullError  # scipy comes with scikit-image

    idx = np.flatnonzero(np.isfinite(points).all(axis=1))
    chart = points[idx][:, [0, 1, 3]] / points[idx][:, 2:3]
    chart = (chart - chart.mean(0)) / np.where(chart.std(0) > 0, chart.std(0), 1.0)
    try:
        hull = ConvexHull(chart)
    except QhullError as exc:
        raise GeometryError(f"object vertices are flat or too few for a solid ({len(idx)} placed)") from exc
    return idx[hull.simplices]


def _is_closed(triangles: np.ndarray) -> bool:
    """Every edge is shared by exactly two triangles: the surface bounds a solid."""
    edges = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return bool(np.all(counts == 2))


def _is_convex(points: np.ndarray, triangles: np.ndarray) -> bool:
    """A closed surface with every vertex on the inner side of every triangle's plane.

    The convex shadow test keeps only the triangles that face the receiving pixel, through
    which a segment leaves the solid; a flat or open set of faces (one face given alone)
    has no inside, so it takes the per-triangle test, where both windings block light.
    """
    if not _is_closed(triangles):
        return False
    placed = points[np.isfinite(points).all(axis=1)]
    normals = cofactor4(points[triangles[:, 0]], points[triangles[:, 1]], points[triangles[:, 2]], 3)
    sides = normals @ placed.T
    scale = np.abs(sides).max(axis=1, keepdims=True) + 1e-300
    sides = np.where(np.abs(sides) < 1e-9 * scale, 0.0, sides)
    return bool(np.all((sides >= 0).all(axis=1) | (sides <= 0).all(axis=1)))


def _lift_vertices(geom: ViewGeometry, obj: SceneObject, warnings: list[str]) -> np.ndarray:
    frame = geom.frame
    points = np.full((len(obj.vertex_ids), 4), np.nan)
    both = _both_views(obj.x_a, obj.x_b)
    own_only = np.isfinite(obj.x_a).all(axis=1) & ~both
    other_only = np.isfinite(obj.x_b).all(axis=1) & ~both
    planes = vertex_planes(obj)
    free = both & (planes < 0)
    if free.any():
        gamma = relative_affine_structure(frame.H, frame.e_other, obj.x_a[free], obj.x_b[free])
        points[free] = np.concatenate([homogeneous(obj.x_a[free]), gamma[:, None]], axis=1)
    # A vertex in a receiving plane is that plane's point: lifted onto it from its own
    # view's pixel, or from the other view's through the plane's homography.
    for k in np.unique(planes[planes >= 0]):
        on_own = (planes == k) & (both | own_only)
        if on_own.any():
            points[on_own] = lift_plane_points(frame, int(k), obj.x_a[on_own])
        on_other = (planes == k) & other_only
        if on_other.any():
            mapped = homogeneous(obj.x_b[on_other]) @ np.linalg.inv(geom.homographies[k]).T
            points[on_other] = lift_plane_points(frame, int(k), mapped[:, :2] / mapped[:, 2:3])
    lost = [obj.vertex_ids[i] for i in np.flatnonzero((planes < 0) & ~both)]
    if lost:
        warnings.append(
            f"object '{obj.id}': vertices {', '.join(lost)} are seen in one view only and are not base points; "
            "their faces are left out of the shadow"
        )
    return points


def lift_objects(geom: ViewGeometry, corr: Correspondences) -> tuple[list[LiftedObject], list[str]]:
    """Place every object's vertices in the view's frame and triangulate its surface.

    Returns:
        The lifted objects and warnings (vertices that could not be placed).
    """
    warnings: list[str] = []
    lifted = []
    for obj in corr.objects:
        points = _lift_vertices(geom, obj, warnings)
        if not obj.solid:
            tris = np.zeros((0, 3), dtype=np.int64)
        elif obj.faces:
            tris = _faces_to_triangles(obj.faces)
            tris = tris[np.isfinite(points[tris]).all(axis=(1, 2))]
        else:
            tris = _hull_triangles(points)
        lifted.append(LiftedObject(obj.id, points, tris, _is_convex(points, tris) if len(tris) else True))
    return lifted, warnings


def check_plane_consistency(geom: ViewGeometry, corr: Correspondences, tol_px: float = 1.0) -> list[str]:
    """Warn where a plane's own homography disagrees with ``H_0 + e v_k^T`` of the shared frame."""
    frame, out = geom.frame, []
    for k, plane in enumerate(corr.planes[1:], start=1):
        implied = frame.H + np.outer(frame.e_other, frame.plane_v[k])
        err = np.median(transfer_error(implied, plane.points_a, plane.points_b))
        if err > tol_px:
            out.append(f"plane '{plane.id}': shared-epipole model transfers its points with {err:.1f} px median error")
    return out

