"""The dense step of the automatic run (pipeline.dense) and the sheet objects it hands the core."""

from __future__ import annotations

import json

import numpy as np
import pytest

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
                                                   "why": "every object found is modelled from its corners"}


def _textured_run(kind: str):
    from pipeline.api import synthesize
    from pipeline.config import resolve

    scene = make_scene(kind, 4, size=(640, 480))
    a, b = render_textured(scene, 0, seed=5, noise=1.5), render_textured(scene, 1, seed=5, noise=1.5)
    return scene, synthesize(a, b, config=resolve("balanced"))


def test_a_textured_box_whose_faces_do_not_pair_is_shaded_by_the_sheet():
    """A textured ray-cast box (640x480): its faces do not pair by colour, too few image-wide
    matches land on it for an epipole; the objects' regions matched to each other give it,
    and the sheet the shadow (measured 0.893 / 0.858 any-shadow IoU against the truth)."""
    from pipeline.evaluate import score_visibility
    from pipeline.synthetic import truth_visibility

    scene, result = _textured_run("box")
    assert result.report["detection"]["dense"]["used"] is True
    assert any("dense sheet" in w for w in result.report["warnings"])
    assert result.report["detection"]["counts"]["region_matches"] > 20
    for view in (0, 1):
        truth = truth_visibility(scene, view)
        score = score_visibility(np.where(np.isfinite(truth), result.visibility[view], 1.0), truth)
        assert score["iou_shadow"] > 0.75


def test_objects_that_pair_in_no_view_are_shaded_by_the_sheet():
    """A textured sphere and box whose silhouettes overlap in no view under the plane: the
    run still finds the epipole and shades the sheet (0.802 / 0.816 IoU, BENCHMARKS.md §7b)."""
    _, result = _textured_run("sphere")
    det = result.report["detection"]
    assert det["counts"]["objects_paired"] == 0 and det["counts"]["sheet_points"] == 200
    assert det["epipole"]["source"] == "plane parallax of all matches"
    assert all(result.report["views"][v]["shadow_pixels"] > 500 for v in "ab")
