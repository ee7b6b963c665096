"""Marker detection and corner refinement against exact synthetic and rendered truth."""

from __future__ import annotations

import json

import cv2
import det_synth as syn
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from detectors.markers import (
    MarkerOptions,
    detect_markers,
    group_markers_by_plane,
    marker_correspondences,
    plane_from_markers,
    refine_corners_lines,
    srgb_to_linear,
)
from detectors.types import Markers
from shadow.failure import Failed


def _mean_error(refinement: str, seeds=range(4), noise: float = 0.01) -> float:
    errs = []
    for seed in seeds:
        img, truth = syn.marker_image(syn.marker_homography(seed), noise=noise, seed=seed)
        found = detect_markers(img, MarkerOptions(dictionary="DICT_4X4_50", refinement=refinement))
        assert found and list(found.ids) == [3]
        errs.append(np.linalg.norm(found.corners[0] - truth, axis=1))
    return float(np.mean(errs))


def test_line_refinement_removes_the_inward_bias_on_synthetic_markers():
    """Box-filtered, sRGB-encoded, noisy markers: OpenCV's subpix sits ~0.4 px off, line fits ~0.02 px."""
    lines = _mean_error("lines")
    subpix = _mean_error("subpix")
    assert lines < 0.05
    assert subpix > 0.25


def test_apriltag_refinement_is_shifted_to_pixel_centres():
    """CORNER_REFINE_APRILTAG reports pixel-edge coordinates: after the -0.5 shift the mean offset is small."""
    offsets = []
    for seed in range(4):
        img, truth = syn.marker_image(syn.marker_homography(seed))
        found = detect_markers(img, MarkerOptions(dictionary="DICT_4X4_50", refinement="apriltag"))
        offsets.append((found.corners[0] - truth).mean(axis=0))
    assert np.all(np.abs(np.mean(offsets, axis=0)) < 0.15)


@pytest.mark.parametrize("dictionary,expected", [("DICT_4X4_50", "DICT_4X4_50"), ("DICT_5X5_100", "DICT_5X5_50"),
                                                 ("DICT_APRILTAG_36h11", "DICT_APRILTAG_36h11")])
def test_auto_dictionary_finds_the_family(dictionary, expected):
    img, truth = syn.marker_image(syn.marker_homography(1), marker_id=7, dictionary=dictionary)
    found = detect_markers(img)
    assert found.dictionary == expected
    assert list(found.ids) == [7]
    assert np.abs(found.corners[0] - truth).max() < 0.1


def test_blank_image_fails_with_reason():
    result = detect_markers(np.full((120, 160), 200, np.uint8), MarkerOptions(dictionary="DICT_4X4_50"))
    assert isinstance(result, Failed) and not result
    assert "no markers of DICT_4X4_50" in result.reason


@pytest.mark.parametrize("bad,match", [(dict(dictionary="DICT_3X3_1"), "DICT_4X4_50"),
                                       (dict(refinement="magic"), "lines"),
                                       (dict(candidates=("DICT_9X9",)), "candidates")])
def test_bad_marker_options_raise(bad, match):
    with pytest.raises(ValueError, match=match):
        MarkerOptions(**bad)


def test_srgb_linearisation_matches_the_standard():
    assert srgb_to_linear(np.array([0, 10, 128, 255], np.uint8)) == pytest.approx(
        [0.0, 10 / 255 / 12.92, ((128 / 255 + 0.055) / 1.055) ** 2.4, 1.0], rel=1e-5)


def _bundled_errors(name: str, refinement: str) -> np.ndarray:
    """Corner errors (px) of every detected marker in both views against the projected 3D corners."""
    scene = syn.scene_json(name)
    path = syn.scene_or_skip(name)
    truth = {m["id"]: np.array(m["corners_3d"]) for m in scene["markers"]}
    errs = []
    for view in "ab":
        found = detect_markers(cv2.imread(str(path / f"{view}.png")), MarkerOptions(refinement=refinement))
        assert found, found
        assert found.dictionary == "DICT_4X4_50"
        for i, corners in zip(found.ids, found.corners):
            errs.append(np.linalg.norm(corners - syn.project(*syn.scene_camera(scene, view), truth[i]), axis=1))
    return np.concatenate(errs)


def test_box_markers_corner_bias_before_and_after_line_refinement():
    """Measured 2026-12-14 on 32 corners: subpix 0.57 px mean (1.24 max), apriltag 0.36, lines 0.028 (0.07 max)."""
    lines = _bundled_errors("box_markers", "lines")
    subpix = _bundled_errors("box_markers", "subpix")
    assert len(lines) >= 24
    assert lines.mean() < 0.05
    assert lines.max() < 0.15
    assert subpix.mean() > 0.3


# Undegraded renders; measured mean/max (px): curved 0.027/0.10, multi_objects 0.026/0.10,
# room_corner 0.064/0.24, slab 0.046/0.15, unequal_heights 0.035/0.11. (`hard` is blurred and
# JPEG-compressed after sRGB encoding, so the linear-light edge model does not hold: 0.66/2.55.)
@pytest.mark.parametrize("name", ["curved", "multi_objects", "room_corner", "slab", "unequal_heights"])
def test_line_refinement_on_the_other_marker_scenes(name):
    lines = _bundled_errors(name, "lines")
    assert lines.mean() < 0.1
    assert lines.max() < 0.35


def test_box_markers_correspondences_agree_with_the_oracle_points():
    path = syn.scene_or_skip("box_markers")
    if not (path / "points.json").is_file():
        pytest.skip("box_markers/points.json is absent")
    oracle = {p["id"]: p for p in json.loads((path / "points.json").read_text())["planes"]}["ground"]["points"]
    ma, mb = (detect_markers(cv2.imread(str(path / f"{v}.png"))) for v in "ab")
    names, xy_a, xy_b = marker_correspondences(ma, mb)
    assert len(names) >= 12
    for name, pa, pb in zip(names, xy_a, xy_b):
        assert np.linalg.norm(pa - oracle["a"][name]) < 0.25
        assert np.linalg.norm(pb - oracle["b"][name]) < 0.25


@settings(max_examples=12, deadline=None, derandomize=True)
@given(cx=st.floats(52, 68), cy=st.floats(52, 68), half=st.floats(18, 28), angle=st.floats(0, np.pi / 2),
       start=st.tuples(st.floats(-0.8, 0.8), st.floats(-0.8, 0.8)))
def test_line_refinement_is_exact_on_a_box_filtered_square(cx, cy, half, angle, start):
    """A dark square, box-filtered in linear light (area coverage by x16 supersampling): the meets of
    the fitted edge lines sit on the true corners from any start within a pixel. The supersampling
    itself places an axis-aligned edge only to 1/16 px, hence the 0.07 px bound."""
    c, s = np.cos(angle), np.sin(angle)
    truth = np.array([[-half, -half], [half, -half], [half, half], [-half, half]]) @ np.array([[c, -s], [s, c]]).T
    truth = truth + [cx, cy]
    S = 16
    xs = (np.arange(120 * S) + 0.5) / S - 0.5
    X, Y = np.meshgrid(xs, xs)
    u, v = (X - cx) * c + (Y - cy) * s, -(X - cx) * s + (Y - cy) * c
    hi = np.where((np.abs(u) < half) & (np.abs(v) < half), 0.035, 0.8)
    linear = hi.reshape(120, S, 120, S).mean(axis=(1, 3)).astype(np.float32)
    refined = refine_corners_lines(linear, truth + np.array(start), bits=4)
    assert np.abs(refined - truth).max() < 0.07


def test_plane_from_markers_uses_the_shared_corners():
    img, truth = syn.marker_image(syn.marker_homography(2), marker_id=5)
    found = detect_markers(img, MarkerOptions(dictionary="DICT_4X4_50"))
    plane = plane_from_markers(found, found, "ground")
    assert plane.point_ids == ("m5_0", "m5_1", "m5_2", "m5_3")
    assert np.abs(plane.points_a - truth).max() < 0.05
    assert isinstance(plane_from_markers(found, found, ids=(9,)), Failed)


def _square_markers(r, centres_3d, axes, size=0.2, noise=0.0, rng=None):
    """Markers of ids 0.. whose corners are projected 3D squares (centre, two in-plane unit axes)."""
    corners = {v: [] for v in "ab"}
    for c, (u, w) in zip(centres_3d, axes):
        X = np.array([c + size / 2 * (su * u + sw * w) for su, sw in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
        for v, cam in (("a", r.cam_a), ("b", r.cam_b)):
            xy = syn.project(*cam, X)
            corners[v].append(xy + (noise * rng.standard_normal(xy.shape) if noise else 0.0))
    ids = np.arange(len(centres_3d))
    return (Markers(ids, np.array(corners["a"]), "DICT_4X4_50"), Markers(ids, np.array(corners["b"]), "DICT_4X4_50"))


def test_markers_group_by_plane_on_a_physical_two_plane_rig(rng):
    """Four markers on the ground z = 0, three on a wall y = 1.2 (noise 0.05 px, like the line fits)."""
    r = syn.rig((640, 480))
    ex, ey, ez = np.eye(3)
    ground = [np.array([x, y, 0.0]) for x, y in ((-0.8, -0.6), (0.7, -0.5), (-0.5, 0.4), (0.6, 0.5))]
    wall = [np.array([x, 1.2, z]) for x, z in ((-0.7, 0.5), (0.0, 0.9), (0.7, 0.4))]
    ma, mb = _square_markers(r, ground + wall, [(ex, ey)] * 4 + [(ex, ez)] * 3, noise=0.05, rng=rng)
    assert group_markers_by_plane(ma, mb) == [(0, 1, 2, 3), (4, 5, 6)]


@pytest.mark.parametrize("name", ["room_corner", "slab", "box_markers"])
def test_markers_group_by_plane_on_bundled_scenes(name):
    path = syn.scene_or_skip(name)
    plane_of = {m["id"]: m["plane"] for m in syn.scene_json(name)["markers"]}
    ma, mb = (detect_markers(cv2.imread(str(path / f"{v}.png"))) for v in "ab")
    groups = group_markers_by_plane(ma, mb)
    truth: dict[str, list[int]] = {}
    for i in sorted(set(ma.ids) & set(mb.ids)):
        truth.setdefault(plane_of[int(i)], []).append(int(i))
    assert sorted(groups) == sorted(tuple(v) for v in truth.values())


def test_one_multi_dictionary_pass_finds_what_a_detector_per_dictionary_finds():
    from detectors.features import to_gray
    from detectors.markers import _CV_REFINE, AUTO_DICTIONARIES, _detect
    from pipeline.scenes import load_scene

    gray = to_gray(load_scene("room_corner").load_images()[0])
    together = _detect(gray, AUTO_DICTIONARIES, "subpix")
    for name in ("DICT_4X4_1000", "DICT_5X5_1000"):
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = _CV_REFINE["subpix"]
        alone = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)), params)
        corners, ids, _ = alone.detectMarkers(gray)
        ids = np.zeros(0, int) if ids is None else ids.ravel()
        order = np.argsort(ids)
        assert np.array_equal(together[name][0], ids[order])
        if len(ids):
            assert np.allclose(together[name][1], np.asarray(corners, float).reshape(-1, 4, 2)[order], atol=1e-4)
    assert len(together["DICT_4X4_1000"][0]) >= 5


def test_markers_without_the_multi_dictionary_call(monkeypatch):
    """OpenCV before 4.12 has no detectMarkersMultiDict: one detector per dictionary, the same result."""
    from detectors import markers
    from detectors.features import to_gray
    from pipeline.scenes import load_scene

    gray = to_gray(load_scene("room_corner").load_images()[0])
    together = markers._detect(gray, markers.AUTO_DICTIONARIES, "subpix")
    real = cv2.aruco.ArucoDetector

    class OldDetector:  # only what OpenCV 4.9 has
        def __init__(self, dictionary, params):
            self._detector = real(dictionary, params)

        def detectMarkers(self, image):
            return self._detector.detectMarkers(image)

    monkeypatch.setattr(cv2.aruco, "ArucoDetector", OldDetector)
    alone = markers._detect(gray, markers.AUTO_DICTIONARIES, "subpix")
    assert together.keys() == alone.keys()
    for name in together:
        assert np.array_equal(together[name][0], alone[name][0])
        assert np.allclose(together[name][1], alone[name][1])


def test_srgb_lookup_equals_the_curve_on_every_level():
    from detectors.markers import _srgb_curve

    levels = np.arange(256, dtype=np.uint8).reshape(16, 16)
    assert np.array_equal(srgb_to_linear(levels), _srgb_curve(levels))
    assert srgb_to_linear(levels).dtype == np.float32
    assert np.array_equal(srgb_to_linear(levels.astype(np.uint16)), _srgb_curve(levels))


@pytest.mark.parametrize("n", [1, 2, 5, 6])
def test_short_median_is_numpys(n, rng):
    from detectors.markers import _median

    x = rng.standard_normal(n)
    assert _median(x) == np.median(x)


def _squeezed_marker(img: np.ndarray, marker_id: int, x: int, y: int, w: int, h: int) -> None:
    """Draw a DICT_4X4_50 marker squeezed to w x h px (a marker seen at a grazing angle, or a
    marker-like patch of texture) onto a white image, in place."""
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    img[y:y + h, x:x + w] = cv2.resize(cv2.aruco.generateImageMarker(d, marker_id, 48), (w, h),
                                       interpolation=cv2.INTER_AREA)


@pytest.mark.parametrize("w,h", [(6, 24), (8, 36), (10, 48)])
def test_a_marker_too_thin_for_its_edge_profiles_is_rejected_not_a_crash(w, h):
    """OpenCV decodes an 8 x 36 px squeezed marker (1.3 px modules across); its short sides are
    shorter than the line refinement's profile margins, which used to reach ``cv2.remap`` with an
    empty map (an internal error of the automatic run on a real photo). Such a quad is a false
    marker for the run: rejected, with a reason."""
    img = np.full((120, 120), 255, np.uint8)
    _squeezed_marker(img, 3, 30, 30, w, h)
    raw = detect_markers(img, MarkerOptions(dictionary="DICT_4X4_50", refinement="subpix"))
    assert raw and list(raw.ids) == [3]  # OpenCV does find it
    found = detect_markers(img, MarkerOptions(dictionary="DICT_4X4_50"))
    assert isinstance(found, Failed) and "too small" in found.reason
    assert isinstance(detect_markers(np.ascontiguousarray(img.T), MarkerOptions(dictionary="DICT_4X4_50")), Failed)


def test_a_thin_false_marker_beside_a_real_one_is_left_out():
    img = np.full((120, 200), 255, np.uint8)
    _squeezed_marker(img, 3, 30, 30, 8, 36)
    _squeezed_marker(img, 7, 100, 30, 60, 60)
    assert list(detect_markers(img, MarkerOptions(dictionary="DICT_4X4_50", refinement="subpix")).ids) == [3, 7]
    found = detect_markers(img, MarkerOptions(dictionary="DICT_4X4_50"))
    assert found and list(found.ids) == [7]


def test_line_refinement_of_a_tiny_or_degenerate_quad_keeps_its_corners():
    linear = np.ones((40, 40), np.float32)
    tiny = np.array([[10.0, 10.0], [13.0, 10.0], [13.0, 13.0], [10.0, 13.0]])
    assert np.array_equal(refine_corners_lines(linear, tiny), tiny)
    degenerate = np.array([[10.0, 10.0], [10.0, 10.0], [30.0, 30.0], [10.0, 30.0]])
    assert np.array_equal(refine_corners_lines(linear, degenerate), degenerate)


def test_a_false_marker_in_a_real_photo_is_rejected_not_a_crash():
    """skimage's rocket photo under a mild perspective warp: OpenCV decodes a 55 x 8 px sliver of
    it as DICT_ARUCO_ORIGINAL id 0, which used to crash the line refinement (``cv2.remap`` on an
    empty map) and with it the automatic run on this pair."""
    skimage_data = pytest.importorskip("skimage.data")
    photo = np.ascontiguousarray(skimage_data.rocket()[..., ::-1])   # BGR, as cv2.imread gives it
    h, w = photo.shape[:2]
    src = np.float32([[0, 0], [w, 0], [w, h], [0, h]])
    dst = src + np.float32([[23.4, 15.8], [1.2, -11.0], [-34.3, -6.0], [-7.0, -23.3]])
    warped = cv2.warpPerspective(photo, cv2.getPerspectiveTransform(src, dst), (w, h), borderMode=cv2.BORDER_REFLECT)
    raw = detect_markers(warped, MarkerOptions(refinement="subpix"))
    assert raw and raw.dictionary == "DICT_ARUCO_ORIGINAL" and list(raw.ids) == [0]
    sides = np.linalg.norm(raw.corners[0] - np.roll(raw.corners[0], -1, axis=0), axis=1)
    assert sides.min() < 10 < 50 < sides.max()
    found = detect_markers(warped)
    assert isinstance(found, Failed) and "too small" in found.reason
