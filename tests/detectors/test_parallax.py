"""Dense plane parallax (detectors.parallax) on physically built textured scenes.

The scenes are ray cast (``pipeline.synthetic``), so every pixel's true gamma is known
(``surface_gamma``) in the frame of the true plane homography and epipole.
"""

from __future__ import annotations

import numpy as np
import pytest

from detectors.options import DenseParallaxOptions
from detectors.parallax import GammaMap, gamma_from_positions, gamma_map, occluder_sheet, orient_epipole
from pipeline.synthetic import correspondences, make_scene, render_textured, surface_gamma, view_inputs
from shadow.failure import Failed

SIZE = (320, 240)


def _measured(kind: str, view: int, seed: int = 1):
    scene = make_scene(kind, seed, size=SIZE)
    geom, _, _ = view_inputs(scene, view)
    labels, truth = surface_gamma(scene, view, geom)
    own, other = render_textured(scene, view, seed=3), render_textured(scene, 1 - view, seed=3)
    gmap = gamma_map(own, other, geom.frame.H, geom.frame.e_other)
    assert not isinstance(gmap, Failed), gmap
    return labels, truth, gmap


@pytest.mark.parametrize("kind", ["box", "rectified", "unequal"])
@pytest.mark.parametrize("view", [0, 1])
def test_gamma_map_measures_the_true_relative_affine_structure(kind, view):
    """Finite epipoles (polar lines) and one at infinity (rectified: parallel lines), both views."""
    labels, truth, gmap = _measured(kind, view)
    sure = gmap.confidence >= 0.5
    obj, plane = labels == -2, labels == 0
    assert sure[obj].mean() > 0.4 and sure[plane].mean() > 0.5
    rel = np.abs(gmap.gamma - truth)[sure & obj] / np.nanmax(truth[obj])
    assert np.median(rel) < 0.04 and np.percentile(rel, 80) < 0.1
    # the plane stays put: its parallax is below a pixel nearly everywhere it is measured
    assert np.percentile(np.abs(gmap.parallax_px[sure & plane]), 99) < 1.5


def test_off_plane_pixels_are_the_objects():
    labels, _, gmap = _measured("two_boxes", 0)
    off = gmap.off_plane(1.5)
    assert off[labels == 0].mean() < 0.01          # few false alarms on the floor
    assert off[labels == -2].mean() > 0.4          # most of the boxes (feet have little parallax)


def test_occluder_sheet_keeps_the_objects_and_drops_specks():
    labels, _, gmap = _measured("box", 0)
    occ, gamma = occluder_sheet(gmap, 1.5, 0.0, min_area_px=40)
    grid = gmap.grid
    xi, yi = np.rint(grid.map_x[occ]).astype(int), np.rint(grid.map_y[occ]).astype(int)
    inside = (xi >= 0) & (xi < SIZE[0]) & (yi >= 0) & (yi < SIZE[1])
    assert inside.all()
    assert (labels[yi, xi] == -2).mean() > 0.9       # the occluders are object pixels
    assert np.isfinite(gamma[occ]).all() and (gamma[occ] > 0).all()
    assert np.isnan(gamma[~occ]).all()
    tiny, _ = occluder_sheet(gmap, 1.5, 0.0, min_area_px=10 ** 6)
    assert not tiny.any()


def test_gap_filling_interpolates_along_a_line():
    labels, _, gmap = _measured("box", 0)
    plain, _ = occluder_sheet(gmap, 1.5, 0.0)
    filled, gamma = occluder_sheet(gmap, 1.5, 12.0)
    assert filled.sum() >= plain.sum()
    assert (gamma[filled] > 0).all()


def test_gamma_from_positions_inverts_the_warp():
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 300, (50, 2))
    gamma = rng.uniform(0, 0.5, 50)
    for e in (np.array([900.0, 120.0, 1.0]), np.array([-2.0, 0.3, 0.0])):
        wh = np.c_[xy, np.ones(50)] - gamma[:, None] * e
        np.testing.assert_allclose(gamma_from_positions(xy, wh[:, :2] / wh[:, 2:3], e), gamma, atol=1e-9)


def test_orient_epipole_makes_objects_stand_above_the_plane():
    scene = make_scene("box", 2, size=SIZE)
    geom, corr, _ = view_inputs(scene, 0)
    obj = corr.objects[0]
    xa, xb = obj.x_a[~obj.base], obj.x_b[~obj.base]
    e = geom.frame.e_other
    np.testing.assert_allclose(orient_epipole(geom.frame.H, -e, xa, xb), e)
    np.testing.assert_allclose(orient_epipole(geom.frame.H, e, xa, xb), e)
    plane = corr.planes[0]
    assert orient_epipole(geom.frame.H, e, plane.points_a, plane.points_b) is None   # no parallax
    assert orient_epipole(geom.frame.H, e, np.empty((0, 2)), np.empty((0, 2))) is None


def test_a_flat_scene_has_no_parallax():
    """The same image twice through the identity: every confident pixel is on the plane."""
    scene = make_scene("box", 1, size=SIZE)
    img = render_textured(scene, 0, seed=3)
    gmap = gamma_map(img, img, np.eye(3), np.array([5000.0, 40.0, 1.0]))
    assert not gmap.off_plane(1.5).any()
    occ, _ = occluder_sheet(gmap, 1.5, 0.0)
    assert not occ.any()


def test_an_image_too_small_for_epipolar_lines_fails_with_a_reason():
    img = np.full((1, 1, 3), 128, np.uint8)
    out = gamma_map(img, img, np.eye(3), np.array([50.0, 40.0, 1.0]))
    assert isinstance(out, Failed) and "epipolar lines" in out.reason


def test_downscaled_matching_keeps_gamma():
    """gamma is scale-free: matching at half size gives the same values at the input's pixels."""
    scene = make_scene("box", 1, size=SIZE)
    geom, _, _ = view_inputs(scene, 0)
    labels, truth = surface_gamma(scene, 0, geom)
    own, other = render_textured(scene, 0, seed=3), render_textured(scene, 1, seed=3)
    half = gamma_map(own, other, geom.frame.H, geom.frame.e_other, DenseParallaxOptions(max_side=160))
    assert half.gamma.shape == labels.shape and half.scale == pytest.approx(0.5)
    sure = (half.confidence >= 0.5) & (labels == -2)
    rel = np.abs(half.gamma - truth)[sure] / np.nanmax(truth[labels == -2])
    assert sure.sum() > 100 and np.median(rel) < 0.08


def test_pixel_maps_read_the_grid_back_at_each_pixel():
    """At half size, reading the grid's own gamma back through ``pixel_maps`` gives the map's
    gamma at the input's pixels (where both are measured, away from edges); the maps are kept
    per shape, and another shape gets its own."""
    import cv2

    scene = make_scene("box", 1, size=SIZE)
    geom, _, _ = view_inputs(scene, 0)
    own, other = render_textured(scene, 0, seed=3), render_textured(scene, 1, seed=3)
    half = gamma_map(own, other, geom.frame.H, geom.frame.e_other, DenseParallaxOptions(max_side=160))
    col, row = half.pixel_maps(half.gamma.shape)
    assert col.shape == half.gamma.shape and half.pixel_maps(half.gamma.shape)[0] is col
    back = cv2.remap(half.grid_gamma.astype(np.float32), col, row, cv2.INTER_NEAREST, borderValue=np.nan)
    both = np.isfinite(back) & np.isfinite(half.gamma) & (half.confidence >= 0.5)
    assert both.sum() > 100
    assert np.median(np.abs(back - half.gamma)[both]) < 0.05 * np.nanmax(np.abs(half.gamma[both]))
    assert half.pixel_maps((10, 12))[0].shape == (10, 12)


def test_options_are_checked():
    with pytest.raises(ValueError, match="block_size"):
        DenseParallaxOptions(block_size=4)
    with pytest.raises(ValueError):
        DenseParallaxOptions(max_side=10)
    with pytest.raises(ValueError):
        DenseParallaxOptions(min_parallax_px=0.0)


def test_matches_set_the_search_range():
    scene = make_scene("box", 1, size=SIZE)
    geom, _, _ = view_inputs(scene, 0)
    corr = correspondences(scene)
    obj = corr.objects[0]
    own, other = render_textured(scene, 0, seed=3), render_textured(scene, 1, seed=3)
    ok = np.isfinite(obj.x_a).all(1) & np.isfinite(obj.x_b).all(1)
    with_matches = gamma_map(own, other, geom.frame.H, geom.frame.e_other, matches=(obj.x_a[ok], obj.x_b[ok]))
    without = gamma_map(own, other, geom.frame.H, geom.frame.e_other)
    assert with_matches.max_parallax_px < without.max_parallax_px


# --- flat faces of the gamma map ----------------------------------------------------------


def _synthetic_map(gamma: np.ndarray, confidence: np.ndarray) -> GammaMap:
    """A GammaMap holding ``gamma`` (parallax = gamma * 400 px), for the face fits alone."""
    return GammaMap(gamma.astype(np.float32), (gamma * 400.0).astype(np.float32), confidence.astype(np.float32),
                    np.array([1.0, 0.0, 0.0]), 100.0, None, None, None, None, 1.0)


def test_gamma_faces_split_a_two_faced_field_into_its_planes():
    """Two affine pieces meeting along a crease, with noise and 5 % wild samples: two faces,
    each with its plane's coefficients, and each point's gamma taken from its own face."""
    from detectors.parallax import gamma_at_points, gamma_faces

    h, w = 120, 160
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    left, right = np.array([0.0008, -0.0010, 0.20]), np.array([-0.0012, -0.0010, 0.34])
    truth = np.where(xs < 70, left[0] * xs + left[1] * ys + left[2], right[0] * xs + right[1] * ys + right[2])
    rng = np.random.default_rng(0)
    gamma = truth + rng.normal(0, 0.0003, truth.shape)
    wild = rng.random(truth.shape) < 0.05
    gamma[wild] = rng.uniform(0, 0.4, wild.sum())
    mask = np.zeros((h, w), bool)
    mask[10:110, 10:150] = True
    faces = gamma_faces(_synthetic_map(gamma, np.ones((h, w))), mask)
    assert len(faces) >= 2
    found = sorted(faces[:2], key=lambda f: f.xy[:, 0].mean())
    np.testing.assert_allclose(found[0].coef[:2], left[:2], atol=5e-5)
    np.testing.assert_allclose(found[1].coef[:2], right[:2], atol=5e-5)
    # the mask's corners: each on its own face, extrapolated past the outline margin
    corners = np.array([[10.0, 10.0], [10.0, 109.0], [149.0, 10.0], [149.0, 109.0]])
    got = gamma_at_points(faces, corners, radius_px=30.0)
    want = np.where(corners[:, 0] < 70, corners @ left[:2] + left[2], corners @ right[:2] + right[2])
    np.testing.assert_allclose(got, want, atol=0.002)


def test_gamma_faces_need_confident_samples():
    from detectors.parallax import gamma_at_points, gamma_faces

    h, w = 60, 80
    mask = np.zeros((h, w), bool)
    mask[10:50, 10:70] = True
    unsure = _synthetic_map(np.full((h, w), 0.1), np.zeros((h, w)))   # a plain face: nothing matched
    assert gamma_faces(unsure, mask) == []
    assert np.isnan(gamma_at_points([], np.array([[20.0, 20.0]]), 30.0)).all()


def test_silhouette_corners_get_their_true_gamma_from_the_measured_faces():
    """A ray-cast textured box: the faces of its measured gamma map, evaluated at the box's
    corners that the view sees on its outline, give the corners' true gamma to a few per cent."""
    from detectors.parallax import gamma_at_points, gamma_faces
    from shadow.epipolar import relative_affine_structure

    scene = make_scene("box", 4, size=(640, 480))
    geom, _, _ = view_inputs(scene, 0)
    labels, _ = surface_gamma(scene, 0, geom)
    own, other = render_textured(scene, 0, seed=5), render_textured(scene, 1, seed=5)
    gmap = gamma_map(own, other, geom.frame.H, geom.frame.e_other)
    faces = gamma_faces(gmap, labels == -2)
    assert len(faces) >= 2
    corners = scene.objects[0].vertices
    x_a, x_b = scene.cameras[0].project(corners), scene.cameras[1].project(corners)
    truth = relative_affine_structure(geom.frame.H, geom.frame.e_other, x_a, x_b)
    top = corners[:, 2] > 0
    got = gamma_at_points(faces, x_a[top], radius_px=25.0)
    known = np.isfinite(got)
    assert known.sum() >= 3
    rel = np.abs(got[known] - truth[top][known]) / truth[top].max()
    assert np.median(rel) < 0.03 and rel.max() < 0.1
