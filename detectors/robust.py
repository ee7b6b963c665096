"""Robust two-view geometry from matches: plane homographies, the epipole, guided matching.

* :func:`fit_plane_homography`: ``cv2.findHomography`` with USAC MAGSAC++ (Barath et al.
  2020), then the normalised DLT of :mod:`shadow.homography` on its inliers.
* :func:`fit_planes`: sequential RANSAC over several planes with a significance test
  for each added plane (support, spatial extent, and difference from the planes
  already found), so a single-plane scene yields one plane.
* :func:`fit_epipole_robust`: RANSAC (``skimage.measure.ransac``) over plane-parallax
  lines (docs/geometry.md §4), then least squares with :func:`shadow.epipolar.fit_epipole`.
* :func:`guided_corner_matches`: object corners matched along epipolar lines of
  ``F = [e_b]_x H_ab`` (Hartley & Zisserman eq. 13.3) by patch NCC with a mutual check.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np
import skimage.measure

from shadow.epipolar import fit_epipole, fundamental_from_plane
from shadow.failure import Failed
from shadow.homography import fit_homography, transfer_error
from shadow.projective import homogeneous, right_singular

from .checks import check, integer, number
from .options import HOMOGRAPHY_METHOD_NAMES, EpipoleOptions, HomographyOptions, MultiPlaneOptions
from .types import EpipoleFit, Matches, PlaneFit, PlaneSet

__all__ = [
    "HOMOGRAPHY_METHODS",
    "HomographyOptions",
    "MultiPlaneOptions",
    "EpipoleOptions",
    "GuidedOptions",
    "fit_plane_homography",
    "fit_planes",
    "homology_invariant",
    "is_second_plane",
    "homology_axis",
    "meet_between",
    "fit_epipole_robust",
    "epipolar_distance",
    "guided_corner_matches",
]

HOMOGRAPHY_METHODS = dict(zip(HOMOGRAPHY_METHOD_NAMES, (cv2.USAC_MAGSAC, cv2.RANSAC, cv2.USAC_ACCURATE)))


def is_layer(spread_px: float, tightest_px: float, options: MultiPlaneOptions = MultiPlaneOptions()) -> bool:
    """Whether a fit whose inliers' median residual is ``spread_px`` is a layer, not a plane.

    A plane's inliers scatter at the noise level; a solid that one homography fits
    within the threshold (Middlebury's motorcycle, nearly parallel to the image, or the
    shelves behind it) fills the threshold's band: 0.64-0.97 px there against 0.21 px for
    its floor and 0.18-0.45 px for every plane of the bundled scenes (BENCHMARKS.md §7d).
    """
    return spread_px > max(options.layer_spread * tightest_px, options.layer_min_px)


def fit_plane_homography(matches: Matches, options: HomographyOptions = HomographyOptions()) -> PlaneFit | Failed:
    """Robust plane homography ``H_ab`` (A -> B) from putative matches.

    Args:
        matches: N putative matches (``xy_a``, ``xy_b``: (N, 2) pixels).
        options: see :class:`HomographyOptions`.

    Returns:
        :class:`PlaneFit` (H refitted by normalised DLT on the inliers, oriented, unit
        norm; inliers re-decided at ``threshold_px``), or :class:`Failed` with the counts.
    """
    n = len(matches)
    need = options.min_inliers
    if n < need:
        return Failed(f"{n} matches, a plane needs {need}")
    H, mask = cv2.findHomography(matches.xy_a.astype(np.float64), matches.xy_b.astype(np.float64),
                                 HOMOGRAPHY_METHODS[options.method], options.threshold_px,
                                 maxIters=options.max_iters, confidence=options.confidence)
    if H is None:
        return Failed(f"{options.method} found no homography among {n} matches")
    inliers = mask.ravel().astype(bool)
    if inliers.sum() < need:
        return Failed(f"{int(inliers.sum())} inliers of {n} matches, needs {need}")
    for _ in range(2):  # DLT on the inliers, re-decide the inliers once
        refit = fit_homography(matches.xy_a[inliers], matches.xy_b[inliers])
        if isinstance(refit, Failed):
            return Failed(f"inliers are degenerate: {refit.reason}")
        residuals = transfer_error(refit, matches.xy_a, matches.xy_b)
        new = residuals < options.threshold_px
        if new.sum() < need:
            break
        inliers = new
    if inliers.sum() < need:
        return Failed(f"{int(inliers.sum())} inliers of {n} matches, needs {need}")
    return PlaneFit(H_ab=refit, inliers=inliers, residuals_px=residuals)


def _homology_eigenvalues(H_1: np.ndarray, H_k: np.ndarray) -> tuple[np.ndarray, complex, complex, float]:
    """``(M, double, single, gap)``: ``M = H_1^-1 H_k``, the mean of its closest pair of
    eigenvalues and the third one (complex where noise splits the double eigenvalue), and
    the pair's distance."""
    M = np.linalg.solve(np.asarray(H_1, float), np.asarray(H_k, float))
    lam = np.linalg.eigvals(M)
    gap, i, j = min((abs(lam[i] - lam[j]), i, j) for i, j in ((0, 1), (0, 2), (1, 2)))
    return M, 0.5 * (lam[i] + lam[j]), lam[3 - i - j], gap


def homology_invariant(H_1: np.ndarray, H_k: np.ndarray) -> tuple[float, np.ndarray, float]:
    """The characteristic ratio ``mu``, the vertex and the pair split of ``H_1^-1 H_k`` (A -> B homographies).

    Two planes of one rigid scene induce ``H_k ~ H_1 + e_b v^T``, so ``H_1^-1 H_k ~ I + e_a w^T``
    is a planar homology with vertex the epipole ``e_a`` and eigenvalues ``(1, 1, mu)`` up to
    scale (Hartley & Zisserman §13.4, §A7.2; ``mu`` is the ratio ``rho_k / rho_1`` of
    docs/geometry.md §5, positive for oriented homographies). ``mu = 1`` is an elation: parallel planes seen
    from cameras at equal heights, or one plane matched to a shifted copy of its repeated
    texture, whose vertex is then the vanishing point of the shift rather than the epipole.

    Returns:
        ``(mu, vertex, split)``: the distinct eigenvalue over the double one (signed, real
        part), the (3,) unit homogeneous vertex in A (the column space of
        ``M / lambda - I``), and ``|lambda_a - lambda_b| / |lambda|`` of the closest pair
        (0 for an exact homology).
    """
    M, double, single, gap = _homology_eigenvalues(H_1, H_k)
    split = float(gap / max(abs(double), 1e-300))
    # Noise can split the double eigenvalue into a complex-conjugate pair; the split says
    # how far from a homology M is, and mu is taken from the real parts.
    mu = float((single / double).real)
    N = M / double.real - np.eye(3) if abs(double.real) > 0 else M
    vertex = np.linalg.svd(N)[0][:, 0]
    return mu, vertex / np.linalg.norm(vertex), split


def _vertex_angle_deg(v: np.ndarray, e: np.ndarray, centre: np.ndarray) -> float:
    """Angle (deg) between the directions from image point ``centre`` towards homogeneous v and e."""
    dv, de = v[:2] - centre * v[2], e[:2] - centre * e[2]
    cos = abs(dv @ de) / max(np.linalg.norm(dv) * np.linalg.norm(de), 1e-300)
    return float(np.degrees(np.arccos(min(1.0, cos))))


def _hull_area(xy: np.ndarray) -> float:
    """Area of the convex hull of (N, 2) points, px^2 (0 for fewer than 3)."""
    if len(xy) < 3:
        return 0.0
    return float(cv2.contourArea(cv2.convexHull(xy.astype(np.float32))))


# Two planes' matches lie on the two sides of their homology's axis, at least this share of
# each on its own side, when the axis is the line where they meet.
AXIS_SIDE_SHARE = 0.95


def homology_axis(H_1: np.ndarray, H_k: np.ndarray) -> np.ndarray:
    """The (3,) unit axis of ``H_1^-1 H_k`` in A: the line of its fixed points.

    ``H_1^-1 H_k ~ I + v w^T`` (:func:`homology_invariant`) fixes the line ``w``: the
    points that both homographies map alike. For two planes of a scene that is the image
    of the line where they meet; for a plane and a shifted copy of its repeated texture,
    the plane's vanishing line. NaN where its double eigenvalue is zero.
    """
    M, double, _, _ = _homology_eigenvalues(H_1, H_k)
    double = double.real
    N = M / double - np.eye(3) if abs(double) > 1e-300 else np.full((3, 3), np.nan)
    if not np.all(np.isfinite(N)):
        return np.full(3, np.nan)
    w = np.linalg.svd(N)[2][0]
    return w / np.linalg.norm(w)


def meet_between(H_1: np.ndarray, H_k: np.ndarray, xy_1: np.ndarray, xy_k: np.ndarray) -> bool:
    """Whether the two planes' matches in A (``xy_1``, ``xy_k``, (N, 2)) lie on the two sides of
    their homology's axis (:func:`homology_axis`), :data:`AXIS_SIDE_SHARE` of each on its own.

    Then the axis is where the planes meet, seen between them: a floor and a wall. A
    shifted copy of a repeated texture cannot do this, as its matches and its plane's lie
    on the same side of the plane's vanishing line. So it tells a second plane from a
    copy where ``mu`` cannot: where it is an elation (``mu = 1``), as it is whenever the
    baseline runs parallel to both planes (two photos taken at one height, along a wall).
    """
    if not len(xy_1) or not len(xy_k):
        return False
    w = homology_axis(H_1, H_k)
    if not np.all(np.isfinite(w)):
        return False
    side_1 = np.sign(homogeneous(np.asarray(xy_1, float)) @ w)
    side_k = np.sign(homogeneous(np.asarray(xy_k, float)) @ w)
    s = np.sign(np.median(side_1)) or 1.0
    return bool(np.mean(side_1 == s) >= AXIS_SIDE_SHARE and np.mean(side_k == -s) >= AXIS_SIDE_SHARE)


def _is_rigid_plane(H_1: np.ndarray, H_k: np.ndarray, e_a: np.ndarray | None, centre: np.ndarray,
                    options: MultiPlaneOptions, points: tuple | None = None) -> bool:
    """Whether H_k relates to H_1 as a second plane of the same rigid scene (see :func:`fit_planes`);
    ``points``: the two planes' matches in A, ``(xy_1, xy_k)``, for :func:`meet_between`."""
    mu, vertex, split = homology_invariant(H_1, H_k)
    if not (split <= options.max_pair_split and mu > 0):
        return False
    if e_a is None:
        return abs(mu - 1.0) > options.min_homology or (points is not None and meet_between(H_1, H_k, *points))
    return _vertex_angle_deg(vertex, np.asarray(e_a, float), centre) <= options.max_vertex_angle_deg


def is_second_plane(H_1: np.ndarray, H_k: np.ndarray, options: MultiPlaneOptions = MultiPlaneOptions(),
                    points: tuple | None = None) -> bool:
    """Whether ``H_k`` is another plane of the same rigid scene as ``H_1``, without a known epipole.

    The test :func:`fit_planes` applies to each added plane: ``H_1^-1 H_k`` is a homology
    with ``mu > 0`` that is not an elation (a repeated-texture copy or a parallel plane),
    or, with the two planes' matches in A (``points``), an elation whose axis runs between
    them (:func:`meet_between`).
    """
    return _is_rigid_plane(H_1, H_k, None, np.zeros(2), options, points)


def _fit_tight_first(matches: Matches, options: MultiPlaneOptions, need: int, tries: int = 3) -> PlaneFit | Failed:
    """The next plane: MAGSAC's largest consensus, unless that is loose and a tight plane hides in it.

    A layer (a solid fitted within the threshold) can out-support a plane and take
    some of its matches, leaving it below the support a further plane needs. So when
    the largest consensus scatters more than ``layer_min_px``, MAGSAC runs again at
    ``tight_threshold_px``, up to ``tries`` times, each time without the matches of the
    loose sets it found before; the first fit of at least ``need`` matches that,
    re-decided at the usual threshold, is a plane to which the first consensus is a
    layer (:func:`is_layer`) is taken first.
    """
    fit = fit_plane_homography(matches, options.homography)
    if not fit or fit.spread_px <= options.layer_min_px:
        return fit
    tight_options = replace(options.homography, threshold_px=options.tight_threshold_px, method=options.tight_method)
    pool = np.arange(len(matches))
    for _ in range(tries):
        if len(pool) < need:
            break
        tight = fit_plane_homography(matches.subset(pool), tight_options)
        if not tight:
            break
        residuals = transfer_error(tight.H_ab, matches.xy_a, matches.xy_b)
        plane = PlaneFit(tight.H_ab, residuals < options.homography.threshold_px, residuals)
        if plane.n_inliers >= need and is_layer(fit.spread_px, plane.spread_px, options):
            return plane
        pool = pool[~tight.inliers]
    return fit


def _planes_among(fits: list[PlaneFit], options: MultiPlaneOptions) -> int:
    """How many of the fits are planes, not layers (:func:`is_layer` against the tightest)."""
    if not fits:
        return 0
    tightest = min(f.spread_px for f in fits)
    return sum(not is_layer(f.spread_px, tightest, options) for f in fits)


def fit_planes(matches: Matches, options: MultiPlaneOptions = MultiPlaneOptions(),
               e_a: np.ndarray | None = None) -> PlaneSet | Failed:
    """Planes found one after another, each on the matches the previous ones left.

    A plane after the first is kept only if it is significant: at least
    ``min_support`` of all matches and ``homography.min_inliers``, inliers spread over
    ``min_extent`` of the matched area, not explained (within ``min_separation_px``)
    by a plane already found, and related to each plane found as a plane of the same
    rigid scene (:func:`homology_invariant`; layers excepted, :func:`is_layer`): ``H_1^-1 H_k`` must be a homology with
    ``mu > 0``; with the epipole ``e_a`` (A's image of C_B, homogeneous) its vertex must be
    ``e_a``; without it, it must not be an elation (``|mu - 1| > min_homology``), unless its
    axis runs between the two planes' matches (:func:`meet_between`: they meet in view, as a
    floor and a wall do). A set failing only this test is a
    repeated texture matched to a shifted copy; its matches are discarded. Two views
    alone cannot tell such a copy from a parallel plane when the cameras are at equal
    heights above it, so pass ``e_a`` (e.g. from :func:`fit_epipole_robust` on object
    matches) to keep parallel planes.

    Args:
        matches: N putative matches.
        options: see :class:`MultiPlaneOptions`.
        e_a: optional (3,) homogeneous epipole in A. Each :class:`PlaneFit`'s masks index the full ``matches``;
    a match belongs to the first plane that claims it.

    Returns:
        :class:`PlaneSet` (planes largest support first, and the matches of rejected
        repeated-texture sets), or :class:`Failed` if not even one plane is found.
    """
    first = _fit_tight_first(matches, options, options.homography.min_inliers)
    if not first:
        return first
    planes = [first]
    claimed = first.inliers.copy()
    repeated = np.zeros(len(matches), dtype=bool)
    total_area = _hull_area(matches.xy_a)
    centre = matches.xy_a.mean(axis=0)
    while _planes_among(planes, options) < options.max_planes and len(planes) < options.max_planes + options.max_layers:
        rest = np.flatnonzero(~claimed)
        need = max(options.homography.min_inliers, int(np.ceil(options.min_support * len(matches))))
        if len(rest) < need:
            break
        fit = _fit_tight_first(matches.subset(rest), options, need)
        if not fit or fit.n_inliers < need:
            break
        idx = rest[fit.inliers]
        if _hull_area(matches.xy_a[idx]) < options.min_extent * total_area:
            break
        if any(np.median(transfer_error(p.H_ab, matches.xy_a[idx], matches.xy_b[idx])) < options.min_separation_px
               for p in planes):
            break
        # A layer is no plane of the scene: no homology test between a layer and anything.
        tightest = min([fit.spread_px] + [p.spread_px for p in planes])
        peers = [] if is_layer(fit.spread_px, tightest, options) else \
            [p for p in planes if not is_layer(p.spread_px, tightest, options)]
        if not all(_is_rigid_plane(p.H_ab, fit.H_ab, e_a, centre, options,
                                   (matches.xy_a[p.inliers], matches.xy_a[idx])) for p in peers):
            claimed[idx] = True  # a repeated-texture copy of a plane found: not a plane, drop its matches
            repeated[idx] = True
            continue
        inliers = np.zeros(len(matches), dtype=bool)
        inliers[idx] = True
        residuals = transfer_error(fit.H_ab, matches.xy_a, matches.xy_b)
        planes.append(PlaneFit(fit.H_ab, inliers, residuals))
        claimed |= inliers
    return PlaneSet(tuple(planes), repeated)


class _EpipoleModel:
    """RANSAC model for ``skimage.measure.ransac``: the meet of parallax lines.

    Data: ``mapped`` (N, 2) = ``H_ab x_a`` and ``x_b`` (N, 2), both in B.
    """

    def __init__(self, e: np.ndarray | None = None) -> None:
        self.e = e

    def __bool__(self) -> bool:
        return self.e is not None

    @classmethod
    def from_estimate(cls, mapped: np.ndarray, x_b: np.ndarray) -> _EpipoleModel:
        lines = np.cross(homogeneous(x_b), homogeneous(mapped))
        norms = np.linalg.norm(lines[:, :2], axis=1)
        if np.any(norms < 1e-9):
            return cls(None)
        s, vt = right_singular(lines / norms[:, None])
        if len(lines) == 2 and s[1] < 1e-9:  # parallel, identical lines
            return cls(None)
        return cls(vt[-1])

    def residuals(self, mapped: np.ndarray, x_b: np.ndarray) -> np.ndarray:
        return epipolar_distance(self.e, mapped, x_b)


def epipolar_distance(e_b: np.ndarray, mapped: np.ndarray, x_b: np.ndarray) -> np.ndarray:
    """(N,) distance in px of each ``x_b`` from the line through ``mapped`` and ``e_b``.

    Args:
        e_b: (3,) homogeneous epipole in B (may be at infinity).
        mapped: (N, 2) plane-transferred points ``H_ab x_a`` in B.
        x_b: (N, 2) measured points in B.
    """
    lines = np.cross(homogeneous(mapped), np.broadcast_to(e_b, (len(mapped), 3)))
    norms = np.linalg.norm(lines[:, :2], axis=1)
    return np.abs((lines * homogeneous(x_b)).sum(axis=1)) / np.where(norms > 0, norms, np.inf)


def fit_epipole_robust(H_ab: np.ndarray, x_a: np.ndarray, x_b: np.ndarray,
                       options: EpipoleOptions = EpipoleOptions()) -> EpipoleFit | Failed:
    """The epipole ``e_b`` (image of C_A in B) from off-plane matches, robust to mismatches.

    Args:
        H_ab: (3, 3) plane homography A -> B.
        x_a, x_b: (N, 2) matches, mostly off the plane (on-plane ones are skipped).
        options: see :class:`EpipoleOptions`.

    Returns:
        :class:`EpipoleFit` with masks over all N matches (points with too little
        parallax are never inliers), or :class:`Failed`.
    """
    x_a = np.asarray(x_a, dtype=np.float64)
    x_b = np.asarray(x_b, dtype=np.float64)
    if x_a.shape != x_b.shape or x_a.ndim != 2 or x_a.shape[1] != 2:
        raise ValueError(f"expected two (N, 2) arrays of equal shape, got {x_a.shape} and {x_b.shape}")
    m = homogeneous(x_a) @ np.asarray(H_ab, dtype=np.float64).T
    mapped = m[:, :2] / m[:, 2:3]
    usable = np.flatnonzero(np.linalg.norm(x_b - mapped, axis=1) >= options.min_parallax_px)
    if len(usable) < options.min_inliers:
        return Failed(f"{len(usable)} matches with parallax >= {options.min_parallax_px} px, the epipole needs "
                      f"{options.min_inliers}")
    model, inl = skimage.measure.ransac((mapped[usable], x_b[usable]), _EpipoleModel, min_samples=2,
                                        residual_threshold=options.threshold_px, max_trials=options.max_trials,
                                        rng=np.random.default_rng(options.seed))
    if not model or inl is None or inl.sum() < options.min_inliers:
        got = 0 if inl is None else int(inl.sum())
        return Failed(f"{got} epipole inliers of {len(usable)} parallax lines, needs {options.min_inliers}")
    idx = usable[inl]
    ls = fit_epipole(H_ab, x_a[idx], x_b[idx])
    if not ls:
        return Failed(f"least-squares epipole failed: {ls.reason}")
    residuals = epipolar_distance(ls.e, mapped, x_b)
    inliers = np.zeros(len(x_a), dtype=bool)
    inliers[usable] = residuals[usable] < options.threshold_px
    return EpipoleFit(e_b=ls.e, inliers=inliers, residuals_px=residuals)


@dataclass(frozen=True)
class GuidedOptions:
    """Guided matching of corners along epipolar lines.

    Attributes:
        max_line_distance_px: candidates lie within this of the epipolar line (> 0).
        patch_radius: NCC patch half-size in pixels (patch is 2r+1 square, >= 1).
        min_ncc: reject best matches scoring below this NCC, in [-1, 1].
    """

    max_line_distance_px: float = 2.0
    patch_radius: int = 7
    min_ncc: float = 0.6

    def __post_init__(self) -> None:
        check(self, max_line_distance_px=number(0, ends="()"), patch_radius=integer(1), min_ncc=number(-1, 1))


def _patches(gray: np.ndarray, xy: np.ndarray, r: int) -> np.ndarray:
    """(N, (2r+1)^2) zero-mean, unit-norm patches around (N, 2) sub-pixel points (bilinear)."""
    offs = np.arange(-r, r + 1, dtype=np.float32)
    gx, gy = np.meshgrid(offs, offs)
    mx = (xy[:, 0, None, None] + gx[None]).astype(np.float32).reshape(len(xy), -1)
    my = (xy[:, 1, None, None] + gy[None]).astype(np.float32).reshape(len(xy), -1)
    vals = cv2.remap(gray.astype(np.float32), mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    vals = vals - vals.mean(axis=1, keepdims=True)
    norms = np.linalg.norm(vals, axis=1, keepdims=True)
    return vals / np.where(norms > 1e-6, norms, np.inf)


def guided_corner_matches(gray_a: np.ndarray, gray_b: np.ndarray, corners_a: np.ndarray, corners_b: np.ndarray,
                          H_ab: np.ndarray, e_b: np.ndarray,
                          options: GuidedOptions = GuidedOptions()) -> Matches:
    """Match corners of A to corners of B along the epipolar lines of ``F = [e_b]_x H_ab``.

    Each corner of A takes, among B's corners within ``max_line_distance_px`` of its
    epipolar line, the one with the highest patch NCC; a pair is kept if it is also
    B's best along B's line ``F^T x_b`` (mutual) and scores at least ``min_ncc``.

    Args:
        gray_a, gray_b: (H, W) grey images (any real dtype).
        corners_a: (Na, 2) corner pixels in A.
        corners_b: (Nb, 2) corner pixels in B.
        H_ab: (3, 3) plane homography A -> B.
        e_b: (3,) homogeneous epipole in B.
        options: see :class:`GuidedOptions`.

    Returns:
        :class:`Matches` whose ``idx_a``/``idx_b`` index the corner arrays and whose
        ``score`` is the NCC.
    """
    corners_a = np.asarray(corners_a, dtype=np.float64).reshape(-1, 2)
    corners_b = np.asarray(corners_b, dtype=np.float64).reshape(-1, 2)
    if len(corners_a) == 0 or len(corners_b) == 0:
        z, e = np.zeros((0, 2)), np.zeros(0, np.int64)
        return Matches(z, z.copy(), np.zeros(0), e, e.copy())
    F = fundamental_from_plane(H_ab, e_b)
    lines_b = homogeneous(corners_a) @ F.T          # l_b = F x_a, (Na, 3)
    dist = np.abs(lines_b @ homogeneous(corners_b).T) / np.linalg.norm(lines_b[:, :2], axis=1, keepdims=True)
    ncc = _patches(gray_a, corners_a, options.patch_radius) @ _patches(gray_b, corners_b, options.patch_radius).T
    score = np.where(dist <= options.max_line_distance_px, ncc, -np.inf)
    best_b = np.argmax(score, axis=1)
    best_a = np.argmax(score, axis=0)
    ia = np.arange(len(corners_a))
    keep = (best_a[best_b] == ia) & (score[ia, best_b] >= options.min_ncc)
    ia, ib = ia[keep], best_b[keep]
    return Matches(corners_a[ia], corners_b[ib], score[ia, ib].astype(np.float64), ia.astype(np.int64),
                   ib.astype(np.int64))
