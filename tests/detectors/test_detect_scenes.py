"""Detectors on the bundled rendered scenes and on a real rectified pair."""

from __future__ import annotations

import functools
import json

import cv2
import det_synth as syn
import numpy as np
import pytest

from detectors.corners import fit_polygon
from detectors.features import FeatureOptions, match_keypoints
from detectors.registry import get_backend
from detectors.robust import HomographyOptions, fit_plane_homography, fit_planes, guided_corner_matches
from shadow.homography import transfer_error


@pytest.mark.parametrize("name", ["no_markers", "box_markers"])
def test_sift_magsac_recovers_the_ground_homography(name):
    """Measured 2026-12-14: ~360-390 MAGSAC inliers of ~610-670 matches, all on the true ground plane."""
    path = syn.scene_or_skip(name)
    H_true = np.array(syn.scene_json(name)["planes"][0]["homography_ab"])
    a, b = cv2.imread(str(path / "a.png")), cv2.imread(str(path / "b.png"))
    sift = get_backend("opencv_sift")
    matches = match_keypoints(sift.detect(a), sift.detect(b))
    fit = fit_plane_homography(matches, HomographyOptions(threshold_px=2.0))
    assert fit, fit
    err = transfer_error(H_true, matches.xy_a[fit.inliers], matches.xy_b[fit.inliers])
    assert fit.n_inliers >= 200
    assert np.mean(err < 2.0) > 0.98
    assert np.median(err) < 0.6
    planes = fit_planes(matches)
    assert len(planes) == 1


def test_single_plane_scene_with_a_tiled_texture_gets_one_plane():
    """unequal_heights: besides the ground, ~100 SIFT matches pair gravel with a copy of the same
    texture tile ~1 m away (the generator tiles one photo); they form a homography, but an
    elation of the ground's, so fit_planes discards them."""
    path = syn.scene_or_skip("unequal_heights")
    H_true = np.array(syn.scene_json("unequal_heights")["planes"][0]["homography_ab"])
    a, b = cv2.imread(str(path / "a.png")), cv2.imread(str(path / "b.png"))
    sift = get_backend("opencv_sift")
    matches = match_keypoints(sift.detect(a), sift.detect(b))
    planes = fit_planes(matches)
    assert len(planes) == 1
    err = transfer_error(H_true, matches.xy_a[planes[0].inliers], matches.xy_b[planes[0].inliers])
    assert np.mean(err < 2.0) > 0.98


def test_low_texture_floor_of_the_motorcycle_pair():
    """Middlebury motorcycle (rectified, skimage.data): the concrete floor (bottom 100 rows) gives
    ~50 SIFT matches at OpenCV's default contrast 0.04 and ~290 with contrast 0.01 + CLAHE inside a floor mask."""
    try:
        import skimage.data
        left, right, _ = skimage.data.stereo_motorcycle()
    except Exception as exc:  # pragma: no cover - depends on scikit-image's data files
        pytest.skip(f"stereo_motorcycle unavailable: {exc}")
    left, right = cv2.cvtColor(left, cv2.COLOR_RGB2GRAY), cv2.cvtColor(right, cv2.COLOR_RGB2GRAY)
    floor = np.zeros(left.shape, bool)
    floor[400:] = True
    sift = get_backend("opencv_sift")

    def rectified_matches(options: FeatureOptions) -> int:
        m = match_keypoints(sift.detect(left, options, floor), sift.detect(right, options, floor))
        assert np.all(m.xy_a[:, 1] >= 399.5)
        return int(np.count_nonzero(np.abs(m.xy_a[:, 1] - m.xy_b[:, 1]) < 1.0))   # rectified: same row

    opencv_default = rectified_matches(FeatureOptions(contrast_threshold=0.04))  # OpenCV's SIFT default
    floor_settings = rectified_matches(FeatureOptions(contrast_threshold=0.01, clahe=True))
    assert floor_settings >= 4 * opencv_default
    assert floor_settings >= 150


def test_room_corner_planes_are_true_planes():
    """room_corner: fit_planes finds both walls (each > 98 % consistent with its true homography).
    The floor is not found: most floor matches pair gravel with a copy of its texture tile ~1 m
    away (the generator tiles one photo); that set is rejected as not a homology of the walls'."""
    path = syn.scene_or_skip("room_corner")
    truth = {p["id"]: np.array(p["homography_ab"]) for p in syn.scene_json("room_corner")["planes"]}
    a, b = cv2.imread(str(path / "a.png")), cv2.imread(str(path / "b.png"))
    sift = get_backend("opencv_sift")
    matches = match_keypoints(sift.detect(a), sift.detect(b))
    planes = fit_planes(matches)
    found = set()
    for plane in planes:
        xa, xb = matches.xy_a[plane.inliers], matches.xy_b[plane.inliers]
        consistent = {k: np.mean(transfer_error(H, xa, xb) < 2.0) for k, H in truth.items()}
        best = max(consistent, key=consistent.get)
        assert consistent[best] > 0.98
        found.add(best)
    assert found == {"wall_back", "wall_left"}


@functools.cache
def _silhouette_polygon(name: str, index: int, view: str):
    masks = np.load(syn.SCENES / name / "truth.npz")
    return fit_polygon(masks[f"object_id_{view}"] == index, tol_px=1.0)


def _objects_with_truth(name: str):
    """(scene, points, truth masks, per object: (id, index, (V, 3) vertices)) of a bundled scene."""
    path = syn.scene_or_skip(name)
    for f in ("points.json", "truth.npz"):
        if not (path / f).is_file():
            pytest.skip(f"{name}/{f} is absent")
    scene = syn.scene_json(name)
    points = json.loads((path / "points.json").read_text())
    masks = np.load(path / "truth.npz")
    objects = [(o["id"], i, np.array(o["model"]["vertices_3d"])) for i, o in enumerate(points["objects"]) if "model" in o]
    return scene, masks, objects


@pytest.mark.parametrize("name", ["box_markers", "multi_objects"])
def test_silhouette_polygons_land_on_projected_vertices(name):
    """Measured: 5-8 vertices per silhouette, median 0.05 px from a projected 3D vertex; in
    multi_objects 1 of 50 is 2 px off (a silhouette cut by another object is not a 3D vertex)."""
    scene, masks, objects = _objects_with_truth(name)
    errors = []
    for _, index, vertices in objects:
        for view in "ab":
            poly = _silhouette_polygon(name, index, view)
            assert poly, poly
            assert 4 <= len(poly.vertices) <= 8
            proj = syn.project(*syn.scene_camera(scene, view), vertices)
            errors.append(np.linalg.norm(poly.vertices[:, None] - proj[None], axis=2).min(axis=1))
    errors = np.concatenate(errors)
    assert np.median(errors) < 0.15
    assert np.mean(errors < 1.0) > 0.9


@pytest.mark.parametrize("name", ["box_markers", "multi_objects"])
def test_guided_matching_pairs_silhouette_vertices_of_the_same_3d_vertex(name):
    """Silhouette polygon vertices of each view, matched along the true epipolar lines by NCC."""
    scene, masks, objects = _objects_with_truth(name)
    path = syn.scene_or_skip(name)
    gray = {v: cv2.imread(str(path / f"{v}.png"), cv2.IMREAD_GRAYSCALE) for v in "ab"}
    K, R, t = syn.scene_camera(scene, "b")
    e_b = K @ (R @ np.array(scene["cameras"]["a"]["centre"]) + t)
    H_ab = np.array(scene["planes"][0]["homography_ab"])
    total = 0
    for _, index, vertices in objects:
        polys = {v: _silhouette_polygon(name, index, v).vertices for v in "ab"}
        m = guided_corner_matches(gray["a"], gray["b"], polys["a"], polys["b"], H_ab, e_b)
        va = np.linalg.norm(m.xy_a[:, None] - syn.project(*syn.scene_camera(scene, "a"), vertices)[None], axis=2).argmin(1)
        vb = np.linalg.norm(m.xy_b[:, None] - syn.project(*syn.scene_camera(scene, "b"), vertices)[None], axis=2).argmin(1)
        assert np.array_equal(va, vb)
        total += len(m)
    assert total >= 2 * len(objects) - 1
