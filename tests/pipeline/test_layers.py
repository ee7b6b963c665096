"""Object layers: homographies that fit a solid seen over a small range of depths, not a plane,
and the objects modelled from them (Middlebury's motorcycle)."""

import numpy as np
import pytest

from detectors.regions import _with_layer_objects
from detectors.robust import MultiPlaneOptions
from detectors.silhouettes import outline_on_lines, outline_polygons, pair_objects
from pipeline.planes import FoundPlane, split_layers
from shadow.projective import signed_area, triangulate_polygon

LAYER_SPREAD = MultiPlaneOptions().layer_spread


def _plane(name: str, noise_px: float, markers: int = 0, n: int = 200, seed: int = 0) -> FoundPlane:
    rng = np.random.default_rng(seed)
    xa = rng.uniform(0, 500, (n, 2))
    H = np.array([[1.0, 0.02, -20.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    xb = xa @ H[:2, :2].T + H[:2, 2] + rng.normal(0, noise_px, (n, 2))
    return FoundPlane(name, H, tuple(f"f{i}" for i in range(n)), xa, xb, markers, n)


def test_a_fit_with_residuals_far_wider_than_the_tightest_planes_is_a_layer():
    floor, solid = _plane("floor", 0.2), _plane("solid", 0.2 * LAYER_SPREAD * 1.5, seed=1)
    planes, layers = split_layers([solid, floor])
    assert [p.id for p in planes] == ["floor"] and [p.id for p in layers] == ["solid"]
    assert solid.residual_px > LAYER_SPREAD * floor.residual_px


def test_planes_of_similar_noise_markers_and_a_lone_fit_stay_planes():
    a, b = _plane("a", 0.2), _plane("b", 0.3, seed=1)
    assert split_layers([a, b]) == ([a, b], [])
    loose_markers = _plane("markers 1,2", 2.0, markers=2, seed=2)
    assert split_layers([a, loose_markers]) == ([a, loose_markers], [])
    lone = _plane("lone", 2.0)
    assert split_layers([lone]) == ([lone], [])
    # below layer_min_px a fit is a plane however tight the other is
    assert split_layers([_plane("t", 0.01), b])[1] == []


def test_layer_objects_are_added_over_the_other_objects_as_one_label_each():
    labels = np.zeros((20, 60), np.int32)
    labels[2:8, 2:10] = 1
    moto = np.zeros(labels.shape, bool)
    moto[2:18, 20:30] = moto[2:18, 40:58] = True      # two pieces, one object
    shelves = np.zeros(labels.shape, bool)
    shelves[5:7, 5:9] = True                          # over part of object 1
    out = _with_layer_objects(labels, [moto, np.zeros_like(moto), shelves])
    assert len(np.unique(out[moto])) == 1 and out[10, 25] == 1     # the largest first
    assert out[6, 6] != out[3, 3] and out[3, 3] > 0 and out.max() == 3


def test_outline_on_lines_takes_the_crossing_nearest_the_prediction():
    square = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    lines = np.array([[0.0, 1.0, -4.0], [0.0, 1.0, -4.0], [0.0, 1.0, -40.0]])   # y = 4, y = 4, y = 40
    near = np.array([[9.0, 4.5], [-1.0, 3.0], [5.0, 41.0]])
    out = outline_on_lines(square, lines, near, reach_px=3.0)
    np.testing.assert_allclose(out[:2], [[10.0, 4.0], [0.0, 4.0]])
    np.testing.assert_allclose(out[2], near[2])   # no crossing within reach: the prediction


def test_outline_on_lines_searches_every_piece():
    left = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    right = left + [30.0, 0.0]
    out = outline_on_lines([left, right], np.array([[0.0, 1.0, -5.0]]), np.array([[29.0, 5.0]]), reach_px=3.0)
    np.testing.assert_allclose(out, [[30.0, 5.0]])


def _area_of(poly: np.ndarray, tris: np.ndarray) -> float:
    return sum(abs(signed_area(poly[list(t)])) for t in tris)


def test_triangulation_covers_a_notched_polygon_exactly_once():
    """A comb (three teeth): every triangle inside, their areas add up to the polygon's, V - 2 of them."""
    comb = np.array([[0, 0], [30, 0], [30, 20], [25, 20], [25, 5], [18, 5], [18, 20], [12, 20], [12, 5],
                     [5, 5], [5, 20], [0, 20]], float)
    for poly in (comb, comb[::-1]):
        tris = triangulate_polygon(poly)
        assert len(tris) == len(poly) - 2
        assert _area_of(poly, tris) == pytest.approx(abs(signed_area(poly)))
        centroids = poly[tris].mean(axis=1).astype(np.float32)
        contour = poly.astype(np.float32).reshape(-1, 1, 2)
        import cv2
        assert all(cv2.pointPolygonTest(contour, (float(x), float(y)), False) > 0 for x, y in centroids)


def test_outline_polygons_keep_each_large_piece_and_drop_specks():
    mask = np.zeros((60, 100), bool)
    mask[5:55, 5:45] = True
    mask[20:55, 20:30] = False          # a notch: the outline is not convex
    mask[10:40, 60:90] = True            # a second piece
    mask[2:4, 95:97] = True              # a speck
    pieces = outline_polygons(mask, 1.0, min_area=50)
    assert len(pieces) == 2
    assert all(signed_area(p) > 0 for p in pieces)
    area = [abs(signed_area(p)) for p in pieces]
    assert area[0] == pytest.approx(40 * 50 - 10 * 35, rel=0.08) and area[1] == pytest.approx(30 * 30, rel=0.08)


def test_objects_pair_by_iou_not_by_the_smaller_ones_cover():
    """A small object of B inside the transfer of a large object of A covers itself entirely;
    the large object of B is still the large one's partner (Middlebury: by the smaller one's
    cover, the motorcycle pairs with a sink on the shelf behind it)."""
    la = np.zeros((100, 100), np.int32)
    la[20:80, 10:90] = 1
    lb = np.zeros_like(la)
    lb[25:85, 15:95] = 1        # the same object, shifted
    lb[22:30, 12:20] = 2        # something small inside A's transfer
    assert pair_objects(la, lb, np.eye(3)) == [(1, 1)]


@pytest.fixture(scope="module")
def motorcycle():
    try:
        from pipeline.scenes import load_middlebury
        return load_middlebury()
    except Exception as exc:  # pragma: no cover - depends on scikit-image's data files
        pytest.skip(f"stereo_motorcycle unavailable: {exc}")


def test_the_motorcycle_pair_gives_its_floor_and_the_motorcycle_as_a_layer(motorcycle):
    """Default settings: the floor within 1 px on the truth floor pixels, and the dominant
    homography (the motorcycle, nearly parallel to the image) recognised as a layer."""
    from pipeline.config import resolve
    from pipeline.detection import Detection
    from pipeline.evaluate import score_homography
    from pipeline.planes import find_planes

    a, b = (np.ascontiguousarray(im[..., ::-1]) for im in motorcycle.images)
    planes, layers = find_planes(a, b, resolve("balanced"), Detection())
    assert len(planes) == 1 and len(layers) >= 1      # the shelves behind are a second layer
    err = score_homography(planes[0].H_ab, motorcycle.planes[0].homography_ab, motorcycle.truth.plane_id_a == 0)
    assert err["median"] < 1.0
    disp = motorcycle.meta["disparity"]
    largest = max(layers, key=lambda p: p.matches)
    xi, yi = np.rint(largest.x_a).astype(int).T
    assert np.median(disp[yi, xi]) > 40    # the motorcycle's disparities are 42-58 px, the floor's 9-52


def test_the_motorcycle_run_models_it_as_a_sheet_and_shades_the_floor_beside_its_wheels(motorcycle, tmp_path):
    """The whole automatic run on the real pair: it succeeds, the motorcycle is a layer object
    triangulated from its outline, and the shadow on the truth floor pixels overlaps the
    disparity truth (bench/middlebury.py; BENCHMARKS.md §7d gives the numbers)."""
    import importlib.util
    import sys
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("middlebury", Path(__file__).resolve().parents[2] / "bench" / "middlebury.py")
    mb = importlib.util.module_from_spec(spec)
    sys.modules["middlebury"] = mb
    spec.loader.exec_module(mb)
    row = mb.run([], tmp_path / "run", lights=32)
    assert "failed" not in row, row.get("failed")
    assert row["floor_median_px"] < 1.0
    bike = max(row["objects"], key=lambda o: o["vertices"])
    # V - 2 triangles per simple piece; a self-touching outline may lose a few
    assert bike.get("layer") and bike["triangles"] >= 0.9 * (bike["vertices"] - 2 * bike["pieces"])
    assert row["iou_shadow"] > 0.4       # about 0.5 (BENCHMARKS.md §7d: 0.486 with 64 lights)


def test_an_unreliable_face_corner_epipole_falls_back_to_the_off_plane_matches(motorcycle, monkeypatch):
    """Face corners that agree on an epipole the silhouettes do not touch (as the motorcycle's
    colour patches do) do not stop the run when the objects' descriptor matches give one:
    it is used with a warning. The pair is rectified, so the true epipole is at infinity along x."""
    import types

    from detectors.silhouettes import pair_objects
    from pipeline import objects
    from pipeline.config import resolve
    from pipeline.detection import Detection
    from pipeline.planes import find_planes

    a, b = (np.ascontiguousarray(im[..., ::-1]) for im in motorcycle.images)
    cfg, det = resolve("balanced"), Detection()
    planes, layers = find_planes(a, b, cfg, det)
    la, lb, _ = objects.find_objects(a, b, planes, cfg, det, layers)
    regions = objects.object_regions(la, lb, pair_objects(la, lb, planes[0].H_ab))
    wrong = types.SimpleNamespace(support=19, rival_support=0, hypotheses=100, tangency_px=float("inf"),
                                  tie_margin_px=float("inf"), chosen=[], e_b=np.array([0.0, 1.0, 0.0]), reason="")
    monkeypatch.setattr(objects, "epipole_from_faces", lambda *args, **kw: wrong)
    e_b = objects.find_epipole(a, b, planes, 0, (la, lb), regions, [], cfg, det)
    assert det.epipole["source"] == "off-plane matches"
    assert any("face corners' was unreliable" in w for w in det.warnings)
    centre = np.array([a.shape[1] / 2, a.shape[0] / 2])
    towards = e_b[:2] - centre * e_b[2]              # the epipolar direction at the image centre
    assert np.degrees(np.arctan2(abs(towards[1]), abs(towards[0]))) < 2.0   # measured 0.8 degrees


def _plane_and_layer(n_plane: int, n_layer: int, seed: int = 3):
    """Matches of a tight plane and of a solid fitted loosely by a homography that is no homology
    partner of the plane's (eigenvalues 1.15, 0.85 and 1 of layer_H^-1 plane_H)."""
    from detectors.types import Matches

    rng = np.random.default_rng(seed)
    layer_H = np.array([[1.0, 0.0, -45.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    plane_H = layer_H @ np.array([[1.15, 0.03, 10.0], [0.0, 0.85, 20.0], [0.0, 0.0, 1.0]])

    def mapped(H, x):
        y = np.c_[x, np.ones(len(x))] @ H.T
        return y[:, :2] / y[:, 2:]

    floor = rng.uniform([0, 300], [640, 480], (n_plane, 2))
    solid = rng.uniform([100, 50], [540, 300], (n_layer, 2))
    angle, radius = rng.uniform(0, 2 * np.pi, n_layer), 1.7 * np.sqrt(rng.uniform(0, 1, n_layer))
    xb = np.vstack([mapped(plane_H, floor) + rng.normal(0, 0.2, (n_plane, 2)),
                    mapped(layer_H, solid) + np.c_[np.cos(angle), np.sin(angle)] * radius[:, None]])
    xa = np.vstack([floor, solid])
    return Matches(xa, xb, np.zeros(len(xa)), np.arange(len(xa)), np.arange(len(xa)))


@pytest.mark.parametrize("n_plane, n_layer", [(250, 500), (600, 300)])
def test_a_plane_and_a_layer_are_both_kept_whichever_is_larger(n_plane, n_layer):
    """Sequential fitting with a plane and a layer that are no homology partners: neither is
    thrown away as a repeated-texture copy of the other, whichever is larger (with the layer
    larger, the plane has 250 matches). The plane comes first (a tight search inside a loose
    consensus finds it), the layer after it."""
    from detectors.robust import HomographyOptions, fit_planes, is_layer

    fits = fit_planes(_plane_and_layer(n_plane, n_layer),
                      MultiPlaneOptions(homography=HomographyOptions(min_inliers=30), max_planes=2))
    spreads = [f.spread_px for f in fits]
    assert len(fits) == 2 and not fits.repeated.any()
    assert not is_layer(spreads[0], min(spreads)) and is_layer(spreads[1], min(spreads))
    assert fits[0].inliers[:n_plane].mean() > 0.95 and fits[1].inliers[n_plane:].mean() > 0.8
