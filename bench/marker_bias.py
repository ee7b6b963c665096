"""Marker corner accuracy of each refinement against the rendered scenes' 3D truth.

Projects every marker's ``corners_3d`` with the scene's cameras and compares them
with the corners ``detectors.markers.detect_markers`` finds, per refinement. Run:

    python bench/marker_bias.py
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from detectors.markers import REFINEMENTS, MarkerOptions, detect_markers
from pipeline.scenes import list_scenes, load_scene


def errors(scene, refinement: str, srgb: bool = True) -> np.ndarray:
    out = []
    for view, image in zip("ab", scene.load_images()):
        found = detect_markers(image, replace(MarkerOptions(), refinement=refinement, srgb=srgb))
        if not found:
            continue
        cam = scene.cameras[view]
        for marker in scene.markers:
            hit = np.flatnonzero(found.ids == marker["id"])
            if len(hit):
                truth = cam.project(np.asarray(marker["corners_3d"], float))
                out.append(np.linalg.norm(found.corners[hit[0]] - truth, axis=1))
    return np.concatenate(out) if out else np.zeros(0)


def main() -> None:
    print("| scene | refinement | corners | mean px | max px |")
    print("| --- | --- | --- | --- | --- |")
    for name in list_scenes():
        scene = load_scene(name)
        if not scene.markers:
            continue
        for refinement in REFINEMENTS:
            e = errors(scene, refinement)
            if len(e):
                print(f"| {name} | {refinement} | {len(e)} | {e.mean():.3f} | {e.max():.3f} |")


if __name__ == "__main__":
    main()
