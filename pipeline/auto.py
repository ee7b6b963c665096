"""The fully automatic run: correspondences found in the photos, then the shadow.

    images -> detection images -> planes (markers seed, MAGSAC, model selection)
           -> plane regions and object silhouettes (photometric consistency)
           -> faces of each object, their corners matched across views (detectors.faces)
           -> epipole (a second plane's homology, else face corners, else off-plane matches)
           -> object vertices (face corners that agree with the epipole, silhouette base
              points) -> Correspondences -> the shadow core

Each step is a plain function. A step that cannot succeed raises :class:`AutoFailure`
with one line saying what was found and what was needed; the run then writes
``report.json`` (status ``failed``, the diagnostics so far) and the overlays, and
nothing else.
"""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from detectors.corners import fit_polygon, outline_distance
from detectors.features import FeatureOptions
from detectors.markers import detect_markers, group_markers_by_plane, marker_correspondences
from detectors.parallel import per_view
from detectors.registry import detect_and_match
from detectors.regions import PlaneEvidence, RegionOptions, dilated, local_texture, object_masks, recut_outline
from detectors.robust import (EpipoleOptions, HomographyOptions, MultiPlaneOptions, fit_epipole_robust, fit_planes,
                              homology_invariant, is_layer, is_second_plane)
from detectors.faces import FaceOptions, Pairing, epipole_from_faces, face_pairings, face_polygons, merge_corners, pairings_for_epipole
from detectors.silhouettes import (fill_convex, mask_hull, outline_on_lines, outline_polygons, pair_objects,
                                  transfer, triangulate_polygon)
from detectors.types import Matches
from shadow.epipolar import parallax_px
from shadow.failure import Failed
from shadow.homography import fit_homography, focal_from_squares, transfer_error
from shadow.scene import Correspondences, Plane, SceneObject

from .config import Config, to_dict, to_toml
from .imageio import read_image, to_dtype
from .platforms import (TOP_MAX_VERTICES, TOP_RECUT_PX, axis_misses_image, homology_axis, outside_top,
                        parallax_side, plane_around, plane_region, platform_silhouette, top_polygon, touches_border)
from .points_io import InputError
from .run import RunResult, Timer, composite, report_dict, solve_pair, staged_output, write_shadow_outputs
from .synthetic import points_document

__all__ = ["AutoFailure", "Detection", "detection_image", "check_pair", "find_planes", "find_objects",
           "face_pairs", "find_epipole", "object_from_corners", "detect_correspondences", "run_auto"]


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
    labels: tuple | None = None                        # object labels (A, B)
    plane_labels: tuple | None = None                  # best-explaining plane per pixel (A, B)
    confirmed_labels: tuple | None = None              # the same where a plane confirms the pixel, else -1
    epipole: dict = field(default_factory=dict)
    layers: list = field(default_factory=list)         # homographies that fit an object, not a plane
    modelled: tuple = ((), ())                         # object labels (A, B) that the shadow core models
    objects: list = field(default_factory=list)        # per object dicts with polygons
    undecided: tuple | None = None                     # neither confirmed, unexplained nor object (A, B)
    squares: tuple = (np.zeros((0, 4, 2)), np.zeros((0, 4, 2)))  # marker corners per view (A, B)
    focal: dict = field(default_factory=dict)          # per view, the focal length the squares give
    warnings: list = field(default_factory=list)

    def report(self) -> dict:
        return {"scale": self.scale, "counts": self.counts, "planes": self.planes, "layers": self.layers,
                "markers": self.markers, "focal_px": self.focal,
                "epipole": self.epipole, "objects": [{k: v for k, v in o.items() if not k.startswith("_")}
                                                     for o in self.objects]}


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


def check_pair(img_a: np.ndarray, img_b: np.ndarray) -> None:
    """Reject pairs no detection can use: blank images, or the same image twice."""
    for name, img in (("A", img_a), ("B", img_b)):
        if float(img.std()) < 1.0:
            raise InputError(f"image {name} is blank (all pixels within one level of {img.mean():.0f}); expected a photo")
    if img_a.shape == img_b.shape and np.array_equal(img_a, img_b):
        raise InputError("images A and B are identical; expected two photos from different viewpoints")


# --- planes -----------------------------------------------------------------------------------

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


def split_layers(planes: list[FoundPlane]) -> tuple[list[FoundPlane], list[FoundPlane]]:
    """(planes, layers): the fits whose residuals are far wider than the tightest plane's are
    object layers (:func:`detectors.robust.is_layer`); marker planes and the tightest fit are
    always planes."""
    if len(planes) < 2:
        return planes, []
    tight = min(p.residual_px for p in planes)
    loose = [p.markers == 0 and is_layer(p.residual_px, tight) for p in planes]
    return [p for p, l in zip(planes, loose) if not l], [p for p, l in zip(planes, loose) if l]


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


def find_planes(img_a: np.ndarray, img_b: np.ndarray, config: Config,
                det: Detection) -> tuple[list[FoundPlane], list[FoundPlane]]:
    """Planes: marker groups first (each refitted with the matches it explains), then MAGSAC planes;
    and the object layers among those fits (:func:`split_layers`).

    Raises:
        AutoFailure: no plane has enough support.
    """
    cfg = config.detect
    with ThreadPoolExecutor(max_workers=1) as pool:
        # the markers are found while SIFT runs: its serial parts leave a core idle
        groups = pool.submit(_marker_planes, img_a, img_b, det) if cfg.markers else None
        _, _, matches = detect_and_match(img_a, img_b, cfg.features,
                                         FeatureOptions(max_keypoints=cfg.max_keypoints, contrast_threshold=cfg.contrast_threshold))
        groups = groups.result() if groups is not None else []
    det.counts["matches"] = len(matches)
    claimed = np.zeros(len(matches), bool)
    planes = []
    if cfg.markers:
        for name, ids, xa, xb in groups:
            found = _plane_from_points(name, ids, xa, xb, matches, claimed, 2.0)
            if found is None:
                continue
            p, near = found
            # one marker's four corners extrapolate poorly: it needs the matches to confirm it
            if p.markers >= 2 or p.matches >= cfg.min_plane_inliers:
                planes.append(p)
                claimed |= near
            else:  # its matches stay free for the MAGSAC planes below
                det.warnings.append(f"plane of {name} left out: one marker, confirmed by {p.matches} matches, "
                                    f"needs {cfg.min_plane_inliers} (detect.min_plane_inliers)")
    rest = np.flatnonzero(~claimed)
    fit_reason = f"{len(rest)} matches left by the markers, a plane needs {cfg.min_plane_inliers}"
    if len(planes) < cfg.max_planes and len(rest) >= cfg.min_plane_inliers:
        options = MultiPlaneOptions(homography=HomographyOptions(min_inliers=cfg.min_plane_inliers),
                                    max_planes=cfg.max_planes - len(planes))
        fits = fit_planes(matches.subset(rest), options)
        if not isinstance(fits, Failed):
            marker_planes = list(planes)  # fit_planes has vetted its own fits against each other
            tightest = min((p.residual_px for p in marker_planes), default=np.inf)
            for k, fit in enumerate(fits):
                idx = rest[fit.inliers]
                layer = is_layer(fit.spread_px, min(tightest, fit.spread_px))  # no homology partner needed
                if any(np.median(transfer_error(p.H_ab, matches.xy_a[idx], matches.xy_b[idx])) < 4.0
                       or (not layer and not is_second_plane(p.H_ab, fit.H_ab)) for p in marker_planes):
                    continue  # the same plane as a marker plane, or a repeated-texture copy of it
                sel = idx[_spread(len(idx), PLANE_POINTS)]
                planes.append(FoundPlane(f"plane{len(planes)}", fit.H_ab, tuple(f"f{i}" for i in sel),
                                         matches.xy_a[sel], matches.xy_b[sel], 0, len(idx)))
        else:
            fit_reason = fits.reason
    planes, layers = split_layers(planes)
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


# --- objects ----------------------------------------------------------------------------------

def find_objects(img_a, img_b, planes: list[FoundPlane], config: Config, det: Detection,
                 layers: list[FoundPlane] = ()) -> tuple[np.ndarray, np.ndarray, PlaneEvidence]:
    """Object silhouettes of both views (what the planes do not explain, and the object layers).

    Raises:
        AutoFailure: no object is found, or none is seen in both views.
    """
    Hs = [p.H_ab for p in planes]
    cfg = config.detect
    options = RegionOptions(grabcut_scale=cfg.grabcut_scale, grabcut_model_scale=cfg.grabcut_model_scale,
                            bg_margin_px=cfg.bg_margin_px)
    la, lb, ev_a, ev_b = object_masks(img_a, img_b, Hs, options, [p.H_ab for p in layers])
    det.labels = (la, lb)
    det.undecided = tuple(~ev.confirmed & ~ev.unexplained & (lab == 0) for ev, lab in ((ev_a, la), (ev_b, lb)))
    det.plane_labels = (ev_a.label, ev_b.label)
    det.confirmed_labels = tuple(np.where(ev.confirmed, ev.label, -1).astype(np.int8) for ev in (ev_a, ev_b))
    det.counts["objects_a"], det.counts["objects_b"] = int(la.max()), int(lb.max())
    if la.max() == 0 or lb.max() == 0:
        raise AutoFailure(f"no object: {int(la.max())} regions off the planes in A, {int(lb.max())} in B; "
                          "needs an object standing on a plane, seen in both views")
    return la, lb, ev_a


def base_plane(labels_a: np.ndarray, evidence: PlaneEvidence, n_planes: int) -> int:
    """The plane the objects stand on: the commonest plane label in a ring around them."""
    return max(plane_around(labels_a > 0, np.where(evidence.confirmed, evidence.label, -1), ring_px=4), 0)


def object_regions(labels_a: np.ndarray, labels_b: np.ndarray, pairs: list[tuple[int, int]]) -> list[tuple]:
    """Per paired object, its silhouettes in A and B, each filled to its convex hull.

    The shadow core models an object by the convex hull of its vertices (DESIGN §6),
    and a silhouette's concave notches are segmentation errors far more often than shape.
    """
    return [(fill_convex(labels_a == ia), fill_convex(labels_b == ib)) for ia, ib in pairs]


# A solid's silhouette fills most of its convex hull: 0.84-0.98 on the bundled scenes.
# A mask that fills less took floor with it: 0.39-0.41 at 3 px of blur (BENCHMARKS.md §7c).
MIN_HULL_FILL = 0.67


def is_solid_silhouette(masks: tuple, hulls: tuple, det: Detection, k: int) -> bool:
    """Do an object's silhouettes (``masks``, A and B) fill at least :data:`MIN_HULL_FILL` of
    their convex hulls (``hulls``)? If not, a warning says that the object is left out.

    A region that fills less is floor taken with an object, or objects merged into one;
    the photos cannot say which. Its hull would make floor an object, so it is not
    modelled. Its faces still vote on the epipole, so that merged objects still stop
    the run there as before (BENCHMARKS.md §7c measures both cases).
    """
    fill = [m.sum() / max(h.sum(), 1) for m, h in zip(masks, hulls)]
    if min(fill) >= MIN_HULL_FILL:
        return True
    det.warnings.append(f"object object{k}: its silhouette fills {fill[0]:.0%} / {fill[1]:.0%} of its convex hull "
                        f"in A / B, needs {MIN_HULL_FILL:.0%} to be one solid (floor taken with it, or objects "
                        "merged?); left out, so it casts no shadow")
    return False


def face_pairs(img_a, img_b, regions: list[tuple], H_ab: np.ndarray, det: Detection,
               skip: tuple[bool, ...] = ()) -> list[Pairing]:
    """The flat faces of every object in both views, and their corner matchings (``detectors.faces``);
    each matching's ``group`` is its object's index. Objects flagged in ``skip`` (layer objects,
    modelled by :func:`object_from_layer`) are not searched for faces."""
    pairings: list[Pairing] = []
    for k, (ma, mb) in enumerate(regions):
        if k < len(skip) and skip[k]:
            det.objects.append({"id": f"object{k}", "faces": [0, 0], "face_pairs": 0})
            continue
        fa, fb = per_view(face_polygons, (img_a, ma), (img_b, mb))
        found = face_pairings(fa, fb, H_ab, face_offset=pairings[-1].face + 1 if pairings else 0, group=k)
        det.objects.append({"id": f"object{k}", "faces": [len(fa), len(fb)], "face_pairs": len({p.face for p in found}),
                            "_faces_a": [f.polygon for f in fa], "_faces_b": [f.polygon for f in fb]})
        pairings += found
    det.counts["face_matchings"] = len(pairings)
    return pairings


def find_epipole(img_a, img_b, planes: list[FoundPlane], base: int, labels: tuple, regions: list[tuple],
                 pairings: list[Pairing], config: Config, det: Detection) -> np.ndarray:
    """The epipole ``e_b``: a second plane's homology with the base plane, else the objects' face
    corners, else off-plane descriptor matches.

    Raises:
        AutoFailure: none gives a reliable epipole.
    """
    H0 = planes[base].H_ab
    for k, p in enumerate(planes):
        if k == base:
            continue
        if is_second_plane(H0, p.H_ab):
            mu, vertex, split = homology_invariant(H0, p.H_ab)
            e_b = H0 @ vertex
            det.epipole = {"source": f"homology of planes {planes[base].id} and {p.id}", "mu": mu, "split": split}
            return e_b / np.linalg.norm(e_b)
    la, lb = labels
    ys, xs = np.nonzero(lb > 0)
    hulls = [tuple(mask_hull(m) for m in r) for r in regions]
    faces = epipole_from_faces(H0, pairings, np.array([xs.mean(), ys.mean()]), hulls=hulls)
    unreliable = None
    if not isinstance(faces, Failed):
        det.epipole = {"source": "object face corners", "support": faces.support, "rival_support": faces.rival_support,
                       "hypotheses": faces.hypotheses, "tangency_px": round(faces.tangency_px, 3),
                       "tie_margin_px": None if not np.isfinite(faces.tie_margin_px) else round(faces.tie_margin_px, 3)}
        unreliable = _unreliable_faces(faces, len(hulls))
        if unreliable is None:
            det.warnings.extend(_face_epipole_warnings(faces))
            return faces.e_b
    face_reason = unreliable or faces.reason
    near_a = cv2.dilate((la > 0).astype(np.uint8), np.ones((15, 15), np.uint8)) > 0
    near_b = cv2.dilate((lb > 0).astype(np.uint8), np.ones((15, 15), np.uint8)) > 0
    _, _, m = detect_and_match(img_a, img_b, config.detect.features,
                               FeatureOptions(max_keypoints=config.detect.max_keypoints, contrast_threshold=0.01),
                               mask_a=near_a, mask_b=near_b)
    need = config.detect.epipole_min_inliers
    fit = fit_epipole_robust(H0, m.xy_a, m.xy_b, EpipoleOptions(min_inliers=need)) if len(m) else Failed("no matches")
    det.counts["object_matches"] = len(m)
    if isinstance(fit, Failed):
        if unreliable is not None:
            raise AutoFailure(f"unreliable epipole: {unreliable}; {len(m)} descriptor matches on the objects, {fit.reason}")
        raise AutoFailure(f"unreliable epipole: no second plane gives a homology ({len(planes)} plane(s) found); "
                          f"face corners: {face_reason}; {len(m)} descriptor matches on the objects, {fit.reason}")
    if unreliable is not None:
        det.warnings.append(f"epipole: the face corners' was unreliable ({unreliable}); off-plane matches used")
    det.epipole = {"source": "off-plane matches", "inliers": int(fit.inliers.sum()), "matches": len(m),
                   "median_residual_px": float(np.median(fit.residuals_px[fit.inliers]))}
    return fit.e_b


def _unreliable_faces(faces, n_objects: int) -> str | None:
    """Why the face corners' epipole cannot be trusted, or None."""
    per_tangent = faces.tangency_px / (2 * n_objects)
    if per_tangent > MAX_TANGENCY_PX:
        return (f"{faces.support} face corners agree on it, but the objects' silhouettes miss its epipolar tangents "
                f"by {per_tangent:.1f} px on average (allows {MAX_TANGENCY_PX}); see overlay_a.png and overlay_b.png")
    if faces.tie_margin_px < TIE_MARGIN_PX:
        return (f"two directions more than 5 degrees apart are each supported by {faces.support} face corners, and "
                f"the silhouettes' tangency tells them apart by only {faces.tie_margin_px:.2f} px (needs "
                f"{TIE_MARGIN_PX}); see overlay_a.png and overlay_b.png")
    return None


def _face_epipole_warnings(faces) -> list[str]:
    out = []
    if len({p.face for p in faces.chosen}) == 1:
        out.append(f"epipole: its {faces.support} agreeing corners all come from one face seen in both "
                   "views; with one face a wrong corner matching cannot be outvoted")
    if faces.rival_support >= faces.support:
        out.append(f"epipole: a direction more than 5 degrees away is supported by {faces.rival_support} "
                   f"face corners, as many as the chosen one ({faces.support}); the silhouettes' tangency "
                   f"chose, by {faces.tie_margin_px:.2f} px")
    return out


CORNER_TOL_PX = 6.0
TIE_MARGIN_PX = 1.0  # tangency (px) that must separate equally supported epipole directions
MAX_TANGENCY_PX = 5.0  # mean miss per silhouette tangent; 0.4-1.5 px on the bundled scenes
# A base point needs this fraction of the pixels outside its silhouette within the radius to be its plane's.
TOUCH_RADIUS_PX = 6
TOUCH_FRACTION = 0.25
# A hidden contact corner is judged over a wider ring: the dark, untextured contact band beside
# it is rarely confirmed as plane (6 px found 4 true corners on the bundled scenes, 9 px 9 of 10).
HIDDEN_TOUCH_RADIUS_PX = 9


def onto_epipolar_lines(H_ab: np.ndarray, e_b: np.ndarray, x_a: np.ndarray, x_b: np.ndarray) -> np.ndarray:
    """(N, 2) each ``x_b`` moved to the nearest point of its epipolar line ``e_b x H x_a``."""
    if not len(x_a):
        return x_b
    lines = np.cross(np.c_[transfer(H_ab, x_a), np.ones(len(x_a))], e_b)
    norm = np.linalg.norm(lines[:, :2], axis=1)
    ok = norm > 1e-12  # a base corner at the epipole's own image: leave it
    n = lines[ok, :2] / norm[ok, None]
    d = (np.c_[x_b[ok], np.ones(ok.sum())] * lines[ok]).sum(axis=1) / norm[ok]
    out = x_b.copy()
    out[ok] = x_b[ok] - d[:, None] * n
    return out


def touches_plane(points: np.ndarray, mask: np.ndarray, labels: np.ndarray | None, plane: int,
                  radius: int = TOUCH_RADIUS_PX) -> np.ndarray:
    """(N,) bool: is plane ``plane`` what the image shows just outside the silhouette near each point?

    A contact point of an object with its plane has that plane beside it. A silhouette
    vertex higher up can transfer onto the other view's outline by chance (the plane's
    homography maps it to the plane point hidden behind the object); beside it is a
    wall or another object. At least :data:`TOUCH_FRACTION` of the pixels outside the
    mask within ``radius`` must be ones the plane explains (``labels``: the plane's
    index where ``PlaneEvidence.confirmed``, else -1). A point with nothing outside
    the mask around it, or off the image, is kept (nothing to judge by).
    """
    out = np.ones(len(points), bool)
    if labels is None:
        return out
    h, w = mask.shape
    for i, (x, y) in enumerate(np.rint(points)):
        if not (np.isfinite(x) and np.isfinite(y)):
            continue
        x0, x1, y0, y1 = max(int(x) - radius, 0), min(int(x) + radius + 1, w), max(int(y) - radius, 0), min(int(y) + radius + 1, h)
        if x0 >= x1 or y0 >= y1:
            continue
        outside = ~mask[y0:y1, x0:x1]
        if outside.any():
            out[i] = (labels[y0:y1, x0:x1][outside] == plane).mean() >= TOUCH_FRACTION
    return out


def silhouette_base_points(mask_a: np.ndarray, mask_b: np.ndarray, H_ab: np.ndarray, config: Config,
                           labels: tuple | None = None, plane: int = 0) -> tuple:
    """Silhouette polygon vertices on the plane: a vertex of A whose transfer lies on B's outline, and
    the other way round, where the plane is seen beside them in both views (:func:`touches_plane`,
    with ``labels`` the views' plane labels). Returns matching (N, 2) points in A and B, and the
    two polygon fits."""
    tol = config.detect.polygon_tol_px
    polys = per_view(lambda m: fit_polygon(m, tol, max_vertices=24), (mask_a,), (mask_b,))
    if any(isinstance(p, Failed) for p in polys):
        return np.zeros((0, 2)), np.zeros((0, 2)), polys
    pa, pb = polys[0].vertices, polys[1].vertices
    H_ba = np.linalg.inv(H_ab)
    ta, tb = transfer(H_ab, pa), transfer(H_ba, pb)  # each view's vertices in the other view
    da, db = outline_distance(ta, pb), outline_distance(tb, pa)  # ... and how far off its outline
    on_b, on_a = da < config.detect.base_px, db < config.detect.base_px
    xa, xb = np.vstack([pa[on_b], tb[on_a]]), np.vstack([ta[on_b], pb[on_a]])
    keep = _distinct(xa, 3.0)
    if labels is None:
        return xa[keep], xb[keep], polys
    keep &= touches_plane(xa, mask_a, labels[0], plane) & touches_plane(xb, mask_b, labels[1], plane)
    # contact corners hidden in the other view: their transfer falls inside its silhouette
    hid_a = hidden_contacts(pa, mask_a, ta, da, mask_b, labels[0], plane, config.detect.base_px)
    hid_b = hidden_contacts(pb, mask_b, tb, db, mask_a, labels[1], plane, config.detect.base_px)
    xa = np.vstack([xa[keep], pa[hid_a], tb[hid_b]])
    xb = np.vstack([xb[keep], ta[hid_a], pb[hid_b]])
    keep = _distinct(xa, 3.0)
    return xa[keep], xb[keep], polys


def hidden_contacts(poly: np.ndarray, mask: np.ndarray, transferred: np.ndarray, off_outline_px: np.ndarray,
                    other_mask: np.ndarray, labels: np.ndarray | None, plane: int, depth_px: float) -> np.ndarray:
    """(V,) bool: silhouette vertices that look like contact corners hidden in the other view.

    A contact corner is on the plane, so the plane's homography maps it to its own
    image in the other view (``transferred``, ``off_outline_px`` from that view's
    silhouette outline); where that view's silhouette covers the image by more than
    ``depth_px``, the object hides the corner there and no outline matching can find
    it. The vertex must also have its plane beside it (:func:`touches_plane`, within
    :data:`HIDDEN_TOUCH_RADIUS_PX`). A vertex higher up maps to the plane point
    behind it, which lies further from the other view's epipole and so usually
    outside that silhouette (BENCHMARKS.md §7b measures what this adds).
    """
    if labels is None or not len(poly):
        return np.zeros(len(poly), bool)
    h, w = other_mask.shape
    xi, yi = np.rint(transferred[:, 0]).astype(int), np.rint(transferred[:, 1]).astype(int)
    inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
    inside[inside] = other_mask[yi[inside], xi[inside]]
    deep = np.asarray(off_outline_px) >= depth_px
    return inside & deep & touches_plane(poly, mask, labels, plane, radius=HIDDEN_TOUCH_RADIUS_PX)


def _distinct(xy: np.ndarray, radius: float) -> np.ndarray:
    """(N,) bool keeping the first of points closer than ``radius`` to an earlier one."""
    keep = np.ones(len(xy), bool)
    for i in range(len(xy)):
        if keep[i] and i + 1 < len(xy):
            keep[i + 1:] &= np.linalg.norm(xy[i + 1:] - xy[i], axis=1) >= radius
    return keep


# An object layer maps A's silhouette onto B's with at least this IoU to be the object's.
LAYER_MIN_IOU = 0.5
# A silhouette vertex the layer puts within this of B's outline (along its epipolar line)
# takes the outline's point; the layer's own fit is good to about 2 px on its inliers.
LAYER_REACH_PX = 12.0


def object_layer(mask_a: np.ndarray, mask_b: np.ndarray, layers: list[FoundPlane]) -> FoundPlane | None:
    """The object layer that maps the object's A silhouette best onto its B silhouette
    (IoU at least :data:`LAYER_MIN_IOU`), else None."""
    best, best_iou = None, LAYER_MIN_IOU
    h, w = mask_b.shape
    for layer in layers:
        warped = cv2.warpPerspective(mask_a.astype(np.uint8), layer.H_ab, (w, h), flags=cv2.INTER_NEAREST) > 0
        iou = (warped & mask_b).sum() / max((warped | mask_b).sum(), 1)
        if iou >= best_iou:
            best, best_iou = layer, iou
    return best


# Each piece of a layer object (a motorcycle's front wheel apart from the rest) of at least
# this fraction of its area is a sheet of its own.
LAYER_PIECE_FRACTION = 0.02


def object_from_layer(k: int, silhouettes: tuple, layer: FoundPlane, H_ab: np.ndarray, e_b: np.ndarray,
                      config: Config, det: Detection) -> SceneObject | None:
    """An object of no flat faces, seen over a small range of depths (a layer), as a sheet.

    Its "face corners" would be corners of colour patches, and its convex hull would
    cover the floor seen through it (between a motorcycle's wheels). So it is modelled
    by its own silhouette in A, not filled: the outline's vertices (simplified to
    ``detect.layer_outline_px``), matched along their
    epipolar lines onto B's outline (:func:`layer_vertices`), triangulated as a sheet
    (:func:`detectors.silhouettes.triangulate_polygon`); vertices with less parallax than
    ``detect.base_px`` are its base points. A light between the camera centres sees the
    object much as the cameras do, so its silhouette is what casts the shadow.
    """
    name = f"object{k}"
    record = det.objects[k]
    min_area = LAYER_PIECE_FRACTION * silhouettes[0].sum()
    tol = config.detect.layer_outline_px
    pieces_a = outline_polygons(silhouettes[0], tol, min_area)
    pieces_b = outline_polygons(silhouettes[1], tol, LAYER_PIECE_FRACTION * silhouettes[1].sum())
    faces, start = [], 0
    for piece in pieces_a:
        faces += [tuple(int(i) + start for i in f) for f in triangulate_polygon(piece)]
        start += len(piece)
    if not faces or not pieces_b:
        det.warnings.append(f"object {name}: its layer {layer.id} matches it, but its outline cannot be triangulated; left out")
        return None
    pa = np.vstack(pieces_a)
    xb = layer_vertices(pa, pieces_b, layer, H_ab, e_b)
    is_base = parallax_px(H_ab, pa, xb) < config.detect.base_px
    record.update(layer=layer.id, pieces=len(pieces_a), vertices=len(pa), base=int(is_base.sum()),
                  off_plane=int((~is_base).sum()), triangles=len(faces), _x_a=pa, _x_b=xb, _base=is_base)
    if is_base.all():
        det.warnings.append(f"object {name}: no vertex of its outline has parallax; left out")
        return None
    return SceneObject(name, 0, tuple(f"v{i}" for i in range(len(pa))), pa, xb, is_base, tuple(faces))


def layer_vertices(poly_a: np.ndarray, poly_b, layer: FoundPlane, H_ab: np.ndarray,
                   e_b: np.ndarray) -> np.ndarray:
    """(V, 2) B's points of A's silhouette vertices ``poly_a``, matched along their epipolar lines
    onto B's outline(s) ``poly_b``.

    An object with no flat faces has no corners to match, but its silhouette's vertices
    lie on their epipolar lines in B, near where the object's layer maps them, on
    B's outline ``poly_b`` (:func:`detectors.silhouettes.outline_on_lines`).
    """
    near = onto_epipolar_lines(H_ab, e_b, poly_a, transfer(layer.H_ab, poly_a))
    lines = np.cross(np.c_[transfer(H_ab, poly_a), np.ones(len(poly_a))], e_b)
    return outline_on_lines(poly_b, lines, near, LAYER_REACH_PX)


def object_from_corners(k: int, regions: tuple, pairings: list[Pairing], H_ab: np.ndarray,
                        e_b: np.ndarray, config: Config, det: Detection, base: int = 0) -> SceneObject | None:
    """One object: its face corners that agree with the epipole, and its silhouette's base points.

    ``regions`` are the object's silhouettes with their outlines recut by colour
    (:func:`recut_regions`). The base points are the silhouette polygon's vertices on
    the plane; a face corner within ``detect.corner_snap_px`` of a silhouette vertex
    takes the vertex's place (:func:`onto_silhouette_corners`). A hidden base corner
    is not modelled; BENCHMARKS.md §7b measures what that costs.
    """
    name = f"object{k}"
    record = det.objects[k]
    # The epipole is fixed by now (by every object, or by a homology), so each object's
    # faces may miss it by more than the voting tolerance; the B corners then move onto
    # their epipolar lines, so that every vertex pair is consistent with e_b.
    chosen = pairings_for_epipole(H_ab, [p for p in pairings if p.group == k], e_b, FaceOptions(tol_px=CORNER_TOL_PX))
    ca, cb = merge_corners(chosen)
    ba, bb, polys = silhouette_base_points(*regions, H_ab, config, det.confirmed_labels, base)
    if not any(isinstance(p, Failed) for p in polys):
        ca = onto_silhouette_corners(ca, polys[0].vertices, config.detect.corner_snap_px)
        cb = onto_silhouette_corners(cb, polys[1].vertices, config.detect.corner_snap_px)
    cb = onto_epipolar_lines(H_ab, e_b, ca, cb)
    off = parallax_px(H_ab, ca, cb) >= config.detect.base_px if len(ca) else np.zeros(0, bool)
    record["_poly_a"], record["_poly_b"] = _vertices_of(polys)
    xa, xb = np.vstack([ca[off], ba]), np.vstack([cb[off], bb])
    is_base = np.r_[np.zeros(int(off.sum()), bool), np.ones(len(ba), bool)]
    record.update(vertices=len(xa), base=int(is_base.sum()), off_plane=int(off.sum()), _x_a=xa, _x_b=xb, _base=is_base)
    if off.sum() < 1 or len(xa) < 4:
        det.warnings.append(f"object {name}: {int(off.sum())} corners off the plane and {len(ba)} base points matched; "
                            "a solid needs 4 vertices with at least one off the plane; left out")
        return None
    ids = tuple(f"v{i}" for i in range(len(xa)))
    return SceneObject(name, 0, ids, xa, xb, is_base)


def _vertices_of(polys) -> list:
    """Each polygon fit's vertices, or None where it failed (for the overlays)."""
    return [None if isinstance(p, Failed) else p.vertices for p in polys]


def onto_silhouette_corners(corners: np.ndarray, vertices: np.ndarray, radius: float) -> np.ndarray:
    """(N, 2) ``corners`` each moved onto the nearest silhouette polygon vertex within ``radius`` px.

    A face corner on the silhouette is where two face outlines and the object's outline
    meet; the face outlines come from the image's edges inside the mask, and on blurred
    or dark faces they stop a few pixels short of the corner. The silhouette polygon of
    the recut mask (:func:`recut_regions`) puts its corners within about a pixel of
    the true ones (BENCHMARKS.md §7b), so a face corner that close to one is that
    corner. Corners inside the silhouette (a box's nearest top corner) have no vertex
    near them and stay, and a vertex takes the nearest corner only, so that two
    corners never become one.
    """
    if not radius or not len(corners) or not len(vertices):
        return corners
    d = np.linalg.norm(corners[:, None, :] - vertices[None, :, :], axis=2)
    out = corners.copy()
    taken_c, taken_v = np.zeros(len(corners), bool), np.zeros(len(vertices), bool)
    for flat in np.argsort(d, axis=None):  # nearest pairs first; a vertex takes one corner at most
        c, v = np.unravel_index(flat, d.shape)
        if d[c, v] >= radius:
            break
        if not taken_c[c] and not taken_v[v]:
            out[c], taken_c[c], taken_v[v] = vertices[v], True, True
    return out


def recut_regions(img_a: np.ndarray, img_b: np.ndarray, region: tuple, band_px: int) -> tuple:
    """An object's two convex silhouettes, each outline recut by colour within ``band_px``
    (:func:`detectors.regions.recut_outline`: the foot reaches the contact) and filled to
    its convex hull again; a view whose recut loses the object keeps its silhouette."""
    if not band_px:
        return region
    recut = per_view(lambda image, mask: recut_outline(image, mask, band_px), (img_a, region[0]), (img_b, region[1]))
    return tuple(fill_convex(cut) if cut.any() else mask for cut, mask in zip(recut, region))


def model_object(k: int, regions: tuple, labels: tuple, pair: tuple[int, int], pairings: list[Pairing],
                 H_ab: np.ndarray, e_b: np.ndarray, config: Config, det: Detection, base: int,
                 layer: FoundPlane | None) -> SceneObject | None:
    """Object ``k`` (labels ``pair`` of the views' ``labels``) from its layer if one relates its
    silhouettes (:func:`object_layer`; :func:`object_from_layer`, on the unfilled silhouettes),
    else from its face corners (:func:`object_from_corners`)."""
    if layer is not None:
        silhouettes = (labels[0] == pair[0], labels[1] == pair[1])
        return object_from_layer(k, silhouettes, layer, H_ab, e_b, config, det)
    return object_from_corners(k, regions, pairings, H_ab, e_b, config, det, base)


def detect_correspondences(img_a: np.ndarray, img_b: np.ndarray, config: Config, det: Detection,
                           timer: Timer) -> Correspondences:
    """All steps from the two detection images to :class:`Correspondences` (detection pixels)."""
    with timer.stage("planes"):
        planes, layers = find_planes(img_a, img_b, config, det)
    with timer.stage("objects"):
        la, lb, ev_a = find_objects(img_a, img_b, planes, config, det, layers)
        base = base_plane(la, ev_a, len(planes))
        H0 = planes[base].H_ab
        pairs = pair_objects(la, lb, H0)
        det.counts["objects_paired"] = len(pairs)
        if not pairs:
            raise AutoFailure(f"no object seen in both views: {int(la.max())} in A, {int(lb.max())} in B, none overlap "
                              "under the plane homography")
        regions = object_regions(la, lb, pairs)
        layer_of = [object_layer(*r, layers) for r in regions]
        solid = [layer is not None or is_solid_silhouette((la == ia, lb == ib), r, det, k)
                 for k, ((ia, ib), r, layer) in enumerate(zip(pairs, regions, layer_of))]
        feet = [r if layer is not None or not ok else recut_regions(img_a, img_b, r, config.detect.foot_band_px)
                for r, layer, ok in zip(regions, layer_of, solid)]
    with timer.stage("faces"):
        pairings = face_pairs(img_a, img_b, regions, H0, det, skip=tuple(l is not None for l in layer_of))
    with timer.stage("epipole"):
        e_b = find_epipole(img_a, img_b, planes, base, (la, lb), regions, pairings, config, det)
    with timer.stage("vertices"):
        modelled = [(k, o) for k in range(len(regions))
                    if solid[k] and (o := model_object(k, feet[k], (la, lb), pairs[k], pairings, H0, e_b, config, det, base,
                                          layer_of[k]))]
        objects = [o for _, o in modelled]
        det.modelled = tuple(tuple(pairs[k][v] for k, _ in modelled) for v in range(2))
    order = [base] + [k for k in range(len(planes)) if k != base]
    with timer.stage("platforms"):
        tops = find_platforms(img_a, img_b, planes, e_b, objects, base, det)
        platforms = [o for k, j in tops if (o := platform_object(k, j, tops[(k, j)], planes, order, config, det))]
    if not objects and not platforms:
        raise AutoFailure(f"no object could be modelled: {len(pairs)} seen in both views, none with 4 matched vertices "
                          f"and one off the plane, {sum(not ok for ok in solid)} too hollow to be a solid, and no "
                          "platform (see the report's detection.objects and warnings)")
    objects += platforms
    top_regions = {k: tops[(k, j)][0] for k, j in tops}
    plane_objs = tuple(Plane(planes[k].id, planes[k].ids, planes[k].x_a, planes[k].x_b,
                             *top_regions.get(k, (None, None))) for k in order)
    return Correspondences(plane_objs, tuple(objects))


def find_platforms(img_a: np.ndarray, img_b: np.ndarray, planes: list[FoundPlane], e_b: np.ndarray,
                   objects: list[SceneObject], base: int, det: Detection) -> dict:
    """Planes that are the tops of platforms (``pipeline.platforms``): ``{(k, j): (top polygons
    (A, B), silhouettes (A, B))}`` for plane ``k`` standing on plane ``j``.

    Plane ``k`` is a platform's top when the line where it meets plane ``j`` lies beyond
    both images (so one of the two is nearer at every pixel), its region stays inside
    both images, plane ``j`` is the commonest confirmed plane around it in A, and it
    is raised above ``j``, not sunk below it (a pit's floor): its points' parallax from
    ``j`` lies on the side of the modelled objects' corners from their own plane
    (:func:`pipeline.platforms.parallax_side`). With no object to compare with, a plane
    inside another is taken as raised.
    """
    out = {}
    if len(planes) < 2 or det.confirmed_labels is None or det.undecided is None:
        return out
    corners = [(o.x_a[k], o.x_b[k]) for o in objects  # every object stands on the base plane here
               if (k := ~np.asarray(o.base) & np.isfinite(o.x_a).all(1) & np.isfinite(o.x_b).all(1)).any()]
    above = np.concatenate([parallax_side(planes[base].H_ab, xa, xb, e_b) for xa, xb in corners]) \
        if corners else np.zeros(0)
    for k in range(len(planes)):
        for j in range(len(planes)):
            if j != k and (found := _platform_top(k, j, (img_a, img_b), planes, above, e_b, det)) is not None:
                out[(k, j)] = found
                break
    return out


def _platform_top(k: int, j: int, images: tuple, planes: list[FoundPlane], above: np.ndarray, e_b: np.ndarray,
                  det: Detection) -> tuple | None:
    """Plane ``k`` as a platform's top on plane ``j`` (:func:`find_platforms`' tests): its top
    polygons (A, B) and the platform's silhouettes (A, B), or None."""
    top, below = planes[k], planes[j]
    axis_a = homology_axis(top.H_ab, below.H_ab)
    axis_b = np.linalg.solve(top.H_ab.T, axis_a)  # the same line in B (it lies on plane k)
    if not (axis_misses_image(axis_a, images[0].shape[:2]) and axis_misses_image(axis_b, images[1].shape[:2])):
        return None
    # an object on the top agrees with the top's plane near its foot: its pixels, and
    # 2 px beside them (the cut's outline tolerance), are not the top's
    regions = tuple(plane_region(np.where(dilated(lab > 0, 2), -1, c), k)
                    for c, lab in zip(det.confirmed_labels, det.labels))
    if not all(r.any() for r in regions) or any(touches_border(r) for r in regions):
        return None
    if plane_around(regions[0], det.confirmed_labels[0]) != j:
        return None
    inside = np.argwhere(regions[0])[::97, ::-1].astype(float)  # a sample of the top's pixels
    side = parallax_side(below.H_ab, inside, transfer(top.H_ab, inside), e_b)
    if len(above) and np.median(side) * np.median(above) < 0:
        det.warnings.append(f"plane {top.id}: inside plane {below.id} but below it (a pit?); not a platform")
        return None
    # the confirmed pixels stop short of the top's edges (the plane test's windows
    # straddle them); recut by colour, the corners come within about a pixel
    regions = recut_regions(*images, regions, TOP_RECUT_PX)
    poly = top_polygon(regions[0])
    if poly is None:
        det.warnings.append(f"plane {top.id}: a platform's top on plane {below.id}, but no polygon of "
                            f"at most {TOP_MAX_VERTICES} vertices fits its region; its top is left unbounded")
        return None
    sils = tuple(platform_silhouette(r, u, local_texture(im)) for r, u, im in zip(regions, det.undecided, images))
    return (poly.vertices, transfer(top.H_ab, poly.vertices)), sils


def platform_object(k: int, j: int, found: tuple, planes: list[FoundPlane], order: list[int], config: Config,
                    det: Detection) -> SceneObject | None:
    """The platform under plane ``k``'s region, standing on plane ``j``: its top corners (the
    region polygon, B's through plane ``k``'s homography), which lie in plane ``k``
    (``SceneObject.on_plane``), and its silhouette's base points on plane ``j`` that lie
    outside the top in both views (:func:`pipeline.platforms.outside_top`)."""
    (top_a, top_b), sils = found
    name = f"platform{len([o for o in det.objects if o['id'].startswith('platform')])}"
    ba, bb, polys = silhouette_base_points(*sils, planes[j].H_ab, config, det.confirmed_labels, j)
    keep = outside_top(ba, top_a) & outside_top(bb, top_b)
    ba, bb = ba[keep], bb[keep]
    xa, xb = np.vstack([top_a, ba]), np.vstack([top_b, bb])
    is_base = np.r_[np.zeros(len(top_a), bool), np.ones(len(ba), bool)]
    record = {"id": name, "top_plane": planes[k].id, "plane": planes[j].id, "vertices": len(xa),
              "base": int(is_base.sum()), "off_plane": len(top_a), "_x_a": xa, "_x_b": xb, "_base": is_base,
              "_poly_a": _vertices_of(polys)[0], "_poly_b": _vertices_of(polys)[1]}
    det.objects.append(record)
    if not len(ba):
        det.warnings.append(f"object {name}: the top of plane {planes[k].id} on plane {planes[j].id}, but no point "
                            "of its outline was matched on that plane; left out, so it casts no shadow")
        return None
    # the top corners are points of the top plane (B's are its transfers): lifted onto it, and refined as
    # its points, the top face stays in the plane, which it must not hide (shadow.render's coplanar test)
    on_top = np.where(is_base, -1, order.index(k))
    return SceneObject(name, order.index(j), tuple(f"v{i}" for i in range(len(xa))), xa, xb, is_base, on_plane=on_top)


def _rescale(corr: Correspondences, scale: float) -> Correspondences:
    if scale == 1.0:
        return corr
    planes = tuple(replace(p, points_a=to_original(p.points_a, scale), points_b=to_original(p.points_b, scale),
                           region_a=None if p.region_a is None else to_original(p.region_a, scale),
                           region_b=None if p.region_b is None else to_original(p.region_b, scale))
                   for p in corr.planes)
    objects = tuple(replace(o, x_a=to_original(o.x_a, scale), x_b=to_original(o.x_b, scale)) for o in corr.objects)
    return Correspondences(planes, objects)


def draw_overlay(image: np.ndarray, det: Detection, view: int, e_other_view: np.ndarray | None) -> np.ndarray:
    """What detection saw in one view: plane labels (tint) and inliers (dots), object outlines (magenta),
    silhouette polygons (yellow, red vertices), faces (cyan), matched vertices (green off the
    plane, blue on it), and the epipole (red cross, clamped to the image)."""
    out = image.copy()
    colours = [(0, 200, 0), (200, 120, 0), (0, 160, 255), (200, 0, 200)]
    if det.plane_labels is not None:
        lab = det.plane_labels[view]
        tint = out.copy()
        for k in range(int(lab.max()) + 1):
            tint[lab == k] = colours[k % len(colours)]
        out = cv2.addWeighted(out, 0.75, tint, 0.25, 0)
    for k, (xa, xb) in enumerate(det.inliers):
        for x in (xa, xb)[view]:
            cv2.circle(out, (int(round(x[0])), int(round(x[1]))), 2, colours[k % len(colours)], -1)
    if det.labels is not None:
        contours, _ = cv2.findContours((det.labels[view] > 0).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(out, contours, -1, (255, 0, 255), 1)
    for o in det.objects:
        for face in o.get("_faces_a" if view == 0 else "_faces_b", []):
            cv2.polylines(out, [np.rint(face).astype(np.int32)], True, (255, 255, 0), 1)
        for x, base in zip(o.get("_x_a" if view == 0 else "_x_b", []), o.get("_base", [])):
            cv2.circle(out, (int(round(x[0])), int(round(x[1]))), 4, (255, 0, 0) if base else (0, 255, 0), 2)
        poly = o.get("_poly_a" if view == 0 else "_poly_b")
        if poly is not None:
            cv2.polylines(out, [np.rint(poly).astype(np.int32)], True, (0, 255, 255), 1)
            for v in poly:
                cv2.circle(out, (int(round(v[0])), int(round(v[1]))), 3, (0, 0, 255), 1)
    if e_other_view is not None and abs(e_other_view[2]) > 1e-12:
        e = e_other_view[:2] / e_other_view[2]
        h, w = out.shape[:2]
        if -w < e[0] < 2 * w and -h < e[1] < 2 * h:
            cv2.drawMarker(out, (int(np.clip(e[0], 0, w - 1)), int(np.clip(e[1], 0, h - 1))), (0, 0, 255),
                           cv2.MARKER_CROSS, 25, 2)
    return out


def run_auto(image_a: str | Path, image_b: str | Path, out_dir: str | Path, config: Config) -> RunResult:
    """``shadowpair run A B --out DIR``: everything from the two photos.

    Raises:
        AutoFailure: a step failed; ``report.json`` and the overlays were written.
        InputError: unusable images (nothing written).
    """
    timer = Timer()
    with timer.stage("load"):
        orig_a, orig_b = read_image(image_a), read_image(image_b)
        det_a, scale_a = detection_image(orig_a, config.detect.max_side)
        det_b, scale_b = detection_image(orig_b, config.detect.max_side)
    check_pair(det_a, det_b)
    scale = min(scale_a, scale_b)
    if scale_a != scale_b:  # one scale for both, so that pixels keep one meaning
        det_a, _ = detection_image(orig_a, int(round(max(orig_a.shape[:2]) * scale)))
        det_b, _ = detection_image(orig_b, int(round(max(orig_b.shape[:2]) * scale)))
    det = Detection(scale=scale)
    if scale < 1.0:
        det.warnings.append(f"images downscaled by {scale:.3f} for detection (detect.max_side = {config.detect.max_side})")
    if orig_a.shape[:2] != orig_b.shape[:2]:
        det.warnings.append(f"images differ in size ({orig_a.shape[1]}x{orig_a.shape[0]} and "
                            f"{orig_b.shape[1]}x{orig_b.shape[0]}); each view keeps its own pixels")
    inputs = {"image_a": str(image_a), "image_b": str(image_b), "points": None}
    out_dir = Path(out_dir)
    try:
        corr = detect_correspondences(det_a, det_b, config, det, timer)
    except AutoFailure as exc:
        _write_failure(out_dir, str(exc), det, (det_a, det_b), inputs, config, timer)
        raise
    corr = _rescale(corr, scale)
    shapes = (orig_a.shape[:2], orig_b.shape[:2])
    intrinsics = marker_intrinsics(det, shapes)
    solution = solve_pair(corr, shapes, config, intrinsics, timer, intrinsics_source="marker squares")
    solution = replace(solution, views=tuple(replace(v, visibility=lit_off_the_model(v.visibility, lab, mine))
                                             for v, lab, mine in zip(solution.views, det.labels, det.modelled)))
    with timer.stage("composite"):
        shadowed = [composite(img, v.visibility, config.shadow.strength) for img, v in zip((orig_a, orig_b), solution.views)]
    warnings = (*det.warnings, *solution.warnings)
    solution = replace(solution, warnings=tuple(warnings))
    e_b = solution.geometry[0].frame.e_other
    e_a = solution.geometry[0].frame.e_own
    with staged_output(out_dir) as scratch, timer.stage("write"):
        write_shadow_outputs(scratch, solution, shadowed, config)
        _write_overlays(scratch, det, (det_a, det_b), (_to_detection(e_a, scale), _to_detection(e_b, scale)))
        (scratch / "points.json").write_text(json.dumps(points_document(solution.correspondences or corr), indent=1))
        report = report_dict(solution, solution.correspondences or corr, inputs, config, timer.seconds)
        report["status"] = "ok"
        report["detection"] = det.report()
        (scratch / "report.json").write_text(json.dumps(report, indent=2))
    return RunResult(out_dir, report, tuple(warnings))


# A view's focal length from its marker squares is used when it lies within these multiples
# of the image's longer side, and its squares agree to this relative spread (interquartile
# range over median; 0.11-0.22 on the bundled scenes, BENCHMARKS.md §7b).
FOCAL_RANGE = (0.2, 10.0)
MAX_FOCAL_SPREAD = 0.35


def marker_intrinsics(det: Detection, shapes: tuple) -> dict | None:
    """``{"a": K_a, "b": K_b}`` (original pixels) from each view's marker squares, or None.

    Each marker is a square, so each gives its camera's focal length
    (:func:`shadow.homography.focal_from_square`), with the principal point at the
    image centre and square pixels assumed. The height ratio of the cameras then
    follows from the base plane's homography (``solve_pair``); without it the run
    assumes equal heights, which on unequal_heights (ratio 0.6) costs MAE 0.08-0.11.
    A view with no marker, an implausible focal length or squares that disagree leaves
    the ratio to the default, with a warning when there were markers.
    """
    Ks = {}
    for view, squares, (h, w) in zip("ab", det.squares, shapes):
        if not len(squares):
            return None
        centre = np.array([(w - 1) / 2, (h - 1) / 2])
        f, spread = focal_from_squares(to_original(squares.reshape(-1, 2), det.scale).reshape(-1, 4, 2), centre)
        det.focal[view] = {"f_px": f, "spread": spread, "squares": len(squares)}
        if not (FOCAL_RANGE[0] * max(h, w) <= f <= FOCAL_RANGE[1] * max(h, w)) or not spread <= MAX_FOCAL_SPREAD:
            det.warnings.append(f"height ratio: the {len(squares)} marker square(s) in {view.upper()} give a focal "
                                f"length of {f:.0f} px (spread {spread:.0%}), not usable; assuming equal camera "
                                "heights (set shadow.height_ratio if they differ)")
            return None
        Ks[view] = np.array([[f, 0.0, centre[0]], [0.0, f, centre[1]], [0.0, 0.0, 1.0]])
    return Ks


def lit_off_the_model(visibility: np.ndarray, labels: np.ndarray, modelled: tuple[int, ...]) -> np.ndarray:
    """``visibility`` with 1 on every object detection found that the shadow core does not model.

    The core shades every pixel outside its modelled objects as the plane's. Detection
    knows better: what it found off the planes and could not model (clutter behind a
    motorcycle, an object left out for too few corners) does not receive the shadow.
    ``labels``: detection-pixel object labels; ``modelled``: the labels of modelled objects.
    """
    mask = (labels > 0) & ~np.isin(labels, modelled)
    h, w = visibility.shape
    if mask.shape != (h, w):
        mask = cv2.resize(mask.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
    out = visibility.copy()
    out[mask] = 1.0
    return out


def _to_detection(e: np.ndarray, scale: float) -> np.ndarray:
    """A homogeneous point from original to detection pixels."""
    S = np.array([[scale, 0, 0.5 * scale - 0.5], [0, scale, 0.5 * scale - 0.5], [0, 0, 1.0]])
    return S @ e


def _write_overlays(folder: Path, det: Detection, images, epipoles) -> None:
    # cv2.imwrite, not write_image: an overlay that cannot be written must not hide the run's own failure
    per_view(lambda view: cv2.imwrite(str(folder / f"overlay_{'ab'[view]}.png"),
                                      draw_overlay(images[view], det, view, epipoles[view])), (0,), (1,))


def _write_failure(out_dir: Path, reason: str, det: Detection, images, inputs, config: Config, timer: Timer) -> None:
    report = {"shadowpair": "report/1", "status": "failed", "error": reason, "inputs": inputs,
              "detection": det.report(), "warnings": det.warnings,
              "timings_s": {k: round(v, 6) for k, v in timer.seconds.items()}}
    report["config"] = to_dict(config)
    with staged_output(out_dir) as scratch:
        (scratch / "report.json").write_text(json.dumps(report, indent=2))
        (scratch / "config.toml").write_text(to_toml(config))
        _write_overlays(scratch, det, images, (None, None))
