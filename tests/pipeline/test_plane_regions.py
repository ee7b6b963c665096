"""Regions of the automatic run's planes (pipeline.planes.bounded_regions), on physically built scenes."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pipeline import synthetic as syn
from pipeline.planes import FoundPlane, bounded_regions
from shadow.homography import fit_homography
from shadow.raster import polygon_mask

SIZE = (320, 240)


def _inputs(kind: str, seed: int = 1):
    """The found planes, the views' plane labels (the ray cast's: every plane pixel confirmed),
    B's epipole with an arbitrary sign, the objects and the textured renders, of one synthetic scene."""
    sc = syn.make_scene(kind, seed=seed, size=SIZE)
    corr = syn.correspondences(sc, np.random.default_rng(seed), n_points=30)
    planes = [FoundPlane(p.id, fit_homography(p.points_a, p.points_b), p.point_ids, p.points_a, p.points_b, 0, 30)
              for p in corr.planes]
    labels = tuple(np.where(lab >= 0, lab, -1).astype(np.int8) for lab in (syn.ray_cast(sc, v)[0] for v in (0, 1)))
    cam_a, cam_b = sc.cameras
    e_b = -cam_b.K @ (cam_b.R @ cam_a.centre + cam_b.t)
    images = tuple(np.ascontiguousarray(syn.render_textured(sc, v, seed=seed)[..., ::-1]) for v in (0, 1))
    return corr, planes, labels, e_b, list(corr.objects), images


def _iou(region: np.ndarray, truth: np.ndarray, shape: tuple[int, int]) -> float:
    """IoU of a found region with the plane's true image polygon (the 3D polygon projected)."""
    found, true = polygon_mask(region, shape), polygon_mask(truth, shape)
    return float((found & true).sum() / (found | true).sum())


@pytest.mark.parametrize("seed", [1, 2])
def test_a_low_wall_with_floor_seen_over_it_gets_its_region(seed):
    corr, planes, labels, e_b, objects, images = _inputs("partition", seed)
    regions = bounded_regions(images, labels, planes, 0, 1, e_b, objects)
    truth = (corr.planes[1].region_a, corr.planes[1].region_b)
    for view in (0, 1):
        assert regions[view] is not None
        wall = labels[view] == 1
        # the box in front of it filled over, the outline recut by colour (0.90-1.0 measured)
        assert _iou(regions[view], truth[view], wall.shape) > 0.88
        floor_taken = (polygon_mask(regions[view], wall.shape) & (labels[view] == 0)).sum()
        assert floor_taken <= 0.05 * wall.sum()  # the boundary pixels' squares, no more


def test_a_wall_that_hides_what_lies_beyond_it_stays_unbounded():
    _, planes, labels, e_b, objects, images = _inputs("wall")
    assert bounded_regions(images, labels, planes, 0, 1, e_b, objects) == (None, None)


def test_a_top_over_the_floor_is_bounded_and_the_floor_under_a_top_is_not():
    corr, planes, labels, e_b, objects, images = _inputs("slab")
    top = bounded_regions(images, labels, planes, 0, 1, e_b, objects)
    assert all(r is not None for r in top)
    assert _iou(top[0], corr.planes[1].region_a, labels[0].shape) > 0.9
    # Seen from the top (as base), the floor lies behind it: the floor is not bounded by the top's pixels.
    on_top = [replace(o, plane=0) for o in objects if o.plane == 1]
    assert bounded_regions(images, labels, planes, 1, 0, e_b, on_top) == (None, None)


def test_without_an_object_to_orient_by_no_plane_is_bounded():
    _, planes, labels, e_b, _, images = _inputs("partition")
    assert bounded_regions(images, labels, planes, 0, 1, e_b, []) == (None, None)
