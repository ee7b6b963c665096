"""The dense step of the automatic run: plane parallax per pixel, and the shadow of what it finds.

After the geometry is solved, each view's plane parallax is measured densely
(:func:`detectors.parallax.gamma_map`, along the epipolar lines of the solved frame).
It serves the shadow twice (:func:`with_dense_sheet`):

* **what is not the plane does not receive the base plane's shadow.** A pixel that stands
  confidently off the base plane (a wall, a shelf, clutter the run did not model) is
  lit: the core would shade it as floor. Pixels another receiving plane explains, by
  the photometric check or by their parallax, are that plane's;
* **what stands off the plane and is not a polyhedron casts a shadow** on the base plane
  and on the other receiving planes: every such pixel with its gamma is an occluder
  point, and the sheet they form is shaded one epipolar line at a time
  (:func:`shadow.sheet.sheet_visibility`). Where the core's shadow and the sheet's
  overlap, the darker wins (a lower bound on the shadow; exact wherever one of them
  alone covers a pixel);
* **what neither view sees through is solid:** below each sheet cell, the part of its ray
  that the other view's sheet hides too casts a shadow (:func:`shadow.sheet.hidden_below`,
  the two views' visual hull). It fills the shadow where the matcher left holes in the
  sheet, and adds the sides only the other view sees;
* **the sheet's outline is grown by colour** over what the matcher cannot reach, a limb
  or a face the other view sees edge on (:func:`_grown_sheet`), where no plane point
  that both views see is confirmed (:func:`seen_by_both`).

The polyhedra (from corners or gamma) are left out of the sheet, with a margin: their
exact shadows are the better model where they exist ("model no more than a scene
needs"). Layers (the core's outline sheets) are measured by it as well. The step runs
only when some object is not such a polyhedron; the report's ``detection.dense`` says
whether it ran and what the sheet held.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np
from scipy.ndimage import distance_transform_edt

from detectors.epipole import epipolar_distance_px
from detectors.parallax import DenseParallaxOptions, GammaMap, gamma_map, occluder_sheet, orient_epipole
from detectors.regions import dilated, warp_into
from shadow.failure import Failed
from shadow.frame import ViewFrame
from shadow.projective import apply_homography, homogeneous, resampling
from shadow.scene import SceneObject
from shadow.sheet import SheetView, hidden_below, light_taus, sheet_visibility

from .detection import to_original
from .objects import ON_PLANE_PX, grown_by_colour, hidden_from_other, on_the_plane

__all__ = ["DenseSheet", "measure_sheets", "seen_by_both", "in_front_of_the_plane", "with_dense_sheet", "sheet_object",
           "ObjectGamma", "object_gamma_maps"]


# detection pixels around a modelled object that the sheet leaves to the core's exact shadow
MODEL_MARGIN_PX = 3


@dataclass(frozen=True)
class DenseSheet:
    """One view's dense parallax and the occluder sheet taken from it.

    Attributes:
        gmap: the view's :class:`detectors.parallax.GammaMap` (detection pixels).
        occluder: (rows, cols) grid cells that stand off the base plane and are not a modelled object.
        gamma: (rows, cols) their gamma (NaN elsewhere), in the solved frame's scale.
        off_plane: (H, W) detection pixels of the occluders, lit in the output: they are not
            the base plane (modelled objects and other receiving planes are the core's).
        receiving: (rows, cols) grid cells of the base plane.
        planes: the other receiving planes the view shows, ``(cells, v)`` each (grid pixels,
            :func:`shadow.sheet.sheet_visibility`).
        solid_to: (rows, cols) the gamma down to which each occluder cell's ray is hidden
            from the other view too (:func:`shadow.sheet.hidden_below`), None without it.
    """

    gmap: GammaMap
    occluder: np.ndarray
    gamma: np.ndarray
    off_plane: np.ndarray
    receiving: np.ndarray
    planes: tuple = ()
    solid_to: np.ndarray | None = None

    def report(self) -> dict:
        conf = self.gmap.confidence >= 0.5
        return {"matched_fraction": round(float(conf.mean()), 3),
                "receiving_cells": int(self.receiving.sum()),
                "max_parallax_px": round(float(self.gmap.max_parallax_px), 1),
                "occluder_cells": int(self.occluder.sum()),
                "off_plane_fraction": round(float(self.off_plane.mean()), 3)}


def _to_grid(gmap: GammaMap, mask: np.ndarray) -> np.ndarray:
    """A detection-pixel mask sampled at the grid's cells (nearest)."""
    return _to_grid_labels(gmap, mask.astype(np.int16)) > 0


def _to_grid_labels(gmap: GammaMap, labels: np.ndarray) -> np.ndarray:
    """A detection-pixel label image (int, -1 for none) sampled at the grid's cells (nearest)."""
    s = gmap.scale
    mx, my = to_original(gmap.grid.map_x, s), to_original(gmap.grid.map_y, s)
    return cv2.remap(labels.astype(np.int16), mx.astype(np.float32), my.astype(np.float32), cv2.INTER_NEAREST,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=-1).astype(np.int32)


def _with_parallax_on_planes(gmap: GammaMap, occ: np.ndarray, gamma: np.ndarray, labels: np.ndarray,
                             v_grid: list[np.ndarray]) -> np.ndarray:
    """``labels`` (grid cells' receiving plane, -1 none) with the off-plane cells whose
    measured gamma is another plane's, ``gamma = v_j . x``, labelled ``j``.

    A wall stands off the base plane too: where the photometric check leaves a patch of
    it unconfirmed, the parallax still puts it on the wall, which receives a shadow and
    casts none (:func:`pipeline.objects.on_other_planes` does the same for silhouettes). The
    tolerance is ``ON_PLANE_PX`` of parallax (matching pixels), in gamma by the cell's own
    ratio of gamma to parallax.
    """
    r, c = np.nonzero(occ & (labels <= 0))
    if not len(r) or len(v_grid) < 2:
        return labels
    xh = homogeneous(gmap.grid.point(r.astype(np.float64), c.astype(np.float64)))
    g = gamma[r, c].astype(np.float64)
    par = gmap.grid_parallax_px[r, c].astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        tol = ON_PLANE_PX * np.abs(g / par)
    out = labels.copy()
    best = np.full(len(r), np.inf)
    for j in range(1, len(v_grid)):
        off = np.abs(g - xh @ v_grid[j])
        hit = (off < tol) & (off < best)
        out[r[hit], c[hit]] = j
        best[hit] = off[hit]
    return out


# The sheet's outline is grown by colour (:func:`_grown_sheet`) at most this far (matching
# pixels: the matcher loses a limb of about this width at any image size), into pixels at
# least e^GROW_LIKENESS times likelier under the sheet's colours than under those of the
# image beyond. Measured on the textured ray-cast kinds, the curved and textured bundled
# scenes, the quarter-size Playtable and the motorcycle (BENCHMARKS.md §7b): 3 / 4 / 5 / 8 /
# 12 px at 3, and 1 / 2 / 3 at 8 px. 1 takes the motorcycle from 0.715 to 0.597; 8 px and
# more take the slab's B from 0.80 to 0.70-0.78.
GROW_PX = 4
GROW_LIKENESS = 3.0


def _grown_sheet(image: np.ndarray, gmap: GammaMap, occ: np.ndarray, gamma: np.ndarray, px: np.ndarray,
                 not_object: np.ndarray, options: DenseParallaxOptions) -> tuple[np.ndarray, np.ndarray]:
    """The occluder cells grown by colour from the sheet's pixels.

    The dense parallax cannot reach an object's limb, nor a face the other view sees
    edge on: neither is matched, and neither is the plane seen beside the object, which
    the other view does not see. Colour can: a pixel within :data:`GROW_PX` (matching
    pixels) of the sheet, joined to it, whose appearance is :data:`GROW_LIKENESS` (log)
    likelier under the sheet's than under that of the image beyond
    (:func:`pipeline.objects.grown_by_colour`), is the sheet's, unless it is in
    ``not_object`` (detection pixels: those the photos give a plane whose point both
    views see, :func:`seen_by_both` and :func:`in_front_of_the_plane`, and the modelled
    objects) or the parallax puts it on the plane. So it grows only where the other view
    shows its sheet at the pixel's plane point, or sees that point and the photometric
    check does not confirm the pixel. It takes the gamma of the nearest sheet cell, which
    on a limb is the surface's just inside it. A plain floor is common in the image
    beyond, so a sheet does not grow into it. ``px``: the sheet's detection pixels
    (:func:`_sheet_pixels`).
    """
    if not occ.any():
        return occ, gamma
    near = dilated(px, max(1, int(round(GROW_PX / gmap.scale))))
    on_plane = on_the_plane(gmap, options.min_parallax_px)
    grown = grown_by_colour(px, image, near, ~(not_object | on_plane), GROW_LIKENESS)
    new = _to_grid(gmap, grown) & ~occ
    if not new.any():
        return occ, gamma
    # each new cell takes the gamma of its nearest sheet cell
    _, (ri, ci) = distance_transform_edt(~occ, return_indices=True)
    out_occ, out_gamma = occ | new, gamma.copy()
    out_gamma[new] = gamma[ri[new], ci[new]]
    return out_occ, out_gamma


def seen_by_both(confirmed: np.ndarray, other_off_plane: np.ndarray, H: np.ndarray) -> np.ndarray:
    """``confirmed`` (one view's pixels that the photos give the plane of ``H``, this view
    -> the other's pixels) less those whose plane point the other view cannot see: there it
    shows something standing off the plane (``other_off_plane``).

    The photometric check compares a pixel with the other view's pixel of the same plane
    point. Beside a curved object's limb, or a face the other view sees edge on, both
    pixels show the same object, and agree: a confirmation by accident, which this
    undoes. Occlusion tells the two apart where colour cannot.
    """
    return confirmed & ~hidden_from_other(other_off_plane, H, confirmed.shape)


def in_front_of_the_plane(confirmed: np.ndarray, other_objects: np.ndarray, H: np.ndarray) -> np.ndarray:
    """(H, W) bool: the pixels that show something in front of their plane point: the other
    view sees that point (``H x``, this view -> the other's pixels, lands in its image on
    none of ``other_objects``), and yet the photometric check does not confirm the pixel
    (``confirmed``: the plane's pixels it confirms).

    Were the pixel that plane point, both views would show the same point and agree. A
    curved object's limb is lost by the matcher and by the photometric check alike; this is
    what still says it is not the plane. On a plain plane little is confirmed, and the
    colours decide (:func:`_grown_sheet`).
    """
    there, valid = warp_into(other_objects.astype(np.uint8), H, confirmed.shape)
    return ~confirmed & valid & (there == 0)


def _sheet_pixels(gmap: GammaMap, cells: np.ndarray, shape: tuple[int, int] | None = None) -> np.ndarray:
    """(H, W) bool: the detection pixels of grid ``cells`` (of ``gmap``'s shape unless given)."""
    return _to_image(gmap, cells.astype(np.float32), gmap.gamma.shape if shape is None else shape, 0.0) >= 0.5


def _to_image(gmap: GammaMap, grid_values: np.ndarray, shape: tuple[int, int], fill: float) -> np.ndarray:
    """Grid values at each detection pixel of ``shape`` (bilinear), ``fill`` off the grid."""
    col, row = gmap.pixel_maps(shape)
    return cv2.remap(grid_values.astype(np.float32), col, row, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                     borderValue=fill)


def measure_sheets(images: tuple[np.ndarray, np.ndarray], frames: tuple[ViewFrame, ViewFrame], det_scale: float,
                   modelled: tuple[np.ndarray, np.ndarray], plane_of: tuple[np.ndarray, np.ndarray],
                   options: DenseParallaxOptions, confirmed: tuple[np.ndarray, np.ndarray] | None = None,
                   objects: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[DenseSheet | Failed, DenseSheet | Failed]:
    """Both views' :class:`DenseSheet`, each measured along its solved frame's epipolar lines.

    Args:
        images: the detection images (A, B).
        frames: the solved frames of views A and B (original pixels).
        det_scale: detection pixel = det_scale * (original pixel + 0.5) - 0.5.
        modelled: (H, W) bool per view: the pixels of the objects the core models exactly
            (polyhedra from their corners or gamma).
        plane_of: (H, W) int per view: the receiving plane (the correspondences' index; 0 the
            base plane) the photometric evidence says each pixel shows, -1 for none.
        confirmed: (H, W) bool per view: the base plane's pixels the photometric check
            confirms; None: those of ``plane_of``.
        objects: (H, W) bool per view: the objects found (by colour or parallax); None: the
            modelled ones.
    """
    confirmed = tuple(p == 0 for p in plane_of) if confirmed is None else confirmed
    objects = modelled if objects is None else objects
    D = resampling(det_scale)
    measured = [_measured_view(images[v], images[1 - v], frames[v], D, modelled[v], plane_of[v], options)
                for v in (0, 1)]
    off = [None if isinstance(m, Failed) else m.off_plane() for m in measured]
    sheets = tuple(m if isinstance(m, Failed) else
                   _finished_sheet(images[v], m, plane_of[v], confirmed[v], off[v], off[1 - v], objects[1 - v], options)
                   for v, m in enumerate(measured))
    return _closed_by_each_other(sheets, frames, D)


def _closed_by_each_other(sheets: tuple, frames: tuple[ViewFrame, ViewFrame], D: np.ndarray) -> tuple:
    """Both sheets, each with the solid below its cells that the other view cannot see
    either (:func:`shadow.sheet.hidden_below`); as they are when either failed."""
    if any(isinstance(sh, Failed) for sh in sheets):
        return sheets
    views = tuple(SheetView(sh.gmap.grid, sh.occluder, sh.gamma, f, resampling(sh.gmap.scale) @ D)
                  for sh, f in zip(sheets, frames))
    return tuple(replace(sh, solid_to=hidden_below(views[v], views[1 - v])) for v, sh in enumerate(sheets))


@dataclass(frozen=True)
class _MeasuredView:
    """One view's dense parallax and its sheet before the outline is grown (:func:`measure_sheets`).

    Attributes:
        gmap: the view's gamma map; ``H``: this view -> the other's detection pixels.
        occ, gamma: the sheet's cells and their gamma (grid-shaped).
        ring: (H, W) the modelled objects' pixels with a margin; ``grid_plane``: each grid
            cell's receiving plane (-1 none); ``v_grid``: each plane's ``v`` in grid pixels.
    """

    gmap: GammaMap
    H: np.ndarray
    occ: np.ndarray
    gamma: np.ndarray
    ring: np.ndarray
    grid_plane: np.ndarray
    v_grid: list

    def off_plane(self) -> np.ndarray:
        """(H, W) the detection pixels of the sheet."""
        return _sheet_pixels(self.gmap, self.occ)


def _measured_view(image: np.ndarray, other: np.ndarray, frame: ViewFrame, D: np.ndarray, modelled: np.ndarray,
                   plane_of: np.ndarray, options: DenseParallaxOptions) -> _MeasuredView | Failed:
    """One view's gamma map along its frame's epipolar lines (``D``: original -> detection
    pixels) and its sheet of what stands off the base plane, less the modelled objects
    and the cells another plane explains."""
    H = D @ frame.H @ np.linalg.inv(D)
    gmap = gamma_map(image, other, H, D @ frame.e_other, options)
    if isinstance(gmap, Failed):
        return gmap
    occ, gamma = occluder_sheet(gmap, options.min_parallax_px, options.max_gap_px, options.min_area_px)
    # a modelled object, with a margin for the matcher's blur of its outline, is the core's
    ring = cv2.dilate(modelled.astype(np.uint8), np.ones((MODEL_MARGIN_PX * 2 + 1,) * 2, np.uint8)) > 0
    # plane j's v in grid pixels: gamma = v . x_orig = v . T^-1 x_grid
    T = resampling(gmap.scale) @ D
    v_grid = [np.linalg.inv(T).T @ frame.plane_v[j] for j in range(len(frame.plane_v))]
    grid_plane = _with_parallax_on_planes(gmap, occ, gamma, _to_grid_labels(gmap, plane_of), v_grid)
    occ = occ & ~_to_grid(gmap, ring) & ~(grid_plane > 0)
    return _MeasuredView(gmap, H, occ, gamma, ring, grid_plane, v_grid)


def _finished_sheet(image: np.ndarray, m: _MeasuredView, plane_of: np.ndarray, confirmed: np.ndarray,
                    off_plane: np.ndarray, other_off_plane: np.ndarray | None, other_objects: np.ndarray,
                    options: DenseParallaxOptions) -> DenseSheet:
    """The view's :class:`DenseSheet`: its sheet (``off_plane``: its pixels) grown by colour
    (:func:`_grown_sheet`) where the photos do not give the base plane's point seen by both
    views: where the other view shows its own sheet (``other_off_plane``) at the plane point
    (:func:`seen_by_both`), or sees that point clear of every object (``other_objects``) and
    the photometric check does not confirm it (``confirmed``, :func:`in_front_of_the_plane`)."""
    # the pixels the photos give a plane: the base plane's only where both views see the point
    on_planes = plane_of == 0
    if other_off_plane is not None:
        on_planes = seen_by_both(on_planes, other_off_plane, m.H)
        on_planes &= ~in_front_of_the_plane(confirmed, other_off_plane | other_objects, m.H)
    on_planes |= plane_of > 0  # another plane's pixel is another homography's to check
    occ, gamma = _grown_sheet(image, m.gmap, m.occ, m.gamma, off_plane, m.ring | on_planes, options)
    other = m.grid_plane > 0
    occ &= ~_to_grid(m.gmap, m.ring) & ~other
    gamma = np.where(occ, gamma, np.nan).astype(np.float32)
    off = _sheet_pixels(m.gmap, occ)
    planes = tuple(((m.grid_plane == j) & ~occ, m.v_grid[j]) for j in range(1, len(m.v_grid))
                   if (m.grid_plane == j).any())
    return DenseSheet(m.gmap, occ, gamma, off, ~occ & ~other, planes)


def with_dense_sheet(visibility: np.ndarray, sheet: DenseSheet, frame: ViewFrame, mu_range: tuple[float, float],
                     lights: int, options: DenseParallaxOptions) -> np.ndarray:
    """``visibility`` (original pixels, the core's) with the sheet's shadow and its off-plane pixels lit."""
    gmap = sheet.gmap
    det_shape = gmap.gamma.shape
    receiving = sheet.receiving
    out = visibility.copy()
    if sheet.occluder.any():
        scale = float(np.nanmax(sheet.gamma))
        vis_grid = sheet_visibility(gmap.grid, sheet.gamma, sheet.occluder, receiving,
                                    light_taus(mu_range, lights, frame.rho), options.link_fraction * scale,
                                    sheet.planes, frame.rho, sheet.solid_to)
        vis_det = _to_image(gmap, vis_grid, det_shape, 1.0)
        vis = cv2.resize(vis_det, (visibility.shape[1], visibility.shape[0]), interpolation=cv2.INTER_LINEAR)
        out = np.minimum(out, vis)
    lit = cv2.resize(sheet.off_plane.astype(np.uint8), (visibility.shape[1], visibility.shape[0]),
                     interpolation=cv2.INTER_NEAREST) > 0
    out[lit] = 1.0
    return out.astype(visibility.dtype)


# Matches that orient the epipole lie within this of their epipolar line (detection px).
ORIENTATION_LINE_PX = 2.0
# A sheet object gives the geometry this many of its points, spread over the sheet.
SHEET_POINTS = 200


# The sheet must cover at least this part of the pixels of the objects the run found (by
# colour) in A: a plain-coloured object gives the matcher nothing, and a sheet of its
# outline alone would cast a wrong shadow. Measured: 0 % on box_markers blurred by 3 px
# (IoU 0.11 as a sheet), 21 % on the quarter-size Playtable (its base plane is wrong),
# 39-88 % on textured scenes whose colour regions took floor with them.
MIN_OBJECT_COVERAGE = 0.3


def _oriented_epipole(H_ab: np.ndarray, e_b: np.ndarray,
                      matches: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray] | Failed:
    """``(e_b, x_a, x_b)``: the epipole oriented (:func:`detectors.parallax.orient_epipole`) by
    the matches that lie on their epipolar lines (mismatches have either sign), and those
    matches; Failed when none stands off the plane."""
    on_lines = epipolar_distance_px(e_b, H_ab, *matches) <= ORIENTATION_LINE_PX
    xa, xb = matches[0][on_lines], matches[1][on_lines]
    e = orient_epipole(H_ab, e_b, xa, xb)
    if e is None:
        return Failed("no match off the plane to orient the epipole by")
    return e, xa, xb


@dataclass(frozen=True)
class ObjectGamma:
    """Both views' dense parallax at detection, for modelling objects from gamma.

    Attributes:
        gmaps: (A's map in the frame of ``H_ab`` and e_b, B's in that of ``H_ab^-1`` and e_a).
        epipoles: (e_a, e_b), each oriented so that objects standing on the plane have gamma > 0.
    """

    gmaps: tuple[GammaMap, GammaMap]
    epipoles: tuple[np.ndarray, np.ndarray]


def object_gamma_maps(img_a: np.ndarray, img_b: np.ndarray, H_ab: np.ndarray, e_b: np.ndarray,
                      matches: tuple[np.ndarray, np.ndarray], options: DenseParallaxOptions) -> ObjectGamma | Failed:
    """Both views' :class:`detectors.parallax.GammaMap` about the base plane (detection pixels).

    The epipoles are oriented by the ``matches`` that lie on their epipolar lines
    (:func:`detectors.parallax.orient_epipole`); A's epipole is B's through the plane
    (the baseline meets the plane at one point, seen at both epipoles).
    """
    oriented = _oriented_epipole(H_ab, e_b, matches)
    if isinstance(oriented, Failed):
        return oriented
    e_b, xa, xb = oriented
    H_ba = np.linalg.inv(H_ab)
    e_a = orient_epipole(H_ba, H_ba @ e_b, xb, xa)
    maps = (gamma_map(img_a, img_b, H_ab, e_b, options, (xa, xb)), gamma_map(img_b, img_a, H_ba, e_a, options, (xb, xa)))
    for m in maps:
        if isinstance(m, Failed):
            return m
    return ObjectGamma(maps, (e_a, e_b))


def sheet_object(img_a: np.ndarray, img_b: np.ndarray, H_ab: np.ndarray, e_b: np.ndarray,
                 matches: tuple[np.ndarray, np.ndarray], objects_a: np.ndarray,
                 options: DenseParallaxOptions) -> SceneObject | Failed:
    """The pixels of A that stand off the base plane as a :class:`SceneObject` of sheet points.

    For a scene none of whose objects could be modelled from corners: the points (at most
    :data:`SHEET_POINTS`, spread over the sheet, each with its match in B from the dense
    parallax) give the shadow core its epipole and orientation; ``solid=False`` leaves
    their shadow to :func:`with_dense_sheet`. The epipole is oriented by the matches
    (:func:`detectors.parallax.orient_epipole`) that lie on their epipolar lines. ``objects_a``: (H, W) bool, the pixels of
    the objects found in A, of which the sheet must cover :data:`MIN_OBJECT_COVERAGE`.
    Detection pixels.
    """
    oriented = _oriented_epipole(H_ab, e_b, matches)
    if isinstance(oriented, Failed):
        return oriented
    e = oriented[0]
    gmap = gamma_map(img_a, img_b, H_ab, e, options, matches)
    if isinstance(gmap, Failed):
        return gmap
    occ, _ = occluder_sheet(gmap, options.min_parallax_px, options.max_gap_px, options.min_area_px)
    r, c = np.nonzero(occ)
    if len(r) < options.min_area_px:
        return Failed(f"the dense parallax finds {len(r)} cells off the plane, fewer than {options.min_area_px}")
    if objects_a.any():
        covered = float(_sheet_pixels(gmap, occ, objects_a.shape)[objects_a].mean())
        if covered < MIN_OBJECT_COVERAGE:
            return Failed(f"it stands {covered:.0%} of the objects' pixels off the plane, needs "
                          f"{MIN_OBJECT_COVERAGE:.0%} (plain colours give the matcher nothing)")
    pick = np.linspace(0, len(r) - 1, min(SHEET_POINTS, len(r))).round().astype(np.int64)
    r, c = r[pick], c[pick]
    grid, s = gmap.grid, gmap.scale
    xy = np.stack([grid.map_x[r, c], grid.map_y[r, c]], axis=1).astype(np.float64)
    w = grid.positions(xy, c - gmap.grid_parallax_px[r, c].astype(np.float64))
    x_a, w = to_original(xy, s), to_original(w, s)
    x_b = apply_homography(H_ab, w)
    ids = tuple(f"p{i}" for i in range(len(x_a)))
    return SceneObject("sheet", 0, ids, x_a, x_b, np.zeros(len(ids), bool), solid=False)
