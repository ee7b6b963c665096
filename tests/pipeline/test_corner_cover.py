"""A solid from its face corners must cover its silhouettes (pipeline.objects.object_from_corners),
on a physically built box: corners of a print on one face pair across the views like face
corners, and their hull leaves most of the box out."""

from __future__ import annotations

import numpy as np

from detectors.faces import Pairing
from pipeline import synthetic as syn
from pipeline.config import resolve
from pipeline.detection import Detection
from pipeline.objects import MIN_CORNER_COVER, object_from_corners
from shadow.homography import fit_homography

SIZE = (320, 240)


def _scene():
    sc = syn.make_scene("box", seed=2, size=SIZE)
    corr = syn.correspondences(sc, np.random.default_rng(2), n_points=30)
    H = fit_homography(corr.planes[0].points_a, corr.planes[0].points_b)
    cam_a, cam_b = sc.cameras
    e_b = cam_b.K @ (cam_b.R @ cam_a.centre + cam_b.t)
    labels = [syn.ray_cast(sc, v)[0] for v in (0, 1)]
    masks = tuple(lab == -2 for lab in labels)
    confirmed = tuple(np.where(lab >= 0, lab, -1).astype(np.int8) for lab in labels)
    return sc, H, e_b, masks, confirmed


def _pairing(sc, points_3d) -> Pairing:
    x_a, x_b = (cam.project(points_3d) for cam in sc.cameras)
    return Pairing(0, 0, x_a, x_b, np.ones(len(points_3d), bool))


def _run(corners_3d):
    sc, H, e_b, masks, confirmed = _scene()
    det = Detection(confirmed_labels=confirmed, objects=[{"id": "object0"}])
    obj = object_from_corners(0, masks, [_pairing(sc, corners_3d)], H, e_b, resolve(), det)
    return obj, det


def _top_face(sc) -> np.ndarray:
    return sc.objects[0].vertices[4:]


def test_the_boxs_own_top_corners_cover_it():
    obj, det = _run(_top_face(syn.make_scene("box", seed=2, size=SIZE)))
    assert obj is not None
    assert min(det.objects[0]["corner_cover"]) > 0.9


def _side_panel(sc, lo: float, hi: float, margin: float = 0.3) -> np.ndarray:
    """The corners of a print on the box's first side face, ``margin`` in from its sides,
    from ``lo`` to ``hi`` of its height."""
    v = sc.objects[0].vertices
    p0, p1, up = v[0], v[1], v[4] - v[0]
    left, right = p0 + margin * (p1 - p0), p0 + (1 - margin) * (p1 - p0)
    return np.array([left + lo * up, right + lo * up, right + hi * up, left + hi * up])


def test_a_prints_corners_are_refused():
    """A label low on a side face: its corners and the silhouette's base points span the
    bottom third of the box in the images."""
    obj, det = _run(_side_panel(syn.make_scene("box", seed=2, size=SIZE), 0.05, 0.3))
    assert obj is None
    assert min(det.objects[0]["corner_cover"]) < MIN_CORNER_COVER
    assert any("from the face corners covers" in w for w in det.warnings)
