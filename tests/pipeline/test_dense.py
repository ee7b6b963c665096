"""The dense step of the automatic run (pipeline.dense) and the sheet objects it hands the core."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from detectors.epipole import epipolar_distance_px
from detectors.options import DenseParallaxOptions
from pipeline.dense import sheet_object
from pipeline.points_io import parse_points, points_document
from pipeline.synthetic import correspondences, make_scene, render_textured, surface_gamma, view_inputs
from shadow.epipolar import relative_affine_structure
from shadow.failure import Failed
from shadow.scene import Correspondences, lift_objects, solve_view


def _textured_pair(kind: str = "box", size=(320, 240)):
    scene = make_scene(kind, 1, size=size)
    geom, corr, _ = view_inputs(scene, 0)
    imgs = render_textured(scene, 0, seed=3), render_textured(scene, 1, seed=3)
    obj = corr.objects[0]
    ok = np.isfinite(obj.x_a).all(1) & np.isfinite(obj.x_b).all(1)
    return scene, geom, corr, imgs, (obj.x_a[ok], obj.x_b[ok])


def test_sheet_points_are_true_matches_off_the_plane():
    """Each sheet point of A is matched in B where the scene point really is (gamma from the
    true geometry agrees), and stands above the plane."""
    scene, geom, corr, (a, b), matches = _textured_pair()
    labels, truth = surface_gamma(scene, 0, geom)
    sheet = sheet_object(a, b, geom.frame.H, -geom.frame.e_other, matches, labels == -2, DenseParallaxOptions())
    assert not isinstance(sheet, Failed), sheet
    assert not sheet.solid and not sheet.base.any() and len(sheet.vertex_ids) == 200
    gamma = relative_affine_structure(geom.frame.H, geom.frame.e_other, sheet.x_a, sheet.x_b)
    xi, yi = np.rint(sheet.x_a).astype(int).T
    on_object = labels[yi, xi] == -2
    assert on_object.mean() > 0.9
    rel = np.abs(gamma - truth[yi, xi])[on_object] / np.nanmax(truth)
    assert np.median(rel) < 0.05 and (gamma > 0).mean() > 0.95


def test_a_sheet_object_takes_part_in_the_geometry_and_casts_nothing():
    scene, geom, corr, (a, b), matches = _textured_pair()
    labels, _ = surface_gamma(scene, 0, geom)
    sheet = sheet_object(a, b, geom.frame.H, geom.frame.e_other, matches, labels == -2, DenseParallaxOptions())
    only_sheet = Correspondences(corr.planes, (sheet,))
    solved = solve_view(only_sheet, scene.height_ratio())
    e_true = geom.frame.e_other / np.linalg.norm(geom.frame.e_other)
    e = solved.frame.e_other / np.linalg.norm(solved.frame.e_other)
    assert abs(e @ e_true) > 0.999                      # the epipole, oriented the same way
    lifted, _ = lift_objects(solved, only_sheet)
    assert lifted[0].triangles.shape == (0, 3)


def test_plain_colours_are_refused_for_a_sheet():
    """A flat-shaded box gives the matcher nothing on its faces: the sheet would be its outline."""
    from pipeline.synthetic import render_flat

    scene = make_scene("box", 1, size=(320, 240))
    geom, corr, _ = view_inputs(scene, 0)
    labels, _ = surface_gamma(scene, 0, geom)
    a, b = render_flat(scene, 0), render_flat(scene, 1)
    obj = corr.objects[0]
    out = sheet_object(a, b, geom.frame.H, geom.frame.e_other, (obj.x_a, obj.x_b), labels == -2,
                       DenseParallaxOptions())
    assert isinstance(out, Failed) and ("objects' pixels" in out.reason or "cells off the plane" in out.reason)


def test_no_parallax_match_means_no_orientation():
    scene, geom, corr, (a, b), _ = _textured_pair()
    plane = corr.planes[0]
    out = sheet_object(a, b, geom.frame.H, geom.frame.e_other, (plane.points_a, plane.points_b),
                       np.zeros(a.shape[:2], bool), DenseParallaxOptions())
    assert isinstance(out, Failed) and "orient" in out.reason


def test_solid_false_survives_the_points_file():
    scene = make_scene("box", 0)
    corr = correspondences(scene)
    obj = corr.objects[0]
    from dataclasses import replace

    doc = points_document(Correspondences(corr.planes, (replace(obj, solid=False),)))
    assert doc["objects"][0]["solid"] is False
    back = parse_points(json.loads(json.dumps(doc)))
    assert back.correspondences.objects[0].solid is False
    assert "solid" not in points_document(corr)["objects"][0]
    doc["objects"][0]["solid"] = "no"
    with pytest.raises(Exception, match="solid"):
        parse_points(doc)


def test_the_motorcycle_is_shaded_by_its_sheet(tmp_path):
    """Middlebury's motorcycle: the layers are sheets the dense parallax measures better; with
    the sheet the any-shadow IoU against the disparity truth is 0.712 (BENCHMARKS.md §7d)."""
    from tests.conftest import script_module

    middlebury = script_module("bench/middlebury.py")
    row = middlebury.run([], tmp_path / "out", 64)
    assert row["iou_shadow"] > 0.6
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["detection"]["dense"]["used"] is True
    off = middlebury.run(["detect.dense.enabled=false"], tmp_path / "off", 64)
    assert row["iou_shadow"] > off["iou_shadow"] + 0.1


def test_polyhedra_alone_need_no_sheet(tmp_path):
    from pipeline.api import run_and_save
    from pipeline.config import resolve
    from pipeline.scenes import load_scene

    sc = load_scene("box_markers")
    result = run_and_save(sc.image_a_path, sc.image_b_path, tmp_path / "out", config=resolve())
    assert result.report["detection"]["dense"] == {"used": False,
                                                   "why": "every object found is a polyhedron (from its corners or its gamma)"}
    assert [o["model"] for o in result.report["detection"]["objects"]] == ["corners"]


def _textured_run(kind: str):
    from pipeline.api import synthesize
    from pipeline.config import resolve

    scene = make_scene(kind, 4, size=(640, 480))
    a, b = render_textured(scene, 0, seed=5, noise=1.5), render_textured(scene, 1, seed=5, noise=1.5)
    return scene, synthesize(a, b, config=resolve("balanced"))


def test_a_textured_box_whose_faces_do_not_pair_is_a_polyhedron_from_its_gamma():
    """A textured ray-cast box (640x480): its faces do not pair by colour and too few
    image-wide matches land on it for an epipole; the objects' regions matched to each other
    give it, and the box's silhouette vertices with the dense gamma give its polyhedron
    (measured 0.938 / 0.905 any-shadow IoU against the truth; 0.893 / 0.858 as a sheet)."""
    from pipeline.evaluate import score_visibility
    from pipeline.synthetic import truth_visibility

    scene, result = _textured_run("box")
    det = result.report["detection"]
    assert det["counts"]["region_matches"] > 20
    (obj,) = det["objects"]
    assert obj["model"] == "gamma" and obj["off_plane"] >= 4
    assert min(obj["gamma_model"]["cover"]) >= 0.9
    assert det["dense"]["used"] is False   # every object is a polyhedron: no sheet is needed
    for view in (0, 1):
        truth = truth_visibility(scene, view)
        score = score_visibility(np.where(np.isfinite(truth), result.visibility[view], 1.0), truth)
        assert score["iou_shadow"] > 0.85


def test_objects_that_pair_in_no_view_are_shaded_by_the_sheet(monkeypatch):
    """A textured sphere and box whose silhouettes overlap in no view under the plane, nor pair
    by their matches (their minimum raised out of reach): the run still finds the epipole and
    shades the sheet."""
    import pipeline.auto

    monkeypatch.setattr(pipeline.auto, "MIN_PAIR_MATCHES", 10**6)
    _, result = _textured_run("sphere")
    det = result.report["detection"]
    assert det["counts"]["objects_paired"] == 0 and det["counts"]["sheet_points"] == 200
    assert det["epipole"]["source"] == "plane parallax of all matches"
    assert all(result.report["views"][v]["shadow_pixels"] > 500 for v in "ab")


def test_objects_whose_silhouettes_do_not_overlap_pair_by_their_matches():
    """The textured clutter scene: objects that the plane does not carry onto each other pair
    by their regions' descriptor matches and are modelled from their gamma (BENCHMARKS.md §7b:
    0.958 / 0.950 against 0.927 / 0.922 as sheets; the truth takes a minute, so it is scored
    there, not here)."""
    _, result = _textured_run("clutter")
    det = result.report["detection"]
    assert det["counts"]["objects_paired_by_matches"] >= 1
    assert sum(o.get("model") == "gamma" for o in det["objects"]) >= 2
    assert all(result.report["views"][v]["shadow_pixels"] > 500 for v in "ab")


def _true_vertex_pairs(kind: str):
    """A ray-cast textured scene's silhouettes, polygons and gamma maps, measured about the true plane."""
    from detectors.corners import fit_polygon
    from pipeline.dense import object_gamma_maps
    from pipeline.synthetic import ray_cast

    scene = make_scene(kind, 4, size=(640, 480))
    images = tuple(render_textured(scene, v, seed=5, noise=1.5) for v in (0, 1))
    geom, _, _ = view_inputs(scene, 0)
    H, e_b = geom.frame.H, geom.frame.e_other
    corners = np.vstack([o.vertices for o in scene.objects])
    rng = np.random.default_rng(0)
    floor = np.c_[rng.uniform(-1.5, 1.5, (200, 2)), np.zeros(200)]
    pts = np.vstack([corners, floor])
    matches = tuple(scene.cameras[v].project(pts) for v in (0, 1))
    maps = object_gamma_maps(*images, H, e_b, matches, DenseParallaxOptions())
    masks = tuple(ray_cast(scene, v)[0] == -2 for v in (0, 1))
    polys = tuple(fit_polygon(m, 1.5, max_vertices=24).vertices for m in masks)
    return scene, H, maps, masks, polys


def test_silhouette_vertices_pair_along_epipolar_lines_with_their_gamma():
    """The box's silhouette vertices: those on both outlines pair at the box's true corners,
    every vertex found lies on its true epipolar line, and each lies on the box in both views."""
    from pipeline.objects import vertices_from_gamma

    scene, H, maps, masks, polys = _true_vertex_pairs("box")
    x_a, x_b, how = vertices_from_gamma(polys, masks, maps.gmaps, H, maps.epipoles)
    true_a, true_b = (scene.cameras[v].project(scene.objects[0].vertices) for v in (0, 1))
    pairs = how == 0
    assert pairs.sum() >= 2 and len(x_a) >= 4
    for xa, xb in zip(x_a[pairs], x_b[pairs]):
        k = np.linalg.norm(true_a - xa, axis=1).argmin()
        assert np.linalg.norm(true_a[k] - xa) < 2.5 and np.linalg.norm(true_b[k] - xb) < 2.5
    assert (epipolar_distance_px(maps.epipoles[1], H, x_a, x_b) < 1.5).all()
    for view, pts in ((0, x_a), (1, x_b)):
        grown = cv2.dilate(masks[view].astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
        assert grown[np.rint(pts[:, 1]).astype(int), np.rint(pts[:, 0]).astype(int)].all()


def test_a_model_hull_that_misses_or_overreaches_the_silhouette_is_refused():
    from pipeline.objects import model_outline_check

    mask = np.zeros((100, 100), bool)
    mask[20:80, 20:80] = True
    plane = ~mask
    square = np.array([[20.0, 20.0], [79.0, 20.0], [79.0, 79.0], [20.0, 79.0]])
    cover, on_plane = model_outline_check(square, mask, plane)
    assert cover > 0.97 and on_plane == 0.0
    half = square * [1.0, 0.5] + [0.0, 10.0]           # misses the lower half
    assert model_outline_check(half, mask, plane)[0] < 0.6
    wide = (square - 50.0) * 1.4 + 50.0               # claims floor around the object
    assert model_outline_check(wide, mask, plane)[1] > 0.3
    assert model_outline_check(square[:2], mask, plane) == (0.0, 1.0)


def test_plane_specks_inside_a_hull_are_not_floor_it_takes():
    """Islands of plane evidence on the object's own faces (zero-parallax specks) do not count
    against its hull; floor that goes on outside the hull does, a channel between two merged
    objects included."""
    from pipeline.objects import model_outline_check

    mask = np.zeros((100, 100), bool)
    mask[20:80, 20:80] = True
    plane = ~mask
    for y, x in ((30, 30), (50, 60), (70, 40)):
        plane[y:y + 6, x:x + 6] = True                   # 108 px of specks, 5 % of the core
    square = np.array([[20.0, 20.0], [79.0, 20.0], [79.0, 79.0], [20.0, 79.0]])
    assert model_outline_check(square, mask, plane) == (pytest.approx(1.0, abs=0.01), 0.0)
    merged = mask.copy()
    merged[:, 47:53] = False                             # two objects, the floor between them
    floor = ~merged
    cover, on_plane = model_outline_check(square, merged, floor)
    assert cover > 0.97 and on_plane > 0.05


def test_a_silhouette_is_completed_by_the_off_plane_pixels_that_touch_it():
    """The colour step gave half a box; the parallax stands the whole box off the plane, and
    a second object and a wall elsewhere: only the box's own component is taken."""
    from detectors.parallax import GammaMap
    from pipeline.objects import completed_silhouette

    h, w = 120, 160
    parallax = np.zeros((h, w), np.float32)
    parallax[30:90, 40:80] = 20.0       # the box
    parallax[30:60, 120:150] = 20.0     # another object, apart
    parallax[0:20, :] = 30.0            # a wall, confirmed as a plane
    gmap = GammaMap(parallax / 400.0, parallax, np.ones((h, w), np.float32), np.array([1.0, 0.0, 0.0]), 100.0,
                    None, None, None, None, 1.0)
    half = np.zeros((h, w), bool)
    half[30:90, 40:60] = True
    wall = np.zeros((h, w), bool)
    wall[0:20, :] = True
    grown = completed_silhouette(half, gmap, 1.5, wall)
    box = parallax == 20.0
    box[:, 100:] = False
    assert (grown == box).mean() > 0.99
    assert not grown[:, 100:].any() and not grown[:20].any()
    alone = np.zeros((h, w), bool)
    alone[100:110, 10:20] = True        # touches nothing off the plane
    np.testing.assert_array_equal(completed_silhouette(alone, gmap, 1.5, wall), alone)


def test_a_box_on_a_slab_is_not_one_convex_solid_by_its_gamma():
    """The slab's outline hides the box on it; the measured surface stands above the slab's
    highest corner by far more than a convex solid's may (measured 0.74), a lone box not at all."""
    from pipeline.objects import gamma_above_model

    for kind, lo, hi in (("slab", 0.3, np.inf), ("box", -np.inf, 0.05)):
        scene, H, maps, masks, _ = _true_vertex_pairs(kind)
        big = scene.objects[0] if kind == "box" else max(scene.objects, key=lambda o: np.ptp(o.vertices[:, 0]))
        x_a, x_b = (scene.cameras[v].project(big.vertices) for v in (0, 1))
        top = relative_affine_structure(H, maps.epipoles[1], x_a, x_b).max()
        above = gamma_above_model(maps.gmaps[0], masks[0], top)
        assert lo < above < hi, (kind, above)


def test_textured_objects_found_by_their_parallax_are_polyhedra(tmp_path):
    """textured_objects: the printed box's colour regions are pieces that pair wrongly; its
    off-plane region of the dense parallax, recut at the feet, is modelled from its gamma and
    the scene reaches 0.969 / 0.956 any-shadow IoU, MAE 0.030 / 0.043 (0.733 / 0.762 and
    0.226 / 0.212 as a sheet)."""
    from pipeline.api import run_and_save
    from pipeline.config import resolve
    from pipeline.evaluate import evaluate_run
    from pipeline.scenes import load_scene

    sc = load_scene("textured_objects")
    result = run_and_save(sc.image_a_path, sc.image_b_path, tmp_path / "out", config=resolve())
    det = result.report["detection"]
    assert det["counts"]["parallax_objects"] >= 1
    assert any(o.get("found_by") == "parallax" and o.get("model") == "gamma" for o in det["objects"])
    views = evaluate_run(tmp_path / "out", sc)["views"]
    for v in "ab":
        assert views[v]["iou_shadow"] > 0.92 and views[v]["mae_shadow"] < 0.06


def test_colour_regions_inside_a_parallax_region_fill_its_plain_band():
    """The parallax found a box's top; the colour step found its plain foot band (inside the
    hull of both) and a floor blob reaching far outside: only the band is taken."""
    from pipeline.objects import with_overlapping_regions

    top = np.zeros((100, 100), bool)
    top[20:60, 30:70] = True
    labels = np.zeros((100, 100), np.int32)
    labels[58:70, 32:68] = 1          # the foot band, mostly below the top's hull
    labels[0:100, 0:10] = 2           # a floor blob
    none = np.zeros((100, 100), bool)
    joined = with_overlapping_regions(top, labels, none)
    np.testing.assert_array_equal(joined, top)          # the band lies mostly outside the top's hull
    band_in = labels.copy()
    band_in[58:70, 32:68] = 0
    band_in[50:62, 32:68] = 1         # now mostly inside it
    grown = with_overlapping_regions(top, band_in, none)
    assert grown[61, 50] and not grown[:, :10].any()
    assert not with_overlapping_regions(top, band_in, band_in == 1)[61, 50]   # excluded regions are not taken


def test_the_textured_raycast_bench_scores_a_run_against_the_analytic_truth():
    from tests.conftest import script_module

    bench = script_module("bench/textured_raycast.py")
    row = bench.score("rectified")   # an epipole at infinity: parallel epipolar lines
    assert "failed" not in row and "gamma" in row["models"]
    assert min(row["iou_a"], row["iou_b"]) > 0.85 and max(row["mae_a"], row["mae_b"]) < 0.2


def test_pixels_whose_gamma_is_another_planes_lie_on_it():
    """``H_k = H_0 + e v^T`` (docs/geometry.md §5): a pixel with ``gamma = v . x`` is seen where
    plane k's homography puts it; a pixel standing half as high is not, nor is an unmeasured one."""
    from types import SimpleNamespace

    from pipeline.objects import on_other_planes

    h, w = 60, 80
    H0 = np.array([[1.0, 0.02, 3.0], [0.01, 1.0, -2.0], [1e-5, 2e-5, 1.0]])
    e = np.array([100.0, 10.0, 0.0])  # the other view's epipole, at infinity
    v = np.array([2e-3, 1e-2, -0.1])
    Hk = H0 + np.outer(e, v)
    ys, xs = np.mgrid[0:h, 0:w]
    gamma = (v[0] * xs + v[1] * ys + v[2]).astype(np.float32)
    gamma[:, w // 2:] *= 0.5  # the right half stands off plane k
    gamma[:5] = np.nan
    gmap = SimpleNamespace(gamma=gamma, confidence=np.ones((h, w), np.float32))
    on = on_other_planes(gmap, H0, e, [Hk])
    far = np.abs(v[0] * xs + v[1] * ys + v[2]) * 0.5 * np.linalg.norm(e[:2]) > 2.0  # half the height is 2 px off
    assert on[5:, : w // 2].all()
    assert far[5:, w // 2:].sum() > 1000
    assert not on[5:, w // 2:][far[5:, w // 2:]].any()
    assert not on[:5].any()
    assert not on_other_planes(gmap, H0, e, []).any()


def test_sheet_cells_whose_parallax_is_a_walls_are_the_walls():
    """A box before a wall, the true gamma of view A: with no photometric confirmation at all,
    the wall's cells are put on the wall by their parallax, and the box's are not (measured: all, none)."""
    from detectors.parallax import GammaMap
    from pipeline.dense import _with_parallax_on_planes
    from shadow.sheet import epipolar_grid, shadow_columns, with_parallax_columns

    scene = make_scene("wall", 1, size=(320, 240))
    geom, _, _ = view_inputs(scene, 0)
    labels, gamma = surface_gamma(scene, 0, geom)
    f = geom.frame
    grid = with_parallax_columns(epipolar_grid(labels.shape, f.e_own, 0.0), labels.shape, f.e_own)
    xi, yi = np.rint(grid.map_x).astype(int), np.rint(grid.map_y).astype(int)
    inside = (xi >= 0) & (xi < 320) & (yi >= 0) & (yi < 240)
    lab = np.where(inside, labels[np.clip(yi, 0, 239), np.clip(xi, 0, 319)], -1)
    g = np.where(inside, gamma[np.clip(yi, 0, 239), np.clip(xi, 0, 319)], np.nan)
    cols = np.broadcast_to(np.arange(g.shape[1], dtype=np.float64), g.shape)
    moved, _ = shadow_columns(grid, cols.ravel(), np.nan_to_num(g).ravel(), 1.0)  # where B's warp shows it
    par = np.abs(cols - moved.reshape(g.shape)).astype(np.float32)
    gmap = GammaMap(gamma, None, None, f.e_other, 100.0, grid, g.astype(np.float32), par, None, 1.0)
    box, wall = lab == -2, lab == 1
    assert box.sum() > 500 and wall.sum() > 5000
    out = _with_parallax_on_planes(gmap, (box | wall) & (par >= 1.5), g, np.full(g.shape, -1), [None, f.plane_v[1]])
    assert (out[wall & (par >= 1.5)] == 1).mean() > 0.95
    assert (out[box] == 1).mean() < 0.05


def _sphere_sheet_without_its_limb(limb_px: int = 4, band_px: int = 8):
    """The textured sphere scene's view A with its true gamma on the epipolar grid, as the
    matcher sees it: the objects' cells within ``limb_px`` of their outline and the floor
    within ``band_px`` of it unmatched (a limb and the floor the other view does not see),
    the rest matched. Returns the rendered image, the map, the sheet's cells and gamma, the
    true object pixels and the limb's pixels."""
    from detectors.parallax import GammaMap
    from detectors.regions import dilated
    from shadow.sheet import epipolar_grid, with_parallax_columns

    scene = make_scene("sphere", 4, size=(320, 240))
    geom, _, _ = view_inputs(scene, 0)
    labels, gamma = surface_gamma(scene, 0, geom)
    image = render_textured(scene, 0, seed=5)
    f = geom.frame
    obj = labels == -2
    inner = cv2.erode(obj.astype(np.uint8), np.ones((2 * limb_px + 1,) * 2, np.uint8)) > 0
    unmatched = (obj & ~inner) | (dilated(obj, band_px) & ~obj)
    par = np.where(obj, 10.0, 0.0).astype(np.float32)
    conf = np.where(unmatched, 0.0, 1.0).astype(np.float32)
    grid = with_parallax_columns(epipolar_grid(labels.shape, f.e_own, 0.0), labels.shape, f.e_own)
    xi, yi = np.rint(grid.map_x).astype(int), np.rint(grid.map_y).astype(int)
    ok = (xi >= 0) & (xi < 320) & (yi >= 0) & (yi < 240)
    xi, yi = np.clip(xi, 0, 319), np.clip(yi, 0, 239)
    occ = ok & inner[yi, xi]
    g = np.where(occ, gamma[yi, xi], np.nan).astype(np.float32)
    gmap = GammaMap(gamma.astype(np.float32), par, conf, f.e_other, 100.0, grid, g, np.where(occ, 10.0, 0.0), None, 1.0)
    return image, gmap, occ, g, obj, obj & ~inner


def test_a_sheet_grows_by_colour_over_the_limb_the_matcher_lost():
    """The sphere's unmatched limb is the sheet's again, with the surface's gamma, and the
    unmatched floor beside it is not (measured: 55 % of the limb's pixels, none of the floor's)."""
    from pipeline.dense import _grown_sheet, _sheet_pixels

    image, gmap, occ, gamma, obj, limb = _sphere_sheet_without_its_limb()
    before = _sheet_pixels(gmap, occ, obj.shape)
    grown, g = _grown_sheet(image, gmap, occ, gamma, before, np.zeros(obj.shape, bool), DenseParallaxOptions())
    assert (grown >= occ).all() and grown.sum() > occ.sum()
    px = _sheet_pixels(gmap, grown, obj.shape)
    new = px & ~before
    assert (px & limb).sum() > 0.4 * limb.sum()
    assert (new & ~obj).sum() < 0.02 * new.sum()
    assert np.isfinite(g[grown]).all() and (g[grown] > 0).all()


def test_a_sheet_does_not_grow_into_what_has_its_colours():
    """The same sheet on a plain grey image, and on the sphere's image where every pixel around
    it is confirmed as the plane: nothing is grown."""
    from pipeline.dense import _grown_sheet, _sheet_pixels

    image, gmap, occ, gamma, obj, _ = _sphere_sheet_without_its_limb()
    px, plain, options = _sheet_pixels(gmap, occ, obj.shape), np.full_like(image, 128), DenseParallaxOptions()
    assert (_grown_sheet(plain, gmap, occ, gamma, px, np.zeros(obj.shape, bool), options)[0] == occ).all()
    assert (_grown_sheet(image, gmap, occ, gamma, px, np.ones(obj.shape, bool), options)[0] == occ).all()


def test_a_plane_point_hidden_from_the_other_view_is_not_confirmed():
    """Every pixel of A taken as confirmed: ``seen_by_both`` keeps those whose point of the
    floor (on its ray, in 3D) B sees, and drops those whose floor point B sees behind an
    object, the objects' own pixels among them (measured: agrees on 99.99 % of the floor's
    pixels and 99.7 % of the objects')."""
    from pipeline.dense import seen_by_both

    scene, H, labels_a, labels_b, inside, seen = _floor_points_seen_by_b()
    kept = seen_by_both(np.ones(labels_a.shape, bool), labels_b == -2, H)
    for part in (labels_a == 0, labels_a == -2):
        assert (kept == seen)[part & inside].mean() > 0.99


def _floor_points_seen_by_b():
    """The physical sphere scene (320x240) by ray casting: its floor homography A -> B, both
    views' labels, and for each pixel of A whether the floor point on its ray (in 3D) lands
    in B, and whether B sees it there."""
    from pipeline.synthetic import ray_cast

    scene = make_scene("sphere", 4, size=(320, 240))
    geom, _, _ = view_inputs(scene, 0)
    labels_a, _ = ray_cast(scene, 0)
    labels_b, _ = ray_cast(scene, 1)
    cam = scene.cameras[0]
    ys, xs = np.mgrid[0:240, 0:320]
    rays = np.stack([xs, ys, np.ones_like(xs)], -1).reshape(-1, 3).astype(float) @ np.linalg.inv(cam.K).T @ cam.R
    centre = -cam.R.T @ cam.t
    floor_points = centre + rays * (-centre[2] / rays[:, 2])[:, None]  # the ground is z = 0
    xi, yi = np.rint(scene.cameras[1].project(floor_points)).astype(int).T
    inside = ((xi >= 0) & (xi < 320) & (yi >= 0) & (yi < 240)).reshape(240, 320)
    seen = np.zeros(labels_a.shape, bool)
    seen[inside] = labels_b[yi.reshape(240, 320)[inside], xi.reshape(240, 320)[inside]] == 0
    return scene, geom.frame.H, labels_a, labels_b, inside, seen


def test_an_unconfirmed_pixel_whose_plane_point_the_other_view_sees_is_in_front_of_it():
    """The sphere scene with a perfect photometric check (A's floor pixels whose floor point B
    sees, by ray casting): ``in_front_of_the_plane`` takes next to none of the floor, and the
    sphere's pixels whose floor point B sees (measured: 5 floor pixels of 74 000, at the
    sphere's outline; 99.8 % of those sphere pixels, a third of all of them; 5 of the 1 850
    others)."""
    from pipeline.dense import in_front_of_the_plane

    _, H, labels_a, labels_b, inside, seen = _floor_points_seen_by_b()
    confirmed = (labels_a == 0) & seen
    front = in_front_of_the_plane(confirmed, labels_b == -2, H)
    sphere = labels_a == -2
    assert (front & (labels_a == 0)).sum() <= 20
    assert front[sphere & seen & inside].mean() > 0.99
    assert front[sphere & ~seen].mean() < 0.01


def test_a_face_one_view_sees_edge_on_is_completed_by_colour():
    """The textured ray-cast box in B, its silhouette without the pixels whose surface A does
    not see (by ray casting: the face A sees edge on): the colour completion gives most of
    them back in stripes, enough for its polygon, and next to no floor (measured: 48 % of
    them, 4 floor px against 1 608). On a plain image it adds nothing."""
    from pipeline.objects import completed_by_colour
    from pipeline.synthetic import ray_cast

    scene = make_scene("box", 4, size=(640, 480))
    geom, _, _ = view_inputs(scene, 1)
    labels_a, points_a = ray_cast(scene, 0)
    labels_b, points_b = ray_cast(scene, 1)
    box_a, box_b = labels_a == -2, labels_b == -2
    xi, yi = np.rint(scene.cameras[0].project(points_b[box_b])).astype(int).T
    seen_by_a = np.linalg.norm(points_a[np.clip(yi, 0, 479), np.clip(xi, 0, 639)] - points_b[box_b], axis=1) < 1e-2
    only_b = np.zeros(box_b.shape, bool)
    only_b[box_b] = ~seen_by_a
    assert only_b.sum() > 300
    mask, nothing = box_b & ~only_b, np.zeros(box_b.shape, bool)
    image_b = render_textured(scene, 1, seed=5)
    done = completed_by_colour(mask, image_b, box_a, geom.frame.H, nothing, nothing)
    assert (done & only_b).sum() > 0.35 * only_b.sum()
    assert (done & ~box_b).sum() < 0.01 * only_b.sum()
    plain = np.full_like(image_b, 128)
    assert (completed_by_colour(mask, plain, box_a, geom.frame.H, nothing, nothing) == mask).all()
