"""Dense occluders (shadow.dense) from the true gamma maps of physical scenes.

The samples are what a perfect dense detector would give: every pixel whose ray hits an object,
with its gamma in the view's frame (``pipeline.synthetic.surface_gamma``). The reference is the
exact polyhedral model (the core on ``view_inputs``' exact correspondences), which equals the 3D
truth to float precision (test_visibility.py); both are checked.
"""

from dataclasses import replace
from functools import cache

import numpy as np
import pytest

from pipeline import synthetic as syn
from shadow.dense import (
    GammaSamples,
    boundary_samples,
    choose_model,
    dense_objects,
    gamma_samples,
    hull_fill,
    hull_gap_px,
    subsample,
    transfer_with_gamma,
)
from shadow.render import OBJECT
from shadow.scene import lift_objects
from tests.conftest import SIZE, scene, script_module, truth, view_inputs

bench = script_module("bench/dense_occluders.py")


@cache
def setup(kind: str, seed: int = 1):
    """The bench's scene setup at the tests' size: geometry, exact visibility, true gamma maps."""
    return bench.scene_setup(kind, seed, SIZE)


def scores(kind: str, objects, reference: str = "exact") -> dict:
    s = setup(kind)
    pred = bench.shade(s.geoms, s.corr, objects, s.shapes)
    ref = s.exact if reference == "exact" else [np.where(np.isfinite(t), t, 1.0) for t in (truth(kind, 0), truth(kind, 1))]
    return bench.score(pred, ref, s.planes)


@pytest.mark.parametrize("view", [0, 1])
def test_transfer_with_gamma_gives_the_other_views_pixels(view):
    """Every ray-cast surface point (objects and planes) lands where the other camera sees it."""
    sc = scene("box")
    geom, _, _ = view_inputs("box", view)
    labels, gamma = syn.surface_gamma(sc, view, geom)
    _, points = syn.ray_cast(sc, view)
    hit = labels != -1
    rows, cols = np.nonzero(hit)
    moved = transfer_with_gamma(np.stack([cols, rows], 1).astype(float), gamma[hit], geom.frame.H, geom.frame.e_other)
    err = np.linalg.norm(moved - sc.cameras[1 - view].project(points[hit]), axis=1)
    assert (labels == OBJECT).sum() > 500
    assert err.max() < 1e-6


def test_convex_model_of_a_box_matches_the_exact_model_and_the_truth():
    """The hull of both views' samples lies within half a pixel inside the true box (pixel centres),
    so its penumbra outline is off by under a pixel: measured at 200x150, seed 1, MAE 1.7e-4 over
    the plane pixels and any-shadow IoU 0.957, the same against the exact model and the 3D truth."""
    s = setup("box")
    objects = dense_objects(s.frames, *s.maps, model="convex")
    assert len(objects) == 1 and len(objects[0].vertex_ids) < 100  # hull vertices only, of ~1700 samples
    for reference in ("exact", "truth"):
        got = scores("box", objects, reference)
        assert got["mae"] < 4e-4 and got["iou"] > 0.93, (reference, got)


def test_both_views_close_the_object_better_than_one():
    """A's sheet misses the faces only B sees; the hull of both views' samples is closer to the exact model."""
    for kind in ("box", "wall"):
        s = setup(kind)
        both = scores(kind, dense_objects(s.frames, *s.maps))
        only_a = scores(kind, dense_objects(s.frames, s.maps[0], None))
        assert both["mae"] < 0.8 * only_a["mae"], (kind, both, only_a)


@pytest.mark.parametrize("kind", ["two_boxes", "slab"])
def test_parts_beat_the_hull_on_non_convex_objects(kind):
    """Two boxes as one object (the hull bridges them) and a cube on a slab with the slab's top as part
    of the object (the hull fills the corner round the cube): measured at 200x150, seed 1, the hull
    gives IoU 0.57 / 0.70, parts 0.95 / 0.97 (MAE 10x lower); choose_model says parts."""
    s = setup(kind)
    hull = scores(kind, dense_objects(s.frames, *s.maps, model="convex"))
    parts = dense_objects(s.frames, *s.maps, model="parts")
    got = scores(kind, parts)
    assert got["iou"] > 0.93 and hull["iou"] < 0.75, (got, hull)
    assert got["mae"] < 0.2 * hull["mae"]
    assert choose_model(s.frames, *s.maps)[0] == "parts"
    # Every part is a closed convex solid the core takes as one: no per-triangle path.
    lifted, warnings = lift_objects(s.geoms[0], replace(s.corr, objects=parts))
    assert not warnings and all(o.convex for o in lifted)


def test_choose_model_keeps_the_hull_of_a_box_and_says_why():
    s = setup("box")
    fills, gaps = hull_fill(s.frames, *s.maps), hull_gap_px(s.frames, *s.maps)
    assert min(fills.values()) > 0.97 and max(gaps.values()) < 0.1
    model, reason = choose_model(s.frames, *s.maps)
    assert model == "convex" and "\n" not in reason and "A 100% filled" in reason
    two = setup("two_boxes")
    assert hull_fill(two.frames, *two.maps)["a"] < 0.8


def test_parts_of_a_box_merge_into_one_per_view_and_tiles_without_merging_stay_many():
    s = setup("box")
    assert len(dense_objects(s.frames, *s.maps, model="parts")) == 2
    tiles = dense_objects(s.frames, *s.maps, model="parts", tile_px=8, merge=False)
    assert len(tiles) > 20
    assert scores("box", tiles)["iou"] > 0.93


def test_mesh_model_shades_like_the_exact_model():
    s = setup("box")
    objects = dense_objects(s.frames, *s.maps, model="mesh", step=8)
    assert len(objects) == 2 and all(o.faces for o in objects)
    got = scores("box", objects)
    assert got["mae"] < 4e-4 and got["iou"] > 0.93


def test_subsampling_keeps_the_outline_and_the_grid():
    m = setup("two_boxes").maps[0]
    edge = boundary_samples(m)
    keep = subsample(m, 4)
    on_grid = (m.pixels % 4 == 0).all(axis=1)
    assert np.array_equal(keep, edge | on_grid)
    assert keep.sum() < 0.5 * len(keep) and edge.sum() > 100
    assert subsample(m, 1).all()
    # the contour where the near box hides the far one is outline too, not only the silhouette
    assert edge.sum() > boundary_samples(GammaSamples(m.pixels, np.zeros_like(m.gamma))).sum()


def test_plane_labels_become_on_plane_vertices():
    s = setup("slab")
    assert (s.maps[0].plane_of() == 1).sum() > 100
    objects = dense_objects(s.frames, *s.maps, model="parts")
    on_top = [o for o in objects if o.on_plane is not None and (o.on_plane == 1).any()]
    assert on_top and all(set(np.unique(o.on_plane)) <= {-1, 1} for o in on_top)


def test_gamma_samples_from_an_image():
    img = np.full((5, 6), np.nan)
    img[1:3, 2:5] = 0.5
    m = gamma_samples(img)
    assert len(m.gamma) == 6 and set(map(tuple, m.pixels.astype(int))) == {(x, y) for x in (2, 3, 4) for y in (1, 2)}
    labelled = gamma_samples(img, plane_image=np.full((5, 6), -7))
    assert (labelled.plane_of() == -1).all()


def test_bad_input_is_refused():
    frames = setup("box").frames
    good = setup("box").maps[0]
    with pytest.raises(ValueError, match="no samples"):
        GammaSamples(np.zeros((0, 2)), np.zeros(0))
    with pytest.raises(ValueError, match="not finite"):
        GammaSamples([[0, 0], [1, 0]], [0.1, np.nan])
    with pytest.raises(ValueError, match="one gamma per pixel"):
        GammaSamples([[0, 0], [1, 0]], [0.1])
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        GammaSamples(np.zeros((3, 3)), np.zeros(3))
    with pytest.raises(ValueError, match="integer"):
        GammaSamples([[0.5, 0]], [0.1])
    with pytest.raises(ValueError, match="repeat a pixel"):
        GammaSamples([[1, 1], [1, 1]], [0.1, 0.2])
    with pytest.raises(ValueError, match="planes"):
        GammaSamples([[1, 1]], [0.1], planes=[0.5])
    with pytest.raises(ValueError, match="selected|not finite"):
        gamma_samples(np.full((3, 3), np.nan), np.ones((3, 3), bool))
    with pytest.raises(ValueError, match="does not match"):
        gamma_samples(np.zeros((3, 3)), np.ones((2, 3), bool))
    with pytest.raises(ValueError, match="gamma must be"):
        transfer_with_gamma(np.zeros((3, 2)), np.zeros(2), np.eye(3), np.array([1.0, 0, 0]))
    with pytest.raises(ValueError, match="finite"):
        transfer_with_gamma(np.zeros((1, 2)), np.array([np.nan]), np.eye(3), np.array([1.0, 0, 0]))
    with pytest.raises(ValueError, match="behind the other camera"):
        transfer_with_gamma(np.zeros((2, 2)), np.array([0.0, -2.0]), np.eye(3), np.array([0.0, 0, 1]))
    with pytest.raises(ValueError, match="no samples given"):
        dense_objects(frames)
    with pytest.raises(ValueError, match="unknown dense model"):
        dense_objects(frames, good, model="voxels")
    with pytest.raises(ValueError, match="step"):
        dense_objects(frames, good, step=0)
    with pytest.raises(ValueError, match="frame of view B"):
        dense_objects((frames[0], None), good, good)
    with pytest.raises(ValueError, match="must be GammaSamples"):
        dense_objects(frames, good.gamma)
    with pytest.raises(ValueError, match="thickness"):
        dense_objects(frames, good, thickness=0.01)
    line = GammaSamples([[x, 40] for x in range(60, 90)], np.full(30, 0.05))
    for model in ("convex", "parts", "mesh"):
        with pytest.raises(ValueError, match="no solid|one line"):
            dense_objects(frames, line, model=model)


def test_the_bench_measures_and_charts(tmp_path):
    rows = [bench.measure(setup(kind), label, 8, 1) for kind in ("box", "two_boxes") for label in ("convex", "auto")]
    assert {r["used"] for r in rows} == {"convex", "parts"}
    text = bench.table(bench.summary(rows))
    assert text.count("\n") == 3 and "| auto | 8 |" in text
    bench.chart(rows, {"box": 10.0, "two_boxes": 20.0}, tmp_path / "chart.png")
    assert (tmp_path / "chart.png").stat().st_size > 10_000
