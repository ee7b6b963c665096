"""A low wall on the bundled low_wall scene (Mitsuba): it shades the floor seen behind it, with
known correspondences and fully automatic."""

from __future__ import annotations

import json

import pytest

from pipeline.api import run_and_save
from pipeline.config import resolve
from pipeline.evaluate import evaluate_run
from pipeline.scenes import load_scene


@pytest.fixture(scope="module")
def scene():
    return load_scene("low_wall")


def _scores(out, sc) -> dict:
    views = evaluate_run(out, sc)["views"]
    return {v: (views[v]["iou_shadow"], views[v]["mae_shadow"]) for v in "ab"}


def test_the_walls_region_makes_it_shade_the_floor_behind_it(tmp_path, scene):
    intrinsics = {v: scene.cameras[v].K for v in "ab"}
    run_and_save(scene.image_a_path, scene.image_b_path, tmp_path / "with", scene.points_path, resolve(), intrinsics)
    assert all(iou > 0.99 and mae < 0.005 for iou, mae in _scores(tmp_path / "with", scene).values())
    # the same points without the wall's region: the wall is everywhere behind itself and shades nothing
    doc = json.loads(scene.points_path.read_text())
    for plane in doc["planes"]:
        if plane["id"] == "wall":
            del plane["region"]
    blind = tmp_path / "blind.json"
    blind.write_text(json.dumps(doc))
    run_and_save(scene.image_a_path, scene.image_b_path, tmp_path / "without", blind, resolve(), intrinsics)
    assert _scores(tmp_path / "without", scene)["a"][1] > 0.2


def test_the_automatic_run_bounds_the_wall_and_models_the_printed_box_from_its_gamma(tmp_path, scene):
    """The printed box's faces give no corners; in B its top, seen against the wall, is cut off
    its silhouette (the photometric step takes it for the wall's occlusion), and the off-plane
    parallax that touches it completes it, after the colour completion or without it
    (BENCHMARKS.md §7b)."""
    result = run_and_save(scene.image_a_path, scene.image_b_path, tmp_path / "out", config=resolve("balanced"))
    det = result.report["detection"]
    wall = [p for p in det["planes"] if p["id"].startswith("markers 28")]
    assert wall and wall[0]["region"] == ["bounded", "bounded"]
    box = [o for o in det["objects"] if o.get("model") == "gamma"]
    assert box and box[0]["gamma_model"].get("silhouettes", "").endswith("by the parallax")
    for iou, mae in _scores(tmp_path / "out", scene).values():
        assert iou > 0.75 and mae < 0.2
