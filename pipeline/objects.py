"""The object steps of the automatic run: silhouettes, faces, the epipole and the vertices.

    plane regions and object silhouettes (photometric consistency, graph cut)
      -> faces of each object, their corners matched across views (detectors.faces)
      -> epipole (a second plane's homology, else face corners, else off-plane matches)
      -> object vertices (face corners that agree with the epipole, silhouette base
         points), or a sheet for an object layer
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from detectors.corners import fit_polygon, outline_distance
from detectors.epipole import (
    ParallaxEpipole,
    ParallaxOptions,
    direction_angle_deg,
    epipolar_distance_px,
    epipole_from_parallax,
    epipole_from_plane_pose,
    ghost_matches,
    normal_from_square_homography,
    region_matches,
    square_homography,
)
from detectors.faces import (
    FaceOptions,
    Pairing,
    epipole_from_faces,
    face_pairings,
    face_polygons,
    merge_corners,
    pairings_for_epipole,
)
from detectors.parallax import FACE_MIN_SAMPLES, GammaMap, gamma_at_points, gamma_faces, inner_samples
from detectors.parallel import per_view
from detectors.regions import PlaneEvidence, object_masks, plane_around, plane_likeness, recut_outline, warp_into
from detectors.registry import detect_and_match
from detectors.robust import fit_epipole_robust, homology_invariant, is_second_plane
from detectors.silhouettes import fill_convex, mask_hull, outline_on_lines, outline_polygons, transfer, values_at
from detectors.types import Polygon
from shadow.epipolar import parallax_px, relative_affine_structure
from shadow.failure import Failed
from shadow.projective import apply_homography, triangulate_polygon
from shadow.scene import SceneObject

from .config import Config
from .detection import AutoFailure, Detection, square_focal
from .planes import FoundPlane

__all__ = ["find_objects", "base_plane", "object_regions", "is_solid_silhouette", "face_pairs", "find_epipole",
           "parallax_epipole", "marker_pose_epipole",
           "silhouette_base_points", "object_from_corners", "object_from_layer", "model_object", "recut_regions",
           "recut_and_fit", "silhouette_polygon", "object_from_gamma", "vertices_from_gamma", "model_outline_check",
           "on_the_plane", "on_other_planes", "completed_silhouette", "parallax_components", "gamma_above_model",
           "with_overlapping_regions"]


def find_objects(img_a, img_b, planes: list[FoundPlane], config: Config, det: Detection,
                 layers: list[FoundPlane] = ()) -> tuple[np.ndarray, np.ndarray, PlaneEvidence]:
    """Object silhouettes of both views (what the planes do not explain, and the object layers).

    Raises:
        AutoFailure: no object is found, or none is seen in both views.
    """
    Hs = [p.H_ab for p in planes]
    la, lb, ev_a, ev_b = object_masks(img_a, img_b, Hs, config.detect.regions, [p.H_ab for p in layers])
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

    The shadow core models an object by the convex hull of its vertices (docs/geometry.md §6),
    and a silhouette's concave notches are segmentation errors far more often than shape.
    """
    return [(fill_convex(labels_a == ia), fill_convex(labels_b == ib)) for ia, ib in pairs]


# A solid's silhouette fills most of its convex hull: 0.84-0.98 on the bundled scenes.
# A mask that fills less took floor with it: 0.39-0.41 at 3 px of blur (BENCHMARKS.md §7c).
MIN_HULL_FILL = 0.67


def is_solid_silhouette(masks: tuple, hulls: tuple, det: Detection, k: int) -> bool:
    """Do an object's silhouettes (``masks``, A and B) fill at least :data:`MIN_HULL_FILL` of
    their convex hulls (``hulls``)? If not, a warning says that it is not modelled from its
    corners (its dense gamma may still model it: :func:`object_from_gamma`).

    A region that fills less is floor taken with an object, or objects merged into one;
    the photos cannot say which. Its hull would make floor an object, so it is not
    modelled. Its faces still vote on the epipole, so that merged objects still stop
    the run there (BENCHMARKS.md §7c measures both cases).
    """
    fill = [m.sum() / max(h.sum(), 1) for m, h in zip(masks, hulls)]
    if min(fill) >= MIN_HULL_FILL:
        return True
    det.warnings.append(f"object object{k}: its silhouette fills {fill[0]:.0%} / {fill[1]:.0%} of its convex hull "
                        f"in A / B, needs {MIN_HULL_FILL:.0%} to be one solid (floor taken with it, or objects "
                        "merged?); not modelled from its corners")
    return False


def face_pairs(img_a, img_b, regions: list[tuple], H_ab: np.ndarray, det: Detection,
               skip: tuple[bool, ...] = (), options: FaceOptions = FaceOptions()) -> list[Pairing]:
    """The flat faces of every object in both views, and their corner matchings (``detectors.faces``
    with ``options``, the run's ``detect.faces``); each matching's ``group`` is its object's index.
    Objects flagged in ``skip`` (layer objects, modelled by :func:`object_from_layer`) are not
    searched for faces."""
    pairings: list[Pairing] = []
    for k, (ma, mb) in enumerate(regions):
        if k < len(skip) and skip[k]:
            det.objects.append({"id": f"object{k}", "faces": [0, 0], "face_pairs": 0})
            continue
        fa, fb = per_view(face_polygons, (img_a, ma, options), (img_b, mb, options))
        found = face_pairings(fa, fb, H_ab, face_offset=pairings[-1].face + 1 if pairings else 0, group=k,
                              options=options)
        det.objects.append({"id": f"object{k}", "faces": [len(fa), len(fb)], "face_pairs": len({p.face for p in found}),
                            "_faces_a": [f.polygon for f in fa], "_faces_b": [f.polygon for f in fb]})
        pairings += found
    det.counts["face_matchings"] = len(pairings)
    return pairings


def find_epipole(img_a, img_b, planes: list[FoundPlane], base: int, labels: tuple, regions: list[tuple],
                 pairings: list[Pairing], config: Config, det: Detection) -> np.ndarray:
    """The epipole ``e_b``: a second plane's homology with the base plane, else the objects' face
    corners, else off-plane descriptor matches on the objects, else the plane parallax of all
    the planes' matches (:func:`parallax_epipole`, options ``detect.parallax``).

    The parallax fit, whose uncertainty is measured, also checks the epipole of the
    objects: where they disagree by more than ``check_sigmas`` of its uncertainties (and
    ``check_floor_deg``), the parallax fit's is used (``prefer_when_disagreeing``), with a
    warning. The plane's pose from the marker squares (:func:`marker_pose_epipole`) is a
    check only. The report's ``detection.epipole`` has both checks (``parallax``,
    ``plane_pose``): their fits, uncertainties and angles to the epipole used at the image
    centre, or why they failed.

    Raises:
        AutoFailure: none gives a reliable epipole.
    """
    options = config.detect.parallax
    plane = planes[base]
    h, w = img_b.shape[:2]
    centre = np.array([(w - 1) / 2, (h - 1) / 2])
    if not options.enabled:
        return _epipole_of_the_objects(img_a, img_b, planes, base, labels, regions, pairings, config, det)
    par = parallax_epipole(img_a, img_b, plane, det, options, with_regions=False)  # a check: no harvest
    pose = marker_pose_epipole(img_a.shape, img_b.shape, plane, det)
    try:
        e_b = _epipole_of_the_objects(img_a, img_b, planes, base, labels, regions, pairings, config, det)
    except AutoFailure as exc:
        if isinstance(par, Failed):  # the source of last resort: with the objects' regions matched
            par = parallax_epipole(img_a, img_b, plane, det, options)
        if isinstance(par, Failed):
            raise AutoFailure(f"{exc}; plane parallax of all matches: {par.reason}") from None
        e_b = par.e_b
        det.epipole = {"source": par.source}
        det.warnings.append(f"epipole: {str(exc).removeprefix('unreliable epipole: ')}; the {par.source} used")
    if not isinstance(par, Failed) and det.epipole["source"] != par.source:
        angle = direction_angle_deg(par.e_b, e_b, centre)
        if angle > max(options.check_sigmas * par.uncertainty_deg, options.check_floor_deg):
            used = options.prefer_when_disagreeing
            det.warnings.append(f"epipole: the one from the {det.epipole['source']} is {angle:.1f} degrees away from "
                                f"the one from the {par.source} (uncertainty {par.uncertainty_deg:.1f} degrees); the "
                                f"{'latter' if used else 'former'} used")
            if used:
                det.epipole = {"source": par.source, "overruled": det.epipole}
                e_b = par.e_b
    det.epipole["parallax"] = _parallax_report(par, e_b, centre)
    det.epipole["plane_pose"] = {"failed": pose.reason} if isinstance(pose, Failed) else pose[1]
    if not isinstance(pose, Failed):
        det.epipole["plane_pose"]["angle_deg"] = round(direction_angle_deg(pose[0], e_b, centre), 3)
        if not isinstance(par, Failed):
            det.epipole["plane_pose"]["parallax_angle_deg"] = round(direction_angle_deg(pose[0], par.e_b, centre), 3)
        angle, unc = det.epipole["plane_pose"]["angle_deg"], det.epipole["plane_pose"]["uncertainty_deg"]
        if angle > max(options.check_sigmas * unc, options.check_floor_deg):
            det.warnings.append(f"epipole: the one from the marker squares' plane pose is {angle:.1f} degrees away "
                                f"from the one used (uncertainty {unc:.1f} degrees); one of them is wrong")
    return e_b


def _parallax_report(par, e_b: np.ndarray, centre: np.ndarray) -> dict:
    if isinstance(par, Failed):
        return {"failed": par.reason}
    return {"inliers": int(par.inliers.sum()), "used": par.used, "residual_px": round(par.residual_px, 3),
            "uncertainty_deg": round(par.uncertainty_deg, 3), "log10_nfa": round(par.log_nfa, 1),
            "angle_deg": round(direction_angle_deg(par.e_b, e_b, centre), 3)}


def parallax_epipole(img_a, img_b, plane: FoundPlane, det: Detection, options: ParallaxOptions = ParallaxOptions(),
                     with_regions: bool = True) -> ParallaxEpipole | Failed:
    """The epipole from the plane parallax of all the planes' putative matches (``det.matches``):
    those the plane explains (on it, or ghosts of repeated texture) left out
    (:func:`detectors.epipole.ghost_matches`), the rest fitted robustly
    (:func:`detectors.epipole.epipole_from_parallax`), its uncertainty with the plane's points'.
    When they are too few and ``with_regions`` (or the regions were matched already, to
    pair them), the objects' regions are matched to each other
    (:func:`detectors.epipole.region_matches`) and the fit is made again with them."""
    m = det.matches
    if m is None or not len(m):
        return Failed("no putative matches")
    h, w = img_b.shape[:2]
    centre = np.array([(w - 1) / 2, (h - 1) / 2])

    def fit(xy_a: np.ndarray, xy_b: np.ndarray, ghosts: np.ndarray) -> ParallaxEpipole | Failed:
        det.counts["parallax_candidates"] = int((~ghosts).sum())
        return epipole_from_parallax(xy_a[~ghosts], xy_b[~ghosts], plane.H_ab, options, centre=centre,
                                     plane_points=(plane.x_a, plane.x_b))

    xy_a, xy_b = m.xy_a, m.xy_b
    ghosts = ghost_matches(img_a, img_b, plane.H_ab, xy_a, xy_b, options)
    found = fit(xy_a, xy_b, ghosts)
    if isinstance(found, Failed) and det.labels is not None and (with_regions or det.region_matches is not None):
        # the objects' own descriptors, matched region to region: more off-plane matches
        # (each match's ghost test is its own, so only the new ones are tested)
        if det.region_matches is None:  # not matched already for the pairing
            det.region_matches = region_matches(img_a, img_b, det.labels[0] > 0, det.labels[1] > 0)
            det.counts["region_matches"] = len(det.region_matches[0])
        ta, tb = det.region_matches
        ghosts = np.concatenate([ghosts, ghost_matches(img_a, img_b, plane.H_ab, ta, tb, options)])
        xy_a, xy_b = np.concatenate([xy_a, ta]), np.concatenate([xy_b, tb])
        found = fit(xy_a, xy_b, ghosts)
    if isinstance(found, Failed):
        return Failed(f"{int(ghosts.sum())} of {len(xy_a)} matches are on the plane or ghosts of its texture, "
                      f"{int((~ghosts).sum())} left: {found.reason}")
    return found


# a marker square is on the base plane when the plane maps its corners in A to within this of
# a square's corners in B (detection px)
_SQUARE_ON_PLANE_PX = 3.0


def marker_pose_epipole(shape_a: tuple, shape_b: tuple, plane: FoundPlane,
                        det: Detection) -> tuple[np.ndarray, dict] | Failed:
    """``(e_b, report)``: the epipole from the base plane's pose, when both views' marker squares
    give their focal lengths (principal point at the image centre, square pixels): the
    calibrated homography decomposed (:func:`detectors.epipole.epipole_from_plane_pose`), its
    twofold ambiguity resolved by the plane's normal from the squares on the base plane in A.
    The uncertainty is the largest change of direction at the image centre when each focal
    length moves by half its squares' spread."""
    sq_a, sq_b = det.squares
    if not len(sq_a) or not len(sq_b):
        return Failed(f"{len(sq_a)} marker squares in A, {len(sq_b)} in B; needs both")
    fs = []
    for view, sq, shape in (("A", sq_a, shape_a), ("B", sq_b, shape_b)):
        h, w = shape[:2]
        f, spread, usable = square_focal(sq, shape)
        if not usable:
            return Failed(f"the squares in {view} give a focal length of {f:.0f} px (spread {spread:.0%}), not usable")
        fs.append((f, spread, np.array([(w - 1) / 2, (h - 1) / 2])))
    on = [q for q in sq_a
          if np.min(np.linalg.norm(apply_homography(plane.H_ab, q)[None] - sq_b, axis=2).max(axis=1)) < _SQUARE_ON_PLANE_PX]

    squares = [G for G in (square_homography(q) for q in on) if G is not None]  # the same for every focal length

    def estimate(fa: float, fb: float) -> np.ndarray | None:
        Ka, Kb = (np.array([[f, 0.0, c[0]], [0.0, f, c[1]], [0.0, 0.0, 1.0]]) for f, c in ((fa, fs[0][2]), (fb, fs[1][2])))
        normals = [n for n in (normal_from_square_homography(G, Ka) for G in squares) if n is not None]
        normal = np.mean([n * np.sign(n @ normals[0]) for n in normals], axis=0) if normals else None
        sols = epipole_from_plane_pose(plane.H_ab, Ka, Kb, plane.x_a, plane.x_b, normal)
        if isinstance(sols, Failed) or (normal is None and len(sols) > 1):
            return None
        return sols[0].e_b

    e_b = estimate(fs[0][0], fs[1][0])
    if e_b is None:
        return Failed("the calibrated homography has no single decomposition with the plane in front of both "
                      f"cameras ({len(on)} squares on the base plane to tell)")
    h, w = shape_b[:2]
    centre = np.array([(w - 1) / 2, (h - 1) / 2])
    moved = [direction_angle_deg(e, e_b, centre)
             for ka in (-0.5, 0.5) for kb in (-0.5, 0.5)
             if (e := estimate(fs[0][0] * (1 + ka * fs[0][1]), fs[1][0] * (1 + kb * fs[1][1]))) is not None]
    unc = max(moved, default=float("nan"))
    return e_b, {"f_px": [round(fs[0][0], 1), round(fs[1][0], 1)], "squares_on_plane": len(on),
                 "uncertainty_deg": round(unc, 3)}


def _epipole_of_the_objects(img_a, img_b, planes: list[FoundPlane], base: int, labels: tuple, regions: list[tuple],
                            pairings: list[Pairing], config: Config, det: Detection) -> np.ndarray:
    """The epipole ``e_b`` from the objects: a second plane's homology with the base plane, else
    the objects' face corners, else off-plane descriptor matches on the objects.

    Raises:
        AutoFailure: none gives a reliable epipole.
    """
    H0 = planes[base].H_ab
    for k, p in enumerate(planes):
        if k == base:
            continue
        if is_second_plane(H0, p.H_ab, config.detect.planes):
            mu, vertex, split = homology_invariant(H0, p.H_ab)
            e_b = H0 @ vertex
            det.epipole = {"source": f"homology of planes {planes[base].id} and {p.id}", "mu": mu, "split": split}
            return e_b / np.linalg.norm(e_b)
    la, lb = labels
    ys, xs = np.nonzero(lb > 0)
    hulls = [tuple(mask_hull(m) for m in r) for r in regions]
    faces = epipole_from_faces(H0, pairings, np.array([xs.mean(), ys.mean()]), config.detect.faces, hulls=hulls)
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
    _, _, m = detect_and_match(img_a, img_b, config.detect.feature_backend, config.detect.features,
                               mask_a=near_a, mask_b=near_b)
    fit = fit_epipole_robust(H0, m.xy_a, m.xy_b, config.detect.epipole) if len(m) else Failed("no matches")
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
                f"by {per_tangent:.1f} px on average (allows {MAX_TANGENCY_PX}): the corners or the silhouettes are "
                "wrong (an outline that took in some floor does this); see overlay_a.png and overlay_b.png")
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
        x0, x1 = max(int(x) - radius, 0), min(int(x) + radius + 1, w)
        y0, y1 = max(int(y) - radius, 0), min(int(y) + radius + 1, h)
        if x0 >= x1 or y0 >= y1:
            continue
        outside = ~mask[y0:y1, x0:x1]
        if outside.any():
            out[i] = (labels[y0:y1, x0:x1][outside] == plane).mean() >= TOUCH_FRACTION
    return out


def silhouette_polygon(mask: np.ndarray, config: Config) -> Polygon | Failed:
    """The fewest-vertex polygon of one view's silhouette (``detect.polygon_tol_px``, at most 24 vertices)."""
    return fit_polygon(mask, config.detect.polygon_tol_px, max_vertices=24)


def silhouette_base_points(mask_a: np.ndarray, mask_b: np.ndarray, H_ab: np.ndarray, config: Config,
                           labels: tuple | None = None, plane: int = 0, polys: tuple | None = None) -> tuple:
    """Silhouette polygon vertices on the plane: a vertex of A whose transfer lies on B's outline, and
    the other way round, where the plane is seen beside them in both views (:func:`touches_plane`,
    with ``labels`` the views' plane labels). Returns matching (N, 2) points in A and B, and the
    two polygon fits (``polys``, the masks' :func:`silhouette_polygon` when given)."""
    if polys is None:
        polys = per_view(silhouette_polygon, (mask_a, config), (mask_b, config))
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
    outside that silhouette (BENCHMARKS.md §7b, "The foot").
    """
    if labels is None or not len(poly):
        return np.zeros(len(poly), bool)
    inside = values_at(np.asarray(other_mask, bool), transferred)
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
    (:func:`shadow.projective.triangulate_polygon`); vertices with less parallax than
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


# A solid modelled from its face corners must cover this part of its silhouette in each view
# with the hull of its vertices; corners found on a print (a panel, a label) leave most of it
# out. Measured: 0.95-1.0 on the bundled plain scenes' objects; a label low on a ray-cast box's
# side 0.69 / 0.76 (tests/pipeline/test_corner_cover.py), and 0.31 / 0.38 on textured_objects'
# printed box when its photo panel's corners paired.
MIN_CORNER_COVER = 0.75


def object_from_corners(k: int, regions: tuple, pairings: list[Pairing], H_ab: np.ndarray,
                        e_b: np.ndarray, config: Config, det: Detection, base: int = 0,
                        polys: tuple | None = None) -> SceneObject | None:
    """One object: its face corners that agree with the epipole, and its silhouette's base points.

    ``regions`` are the object's silhouettes with their outlines recut by colour
    (:func:`recut_regions`), ``polys`` their polygon fits when made already
    (:func:`recut_and_fit`). The base points are the silhouette polygon's vertices on
    the plane; a face corner within ``detect.corner_snap_px`` of a silhouette vertex
    takes the vertex's place (:func:`onto_silhouette_corners`). A hidden base corner
    is not modelled; BENCHMARKS.md §7b measures what that costs.
    """
    name = f"object{k}"
    record = det.objects[k]
    # The epipole is fixed by now (by every object, or by a homology), so each object's
    # faces may miss it by more than the voting tolerance; the B corners then move onto
    # their epipolar lines, so that every vertex pair is consistent with e_b.
    chosen = pairings_for_epipole(H_ab, [p for p in pairings if p.group == k], e_b,
                                  replace(config.detect.faces, tol_px=CORNER_TOL_PX))
    ca, cb = merge_corners(chosen)
    ba, bb, polys = silhouette_base_points(*regions, H_ab, config, det.confirmed_labels, base, polys)
    if not any(isinstance(p, Failed) for p in polys):
        ca = onto_silhouette_corners(ca, polys[0].vertices, config.detect.corner_snap_px)
        cb = onto_silhouette_corners(cb, polys[1].vertices, config.detect.corner_snap_px)
    cb = onto_epipolar_lines(H_ab, e_b, ca, cb)
    off = parallax_px(H_ab, ca, cb) >= config.detect.base_px if len(ca) else np.zeros(0, bool)
    record["_poly_a"], record["_poly_b"] = vertices_of(polys)
    xa, xb = np.vstack([ca[off], ba]), np.vstack([cb[off], bb])
    is_base = np.r_[np.zeros(int(off.sum()), bool), np.ones(len(ba), bool)]
    record.update(vertices=len(xa), base=int(is_base.sum()), off_plane=int(off.sum()), _x_a=xa, _x_b=xb, _base=is_base)
    if off.sum() < 1 or len(xa) < 4:
        det.warnings.append(f"object {name}: {int(off.sum())} corners off the plane and {len(ba)} base points matched; "
                            "a solid needs 4 vertices with at least one off the plane; not modelled from its corners")
        return None
    cover = [model_outline_check(x[np.isfinite(x).all(axis=1)], r, np.zeros(r.shape, bool))[0]
             for x, r in ((xa, regions[0]), (xb, regions[1]))]
    record["corner_cover"] = [round(c, 3) for c in cover]
    if min(cover) < MIN_CORNER_COVER:
        det.warnings.append(f"object {name}: the hull of its {len(xa)} vertices from the face corners covers "
                            f"{cover[0]:.0%} / {cover[1]:.0%} of its silhouette in A / B, needs {MIN_CORNER_COVER:.0%} "
                            "(corners of a print or of a face inside it?); not modelled from its corners")
        return None
    ids = tuple(f"v{i}" for i in range(len(xa)))
    return SceneObject(name, 0, ids, xa, xb, is_base)


def vertices_of(polys) -> list:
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
    return per_view(_recut_view, (img_a, region[0], band_px), (img_b, region[1], band_px))


def _recut_view(image: np.ndarray, mask: np.ndarray, band_px: int) -> np.ndarray:
    """One view of :func:`recut_regions`."""
    cut = recut_outline(image, mask, band_px)
    return fill_convex(cut) if cut.any() else mask


def recut_and_fit(img_a: np.ndarray, img_b: np.ndarray, region: tuple, config: Config) -> tuple[tuple, tuple]:
    """``(feet, polys)``: :func:`recut_regions` with ``detect.foot_band_px``, and the recut
    silhouettes' :func:`silhouette_polygon`, each view's recut and fit in its own thread."""
    band = config.detect.foot_band_px

    def view(image: np.ndarray, mask: np.ndarray) -> tuple:
        foot = _recut_view(image, mask, band) if band else mask
        return foot, silhouette_polygon(foot, config)

    (foot_a, poly_a), (foot_b, poly_b) = per_view(view, (img_a, region[0]), (img_b, region[1]))
    return ((foot_a, foot_b) if band else region), (poly_a, poly_b)


def model_object(k: int, regions: tuple, labels: tuple, pair: tuple[int, int], pairings: list[Pairing],
                 H_ab: np.ndarray, e_b: np.ndarray, config: Config, det: Detection, base: int,
                 layer: FoundPlane | None, polys: tuple | None = None) -> SceneObject | None:
    """Object ``k`` (labels ``pair`` of the views' ``labels``) from its layer if one relates its
    silhouettes (:func:`object_layer`; :func:`object_from_layer`, on the unfilled silhouettes),
    else from its face corners (:func:`object_from_corners`, with the ``polys`` of ``regions``
    when fitted already)."""
    if layer is not None:
        silhouettes = (labels[0] == pair[0], labels[1] == pair[1])
        return object_from_layer(k, silhouettes, layer, H_ab, e_b, config, det)
    return object_from_corners(k, regions, pairings, H_ab, e_b, config, det, base, polys)


# A silhouette vertex's gamma comes from the face whose samples come nearest it, among
# those with samples within this part of its silhouette's extent (at least
# GAMMA_RADIUS_MIN_PX).
GAMMA_RADIUS_FRACTION = 0.25
GAMMA_RADIUS_MIN_PX = 10.0
# A vertex's position predicted from its gamma agrees with a point of the other view
# when within this many pixels, or this part of its parallax if more: gamma is
# measured to a few per cent (tests/detectors/test_parallax.py).
AGREE_PX = 4.0
AGREE_FRACTION = 0.08
# Two silhouette vertices are one corner only if they lie this close to each other's
# epipolar line (the polygon fits are good to about a pixel).
PAIR_LINE_PX = 3.0
# The modelled solid's outline (the hull of its vertices) must cover this part of its
# silhouette in each view ...
MIN_MODEL_COVER = 0.9
# ... and claim at most this part of pixels that the photos show to be the plane
# (confirmed by photometric consistency, or by the dense parallax), once its outline is eroded by MODEL_EDGE_PX.
MAX_MODEL_ON_PLANE = 0.05
MODEL_EDGE_PX = 4


def _predicted(H: np.ndarray, e_other: np.ndarray, x: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """(N, 2) the other view's pixels of ``x`` with ``gamma``: ``x_other ~ H x + gamma e_other``."""
    q = np.c_[x, np.ones(len(x))] @ np.asarray(H, float).T + np.asarray(gamma, float)[:, None] * e_other[None]
    with np.errstate(divide="ignore", invalid="ignore"):
        return q[:, :2] / q[:, 2:3]


def _tolerance(H: np.ndarray, x: np.ndarray, x_other: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return np.maximum(AGREE_PX, AGREE_FRACTION * np.nan_to_num(parallax_px(H, x, x_other), nan=0.0))


def vertices_from_gamma(polys: tuple, masks: tuple, gmaps: tuple, H_ab: np.ndarray, epipoles: tuple,
                        allowed: tuple | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An object's vertices seen by both views, from its silhouette polygons and the dense gamma.

    Each view's gamma map over the silhouette is split into its flat faces
    (:func:`detectors.parallax.gamma_faces`), and each silhouette vertex's gamma is that
    of its face (:func:`detectors.parallax.gamma_at_points`), which puts it in the other
    view (``x_other ~ H x + gamma e_other``). Two silhouette vertices, one per view, that
    lie on each other's epipolar line (:data:`PAIR_LINE_PX`) and each predict the other
    (:data:`AGREE_PX`, :data:`AGREE_FRACTION`) are one corner, kept at the polygon fits'
    positions (B's moved onto its line). A vertex on one outline only (a top corner the
    other view sees inside its silhouette) is kept at its predicted position if that lies
    where the other view may show the object (``allowed``, else its silhouette) and the
    other view's own faces predict it back: a vertex hidden from the other view has the
    nearer surface's gamma there, and fails.

    Args:
        polys: the silhouette polygons' vertices (A, B); ``masks``: the silhouettes.
        gmaps: the views' :class:`GammaMap` (A's in the frame of ``H_ab`` and e_b, B's of
            ``H_ab^-1`` and e_a); ``epipoles``: (e_a, e_b), oriented as the maps were made.
        allowed: (H, W) bool per view, where the object may be (its silhouette and what no
            plane confirms); the silhouettes when None.

    Returns:
        ``(x_a, x_b, how)``: (N, 2) each, and (N,) 0 for a corner on both outlines, 1 for
        one from A's outline, 2 from B's.
    """
    allowed = masks if allowed is None else allowed
    Hs = (np.asarray(H_ab, float), np.linalg.inv(H_ab))
    e_other = (epipoles[1], epipoles[0])
    faces = [gamma_faces(gmaps[v], masks[v]) for v in (0, 1)]
    radius = [max(GAMMA_RADIUS_MIN_PX, GAMMA_RADIUS_FRACTION * float(np.ptp(polys[v], axis=0).max()))
              if len(polys[v]) else GAMMA_RADIUS_MIN_PX for v in (0, 1)]
    pred = [_predicted(Hs[v], e_other[v], polys[v], gamma_at_points(faces[v], polys[v], radius[v])) for v in (0, 1)]
    pa, pb = polys
    used_a, used_b = np.zeros(len(pa), bool), np.zeros(len(pb), bool)
    xa, xb, how = [], [], []
    if len(pa) and len(pb):
        tol_a, tol_b = _tolerance(Hs[0], pa, pred[0]), _tolerance(Hs[1], pb, pred[1])
        with np.errstate(invalid="ignore"):
            d_ab = np.linalg.norm(pred[0][:, None, :] - pb[None], axis=2)  # A's predictions to B's vertices
            d_ba = np.linalg.norm(pred[1][:, None, :] - pa[None], axis=2).T  # B's predictions to A's vertices
            line = epipolar_distance_px(epipoles[1], Hs[0], np.repeat(pa, len(pb), 0),
                                        np.tile(pb, (len(pa), 1))).reshape(len(pa), len(pb))
            agree = (d_ab < tol_a[:, None]) & (d_ba < tol_b[None, :]) & (line < PAIR_LINE_PX)
        cost = np.where(agree, np.nan_to_num(d_ab + d_ba, nan=np.inf), np.inf)
        for flat in np.argsort(cost, axis=None):  # nearest pairs first, each vertex in one pair at most
            i, j = np.unravel_index(flat, cost.shape)
            if not np.isfinite(cost[i, j]):
                break
            if not used_a[i] and not used_b[j]:
                used_a[i] = used_b[j] = True
                xa.append(pa[i])
                xb.append(onto_epipolar_lines(Hs[0], epipoles[1], pa[i:i + 1], pb[j:j + 1])[0])
                how.append(0)
    for v, used in ((0, used_a), (1, used_b)):
        own, other = polys[v], pred[v]
        there = ~used & values_at(np.asarray(allowed[1 - v], bool), other)
        if not there.any():
            continue
        back = _predicted(Hs[1 - v], e_other[1 - v], other[there],
                          gamma_at_points(faces[1 - v], other[there], radius[1 - v]))
        tol = _tolerance(Hs[v], own[there], other[there])
        with np.errstate(invalid="ignore"):
            ok = np.linalg.norm(back - own[there], axis=1) < tol
        for x, y in zip(own[there][ok], other[there][ok]):
            xa.append(x if v == 0 else y)
            xb.append(y if v == 0 else x)
            how.append(1 + v)
    if not xa:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, int)
    return np.array(xa, float), np.array(xb, float), np.array(how, int)


# The off-plane pixels of the dense parallax complete a silhouette only where they touch it
# within this many pixels.
COMPLETION_TOUCH_PX = 3


def _off_plane_pixels(gmap: GammaMap, exclude: np.ndarray, min_parallax_px: float) -> np.ndarray:
    """(H, W) uint8: the pixels the dense parallax stands confidently off the plane
    (``GammaMap.off_plane``), less ``exclude``, opened by 3 x 3 (specks) and closed by 5 x 5
    (joined across the rows the matcher lost), never into ``exclude``."""
    off = (gmap.off_plane(min_parallax_px) & ~exclude).astype(np.uint8)
    off = cv2.morphologyEx(off, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    return cv2.morphologyEx(off, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8)) & (~exclude).astype(np.uint8)


def completed_silhouette(mask: np.ndarray, gmap: GammaMap, min_parallax_px: float, others: np.ndarray) -> np.ndarray:
    """``mask`` with the confidently off-plane pixels of ``gmap`` that touch it, filled to
    its convex hull.

    The photometric step cannot tell an object's face from the floor the other view
    does not see: both disagree with the plane. The dense parallax can: a face both views
    see is matched, and has parallax; floor one view does not see is not matched. So the
    off-plane components (``GammaMap.off_plane``, less specks, joined across the rows the
    matcher lost by a 5 x 5 closing) within
    :data:`COMPLETION_TOUCH_PX` of the mask are the object's too. ``others``: pixels
    that are not taken (other objects', and those a plane is confirmed on: a wall stands
    off the base plane as well).
    """
    n, labels = cv2.connectedComponents(_off_plane_pixels(gmap, others, min_parallax_px), connectivity=8)
    if n <= 1:
        return mask
    k = 2 * COMPLETION_TOUCH_PX + 1
    near = cv2.dilate(mask.astype(np.uint8), np.ones((k, k), np.uint8)) > 0
    touching = np.unique(labels[near & (labels > 0)])
    if not len(touching):
        return mask
    return fill_convex(mask | np.isin(labels, touching))


# A silhouette is completed by colour (:func:`completed_by_colour`) up to this part of its
# size beyond it, into pixels at least e^COLOUR_LIKENESS likelier under its colours than
# under the rest of the image's. Measured on the textured ray-cast kinds (BENCHMARKS.md
# §7b); filling the completed silhouette to its hull took the full-size Playtable from
# 0.553 to 0.456 (chairs modelled as solids).
COLOUR_REACH = 0.25
COLOUR_LIKENESS = 3.0


def completed_by_colour(mask: np.ndarray, image: np.ndarray, other_mask: np.ndarray, H: np.ndarray,
                        others: np.ndarray, on_plane: np.ndarray) -> np.ndarray:
    """``mask`` with the pixels beside it that show the object by colour where the other view
    cannot see the plane point (its silhouette ``other_mask`` covers ``H x``: this view ->
    the other's pixels), within :data:`COLOUR_REACH` of the mask's size and joined to it.

    A face the other view sees edge on has no parallax match, and the photometric check
    finds it consistent with the plane by accident: at its plane point the other view shows
    the same object. Its own view's colours tell it from the floor hidden there.
    ``others``: pixels not to take; ``on_plane``: pixels the parallax puts on the plane.
    """
    if not mask.any():
        return mask
    ys, xs = np.nonzero(mask)
    # within the reach: a distance transform, whose cost does not grow with it as a dilation's does
    reach = max(1.0, COLOUR_REACH * max(np.ptp(xs), np.ptp(ys)))
    near = cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE) <= reach
    allowed = hidden_from_other(other_mask, H, mask.shape) & ~others & ~on_plane
    return mask | grown_by_colour(mask, image, near, allowed, COLOUR_LIKENESS)


def hidden_from_other(other_mask: np.ndarray, H: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(``shape``) bool: the pixels whose plane point (``H x``, this view -> the other's
    pixels) the other view sees behind ``other_mask`` (what stands off the plane there)."""
    there, valid = warp_into(other_mask.astype(np.uint8), H, shape)
    return (there > 0) & valid


def grown_by_colour(mask: np.ndarray, image: np.ndarray, near: np.ndarray, allowed: np.ndarray,
                    likeness: float) -> np.ndarray:
    """(H, W) bool: the ``allowed`` pixels of ``near`` outside ``mask``, joined to it through
    such pixels, whose appearance is at least ``likeness`` (log) likelier under the mask's
    than under that of the image beyond ``near`` (:func:`detectors.regions.plane_likeness`)."""
    like = plane_likeness(image, ~near, mask)
    band = near & ~mask & allowed & (like < -likeness)
    _, labels = cv2.connectedComponents((band | mask).astype(np.uint8), connectivity=8)
    keep = np.unique(labels[mask])
    return np.isin(labels, keep[keep > 0]) & band


# A pixel whose measured parallax puts it within this of where another found plane's
# homography does lies on that plane: a wall stands off the base plane too.
ON_PLANE_PX = 1.5


def on_other_planes(gmap: GammaMap, H: np.ndarray, e_other: np.ndarray, others: list[np.ndarray],
                    min_confidence: float = 0.5) -> np.ndarray:
    """(H, W) bool: pixels the dense parallax confidently puts on one of the other planes.

    The dense analogue of a plane's photometric confirmation: ``gmap`` is measured against
    the base plane (``H``, ``e_other``: own view -> other), and each pixel's gamma predicts
    its position in the other view (``x_other ~ H x + gamma e_other``); where that lies
    within :data:`ON_PLANE_PX` of another plane's transfer (``others``: own -> other
    homographies), the pixel is that plane's. Patches of a wall that the photometric check
    leaves unconfirmed are so kept from the silhouette of an object in front of it.
    """
    out = np.zeros(gmap.gamma.shape, bool)
    if not len(others):
        return out
    with np.errstate(invalid="ignore"):
        ys, xs = np.nonzero(np.isfinite(gmap.gamma) & (gmap.confidence >= min_confidence))
    x = np.stack([xs, ys], axis=1).astype(np.float64)
    there = _predicted(H, e_other, x, gmap.gamma[ys, xs])
    for H_k in others:
        with np.errstate(invalid="ignore"):
            out[ys, xs] |= np.linalg.norm(there - apply_homography(H_k, x), axis=1) < ON_PLANE_PX
    return out


def parallax_components(gmap: GammaMap, exclude: np.ndarray, min_area: float, min_parallax_px: float) -> np.ndarray:
    """(H, W) int32 labels (0: none, 1..K) of the regions the dense parallax stands confidently
    off the plane (``GammaMap.off_plane``), less ``exclude``, opened by 3 x 3 and closed by
    5 x 5 (a row the matcher lost), of at least ``min_area`` pixels."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(_off_plane_pixels(gmap, exclude, min_parallax_px),
                                                           connectivity=8)
    keep = np.zeros(n, np.int32)
    big = [i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] >= min_area]
    keep[big] = np.arange(1, len(big) + 1)
    return keep[labels]


def with_overlapping_regions(mask: np.ndarray, labels: np.ndarray, exclude: np.ndarray,
                             min_inside: float = 0.5) -> np.ndarray:
    """``mask`` with the colour regions (``labels`` > 0, not in ``exclude``) that lie at least
    ``min_inside`` inside its convex hull, filled to the hull of both."""
    hull = fill_convex(mask)
    inside = labels[hull & ~exclude]
    ids, counts = np.unique(inside[inside > 0], return_counts=True)
    area = np.bincount(labels.ravel(), minlength=int(labels.max()) + 1)
    take = [int(i) for i, c in zip(ids, counts) if c >= min_inside * area[i]]
    return fill_convex(mask | np.isin(labels, take)) if take else mask


def on_the_plane(gmap: GammaMap, min_parallax_px: float, min_confidence: float = 0.5) -> np.ndarray:
    """(H, W) bool: pixels the dense parallax confidently puts on the plane (less than
    ``min_parallax_px`` of it)."""
    with np.errstate(invalid="ignore"):
        return (gmap.confidence >= min_confidence) & (np.abs(gmap.parallax_px) < min_parallax_px)


# The measured surface of a convex model stays below its highest vertex in gamma: this much
# above it (a robust top of the samples, GAMMA_TOP_PERCENTILE) says that the outline hides
# something higher inside it. Measured: 0-0.10 on boxes whose model lacks a top corner or
# has it a little low, 0.68-0.74 for a box on a slab (textured ray-cast scenes).
MAX_ABOVE_MODEL = 0.25
GAMMA_TOP_PERCENTILE = 98


def gamma_above_model(gmap: GammaMap, mask: np.ndarray, top: float, min_confidence: float = 0.5) -> float:
    """How far the measured surface inside ``mask`` rises above ``top`` (the model's highest
    vertex gamma, the map's frame), as a part of ``top``; 0 when it does not, or when
    nothing is measured.

    In the frame of a plane's parallax, a solid's points map to ``(x, y, gamma)`` by a
    projective map of space that keeps convex sets convex for points in front of the
    camera, and gamma along a segment is a weighted mean of its ends': no point of a
    convex model stands higher in gamma than its highest vertex. A box on a slab, whose
    outline is the slab's, does.
    """
    sure = inner_samples(gmap, mask, min_confidence)
    if sure.sum() < FACE_MIN_SAMPLES or not top > 0:
        return 0.0
    return max(0.0, float(np.percentile(gmap.gamma[sure], GAMMA_TOP_PERCENTILE)) / top - 1.0)


def model_outline_check(points: np.ndarray, mask: np.ndarray, plane: np.ndarray) -> tuple[float, float]:
    """``(cover, on_plane)``: the part of ``mask`` inside the convex hull of ``points``, and
    the part of the hull (eroded by :data:`MODEL_EDGE_PX`) that ``plane`` (the pixels
    confirmed as the plane) covers where it reaches in from outside the hull
    (:func:`plane_reaching_in`)."""
    if len(points) < 3:
        return 0.0, 1.0
    out = np.zeros(mask.shape, np.uint8)
    cv2.fillPoly(out, [np.rint(cv2.convexHull(points.astype(np.float32))).astype(np.int32)], 1)
    hull = out > 0
    k = 2 * MODEL_EDGE_PX + 1
    core = cv2.erode(out, np.ones((k, k), np.uint8)) > 0
    cover = float((hull & mask).sum() / max(mask.sum(), 1))
    return cover, float((core & plane_reaching_in(plane, hull)).sum() / max(core.sum(), 1))


def plane_reaching_in(plane: np.ndarray, hull: np.ndarray) -> np.ndarray:
    """(H, W) bool: the pixels of ``plane`` in components (8-connected) that also lie outside
    ``hull``.

    A hull that takes in floor (two objects merged, a silhouette grown onto the plane)
    takes floor that goes on outside it. Islands of plane evidence inside it are the dense
    matcher's and the photometric check's specks on the object's own faces (a dark or
    smooth print matched at zero parallax): on the textured ray-cast box of seed 2 they
    are 5-7 % of a hull that is all object."""
    ys, xs = np.nonzero(hull)
    if not len(ys):
        return np.zeros(plane.shape, bool)
    h, w = plane.shape
    y0, y1, x0, x1 = max(ys.min() - 1, 0), min(ys.max() + 2, h), max(xs.min() - 1, 0), min(xs.max() + 2, w)
    window = plane[y0:y1, x0:x1]
    _, labels = cv2.connectedComponents(window.astype(np.uint8), connectivity=8)
    outside = np.unique(labels[window & ~hull[y0:y1, x0:x1]])
    out = np.zeros(plane.shape, bool)
    out[y0:y1, x0:x1] = np.isin(labels, outside[outside > 0])
    return out


def object_from_gamma(k: int, regions: tuple, polys: tuple, gmaps: tuple, H_ab: np.ndarray, epipoles: tuple,
                      config: Config, det: Detection, base: int = 0, require_base: bool = False) -> SceneObject | Failed:
    """Object ``k`` as a polyhedron from its silhouettes' vertices and the dense gamma, when its
    face corners could not model it (a printed, textured or plain-faced solid whose faces do
    not pair by colour).

    Its vertices off the plane are :func:`vertices_from_gamma`'s (the object may be where
    its silhouette is or where the photos explain no plane and no object was found: a
    face one view sees almost edge on is not matched, and its photo cannot tell it from
    floor the other view does not see),
    its base points :func:`silhouette_base_points`' and those of the former with less
    parallax than ``detect.base_px`` (moved onto the plane, where the silhouettes' base
    points are not near them). The model is used only if, in both views, its hull covers
    :data:`MIN_MODEL_COVER` of the silhouette and lies on at most
    :data:`MAX_MODEL_ON_PLANE` confirmed plane (:func:`model_outline_check`); else the
    object is left to the dense sheet: the result is Failed, with the reason.
    ``require_base``: a model with no base point fails too (it does not reach the plane).
    """
    name = f"object{k}"
    record = det.objects[k]
    failed = [p for p in polys if isinstance(p, Failed)]
    if failed:
        return Failed(f"its silhouette polygon: {failed[0].reason}")
    confirmed = det.confirmed_labels or (np.full(regions[0].shape, -1), np.full(regions[1].shape, -1))
    undecided = det.undecided or tuple(np.zeros(r.shape, bool) for r in regions)
    labels = det.labels or tuple(np.zeros(r.shape, np.int32) for r in regions)
    # the photos say "not the plane" there, but the object step gave it to no object
    allowed = tuple(r | ((c < 0) & ~u & (lab == 0)) for r, c, u, lab in zip(regions, confirmed, undecided, labels))
    xa, xb, how = vertices_from_gamma((polys[0].vertices, polys[1].vertices), regions, gmaps, H_ab, epipoles, allowed)
    with np.errstate(invalid="ignore"):
        par = parallax_px(H_ab, xa, xb) if len(xa) else np.zeros(0)
        off = (par >= config.detect.base_px) & (relative_affine_structure(H_ab, epipoles[1], xa, xb) > 0)
        low = np.abs(par) < config.detect.base_px
    ba, bb, _ = silhouette_base_points(*regions, H_ab, config, det.confirmed_labels, base, polys)
    # a vertex on the plane by its gamma is a base point too, after the silhouettes' own
    ba, bb = np.vstack([ba, xa[low]]), np.vstack([bb, transfer(H_ab, xa[low])])
    xa, xb, how = xa[off], xb[off], how[off]
    keep = _distinct(np.vstack([xa, ba]), 3.0)
    x_a, x_b = np.vstack([xa, ba])[keep], np.vstack([xb, bb])[keep]
    is_base = np.r_[np.zeros(len(xa), bool), np.ones(len(ba), bool)][keep]
    checks = [model_outline_check(x, r, (c == base) | on_the_plane(g, config.detect.dense.min_parallax_px))
              for x, r, c, g in zip((x_a, x_b), regions, confirmed, gmaps)]
    record["gamma_model"] = {"on_both_outlines": int((how == 0).sum()), "from_a": int((how == 1).sum()),
                             "from_b": int((how == 2).sum()), "base": int(is_base.sum()),
                             "cover": [round(c, 3) for c, _ in checks], "on_plane": [round(p, 3) for _, p in checks]}
    n_off, n_base = int((~is_base).sum()), int(is_base.sum())
    if n_off < 1 or len(x_a) < 4:
        return Failed(f"{n_off} vertices off the plane and {n_base} base points; a solid needs 4 vertices with at "
                      "least one off the plane")
    if not all(c >= MIN_MODEL_COVER and p <= MAX_MODEL_ON_PLANE for c, p in checks):
        return Failed(f"{n_off} vertices off the plane and {n_base} base points, whose hull covers "
                      f"{checks[0][0]:.0%} / {checks[1][0]:.0%} of its silhouette and lies {checks[0][1]:.0%} / "
                      f"{checks[1][1]:.0%} on the plane in A / B (needs {MIN_MODEL_COVER:.0%} and at most "
                      f"{MAX_MODEL_ON_PLANE:.0%})")
    above = [gamma_above_model(g, r, top) for g, r, top in
             zip(gmaps, regions, (relative_affine_structure(H_ab, epipoles[1], x_a, x_b).max(),
                                  relative_affine_structure(np.linalg.inv(H_ab), epipoles[0], x_b, x_a).max()))]
    record["gamma_model"]["above_model"] = [round(float(a), 3) for a in above]
    if max(above) > MAX_ABOVE_MODEL:
        return Failed(f"its surface stands {above[0]:.0%} / {above[1]:.0%} above its highest vertex in A / B (at most "
                      f"{MAX_ABOVE_MODEL:.0%}): it is not one convex solid (an object on top of another?)")
    if require_base and not n_base:
        return Failed("no base point: it does not reach the plane")
    record.update(model="gamma", vertices=len(x_a), base=n_base, off_plane=n_off,
                  _x_a=x_a, _x_b=x_b, _base=is_base)
    return SceneObject(name, 0, tuple(f"v{i}" for i in range(len(x_a))), x_a, x_b, is_base)
