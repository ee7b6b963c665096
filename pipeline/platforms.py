"""Platforms: a plane found inside another one is the top of a solid standing on it.

A slab or a low table on the floor shows its top as a plane of its own. Two things
follow, and the automatic run needs both, or the platform casts no shadow and its plane
covers the whole image:

* **The top plane is bounded.** Two planes meet in a line, and on either side of it a
  different one is nearer the cameras. A room's floor and wall meet inside the image,
  along the wall region's edge, and a z-buffer over the two unbounded planes shows each
  where it is seen. A platform's top is parallel to the floor, or nearly so: around its
  region its plane is still above the floor, where the floor is seen
  (:func:`stays_on_its_side`), so it must end at the region's edge; it is raised, not
  sunk (a pit), which :func:`parallax_side` tells. The top then needs its region
  (:func:`plane_region`), its image polygon in both views.
* **The platform is an object.** Its top corners are the region polygon's vertices,
  and B's are exact through the top's homology. Its base points are where its outline
  meets the supporting plane: the silhouette is the top region and the untextured side
  faces beside it (:func:`platform_silhouette`), and its base points come from
  ``pipeline.objects.silhouette_base_points``, keeping only those that lie outside the
  top polygon in both views (:func:`outside_top`).
"""

from __future__ import annotations

import cv2
import numpy as np

from detectors.corners import Polygon, fit_polygon, nearest_edge
from detectors.regions import closed, dilated, local_texture, plane_around, ring_around
from detectors.silhouettes import fill_convex, largest_component, transfer
from shadow.scene import SceneObject

from .config import Config
from .detection import Detection
from .objects import recut_regions, silhouette_base_points, vertices_of
from .planes import FoundPlane

__all__ = ["stays_on_its_side", "sides_inside", "plane_region", "touches_border", "parallax_side",
           "platform_silhouette", "outside_top", "top_polygon", "find_platforms", "platform_object"]

# Confirmed pixels of a platform's top lie in strands (the plane test needs texture); closing
# with this ellipse joins them into its region.
REGION_CLOSE_PX = 15
# A side face is untextured: its grey window's standard deviation is below this (8-bit levels;
# twice the plane test's ``min_texture``, which the sides fail).
SIDE_TEXTURE = 8.0
# A base point lies at least this far outside the top polygon (px): a silhouette vertex on the
# top's outline is a top corner whose transfer fell on the other outline by chance.
BASE_OUTSIDE_PX = 3.0
# The top region's outline is recut by colour within this (px) before its polygon is fitted:
# on slab, 3 / 5 / 7 px gave MAE 0.068 / 0.052 / 0.061 in A (BENCHMARKS.md §7b).
TOP_RECUT_PX = 5
# The top polygon fits the region to this (px), with at most this many vertices.
TOP_TOL_PX = 3.0
TOP_MAX_VERTICES = 12


def stays_on_its_side(H_top: np.ndarray, H_below: np.ndarray, e_b: np.ndarray, region: np.ndarray,
                      around: np.ndarray) -> bool:
    """Does plane ``top``, carried on over the pixels ``around`` its ``region`` (where plane
    ``below`` is seen), stay on the side of ``below`` that it is on inside the region, past
    every edge of the region?

    Two planes meet in a line, and on either side of it a different one is nearer the
    cameras. A wall meets the floor along its region's lower edge; past that edge the
    wall's plane runs under the floor, so unbounded planes already show each where it is
    seen. A slab's top meets the floor far away, if anywhere: past each of its edges the
    top's plane is still above the floor, where the floor is seen, so the top must end
    there. The sides come from :func:`parallax_side` on A's pixels and their transfers by
    ``H_top``. The pixels around are grouped by the edge of the region's outline they are
    nearest; each edge with at least :data:`EDGE_RING_PX` of them (where a side face hides
    the floor there are none) must agree with the inside at :data:`RING_SIDE_FRACTION`
    of them. Judged edge by edge, a tall board standing on the floor fails at its foot,
    however much floor it has beside it. This is judged next to the region: where the
    meeting line lies, the homology of two nearly parallel planes cannot tell (at
    ``detect.max_side`` 400 the slab's axis estimate crossed the image).
    """
    outline = _outline(region)
    ring = np.argwhere(around)[::3, ::-1].astype(float)
    if outline is None or not region.any() or not len(ring):
        return False
    side = np.sign(np.sum(sides_inside(H_top, H_below, e_b, region)))
    agrees = parallax_side(H_below, ring, transfer(H_top, ring), e_b) == side
    edge = nearest_edge(ring, outline)
    counts = np.bincount(edge, minlength=len(outline))
    judged = counts * 3 >= EDGE_RING_PX  # the ring was sampled every 3rd pixel
    if side == 0 or not judged.any():
        return False
    agreeing = np.bincount(edge, weights=agrees, minlength=len(outline))
    return bool(np.all(agreeing[judged] >= RING_SIDE_FRACTION * counts[judged]))


def sides_inside(H_top: np.ndarray, H_below: np.ndarray, e_b: np.ndarray, region: np.ndarray) -> np.ndarray:
    """(N,) :func:`parallax_side` of plane ``top`` from plane ``below`` at a sample of ``region``'s pixels
    (every 97th)."""
    inside = np.argwhere(region)[::97, ::-1].astype(float)
    return parallax_side(H_below, inside, transfer(H_top, inside), e_b)


def _outline(region: np.ndarray) -> np.ndarray | None:
    """(V, 2) the outline polygon of a (convex) region, simplified within 2 px; None if empty."""
    contours, _ = cv2.findContours(region.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return None
    poly = cv2.approxPolyDP(max(contours, key=cv2.contourArea), 2.0, True).reshape(-1, 2).astype(float)
    return poly if len(poly) >= 3 else None


# stays_on_its_side: past each edge of a top's region, the share of the pixels around it at
# which its plane must stay on its inside's side of the plane seen there (a few noisy ones
# may not), and the fewest such pixels that let an edge be judged
RING_SIDE_FRACTION = 0.9
EDGE_RING_PX = 30
# ... and how far around the region those pixels are (as detectors.regions.plane_around)
RING_PX = 9


def plane_region(confirmed_labels: np.ndarray, k: int) -> np.ndarray:
    """(H, W) bool: plane ``k``'s region, the convex hull of its largest confirmed area.

    Single confirmed pixels elsewhere (the plane's homography agrees with the floor's
    texture by chance) are opened away first; the strands left are closed into areas,
    and the largest is filled to its convex hull.
    """
    mine = cv2.morphologyEx((confirmed_labels == k).astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)) > 0
    region = largest_component(closed(mine, REGION_CLOSE_PX))  # strands joined, then the largest
    return fill_convex(region) if region.any() else region  # the hull has no holes to fill


def touches_border(mask: np.ndarray) -> bool:
    """Does the mask reach the image's edge?"""
    return bool(mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())


def parallax_side(H_ab: np.ndarray, x_a: np.ndarray, x_b: np.ndarray, e_b: np.ndarray) -> np.ndarray:
    """(N,) +1 / -1: on which side of the plane of ``H_ab`` each point pair lies.

    A point's B image and the plane's transfer of its A image lie on one epipolar line,
    which starts at the epipole (camera A's centre). Along the 3D ray from camera A, a
    point between the camera and the plane comes before the plane's point, so its B
    image lies between the epipole and the transfer; a point beyond the plane lies
    past the transfer. The sign of ``(x_b - H x_a) . (e_b - H x_a)`` therefore tells
    the two sides apart. Which sign is "above" depends on the rig (an epipole behind
    camera B flips it), so callers compare signs with points known to be above.
    """
    t = transfer(H_ab, x_a)
    towards = np.asarray(e_b[:2], float)[None] - e_b[2] * t  # e_b - t, up to e_b's scale
    return np.sign(((x_b - t) * towards).sum(axis=1))


def platform_silhouette(region: np.ndarray, undecided: np.ndarray, texture: np.ndarray) -> np.ndarray:
    """(H, W) bool: the platform seen in one view: its top ``region`` and the side faces beside it.

    A side face is neither confirmed by a plane nor unexplained (uniform, it agrees under
    any warp), and it is untextured: the ``undecided`` pixels with ``texture`` (the grey
    window's standard deviation) under :data:`SIDE_TEXTURE`, opened, in the components
    that touch the region. The union is filled to its convex hull.
    """
    side = undecided & (texture < SIDE_TEXTURE)
    side = cv2.morphologyEx(side.astype(np.uint8), cv2.MORPH_OPEN, np.ones((5, 5), np.uint8)) > 0
    _, lab = cv2.connectedComponents(side.astype(np.uint8))
    ring = cv2.dilate(region.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    touching = np.unique(lab[ring & side])
    return fill_convex(region | np.isin(lab, touching[touching > 0]))


def top_polygon(region: np.ndarray) -> Polygon | None:
    """The top region's polygon (:func:`detectors.corners.fit_polygon`), or None if none fits."""
    poly = fit_polygon(region, TOP_TOL_PX, max_vertices=TOP_MAX_VERTICES)
    return poly if isinstance(poly, Polygon) else None


def outside_top(points: np.ndarray, top: np.ndarray) -> np.ndarray:
    """(N,) bool: points at least :data:`BASE_OUTSIDE_PX` outside the (V, 2) top polygon."""
    contour = np.asarray(top, np.float32).reshape(-1, 1, 2)
    signed = np.array([cv2.pointPolygonTest(contour, (float(x), float(y)), True) for x, y in points])
    return signed <= -BASE_OUTSIDE_PX if len(points) else np.zeros(0, bool)


# --- the platform step of the automatic run ---------------------------------------------------

def find_platforms(img_a: np.ndarray, img_b: np.ndarray, planes: list[FoundPlane], e_b: np.ndarray,
                   objects: list[SceneObject], base: int, det: Detection) -> dict:
    """Planes that are the tops of platforms (``pipeline.platforms``): ``{(k, j): (top polygons
    (A, B), silhouettes (A, B))}`` for plane ``k`` standing on plane ``j``.

    Plane ``k`` is a platform's top when its region stays inside both images, plane ``j``
    is the commonest confirmed plane around it in A, plane ``k`` carried on over ``j``
    around its region stays on the side of ``j`` it is on inside
    (:func:`stays_on_its_side`: so it must end there), and it is raised above ``j``, not
    sunk below it (a pit's floor): its points' parallax from ``j`` lies on the side of the
    modelled objects' corners from their own plane (:func:`pipeline.platforms.parallax_side`).
    With no object to compare with, a plane inside another is taken as raised.
    """
    out = {}
    if len(planes) < 2 or det.confirmed_labels is None or det.undecided is None:
        return out
    corners = [(o.x_a[k], o.x_b[k]) for o in objects  # every object stands on the base plane here
               if (k := ~np.asarray(o.base) & np.isfinite(o.x_a).all(1) & np.isfinite(o.x_b).all(1)).any()]
    above = np.concatenate([parallax_side(planes[base].H_ab, xa, xb, e_b) for xa, xb in corners]) \
        if corners else np.zeros(0)
    for k in range(len(planes)):
        if (found := _platform_top(k, (img_a, img_b), planes, above, e_b, det)) is not None:
            out[found[0]] = found[1]
    return out


def _platform_top(k: int, images: tuple, planes: list[FoundPlane], above: np.ndarray, e_b: np.ndarray,
                  det: Detection) -> tuple | None:
    """Plane ``k`` as a platform's top (:func:`find_platforms`' tests): ``((k, j), (its top
    polygons (A, B), the platform's silhouettes (A, B)))`` with ``j`` the plane it stands
    on, or None."""
    # an object on the top agrees with the top's plane near its foot: its pixels, and
    # 2 px beside them (the cut's outline tolerance), are not the top's
    regions = tuple(plane_region(np.where(dilated(lab > 0, 2), -1, c), k)
                    for c, lab in zip(det.confirmed_labels, det.labels))
    if not all(r.any() for r in regions) or any(touches_border(r) for r in regions):
        return None
    j = plane_around(regions[0], det.confirmed_labels[0], RING_PX)
    if j < 0 or j == k:
        return None
    top, below = planes[k], planes[j]
    around = ring_around(regions[0], RING_PX) & (det.confirmed_labels[0] == j)  # plane_around's ring
    if not stays_on_its_side(top.H_ab, below.H_ab, e_b, regions[0], around):
        return None  # the planes meet beside it (a wall on the floor): both stay unbounded
    if len(above) and np.median(sides_inside(top.H_ab, below.H_ab, e_b, regions[0])) * np.median(above) < 0:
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
    return (k, j), ((poly.vertices, transfer(top.H_ab, poly.vertices)), sils)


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
    poly_a, poly_b = vertices_of(polys)
    record = {"id": name, "top_plane": planes[k].id, "plane": planes[j].id, "vertices": len(xa),
              "base": int(is_base.sum()), "off_plane": len(top_a), "_x_a": xa, "_x_b": xb, "_base": is_base,
              "_poly_a": poly_a, "_poly_b": poly_b}
    det.objects.append(record)
    if not len(ba):
        det.warnings.append(f"object {name}: the top of plane {planes[k].id} on plane {planes[j].id}, but no point "
                            "of its outline was matched on that plane; left out, so it casts no shadow")
        return None
    # the top corners are points of the top plane (B's are its transfers): lifted onto it, and refined as
    # its points, the top face stays in the plane, which it must not hide (shadow.render's coplanar test)
    on_top = np.where(is_base, -1, order.index(k))
    return SceneObject(name, order.index(j), tuple(f"v{i}" for i in range(len(xa))), xa, xb, is_base, on_plane=on_top)
