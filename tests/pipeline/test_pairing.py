"""Objects paired by their descriptor matches, on ray-cast scenes of pipeline.synthetic (exact
labels and exact matches of surface points)."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from detectors.silhouettes import pair_by_matches, pair_objects
from pipeline.planes import FoundPlane
from pipeline.synthetic import box, make_scene, ray_cast

SIZE = (640, 480)


def _object_labels(scene, view: int) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) int labels 1..K of the objects' pixels (by nearest object centre) and the points."""
    label, points = ray_cast(scene, view)
    on = label == -2
    centres = np.array([o.vertices.mean(axis=0) for o in scene.objects])
    nearest = np.argmin(np.linalg.norm(points[..., None, :2] - centres[None, None, :, :2], axis=-1), axis=-1)
    return np.where(on, nearest + 1, 0).astype(np.int32), points


def _surface_matches(scene, rng, n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """Exact matches: A's object pixels whose surface point B sees (the same point first hit)."""
    labels_a, pts_a = _object_labels(scene, 0)
    ys, xs = np.nonzero(labels_a)
    pick = rng.choice(len(xs), n, replace=False)
    X = pts_a[ys[pick], xs[pick]]
    cam_b = scene.cameras[1]
    xb = cam_b.project(X)
    w, h = cam_b.size
    inside = (xb[:, 0] >= 0) & (xb[:, 0] < w - 1) & (xb[:, 1] >= 0) & (xb[:, 1] < h - 1)
    _, pts_b = ray_cast(scene, 1)
    ib = np.round(xb[inside]).astype(int)
    seen = np.linalg.norm(pts_b[ib[:, 1], ib[:, 0]] - X[inside], axis=1) < 0.02
    xa = np.c_[xs[pick], ys[pick]].astype(float)[inside][seen]
    return xa, xb[inside][seen]


def _homography(scene, plane_index: int, rng) -> np.ndarray:
    """The plane's exact H_ab from points on it seen by both cameras."""
    plane = scene.planes[plane_index]
    lo, hi = plane.polygon.min(axis=0), plane.polygon.max(axis=0)
    X = rng.uniform(lo, hi, (200, 3))
    X -= ((X @ plane.normal) - plane.d)[:, None] * plane.normal  # onto the plane
    H, _ = cv2.findHomography(scene.cameras[0].project(X), scene.cameras[1].project(X), 0)
    return H


def _found(scene, rng) -> list[FoundPlane]:
    return [FoundPlane(p.id, _homography(scene, k, rng), (), np.zeros((0, 2)), np.zeros((0, 2)), 0, 100)
            for k, p in enumerate(scene.planes)]


def _top_only(scene, view: int) -> np.ndarray:
    """(H, W) int labels of the objects' pixels higher than 80 % of the object: masks that
    lost the rest to the plane (a plain or dark face whose parallax the photos do not show)."""
    labels, points = _object_labels(scene, view)
    top = max(o.vertices[:, 2].max() for o in scene.objects)
    return np.where(points[..., 2] > 0.8 * top, labels, 0)


@pytest.mark.parametrize("seed", [1, 2])
def test_a_box_whose_masks_lost_all_but_its_top_pairs_by_its_matches(seed):
    """A tall box (0.9 m) whose masks keep only its top: the plane carries A's beside B's by the parallax, so
    the silhouettes do not pair, and the matches on the box do; half of the matches replaced
    by random pixels do not change that."""
    rng = np.random.default_rng(seed)
    scene = make_scene("box", seed, size=SIZE)
    scene = replace(scene, objects=(box(scene.objects[0].vertices[:4, :2].mean(axis=0), (0.3, 0.3, 0.9), yaw=0.4),))
    la, lb = _top_only(scene, 0), _top_only(scene, 1)
    H = _found(scene, rng)[0].H_ab
    assert pair_objects(la, lb, H) == []
    xa, xb = _surface_matches(scene, rng)
    bad = rng.random(len(xa)) < 0.5
    xb = np.where(bad[:, None], rng.uniform([0, 0], SIZE, xb.shape), xb)
    assert pair_by_matches(la, lb, xa, xb, 5) == [(1, 1)]


def test_two_objects_pair_each_with_its_own_and_few_matches_pair_nothing():
    rng = np.random.default_rng(3)
    scene = make_scene("two_boxes", 4, size=SIZE)
    la, lb = _object_labels(scene, 0)[0], _object_labels(scene, 1)[0]
    xa, xb = _surface_matches(scene, rng)
    assert sorted(pair_by_matches(la, lb, xa, xb, 5)) == [(1, 1), (2, 2)]
    # the same labels swapped in B: the pairs follow the matches, not the label numbers
    swapped = np.where(lb > 0, 3 - lb, 0)
    assert sorted(pair_by_matches(la, swapped, xa, xb, 5)) == [(1, 2), (2, 1)]
    assert pair_by_matches(la, lb, xa[:3], xb[:3], 5) == []
    random_b = rng.uniform([0, 0], SIZE, xb.shape)
    assert pair_by_matches(la, lb, xa[:40], random_b[:40], 5) == []
