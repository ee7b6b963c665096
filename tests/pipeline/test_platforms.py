"""Platforms: a plane bounded inside another is the top of a solid standing on it."""

import json

import numpy as np
import pytest

from detectors.regions import plane_around
from pipeline.platforms import outside_top, parallax_side, plane_region, platform_silhouette, stays_on_its_side, touches_border
from tests.detectors.det_synth import rig


def _plane_homography(r, origin, e1, e2):
    """H_ab of the world plane ``origin + u e1 + v e2`` (plane-to-image maps K [R e1, R e2, R o + t])."""
    def G(cam):
        K, R, t = cam
        return K @ np.column_stack([R @ e1, R @ e2, R @ origin + t])
    H = G(r.cam_b) @ np.linalg.inv(G(r.cam_a))
    return H / H[2, 2]


def _image_mask(r, world_polygon, shape=(240, 320)):
    """(H, W) bool: the A pixels inside the image of a planar world polygon."""
    import cv2

    K, R, t = r.cam_a
    p = np.stack([K @ (R @ X + t) for X in world_polygon])
    mask = np.zeros(shape, np.uint8)
    cv2.fillPoly(mask, [np.rint(p[:, :2] / p[:, 2:]).astype(np.int32)], 1)
    return mask > 0


def test_a_raised_top_stays_above_the_floor_around_it_and_a_wall_does_not():
    """Around a slab's top (20 cm up) the top's plane is still above the floor, so the top must
    end at its region's edge; past a wall's lower edge the wall's plane runs under the floor."""
    r = rig((320, 240))
    x, y, z = np.eye(3)
    floor = _plane_homography(r, np.zeros(3), x, y)
    K, R, t = r.cam_b
    e_b = K @ (R @ r.centre("a") + t)
    top = _plane_homography(r, np.array([0, 0, 0.2]), x, y)
    square = [np.array([u, v, 0.2]) for u, v in ((-0.2, -0.2), (0.2, -0.2), (0.2, 0.2), (-0.2, 0.2))]
    region = _image_mask(r, square)
    ring = _image_mask(r, [np.array([2 * X[0], 2 * X[1], 0.0]) for X in square]) & ~region
    assert region.any() and ring.any()
    assert stays_on_its_side(top, floor, e_b, region, ring)
    wall = _plane_homography(r, np.array([0, 0.3, 0]), x, z)  # a wall standing on the floor's y = 0.3 line
    wall_region = _image_mask(r, [np.array([u, 0.3, h]) for u, h in ((-0.4, 0.0), (0.4, 0.0), (0.4, 0.3), (-0.4, 0.3))])
    in_front = _image_mask(r, [np.array([u, v, 0.0]) for u, v in ((-0.4, 0.0), (0.4, 0.0), (0.4, 0.3), (-0.4, 0.3))])
    assert wall_region.any() and (in_front & ~wall_region).any()
    assert not stays_on_its_side(wall, floor, e_b, wall_region, in_front & ~wall_region)


def test_a_board_standing_on_the_floor_is_not_a_top_however_tall_and_narrow():
    """Beside a tall, narrow board most of the floor around it lies where the board's plane is
    still on its own side of the floor; only past its foot does the plane run under the floor.
    Judged edge by edge, the foot decides; judged by the share of the whole ring (90 %), the
    8 x 300 px and 20 x 300 px boards passed as tops. A slab's top passes either way."""
    import cv2

    f, w, h = 500.0, 640, 480
    K = np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1]])
    t = np.array([-0.5, 0.0, 0.0])  # camera B = camera A moved 0.5 m along x; y points down

    def plane(n, d):  # the homography A -> B of the plane n . X = d (A's frame)
        return K @ (np.eye(3) - np.outer(t, n) / d) @ np.linalg.inv(K)

    def proj(X):
        x = K @ X
        return x[:2] / x[2]

    e_b, floor = K @ t, plane(np.array([0, 1.0, 0]), 1.0)  # the floor is y = 1, seen below the horizon
    yy, xx = np.mgrid[0:h, 0:w]
    floor_seen = yy > h / 2 + 1
    square = np.ones((19, 19), np.uint8)
    for half_width in (0.02, 0.05):  # boards 8 and 20 px wide, 300 px tall, at 2.5 m
        (x0, y0), (x1, y1) = proj(np.array([-half_width, -0.5, 2.5])), proj(np.array([half_width, 1.0, 2.5]))
        region = (xx >= x0) & (xx <= x1) & (yy >= y0) & (yy <= y1)
        ring = (cv2.dilate(region.astype(np.uint8), square) > 0) & ~region & floor_seen
        assert not touches_border(region)
        assert not stays_on_its_side(plane(np.array([0, 0, 1.0]), 2.5), floor, e_b, region, ring), half_width
    top = np.array([proj(np.array([u, 0.9, v])) for u, v in ((-0.5, 4), (0.5, 4), (0.5, 6), (-0.5, 6))])
    region = np.zeros((h, w), np.uint8)
    cv2.fillConvexPoly(region, np.rint(top).astype(np.int32), 1)
    region = region > 0
    ring = (cv2.dilate(region.astype(np.uint8), square) > 0) & ~region & floor_seen
    assert stays_on_its_side(plane(np.array([0, 1.0, 0]), 0.9), floor, e_b, region, ring)  # a slab 10 cm high


def test_parallax_side_tells_raised_points_from_sunken_ones():
    """Points 0.1-0.5 m above the floor get one sign, points below it the other, in both
    orders of the cameras (the epipole's side flips with them)."""
    r = rig((320, 240))
    x, y, _ = np.eye(3)
    rng = np.random.default_rng(3)
    for cam_a, cam_b in ((r.cam_a, r.cam_b), (r.cam_b, r.cam_a)):
        swapped = type(r)(cam_a, cam_b, r.size)
        H = _plane_homography(swapped, np.zeros(3), x, y)
        K, R, t = cam_b
        e_b = K @ (R @ swapped.centre("a") + t)
        sides = []
        for sign in (1, -1):
            X = np.c_[rng.uniform(-0.5, 0.5, (20, 2)), sign * rng.uniform(0.1, 0.5, 20)]
            xa, xb = (np.stack([K_ @ (R_ @ p + t_) for p in X]) for K_, R_, t_ in (cam_a, cam_b))
            sides.append(parallax_side(H, xa[:, :2] / xa[:, 2:], xb[:, :2] / xb[:, 2:], e_b))
        assert abs(sides[0].sum()) == 20 and abs(sides[1].sum()) == 20 and sides[0][0] == -sides[1][0]


def test_plane_region_joins_strands_before_taking_the_largest():
    labels = np.full((60, 140), -1, np.int8)
    labels[20:50, 20:118] = 1
    labels[20:50, 60:66] = -1  # an untextured stripe across the top: two strands
    region = plane_region(labels, 1)
    assert region[20:50, 20:118].mean() > 0.97 and not region[:, :19].any()


def test_plane_region_is_the_hull_of_the_largest_confirmed_area():
    labels = np.full((100, 120), -1, np.int8)
    labels[::2, ::2] = 0  # the floor, confirmed in strands
    labels[30:60, 40:80] = 1
    labels[32:58:5, 42:78:5] = -1  # the top's unconfirmed pixels
    labels[5, 5] = labels[90, 110] = 1  # stray agreement with the floor's texture
    region = plane_region(labels, 1)
    assert not region[:30].any() and not region[60:].any() and not region[:, :40].any() and not region[:, 80:].any()
    assert region[30:60, 40:80].mean() > 0.97  # the corners next to a hole lose a pixel or two
    assert not touches_border(region) and touches_border(np.ones((4, 4), bool))
    assert plane_around(region, labels) == 0
    assert not plane_region(labels, 2).any()


def test_platform_silhouette_takes_the_untextured_sides_and_leaves_the_floor():
    rng = np.random.default_rng(0)
    texture = rng.uniform(10, 40, (100, 120))  # a textured floor
    region = np.zeros((100, 120), bool)
    region[30:60, 40:80] = True
    texture[60:72, 38:80] = 1.0  # the front side face, below the top: untextured
    undecided = np.zeros((100, 120), bool)
    undecided[60:72, 38:80] = True
    undecided[80:95, 10:30] = True  # undecided floor, textured, not touching the top
    undecided[20:29, 40:80] = True  # undecided floor behind the top: touching but textured
    sil = platform_silhouette(region, undecided, texture)
    assert sil[30:72, 40:80].all() and sil[65, 38]
    assert not sil[85, 20] and not sil[22, 60]


def test_a_lone_platform_is_modelled_when_no_other_object_is(tmp_path, monkeypatch):
    """With the box on the slab left out, the slab alone is modelled and the run succeeds."""
    import pipeline.auto as auto
    from pipeline.api import run_and_save
    from pipeline.config import resolve
    from pipeline.scenes import load_scene

    monkeypatch.setattr(auto, "is_solid_silhouette", lambda *args: False)
    sc = load_scene("slab")
    result = run_and_save(sc.image_a_path, sc.image_b_path, tmp_path / "out", config=resolve())
    assert [o["id"] for o in result.report["objects"]] == ["platform0"]


def test_base_points_lie_outside_the_top():
    top = np.array([[10.0, 10.0], [50.0, 10.0], [50.0, 40.0], [10.0, 40.0]])
    points = np.array([[30.0, 45.0], [30.0, 41.0], [30.0, 25.0], [50.0, 40.0]])
    np.testing.assert_array_equal(outside_top(points, top), [True, False, False, False])
    assert outside_top(np.zeros((0, 2)), top).shape == (0,)


def test_the_slab_is_modelled_as_a_platform_and_casts_its_shadow(tmp_path):
    """The bundled slab: the slab's top is found as a plane, bounded by its region, and the slab
    as an object on the ground (BENCHMARKS.md §7b: 0.922 / 0.942 any-shadow IoU; with
    only the box on it modelled, 0.344 / 0.458)."""
    from pipeline.api import run_and_save
    from pipeline.config import resolve
    from pipeline.evaluate import evaluate_run
    from pipeline.scenes import load_scene

    sc = load_scene("slab")
    run_and_save(sc.image_a_path, sc.image_b_path, tmp_path / "out", config=resolve())
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    platforms = [o for o in report["detection"]["objects"] if o["id"].startswith("platform")]
    assert len(platforms) == 1 and platforms[0]["base"] >= 2 and platforms[0]["off_plane"] >= 4
    # its top corners are points of the top plane (SceneObject.on_plane), and the points file says so
    points = json.loads((tmp_path / "out" / "points.json").read_text())
    slab = next(o for o in points["objects"] if o["id"] == platforms[0]["id"])
    assert len(slab["on_plane"]) == platforms[0]["off_plane"]
    assert set(slab["on_plane"].values()) == {platforms[0]["top_plane"]}
    views = evaluate_run(tmp_path / "out", sc)["views"]
    for v in "ab":
        assert views[v]["iou_shadow"] > 0.85 and views[v]["mae_shadow"] < 0.08, views[v]


def test_the_slab_is_a_platform_at_a_low_detection_resolution_too(tmp_path):
    """At detect.max_side 400 the homology of the top and the ground puts their meeting line
    across the image, so a test of that line would take the top as unbounded (0.32 / 0.44
    any-shadow IoU, no warning). Judged around the top's region, it is bounded (0.70 / 0.58)."""
    from pipeline.api import run_and_save
    from pipeline.config import resolve
    from pipeline.evaluate import evaluate_run
    from pipeline.scenes import load_scene

    sc = load_scene("slab")
    result = run_and_save(sc.image_a_path, sc.image_b_path, tmp_path / "out", config=resolve(assignments=["detect.max_side=400"]))
    assert [o["id"] for o in result.report["detection"]["objects"]] == ["object0", "platform0"]
    views = evaluate_run(tmp_path / "out", sc)["views"]
    assert min(views[v]["iou_shadow"] for v in "ab") > 0.5


@pytest.mark.parametrize("name", ["room_corner", "box_markers"])
def test_walls_and_single_planes_are_not_platforms(tmp_path, name):
    from pipeline.api import run_and_save
    from pipeline.config import resolve
    from pipeline.scenes import load_scene

    sc = load_scene(name)
    run_and_save(sc.image_a_path, sc.image_b_path, tmp_path / "out", config=resolve())
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert not [o for o in report["detection"]["objects"] if o["id"].startswith("platform")]
