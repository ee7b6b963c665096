"""The fully automatic run: correspondences found in the photos, then the shadow.

    images -> detection images -> planes (markers seed, MAGSAC, model selection)
           -> plane regions and object silhouettes (photometric consistency)
           -> faces of each object, their corners matched across views (detectors.faces)
           -> epipole (a second plane's homology, else face corners, else off-plane matches)
           -> object vertices (face corners that agree with the epipole, silhouette base
              points) -> Correspondences -> the shadow core

The steps are plain functions in ``pipeline.planes``, ``pipeline.objects`` and
``pipeline.platforms``, each recording what it found in a ``pipeline.detection.Detection``.
A step that cannot succeed raises :class:`AutoFailure` with one line saying what was
found and what was needed; :func:`detect_pair` returns it with the diagnostics so far,
and the run (``pipeline.api``) raises it with them, for ``report.json`` and the overlays.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace

import cv2
import numpy as np

from detectors.epipole import region_matches
from detectors.parallel import beside, per_view
from detectors.silhouettes import fill_convex, pair_by_matches, pair_objects
from shadow.epipolar import parallax_px
from shadow.failure import Failed
from shadow.projective import resampling
from shadow.scene import Correspondences, Plane, SceneObject

from .config import Config
from .detection import AutoFailure, Detection, check_pair, detection_image, plane_order, square_focal, to_original
from .objects import (
    base_plane,
    completed_by_colour,
    completed_silhouette,
    face_pairs,
    find_epipole,
    find_objects,
    is_solid_silhouette,
    model_object,
    object_from_gamma,
    object_layer,
    object_regions,
    on_other_planes,
    on_the_plane,
    parallax_components,
    parallax_epipole,
    recut_and_fit,
    silhouette_polygon,
    with_overlapping_regions,
)
from .planes import bounded_regions, find_planes, matched_exposure
from .platforms import find_platforms, platform_object
from .run import Timer

__all__ = ["AutoFailure", "Detection", "DetectedPair", "detect_pair", "detect_correspondences", "draw_overlays",
           "marker_intrinsics", "lit_off_the_model"]


def detect_correspondences(img_a: np.ndarray, img_b: np.ndarray, config: Config, det: Detection,
                           timer: Timer) -> Correspondences:
    """All steps from the two detection images to :class:`Correspondences` (detection pixels)."""
    with timer.stage("planes"):
        planes, layers = find_planes(img_a, img_b, config, det)
        img_b = matched_exposure(img_a, img_b, planes, det)  # the steps below compare colours across the views
    with timer.stage("objects"):
        la, lb, ev_a = find_objects(img_a, img_b, planes, config, det, layers)
        base = base_plane(la, ev_a, len(planes))
        det.base_plane = base
        H0 = planes[base].H_ab
        pairs = _paired_by_matches(img_a, img_b, la, lb, H0, pair_objects(la, lb, H0), config, det)
        det.counts["objects_paired"] = len(pairs)
        if not pairs:
            unpaired = (f"no object seen in both views: {int(la.max())} in A, {int(lb.max())} in B, none overlap "
                        "under the plane homography")
            if not config.detect.dense.enabled:
                raise AutoFailure(unpaired)
        else:
            regions = object_regions(la, lb, pairs)
            layer_of = [object_layer(*r, layers) for r in regions]
            solid = [layer is not None or is_solid_silhouette((la == ia, lb == ib), r, det, k)
                     for k, ((ia, ib), r, layer) in enumerate(zip(pairs, regions, layer_of))]
    if not pairs:  # what stands off the plane may still be measured densely
        return _sheet_only(img_a, img_b, planes, base, config, det, timer, unpaired)
    # the feet and their polygons do not depend on the faces or the epipole: made beside them
    by_corners = [layer is None and ok for layer, ok in zip(layer_of, solid)]
    with beside(_feet_and_polygons, img_a, img_b, regions, by_corners, config, timer) as feet_job:
        with timer.stage("faces"):
            pairings = face_pairs(img_a, img_b, regions, H0, det, skip=tuple(layer is not None for layer in layer_of),
                                  options=config.detect.faces)
        with timer.stage("epipole"):
            e_b = find_epipole(img_a, img_b, planes, base, (la, lb), regions, pairings, config, det)
        with timer.stage("vertices"):  # from the wait for the feet on, so that the stages add up to the run
            feet = feet_job.result()
            modelled = [(k, o) for k in range(len(regions))
                        if solid[k] and (o := model_object(k, feet[k][0], (la, lb), pairs[k], pairings, H0, e_b, config,
                                                           det, base, layer_of[k], feet[k][1]))]
    from_gamma, maps = _objects_from_gamma(img_a, img_b, feet, layer_of, modelled, pairs, planes, base, e_b, config,
                                           det, timer)
    by_gamma = {k for k, _ in from_gamma}
    modelled = sorted([ko for ko in modelled if ko[0] not in by_gamma] + from_gamma, key=lambda ko: ko[0])
    det.modelled = tuple(tuple(pairs[k][v] for k, _ in modelled) for v in range(2))
    det.polyhedra = tuple(tuple(pairs[k][v] for k, _ in modelled if layer_of[k] is None or k in by_gamma)
                          for v in range(2))
    objects = [o for _, o in modelled]
    if maps is not None and len(modelled) < len(pairs):
        with timer.stage("gamma"):
            objects += _objects_from_parallax((img_a, img_b), maps, H0, base, config, det)
    _name_models(det, dict(modelled), layer_of, by_gamma, config.detect.dense.enabled)
    order = plane_order(base, len(planes))
    with timer.stage("platforms"):
        tops = find_platforms(img_a, img_b, planes, e_b, objects, base, det)
        platforms = [o for k, j in tops if (o := platform_object(k, j, tops[(k, j)], planes, order, config, det))]
    if not objects and not platforms:
        unmodelled = (f"{len(pairs)} seen in both views, none with 4 matched vertices and one off the plane, "
                      f"{sum(not ok for ok in solid)} too hollow to be a solid, and no platform")
        with timer.stage("sheet"):
            sheet = _sheet_or_fail(img_a, img_b, H0, e_b, config, det, unmodelled)
        objects = [sheet]
    objects += platforms
    regions = {k: bounded_regions((img_a, img_b), det.confirmed_labels, planes, base, k, e_b, objects)
               for k in order if k != base}
    regions.update({k: tops[(k, j)][0] for k, j in tops})
    for k, pair in regions.items():  # the report says which planes the run bounded (and so occlude)
        det.planes[k]["region"] = ["bounded" if r is not None else "whole image" for r in pair]
    plane_objs = tuple(Plane(planes[k].id, planes[k].ids, planes[k].x_a, planes[k].x_b,
                             *regions.get(k, (None, None))) for k in order)
    return Correspondences(plane_objs, tuple(objects))


# Two objects left unpaired by their silhouettes pair when at least this many of their
# regions' descriptor matches off the plane join them (and no other pair has more).
MIN_PAIR_MATCHES = 5


def _paired_by_matches(img_a: np.ndarray, img_b: np.ndarray, la: np.ndarray, lb: np.ndarray, H0: np.ndarray,
                       pairs: list[tuple[int, int]], config: Config, det: Detection) -> list[tuple[int, int]]:
    """``pairs`` (by the silhouettes' overlap under the plane, :func:`pair_objects`) and the
    objects left unpaired in both views that the regions' descriptor matches pair
    (:func:`detectors.silhouettes.pair_by_matches`, at least :data:`MIN_PAIR_MATCHES` off the
    plane by ``detect.base_px``). A tall object whose mask misses its foot in one view is
    carried by the plane beside the other's, by its parallax. The regions' matches
    (:func:`detectors.epipole.region_matches`) are kept in ``det`` for the epipole."""
    free_a = np.setdiff1d(np.arange(1, int(la.max()) + 1), [p[0] for p in pairs])
    free_b = np.setdiff1d(np.arange(1, int(lb.max()) + 1), [p[1] for p in pairs])
    if not len(free_a) or not len(free_b):
        return pairs
    x_a, x_b = region_matches(img_a, img_b, la > 0, lb > 0)
    det.region_matches = (x_a, x_b)
    det.counts["region_matches"] = len(x_a)
    with np.errstate(invalid="ignore"):
        off = parallax_px(H0, x_a, x_b) >= config.detect.base_px if len(x_a) else np.zeros(0, bool)
    more = pair_by_matches(np.where(np.isin(la, free_a), la, 0), np.where(np.isin(lb, free_b), lb, 0),
                           x_a[off], x_b[off], MIN_PAIR_MATCHES)
    if more:
        det.counts["objects_paired_by_matches"] = len(more)
    return sorted(pairs + more)


def _name_models(det: Detection, modelled: dict, layer_of: list, by_gamma: set, dense: bool) -> None:
    """Each colour object's record says which model it got (``model``): ``corners``, ``layer``
    or ``gamma`` (a polyhedron from its silhouettes and dense gamma), else ``sheet`` (the
    dense step shades it) or ``none``; the warnings say why the others failed."""
    for k, record in enumerate(det.objects[:len(layer_of)]):
        if k in by_gamma:
            record["model"] = "gamma"
        elif k in modelled:
            record["model"] = "layer" if layer_of[k] is not None else "corners"
        else:
            record["model"] = "sheet" if dense else "none"
    for record in det.objects[len(layer_of):]:
        record.setdefault("model", "sheet" if dense else "none")


def _all_matches(det: Detection) -> tuple[np.ndarray, np.ndarray]:
    """The planes' putative matches and the objects' region matches, (x_a, x_b)."""
    m = det.matches
    found = [(m.xy_a, m.xy_b)] if m is not None else []
    if det.region_matches is not None:
        found.append(det.region_matches)
    return tuple(np.concatenate([f[v] for f in found] or [np.empty((0, 2))]) for v in (0, 1))


def _objects_from_gamma(img_a: np.ndarray, img_b: np.ndarray, feet: list[tuple], layer_of: list, modelled: list,
                        pairs: list[tuple[int, int]], planes: list, base: int, e_b: np.ndarray, config: Config,
                        det: Detection, timer: Timer) -> tuple[list[tuple[int, SceneObject]], object]:
    """``(k, object)`` for each object that neither its layer nor its face corners modelled but
    its silhouettes' vertices and the dense gamma do (:func:`pipeline.objects.object_from_gamma`),
    and the views' :class:`pipeline.dense.ObjectGamma` (None when not measured).

    A silhouette too hollow for the corners (:func:`pipeline.objects.is_solid_silhouette`)
    is tried too, filled to its hull: the gamma model's own checks say whether its hull
    is the object or took floor with it. So is a layer object whose outline sheet touches
    the plane nowhere (no base point: it would float), which the gamma model replaces
    where it succeeds."""
    from .dense import object_gamma_maps

    done = dict(modelled)
    missing = [k for k in range(len(feet))
               if (k not in done and layer_of[k] is None)
               or (layer_of[k] is not None and (k not in done or not done[k].base.any()))]
    if not missing or not config.detect.dense.enabled:
        return [], None
    H0 = planes[base].H_ab
    with timer.stage("gamma"):
        maps = object_gamma_maps(img_a, img_b, H0, e_b, _all_matches(det), config.detect.dense)
        if isinstance(maps, Failed):
            det.warnings.append(f"objects from the dense gamma: {maps.reason}")
            return [], None
        others = [p.H_ab for j, p in enumerate(planes) if j != base]
        walls = (on_other_planes(maps.gmaps[0], H0, maps.epipoles[1], others),
                 on_other_planes(maps.gmaps[1], np.linalg.inv(H0), maps.epipoles[0], [np.linalg.inv(H) for H in others]))
        out = []
        paired = tuple(np.array(sorted({p[v] for p in pairs}), int) for v in (0, 1))
        for k in missing:
            o = _object_from_gamma(k, feet[k], maps, walls, pairs[k], paired, H0, base, config, det, (img_a, img_b))
            if not isinstance(o, Failed):
                out.append((k, o))
            else:
                det.warnings.append(f"object object{k}: from the dense gamma, {o.reason}; left to the dense sheet")
        return out, maps


# The largest off-plane regions of the parallax tried as objects (each costs a recut and
# a gamma model, about 0.2-0.4 s at 1024 px).
MAX_PARALLAX_OBJECTS = 6


def _objects_from_parallax(images: tuple, maps, H0: np.ndarray, base: int, config: Config,
                           det: Detection) -> list[SceneObject]:
    """Objects found by the dense parallax alone, where the colour step's could not be modelled.

    The off-plane regions of both views (:func:`pipeline.objects.parallax_components`, less
    the modelled objects and the confirmed planes) are paired under the plane's homography,
    and each pair (the :data:`MAX_PARALLAX_OBJECTS` largest) is modelled from its gamma
    (:func:`_parallax_object`), alone or with the colour regions inside its hull. An
    unmodelled colour object that such an object covers (half of the latter's pixels in
    it, or it half inside the former) is its colour region: it is counted as modelled, so
    that its floor receives the shadow. ``det.parallax_objects`` gets each object's
    silhouettes."""
    modelled_px = tuple(np.isin(det.labels[v], det.modelled[v]) & (det.labels[v] > 0) for v in (0, 1))
    min_area = config.detect.regions.min_object_fraction * det.labels[0].size
    comps = tuple(parallax_components(maps.gmaps[v], modelled_px[v] | (det.confirmed_labels[v] >= 0), min_area,
                                      config.detect.dense.min_parallax_px) for v in (0, 1))
    found, replaced = [], ([], [])
    comp_area = np.bincount(comps[0].ravel())
    label_area = tuple(np.bincount(det.labels[v].ravel()) for v in (0, 1))
    for ia, ib in sorted(pair_objects(*comps, H0), key=lambda p: -comp_area[p[0]])[:MAX_PARALLAX_OBJECTS]:
        k = len(det.objects)
        det.objects.append({"id": f"object{k}", "found_by": "parallax"})
        alone = (comps[0] == ia, comps[1] == ib)
        first, masks = _parallax_object(k, images, alone, maps, H0, base, config, det)
        o = first
        if isinstance(first, Failed):
            # a plain band of the object (its foot, a dark print) has no parallax: its colour regions fill it in
            joined = tuple(with_overlapping_regions(alone[v], det.labels[v], modelled_px[v]) for v in (0, 1))
            if any((j & ~a).any() for j, a in zip(joined, alone)):
                o, masks = _parallax_object(k, images, joined, maps, H0, base, config, det)
                if isinstance(o, Failed):
                    o = Failed(f"{first.reason}; with its colour regions, {o.reason}")
        if isinstance(o, Failed):
            det.warnings.append(f"object object{k} (found by the parallax): from the dense gamma, {o.reason}; left to "
                                "the dense sheet")
            continue
        found.append(o)
        det.parallax_objects = tuple(det.parallax_objects[v] + (masks[v],) for v in (0, 1))
        for v in (0, 1):
            lab = det.labels[v][masks[v]]
            ids, counts = np.unique(lab[lab > 0], return_counts=True)
            replaced[v].extend(int(i) for i, c in zip(ids, counts) if c >= 0.5 * min(masks[v].sum(), label_area[v][i]))
    det.modelled = tuple(tuple(sorted(set(det.modelled[v]) | set(replaced[v]))) for v in (0, 1))
    det.counts["parallax_objects"] = len(found)
    return found


def _parallax_object(k: int, images: tuple, regions: tuple, maps, H0: np.ndarray, base: int, config: Config,
                     det: Detection) -> tuple[SceneObject | Failed, tuple]:
    """A polyhedron from gamma for an object the parallax found (its regions per view), its
    outline recut at the feet by colour (they have too little parallax to be found by it).
    It must touch the plane: an object found standing off it with no base point is a
    part of one (its top, above a band the matcher could not see). Returns it (or why
    not) and the recut silhouettes."""
    masks, polys = recut_and_fit(*images, (fill_convex(regions[0]), fill_convex(regions[1])), config)
    return object_from_gamma(k, masks, polys, maps.gmaps, H0, maps.epipoles, config, det, base, require_base=True), masks


def _object_from_gamma(k: int, feet: tuple, maps, walls: tuple, labels: tuple, paired: tuple, H0: np.ndarray,
                       base: int, config: Config, det: Detection, images: tuple) -> SceneObject | Failed:
    """Object ``k`` (colour labels ``labels`` of A and B; ``images``: the detection images)
    from its gamma (:func:`_gamma_model_of`) on its silhouettes completed by colour where
    the other view hides the plane point (:func:`pipeline.objects.completed_by_colour`: a
    face one view sees edge on is neither matched nor told from the plane by the photos),
    else on its silhouettes as found. Neither may take the regions of the other views'
    pairs (``paired``: per view, the labels in some pair) nor the pixels that the dense
    parallax puts on another plane (``walls``, :func:`pipeline.objects.on_other_planes`)."""
    masks, polys = feet
    if polys is None:
        polys = per_view(silhouette_polygon, (masks[0], config), (masks[1], config))
    Hs = (H0, np.linalg.inv(H0))
    taken = tuple(np.isin(det.labels[v], paired[v][paired[v] != labels[v]]) | walls[v] for v in (0, 1))
    coloured = tuple(completed_by_colour(masks[v], images[v], masks[1 - v], Hs[v], taken[v],
                                         on_the_plane(maps.gmaps[v], config.detect.dense.min_parallax_px))
                     for v in (0, 1))
    tried: dict = {}  # the parallax completes both the same way more often than not
    if any((c != m).any() for c, m in zip(coloured, masks)):
        c_polys = _polygons_of(coloured, masks, polys, config)
        by_colour = _gamma_model_of(k, coloured, c_polys, maps, taken, H0, base, config, det, tried)
        if not isinstance(by_colour, Failed):
            model = det.objects[k]["gamma_model"]
            model["silhouettes"] = ("completed by colour, then by the parallax" if "silhouettes" in model
                                    else "completed by colour")
            return by_colour
    return _gamma_model_of(k, masks, polys, maps, taken, H0, base, config, det, tried)


def _polygons_of(masks: tuple, before: tuple, polys: tuple, config: Config) -> tuple:
    """Both views' :func:`pipeline.objects.silhouette_polygon` of ``masks``: ``polys`` (those of
    the silhouettes ``before``) where a view's silhouette is the same, fitted again where not."""
    same = tuple(bool(np.array_equal(m, b)) for m, b in zip(masks, before))
    fitted = per_view(lambda v: polys[v] if same[v] else silhouette_polygon(masks[v], config), (0,), (1,))
    return tuple(fitted)


def _gamma_model_of(k: int, masks: tuple, polys: tuple, maps, taken: tuple, H0: np.ndarray, base: int,
                    config: Config, det: Detection, tried: dict) -> SceneObject | Failed:
    """Object ``k`` from its gamma (:func:`pipeline.objects.object_from_gamma`) on the
    silhouettes ``masks``, else on them completed by the dense parallax
    (:func:`completed_silhouette`), which may take neither ``taken`` nor a plane's
    confirmed pixels. ``tried``: the completed silhouettes' outcomes (and their report)
    by the silhouettes' bytes, filled and read here: a completion met before is not
    modelled again."""
    first = object_from_gamma(k, masks, polys, maps.gmaps, H0, maps.epipoles, config, det, base)
    if not isinstance(first, Failed):
        return first
    # not another paired object's, nor a plane's the photos confirm (a wall stands off the base
    # plane too); a region of one view that pairs with nothing may be a piece of this object (its
    # top seen against a wall that the photometric step took for the wall's occlusion)
    others = tuple(t | (det.confirmed_labels[v] >= 0) for v, t in enumerate(taken))
    grown = tuple(completed_silhouette(masks[v], maps.gmaps[v], config.detect.dense.min_parallax_px, others[v])
                  for v in (0, 1))
    if all(g.sum() < 1.05 * m.sum() for g, m in zip(grown, masks)):
        return first
    key = b"".join(np.packbits(g).tobytes() for g in grown)
    if key in tried:
        second, report = tried[key]
        det.objects[k].pop("gamma_model", None)
        if report is not None:
            det.objects[k]["gamma_model"] = copy.deepcopy(report)
    else:
        polys = _polygons_of(grown, masks, polys, config)
        second = object_from_gamma(k, grown, polys, maps.gmaps, H0, maps.epipoles, config, det, base)
        tried[key] = second, copy.deepcopy(det.objects[k].get("gamma_model"))
    if isinstance(second, Failed):
        return Failed(f"{first.reason}; on its silhouettes completed by the parallax, {second.reason}")
    det.objects[k]["gamma_model"]["silhouettes"] = "completed by the parallax"
    return second


def _sheet_only(img_a: np.ndarray, img_b: np.ndarray, planes: list, base: int, config: Config, det: Detection,
                timer: Timer, unpaired: str) -> Correspondences:
    """The correspondences of a scene whose objects could not be paired across the views:
    the epipole from the plane parallax of all matches (the objects' regions matched to
    each other included) and the dense sheet of what stands off the plane."""
    with timer.stage("epipole"):
        par = parallax_epipole(img_a, img_b, planes[base], det, config.detect.parallax)
    if isinstance(par, Failed):
        raise AutoFailure(f"{unpaired}; plane parallax of all matches: {par.reason}")
    det.epipole = {"source": par.source, "parallax": {"inliers": int(par.inliers.sum()),
                                                      "uncertainty_deg": round(par.uncertainty_deg, 3)}}
    with timer.stage("sheet"):
        sheet = _sheet_or_fail(img_a, img_b, planes[base].H_ab, par.e_b, config, det, unpaired)
    p = planes[base]
    return Correspondences((Plane(p.id, p.ids, p.x_a, p.x_b),), (sheet,))


def _sheet_or_fail(img_a: np.ndarray, img_b: np.ndarray, H_ab: np.ndarray, e_b: np.ndarray, config: Config,
                   det: Detection, unmodelled: str) -> SceneObject:
    """The scene's dense sheet (:func:`pipeline.dense.sheet_object`) when no object could be
    modelled from its corners, with a warning; else :class:`AutoFailure` saying why neither."""
    from .dense import sheet_object

    matches = _all_matches(det)
    objects_a = det.labels[0] > 0 if det.labels is not None else np.zeros(img_a.shape[:2], bool)
    sheet = (sheet_object(img_a, img_b, H_ab, e_b, matches, objects_a, config.detect.dense)
             if config.detect.dense.enabled else Failed("detect.dense.enabled is off"))
    if isinstance(sheet, Failed):
        raise AutoFailure(f"no object could be modelled: {unmodelled}; dense parallax: {sheet.reason} (see the "
                          "report's detection.objects and warnings)")
    det.counts["sheet_points"] = len(sheet.vertex_ids)
    det.warnings.append(f"no object could be modelled from its corners ({unmodelled}); what stands off the plane is "
                        "shaded as a dense sheet (detection.dense)")
    return sheet


def _feet_and_polygons(img_a: np.ndarray, img_b: np.ndarray, regions: list[tuple], by_corners: list[bool],
                       config: Config, timer: Timer) -> list[tuple]:
    """Per object, ``(feet, polys)``: for those modelled by their corners, the silhouettes with
    the foot recut and their polygon fits (:func:`pipeline.objects.recut_and_fit`); for the
    others, their silhouettes and None."""
    with timer.stage("outlines"):
        return [recut_and_fit(img_a, img_b, r, config) if ok else (r, None) for r, ok in zip(regions, by_corners)]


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
        palette = np.array(colours, np.uint8)[np.maximum(lab, 0) % len(colours)]
        tint = np.where((lab >= 0)[..., None], palette, out)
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


@dataclass(frozen=True)
class DetectedPair:
    """What detection made of a pair: the correspondences in original pixels (None when a
    step failed, with ``failure`` saying why), what it found, and the detection images."""

    correspondences: Correspondences | None
    det: Detection
    images: tuple[np.ndarray, np.ndarray]
    failure: AutoFailure | None = None


def detect_pair(orig_a: np.ndarray, orig_b: np.ndarray, config: Config, timer: Timer) -> DetectedPair:
    """Detection images (one scale for both views), then :func:`detect_correspondences`.

    Raises:
        InputError: a pair no detection can use (blank, or the same image twice).
    """
    with timer.stage("load"):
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
    try:
        corr = detect_correspondences(det_a, det_b, config, det, timer)
    except AutoFailure as exc:
        return DetectedPair(None, det, (det_a, det_b), exc)
    return DetectedPair(_rescale(corr, scale), det, (det_a, det_b))


def draw_overlays(found: DetectedPair, epipoles: tuple[np.ndarray, np.ndarray] | None) -> tuple[np.ndarray, np.ndarray]:
    """Both views' :func:`draw_overlay` on the detection images; ``epipoles`` (original pixels,
    homogeneous: the epipole in A, in B) are drawn when given."""
    marks = (None, None) if epipoles is None else tuple(_to_detection(e, found.det.scale) for e in epipoles)
    return per_view(lambda view: draw_overlay(found.images[view], found.det, view, marks[view]), (0,), (1,))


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
        f, spread, usable = square_focal(to_original(squares.reshape(-1, 2), det.scale).reshape(-1, 4, 2), (h, w))
        det.focal[view] = {"f_px": f, "spread": spread, "squares": len(squares)}
        if not usable:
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
    return resampling(scale) @ e
