"""Receiving planes as occluders (shadow.plane_occluders): a low wall shades the floor behind it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pipeline import synthetic as syn
from shadow.plane_occluders import clip_polygon_to_box, plane_occluders
from shadow.projective import homogeneous, triangulate_polygon
from shadow.render import view_visibility
from shadow.scene import Correspondences
from tests.conftest import SIZE, scene, truth, view_inputs

SHAPE = (SIZE[1], SIZE[0])


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("view", [0, 1])
def test_a_low_wall_shades_the_floor_behind_it_exactly(seed, view):
    geom, corr, lifted = view_inputs("partition", view, seed)
    ref = truth("partition", view, seed)
    valid = np.isfinite(ref)
    vis = view_visibility(geom, corr, lifted, SHAPE, (0.0, 1.0), "exact").visibility
    assert np.abs(vis - np.where(valid, ref, 1.0))[valid].max() <= 1e-3
    # Without the wall's region the floor behind it is lit where the truth is not.
    blind = Correspondences(tuple(replace(p, region_a=None, region_b=None) if k else p
                                  for k, p in enumerate(corr.planes)), corr.objects)
    lit = view_visibility(geom, blind, lifted, SHAPE, (0.0, 1.0), "exact").visibility
    behind_wall = valid & (np.abs(lit - np.where(valid, ref, 1.0)) > 0.1)
    assert behind_wall.sum() >= 30


def test_the_truth_counts_the_wall_as_opaque():
    """The analytic 3D truth of the partition scene against 2048 shadow rays per pixel."""
    sc = scene("partition")
    labels, pts = syn.ray_cast(sc, 1)
    ref = truth("partition", 1)
    rows, cols = np.nonzero((ref < 0.999) & (ref > 0.001) & (labels == 0))
    pick = np.random.default_rng(0).choice(len(rows), min(120, len(rows)), replace=False)
    dense = syn.sampled_visibility(sc, 0, pts[rows[pick], cols[pick]], (0.0, 1.0), 2048)
    assert np.abs(dense - ref[rows[pick], cols[pick]]).max() <= 2.0 / 2048 + 1e-12


def test_the_sampled_method_sees_the_wall_and_the_paper_method_says_it_does_not():
    geom, corr, lifted = view_inputs("partition", 1)
    ref = truth("partition", 1)
    valid = np.isfinite(ref)
    sampled = view_visibility(geom, corr, lifted, SHAPE, (0.0, 1.0), "sampled", lights=64).visibility
    assert np.abs(sampled - np.where(valid, ref, 1.0))[valid].max() <= 1.5 / 64 + 1e-6
    paper = view_visibility(geom, corr, lifted, SHAPE, (0.0, 1.0), "paper", lights=16)
    assert any("other receiving planes cast" in w for w in paper.warnings)


def test_a_plane_without_a_region_occludes_nothing():
    geom, corr, _ = view_inputs("partition", 0)
    blind = Correspondences(tuple(replace(p, region_a=None, region_b=None) for p in corr.planes), corr.objects)
    assert plane_occluders(geom, blind, SHAPE) == []
    assert [o.plane for o in plane_occluders(geom, corr, SHAPE)] == [0, 1]


def test_the_other_views_region_is_carried_over_by_the_planes_homography():
    """Both pieces of the wall lie in its plane: every lifted vertex has the wall's gamma."""
    geom, corr, _ = view_inputs("partition", 0)
    (wall,) = [o for o in plane_occluders(geom, corr, SHAPE) if o.plane == 1]
    pts = wall.lifted.points
    assert np.abs(pts @ geom.frame.plane_vector(1)).max() <= 1e-9 * np.abs(pts[:, 3]).max()
    # The other view's region, carried into the own view, lands on the wall's true image there.
    region_b = corr.planes[1].region_b
    back = homogeneous(region_b) @ np.linalg.inv(geom.homographies[1]).T
    cam_a = scene("partition").cameras[0]
    world = syn._clip_front(scene("partition").planes[1].polygon, scene("partition").cameras[1])
    np.testing.assert_allclose(back[:, :2] / back[:, 2:3], cam_a.project(world), atol=1e-6)


def test_clipping_cuts_away_the_part_beyond_the_horizon():
    """A polygon crossing the line at infinity (w changes sign) keeps only its w > 0 part, inside the box."""
    square = np.array([[0.0, 0.0, 1.0], [10.0, 0.0, 1.0], [10.0, 10.0, -1.0], [0.0, 10.0, -1.0]])
    out = clip_polygon_to_box(square, (-100.0, -100.0, 100.0, 100.0))
    assert len(out) >= 3
    assert (np.abs(out) <= 100 + 1e-9).all()
    assert out[:, 1].min() == pytest.approx(0.0)
    inside = clip_polygon_to_box(np.array([[1.0, 1.0, 1.0], [2.0, 1.0, 1.0], [2.0, 2.0, 1.0]]), (0.0, 0.0, 5.0, 5.0))
    np.testing.assert_allclose(inside, [[1, 1], [2, 1], [2, 2]])
    assert len(clip_polygon_to_box(-square[:2].repeat(2, axis=0), (0.0, 0.0, 1.0, 1.0))) == 0


@pytest.mark.parametrize("flip", [False, True])
def test_ear_clipping_covers_a_non_convex_polygon_exactly(flip):
    ell = np.array([[0, 0], [4, 0], [4, 1], [1, 1], [1, 3], [0, 3]], float)
    poly = ell[::-1] if flip else ell
    tris = triangulate_polygon(poly)
    assert len(tris) == len(poly) - 2
    a, b, c = poly[tris[:, 0]], poly[tris[:, 1]], poly[tris[:, 2]]
    areas = 0.5 * ((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    assert (areas > 0).all()
    assert areas.sum() == pytest.approx(6.0)
    centroids = (a + b + c) / 3
    assert not ((centroids[:, 0] > 1) & (centroids[:, 1] > 1)).any()  # nothing in the notch


def test_a_platforms_top_is_shaded_by_its_object_not_again_by_its_region():
    geom, corr, lifted = view_inputs("slab", 0)
    assert [o.plane for o in plane_occluders(geom, corr, SHAPE)] == [0, 1]
    slab = corr.objects[0]
    on_top = np.where(np.asarray(slab.base, bool), -1, 1)  # the slab's top corners lie in plane 1
    topped = Correspondences(corr.planes, (replace(slab, on_plane=on_top),) + corr.objects[1:])
    assert [o.plane for o in plane_occluders(geom, topped, SHAPE)] == [0]
    ref = truth("slab", 0)
    valid = np.isfinite(ref)
    vis = view_visibility(geom, topped, lifted, SHAPE, (0.0, 1.0), "exact").visibility
    assert np.abs(vis - np.where(valid, ref, 1.0))[valid].max() <= 1e-3


def test_the_clip_box_holds_the_image_and_reaches_towards_the_epipole():
    from types import SimpleNamespace

    from shadow.plane_occluders import BOX_REACH, _box

    h, w = SHAPE
    assert _box(SimpleNamespace(e_own=np.array([10.0, 20.0, 1.0])), SHAPE) == (-0.5, -0.5, w - 0.5, h - 0.5)
    x0, y0, x1, y1 = _box(SimpleNamespace(e_own=np.array([-300.0, 20.0, 1.0])), SHAPE)
    assert x0 == -300.0 and (y0, x1, y1) == (-0.5, w - 0.5, h - 0.5)
    far = _box(SimpleNamespace(e_own=np.array([1.0, 0.0, 1e-12])), SHAPE)  # at infinity along x
    assert far == (-BOX_REACH * w, -0.5, w - 0.5 + BOX_REACH * w, h - 0.5)
