"""Is the model no bigger than the scene? Planes and silhouette polygon vertices, detected against the truth.

For each bundled scene, the automatic detection (balanced preset) up to the
objects' vertices: how many planes it fitted against the scene's receiving planes,
and, for every object it modelled, how many vertices its silhouette polygon has in
view A against the vertices of the convex hull of the object's true outline (the
oracle ``points.json`` vertices in A), and how many :func:`fit_polygon` gives on
the rendered object's own mask (filled to its hull, as the run fills the detected
masks) at the run's tolerance: the method's answer on a perfect mask.

    python bench/model_size.py
"""

from __future__ import annotations

import cv2
import numpy as np

from detectors.corners import fit_polygon
from pipeline.auto import AutoFailure, Detection, detect_correspondences
from pipeline.config import resolve
from pipeline.imageio import read_image
from pipeline.points_io import read_points
from pipeline.run import Timer
from pipeline.scenes import list_scenes, load_scene
from shadow.failure import Failed


def true_outline_vertices(scene) -> list[int]:
    """Per true object, the number of vertices of its outline's convex hull in view A."""
    corr = read_points(scene.points_path).correspondences
    out = []
    for obj in corr.objects:
        pts = obj.x_a[np.isfinite(obj.x_a).all(1)].astype(np.float32)
        out.append(len(cv2.convexHull(pts)) if len(pts) >= 3 else 0)
    return sorted(out)


def true_mask_polygons(scene, tol_px: float) -> list[int]:
    """Per rendered object, the vertices of fit_polygon on its true (hull-filled) mask in view A."""
    ids = scene.truth.object_id_a
    out = []
    for k in sorted(set(np.unique(ids)) - {-1}):
        mask = (ids == k).astype(np.uint8)
        hull = cv2.convexHull(cv2.findNonZero(mask))
        filled = np.zeros_like(mask)
        cv2.fillConvexPoly(filled, hull, 1)
        poly = fit_polygon(filled.astype(bool), tol_px, max_vertices=64)
        out.append(len(poly.vertices) if not isinstance(poly, Failed) else 0)
    return sorted(out)


def main() -> None:
    tol = resolve().detect.polygon_tol_px
    print(f"| scene | planes (truth) | planes found | outline vertices, truth (hull of the true vertices in A) | "
          f"fit_polygon on the true mask ({tol:g} px) | silhouette polygon found ({tol:g} px) |")
    print("|---|---|---|---|---|---|")
    for name in list_scenes():
        scene = load_scene(name)
        truth_planes = len(read_points(scene.points_path).correspondences.planes)
        det = Detection(scale=1.0)
        imgs = [read_image(p) for p in (scene.image_a_path, scene.image_b_path)]
        try:
            detect_correspondences(imgs[0], imgs[1], resolve(), det, Timer())
            status = ""
        except AutoFailure as exc:
            status = f" (stops: {str(exc)[:40]}...)"
        polys = sorted(len(o["_poly_a"]) for o in det.objects if o.get("_poly_a") is not None)
        planes = det.counts.get("planes", len(det.inliers))
        print(f"| {name} | {truth_planes} | {planes}{status} | {true_outline_vertices(scene)} | "
              f"{true_mask_polygons(scene, tol)} | {polys} |", flush=True)


if __name__ == "__main__":
    main()
