"""The plane step of the automatic run: marker groups first, then MAGSAC planes over the matches.

Each marker group seeds a plane, refitted with the matches it explains; sequential
MAGSAC fits with model selection add only the planes the evidence supports
(``detectors.robust.fit_planes``); fits much looser than the tightest plane are object
layers (:func:`split_layers`), not planes.
"""

from __future__ import annotations

from contextlib import nullcontext
from dataclasses import dataclass, replace

import cv2
import numpy as np

from detectors.markers import detect_markers, group_markers_by_plane, marker_correspondences
from detectors.parallax import orient_epipole
from detectors.parallel import beside, per_view
from detectors.regions import exposure_gains, recut_outline, saturated_fraction, with_gains
from detectors.registry import detect_and_match
from detectors.robust import MultiPlaneOptions, fit_planes, is_layer, is_second_plane
from detectors.silhouettes import fill_convex, largest_component
from detectors.types import Matches
from shadow.epipolar import relative_affine_structure
from shadow.failure import Failed
from shadow.homography import fit_homography, transfer_error
from shadow.projective import apply_homography
from shadow.scene import SceneObject

from .config import Config
from .detection import AutoFailure, Detection

__all__ = ["FoundPlane", "PLANE_POINTS", "find_planes", "split_layers", "matched_exposure", "EXPOSURE_TOLERANCE",
           "bounded_regions"]


def _marker_planes(img_a, img_b, det: Detection) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
    """(name, ids, x_a, x_b) per plane of markers seen in both views."""
    ma, mb = per_view(detect_markers, (img_a,), (img_b,))
    det.markers = {"a": 0 if isinstance(ma, Failed) else len(ma), "b": 0 if isinstance(mb, Failed) else len(mb)}
    det.squares = tuple(np.zeros((0, 4, 2)) if isinstance(m, Failed) else m.corners for m in (ma, mb))
    if isinstance(ma, Failed) or isinstance(mb, Failed) or ma.dictionary != mb.dictionary:
        return []
    det.markers["dictionary"] = ma.dictionary
    names, xa, xb = marker_correspondences(ma, mb)
    ids = np.array([int(n[1:].split("_")[0]) for n in names])
    out = []
    for group in group_markers_by_plane(ma, mb):
        keep = np.isin(ids, group)
        out.append((f"markers {','.join(map(str, group))}", np.array(names)[keep], xa[keep], xb[keep]))
    return out


# A plane keeps at most this many of its matches as reference points (a random subset, the
# same for every run): its homography is fitted on all of them, and more points would only
# slow the refinement and its bootstrap, whose cost grows with the number of points.
PLANE_POINTS = 200


def _spread(n: int, k: int, seed: int = 0) -> np.ndarray:
    return np.sort(np.random.default_rng(seed).choice(n, size=k, replace=False)) if n > k else np.arange(n)


@dataclass(frozen=True)
class FoundPlane:
    """A plane: its homography A -> B and reference points (detection pixels)."""

    id: str
    H_ab: np.ndarray
    ids: tuple[str, ...]
    x_a: np.ndarray
    x_b: np.ndarray
    markers: int
    matches: int

    @property
    def residual_px(self) -> float:
        """Median transfer error of its reference points under its homography (detection px)."""
        return float(np.median(transfer_error(self.H_ab, self.x_a, self.x_b)))


def split_layers(planes: list[FoundPlane],
                 options: MultiPlaneOptions = MultiPlaneOptions()) -> tuple[list[FoundPlane], list[FoundPlane]]:
    """(planes, layers): the fits whose residuals are far wider than the tightest plane's are
    object layers (:func:`detectors.robust.is_layer` with ``options``); marker planes and the
    tightest fit are always planes."""
    if len(planes) < 2:
        return planes, []
    tight = min(p.residual_px for p in planes)
    loose = [p.markers == 0 and is_layer(p.residual_px, tight, options) for p in planes]
    return [p for p, is_loose in zip(planes, loose) if not is_loose], [p for p, is_loose in zip(planes, loose) if is_loose]


def _plane_from_points(name, ids, xa, xb, matches: Matches, claimed, threshold: float) -> tuple[FoundPlane, np.ndarray] | None:
    """A marker group's plane refitted with the unclaimed matches it explains, and those matches (a mask)."""
    H = fit_homography(xa, xb)
    if isinstance(H, Failed):
        return None
    near = (transfer_error(H, matches.xy_a, matches.xy_b) < threshold) & ~claimed
    H = fit_homography(np.concatenate([xa, matches.xy_a[near]]), np.concatenate([xb, matches.xy_b[near]]))
    if isinstance(H, Failed):
        return None
    keep = np.flatnonzero(near)[_spread(int(near.sum()), PLANE_POINTS)]
    names = tuple(ids) + tuple(f"f{i}" for i in keep)
    return FoundPlane(name, H, names, np.concatenate([xa, matches.xy_a[keep]]), np.concatenate([xb, matches.xy_b[keep]]),
                      len(ids) // 4, int(near.sum())), near


# Where the planes found (no marker among them) explain less than this share of the matches,
# the features are detected again at a finer scale (SIFT's sigma FINE_SIGMA, FINE_KEYPOINTS
# times the keypoints), and the finer planes are kept if they explain a larger share. SIFT's
# default blur smooths away the fine texture of a small photo: on the quarter-size
# Playtable (681 x 462) 11 of 551 matches lie within 1 px of the floor's homography; its planes
# explain 17 % of them, without the floor; finer, 28 %, the floor at 0.15 px among them.
# Without markers, the bundled scenes' planes explain 38-62 %, the textured ray-cast ones'
# 51-99 %, the full-size Playtable's 47 %; the motorcycle's 18 % (its layers take most),
# and finer 11 %, so it keeps its features (BENCHMARKS.md §7d).
MIN_PLANE_SHARE = 0.25
FINE_SIGMA = 1.0
FINE_KEYPOINTS = 2


def find_planes(img_a: np.ndarray, img_b: np.ndarray, config: Config,
                det: Detection) -> tuple[list[FoundPlane], list[FoundPlane]]:
    """Planes: marker groups first (each refitted with the matches it explains), then MAGSAC planes;
    and the object layers among those fits (:func:`split_layers`). Features are detected again
    at a finer scale where the planes explain few of the matches (:data:`MIN_PLANE_SHARE`).

    Raises:
        AutoFailure: no plane has enough support.
    """
    cfg = config.detect
    options = cfg.planes
    # the markers are found while SIFT runs: its serial parts leave a core idle
    with beside(_marker_planes, img_a, img_b, det) if cfg.markers else nullcontext() as markers:
        _, _, matches = detect_and_match(img_a, img_b, cfg.feature_backend, cfg.features)
    groups = markers.result() if markers is not None else []
    planes, fit_reason, warnings = _planes_of(matches, groups, options)
    share = _plane_share(planes, len(matches), options)
    if not any(p.markers for p in planes) and share < MIN_PLANE_SHARE and cfg.features.sigma > FINE_SIGMA:
        fine = replace(cfg.features, sigma=FINE_SIGMA, max_keypoints=FINE_KEYPOINTS * cfg.features.max_keypoints)
        _, _, fine_matches = detect_and_match(img_a, img_b, cfg.feature_backend, fine)
        fine_planes, fine_reason, fine_warnings = _planes_of(fine_matches, groups, options)
        fine_share = _plane_share(fine_planes, len(fine_matches), options)
        det.counts["fine_features"] = {"share": round(share, 3), "fine_share": round(fine_share, 3),
                                       "kept": fine_share > share}
        if fine_share > share:
            det.warnings.append(f"planes: they explain {share:.0%} of the {len(matches)} matches (needs "
                                f"{MIN_PLANE_SHARE:.0%}); features detected at a finer scale (SIFT sigma {FINE_SIGMA}, "
                                f"{fine.max_keypoints} keypoints) give {len(fine_matches)} matches, {fine_share:.0%} "
                                "on planes")
            matches, planes, fit_reason, warnings = fine_matches, fine_planes, fine_reason, fine_warnings
        elif not planes:  # the failure says that the finer scale found no plane either
            fit_reason += f"; at a finer scale (SIFT sigma {FINE_SIGMA}), {len(fine_matches)} matches: {fine_reason}"
    det.warnings.extend(warnings)
    det.counts["matches"] = len(matches)
    det.matches = matches  # all of them, for the epipole from every match's parallax (pipeline.objects)
    planes, layers = split_layers(planes, options)
    det.planes = [{"id": p.id, "markers": p.markers, "matches": p.matches, "residual_px": round(p.residual_px, 3)}
                  for p in planes]
    det.layers = [{"id": p.id, "matches": p.matches, "residual_px": round(p.residual_px, 3)} for p in layers]
    if not planes:
        raise AutoFailure(
            f"no receiving plane: {det.markers.get('a', 0)} markers in A, {det.markers.get('b', 0)} in B; "
            f"best homography: {fit_reason}")
    for p in planes:
        det.inliers.append((p.x_a, p.x_b))
    return planes, layers


# A marker group whose corners a marker plane found already transfers within this (median, B
# px) is on that plane: the grouping (detectors.markers.group_markers_by_plane, 0.5 px) splits
# one plane where the corners are off by more, as in a B whose markers are saturated. The
# MAGSAC fits of the matches are held to the same.
SAME_PLANE_PX = 4.0


def _same_plane(plane: FoundPlane, xa: np.ndarray, xb: np.ndarray) -> bool:
    """Whether a group of two or more markers (corners ``xa``, ``xb``) lies on the marker plane
    ``plane``; one marker's four corners are left to the matches, as its own plane is."""
    return bool(plane.markers and len(xa) >= 8 and np.median(transfer_error(plane.H_ab, xa, xb)) < SAME_PLANE_PX)


def _plane_share(planes: list[FoundPlane], n_matches: int, options: MultiPlaneOptions) -> float:
    """The share of the matches that the planes, not the layers (:func:`split_layers`), explain."""
    return sum(p.matches for p in split_layers(planes, options)[0]) / max(n_matches, 1)


def _planes_of(matches: Matches, groups: list, options: MultiPlaneOptions) -> tuple[list[FoundPlane], str, list[str]]:
    """``(planes, why none was fitted, warnings)``: the marker groups' planes, each refitted with
    the matches it explains, then the MAGSAC planes of the matches left."""
    need = options.homography.min_inliers
    claimed = np.zeros(len(matches), bool)
    planes, warnings = [], []
    if len(groups) > options.max_planes:  # the planes of the most markers first, then in order
        groups = sorted(groups, key=lambda g: -len(g[1]))
    claims: list[np.ndarray] = []  # per marker plane, the matches it claimed
    for name, ids, xa, xb in groups:
        same = next((i for i, p in enumerate(planes) if _same_plane(p, xa, xb)), None)
        if same is not None:  # markers of one plane whose corners the grouping split
            p0, n = planes[same], 4 * planes[same].markers  # a marker plane's own corners come first
            name, ids = f"{p0.id},{name.removeprefix('markers ')}", np.concatenate([p0.ids[:n], ids])
            xa, xb = np.concatenate([p0.x_a[:n], xa]), np.concatenate([p0.x_b[:n], xb])
            claimed &= ~claims[same]
        elif len(planes) == options.max_planes:
            warnings.append(f"plane of {name} left out: detect.planes.max_planes is {options.max_planes}")
            continue
        found = _plane_from_points(name, ids, xa, xb, matches, claimed, 2.0)
        if found is None:
            if same is not None:
                claimed |= claims[same]
            continue
        p, near = found
        if same is not None:
            planes[same], claims[same] = p, near
            claimed |= near
        # one marker's four corners extrapolate poorly: it needs the matches to confirm it
        elif p.markers >= 2 or p.matches >= need:
            planes.append(p)
            claims.append(near)
            claimed |= near
        else:  # its matches stay free for the MAGSAC planes below
            warnings.append(f"plane of {name} left out: one marker, confirmed by {p.matches} matches, "
                            f"needs {need} (detect.planes.homography.min_inliers)")
    rest = np.flatnonzero(~claimed)
    fit_reason = f"{len(rest)} matches left by the markers, a plane needs {need}"
    if len(planes) < options.max_planes and len(rest) >= need:
        fits = fit_planes(matches.subset(rest), replace(options, max_planes=options.max_planes - len(planes)))
        if not isinstance(fits, Failed):
            marker_planes = list(planes)  # fit_planes has vetted its own fits against each other
            tightest = min((p.residual_px for p in marker_planes), default=np.inf)
            for _k, fit in enumerate(fits):
                idx = rest[fit.inliers]
                layer = is_layer(fit.spread_px, min(tightest, fit.spread_px), options)  # no homology partner needed
                if any(np.median(transfer_error(p.H_ab, matches.xy_a[idx], matches.xy_b[idx])) < SAME_PLANE_PX
                       or (not layer and not is_second_plane(p.H_ab, fit.H_ab, options, (p.x_a, matches.xy_a[idx])))
                       for p in marker_planes):
                    continue  # the same plane as a marker plane, or a repeated-texture copy of it
                sel = idx[_spread(len(idx), PLANE_POINTS)]
                planes.append(FoundPlane(f"plane{len(planes)}", fit.H_ab, tuple(f"f{i}" for i in sel),
                                         matches.xy_a[sel], matches.xy_b[sel], 0, len(idx)))
        else:
            fit_reason = fits.reason
    return planes, fit_reason, warnings


# B is brought to A's exposure when some channel's gain is further than this from 1: a
# gain within it changes no 8-bit level by more than 5, and leaves the bundled renders
# (gains of exactly 1) as they are.
EXPOSURE_TOLERANCE = 0.02
# Gains outside this range (one photo more than a stop brighter than the other) are taken
# for a failed measurement (a plane that is not one, a wrong homography), not applied.
EXPOSURE_RANGE = (0.5, 2.0)
# B brighter than A with this much more of it saturated gets a warning: gain 1.3 on the
# bundled scenes saturates 6-11 % of B and cuts wrong shadows on three of them, 1.2 at most
# 3.2 % and none (BENCHMARKS.md §7c).
CLIPPED_WARNING = 0.05


def matched_exposure(img_a: np.ndarray, img_b: np.ndarray, planes: list[FoundPlane], det: Detection) -> np.ndarray:
    """``img_b`` with A's exposure and white balance (``detectors.regions.exposure_gains`` over the
    plane of the most matches), for the steps that compare colours across the views; or
    ``img_b`` itself when the gains are within :data:`EXPOSURE_TOLERANCE` of 1. The report
    gets the gains either way."""
    plane = max(planes, key=lambda p: p.matches)
    gains = exposure_gains(img_a, img_b, plane.H_ab)
    plausible = bool(np.all((gains >= EXPOSURE_RANGE[0]) & (gains <= EXPOSURE_RANGE[1])))
    applied = plausible and bool(np.max(np.abs(gains - 1.0)) > EXPOSURE_TOLERANCE)
    det.exposure = {"gains_b_to_a": [round(float(g), 4) for g in gains], "plane": plane.id, "applied": applied}
    shown = ", ".join(f"{g:.2f}" for g in gains)
    if not plausible:
        det.warnings.append(f"exposure: B's gains onto A measure {shown} on {plane.id}, "
                            f"outside {EXPOSURE_RANGE[0]}-{EXPOSURE_RANGE[1]}; colours compared as they are")
    if applied and gains.min() < 1.0:  # B was brighter: what it clipped no gain brings back
        clipped = saturated_fraction(img_b) - saturated_fraction(img_a)
        det.exposure["b_clipped"] = round(clipped, 4)
        if clipped > CLIPPED_WARNING:
            det.warnings.append(f"exposure: B is brighter than A (gains onto A {shown}) "
                                f"and {clipped:.0%} more of its pixels are saturated; their colours cannot be matched, "
                                "so objects there may be cut wrong: check overlay_b.png")
    return with_gains(img_b, gains) if applied else img_b


# The base plane shows behind another plane (a low wall, the floor seen over it) when at least
# this share of its confirmed pixels, and this many, stand behind it by at least BEHIND_PX of
# parallax (pixels near the planes' meeting line have none either way). The share keeps far
# floor that a parallel platform's homography also explains (3.4 % of the slab scene's A)
# from bounding the floor under a platform.
BEHIND_SHARE = 0.05
BEHIND_MIN_PX = 400
BEHIND_PX = 2.0
# Every n-th confirmed base pixel is tested (the count only decides a threshold).
BEHIND_STRIDE = 7


def bounded_regions(images: tuple[np.ndarray, np.ndarray], confirmed: tuple[np.ndarray, np.ndarray],
                    planes: list[FoundPlane], base: int, k: int, e_b: np.ndarray,
                    objects: list[SceneObject]) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Plane k's image region in A and B where a view sees past it, else None (the whole image).

    A region says where a plane is, and so which pixels it hides and where it casts a shadow
    (``shadow.plane_occluders``). Without one, the plane is everywhere behind itself, which is
    right for a wall that hides what lies beyond it and wrong for a low one with the floor
    seen over it. So a view gets a region only when some of the base plane's confirmed pixels
    (``confirmed``: found-plane labels, -1 unconfirmed) lie behind plane k. That is the sign
    of their relative affine structure with respect to plane k: a base-plane point at ``x_a``
    is seen in B at ``H_base x_a ~ H_k x_a + gamma_k e_b``, ``gamma_k > 0`` on the cameras'
    side. ``e_b`` is oriented by the objects (``objects``, standing on the base plane, so in
    front of it); one orientation serves every plane's oriented homography. A table top over
    the floor qualifies, the floor under a platform the objects stand on does not. The region is
    the convex hull of plane k's largest confirmed component where the two planes' homographies
    part (:func:`_distinct`), its outline recut by colour (:func:`_region`): walls and tops are
    convex, objects in front of them are filled over, and the band along a wall's foot where
    the homographies do not part is left to the base plane.
    """
    H_base, H_k = planes[base].H_ab, planes[k].H_ab
    x_a, x_b = _standing_points(objects)
    views = ((H_base, H_k, e_b, x_a, x_b),
             (np.linalg.inv(H_base), np.linalg.inv(H_k), np.linalg.solve(H_base, e_b), x_b, x_a))
    out = []
    for image, labels, (H0, Hk, e, own, other) in zip(images, confirmed, views):
        e = orient_epipole(H0, e, own, other)
        behind = e is not None and _base_behind(labels, base, H0, Hk, e)
        out.append(_region(_distinct(labels == k, H0, Hk), image) if behind else None)
    return out[0], out[1]


def _standing_points(objects: list[SceneObject]) -> tuple[np.ndarray, np.ndarray]:
    """(x_a, x_b) of the vertices off the base plane (plane 0) seen in both views, of the objects standing on it."""
    rows = [(o.x_a[m], o.x_b[m]) for o in objects
            if o.plane == 0 and (m := ~np.asarray(o.base, bool) & np.isfinite(o.x_a).all(1) & np.isfinite(o.x_b).all(1)).any()]
    return tuple(np.concatenate([r[v] for r in rows]) if rows else np.empty((0, 2)) for v in (0, 1))


def _base_behind(labels: np.ndarray, base: int, H0: np.ndarray, Hk: np.ndarray, e: np.ndarray) -> bool:
    """Do enough of the base plane's confirmed pixels lie behind plane k (own view -> other: H0, Hk, e)?"""
    rows, cols = np.nonzero(labels == base)
    if not len(rows):
        return False
    x = np.stack([cols, rows], axis=1)[::BEHIND_STRIDE].astype(np.float64)
    seen, on_k = apply_homography(H0, x), apply_homography(Hk, x)
    moved = np.linalg.norm(seen - on_k, axis=1) >= BEHIND_PX
    behind = np.count_nonzero(relative_affine_structure(Hk, e, x[moved], seen[moved]) < 0) * BEHIND_STRIDE
    return behind >= max(BEHIND_MIN_PX, BEHIND_SHARE * len(rows))


def _distinct(mask: np.ndarray, H0: np.ndarray, Hk: np.ndarray) -> np.ndarray:
    """``mask`` where the two planes' homographies part by at least :data:`BEHIND_PX`.

    Near the line where the planes meet both explain a pixel, and the photometric
    confirmation takes either: the floor along a wall's foot, and beyond its ends, is
    confirmed as the wall there. Only where they part does a confirmed label say which.
    """
    ys, xs = np.nonzero(mask)
    x = np.stack([xs, ys], axis=1).astype(np.float64)
    out = np.zeros(mask.shape, bool)
    out[ys, xs] = np.linalg.norm(apply_homography(H0, x) - apply_homography(Hk, x), axis=1) >= BEHIND_PX
    return out


# The photometric confirmation takes a patch that holds a plane's contrasted edge for the
# plane, so it bleeds past such an edge by its radius and blur (2-5 px above low_wall's wall),
# and stops short of a faint one. A region's outline is recut by colour within this band.
EDGE_BAND_PX = 8


def _largest(mask: np.ndarray) -> np.ndarray:
    """``mask``'s largest component once closed by 5 x 5 (all False for an empty mask)."""
    return largest_component(cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8)))


def _region(mask: np.ndarray, image: np.ndarray) -> np.ndarray | None:
    """The convex region of ``mask``'s largest component, its outline recut by colour
    (``detectors.regions.recut_outline``, :data:`EDGE_BAND_PX`): (K, 2) hull of pixel
    centres (a pixel is in a region when its centre is, ``shadow.raster``)."""
    core = _largest(mask)
    if not core.any():
        return None
    recut = _largest(recut_outline(image, fill_convex(core), EDGE_BAND_PX))
    points = cv2.findNonZero((recut if recut.any() else core).astype(np.uint8))
    return cv2.convexHull(points).reshape(-1, 2).astype(np.float64)
