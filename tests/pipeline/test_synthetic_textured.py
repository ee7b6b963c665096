"""Textured renders, faceted curved objects and the curved scene kinds of :mod:`pipeline.synthetic`."""

from __future__ import annotations

import functools
from dataclasses import replace

import cv2
import numpy as np
import pytest

from pipeline import synthetic as syn
from shadow.render import view_visibility

SIZE = (240, 180)
KINDS = syn.CURVED_KINDS
BACKGROUND = 40


@functools.cache
def scene(kind: str, seed: int = 1, size: tuple[int, int] = SIZE) -> syn.Scene3D:
    return syn.make_scene(kind, seed=seed, size=size)


@functools.cache
def render(kind: str, view: int, seed: int = 1, texture_seed: int = 0) -> np.ndarray:
    return syn.render_textured(scene(kind, seed), view, seed=texture_seed)


def object_pixels(sc: syn.Scene3D, view: int, n: int) -> np.ndarray:
    """(H, W) bool: pixels whose visible surface is object n (its own ray cast finds the same point)."""
    labels, pts = syn.ray_cast(sc, view)
    alone_labels, alone_pts = syn.ray_cast(replace(sc, objects=(sc.objects[n],)), view)
    same = np.linalg.norm(pts - alone_pts, axis=-1) < 1e-9
    return (labels == -2) & (alone_labels == -2) & same


def bilinear(img: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(N, C) colours of img at (N, 2) sub-pixel points (inside the image)."""
    x0, y0 = np.floor(xy).astype(int).T
    fx, fy = (xy - np.floor(xy)).T
    im = img.astype(np.float64)
    return (im[y0, x0] * ((1 - fx) * (1 - fy))[:, None] + im[y0, x0 + 1] * (fx * (1 - fy))[:, None]
            + im[y0 + 1, x0] * ((1 - fx) * fy)[:, None] + im[y0 + 1, x0 + 1] * (fx * fy)[:, None])


# --- curved objects --------------------------------------------------------------------------


def assert_closed_convex(obj: syn.Object3D, z0: float) -> None:
    """Closed, consistently outward-oriented, planar convex faces, convex solid, base flags on z = z0."""
    v = obj.vertices
    edges = [(f[i], f[(i + 1) % len(f)]) for f in obj.faces for i in range(len(f))]
    assert len(set(edges)) == len(edges)
    assert set(edges) == {(j, i) for i, j in edges}  # every edge shared by two faces in opposite directions
    assert len(v) - len(edges) // 2 + len(obj.faces) == 2  # Euler: a sphere-like surface
    assert sorted({i for f in obj.faces for i in f}) == list(range(len(v)))
    centroid = v.mean(axis=0)
    scale = np.ptp(v, axis=0).max()
    for f in obj.faces:
        p = v[list(f)]
        normal = np.cross(p[1] - p[0], p[2] - p[0])
        normal /= np.linalg.norm(normal)
        assert np.abs((p - p[0]) @ normal).max() < 1e-12 * scale  # planar
        turns = np.cross(np.roll(p, -1, axis=0) - p, np.roll(p, -2, axis=0) - np.roll(p, -1, axis=0)) @ normal
        assert np.all(turns > 0)  # convex, counter-clockwise seen from outside
        assert (centroid - p[0]) @ normal < 0  # outward
        assert np.all((v - p[0]) @ normal < 1e-12 * scale)  # the whole solid behind every face: convex
    np.testing.assert_array_equal(obj.base, np.abs(v[:, 2] - z0) < 1e-12)


@pytest.mark.parametrize("facets", [3, 7, 24])
def test_cylinder_is_a_closed_convex_prism_on_its_plane(facets):
    obj = syn.cylinder([0.3, -0.2], 0.15, 0.4, facets=facets, z0=0.35, ident="c", plane=1)
    assert_closed_convex(obj, 0.35)
    assert (obj.id, obj.plane, int(obj.base.sum()), len(obj.faces)) == ("c", 1, facets, facets + 2)
    np.testing.assert_allclose(np.linalg.norm(obj.vertices[:, :2] - [0.3, -0.2], axis=1), 0.15)
    np.testing.assert_allclose(obj.vertices[:, 2].max(), 0.75)


@pytest.mark.parametrize(("rings", "segments"), [(2, 3), (8, 16), (5, 11)])
def test_sphere_is_a_closed_convex_polyhedron_resting_on_one_base_vertex(rings, segments):
    obj = syn.sphere([0.1, 0.2], 0.25, rings=rings, segments=segments, z0=0.0)
    assert_closed_convex(obj, 0.0)
    assert int(obj.base.sum()) == 1 and len(obj.vertices) == 2 + (rings - 1) * segments
    np.testing.assert_allclose(np.linalg.norm(obj.vertices - [0.1, 0.2, 0.25], axis=1), 0.25)


@pytest.mark.parametrize("kind", KINDS)
def test_curved_scenes_hold_closed_convex_objects_apart_on_the_ground(kind):
    for seed in range(4):
        objects = scene(kind, seed).objects
        for obj in objects:
            assert_closed_convex(obj, 0.0)
        centres = [o.vertices[:, :2].mean(axis=0) for o in objects]
        radii = [np.linalg.norm(o.vertices[:, :2] - c, axis=1).max() for o, c in zip(objects, centres)]
        for i in range(len(objects)):
            for j in range(i + 1, len(objects)):
                assert np.linalg.norm(centres[i] - centres[j]) > radii[i] + radii[j]


def test_clutter_hides_part_of_the_tall_box_from_view_a_only():
    for seed in range(2):
        sc = scene("clutter", seed)
        assert [o.id for o in sc.objects][:2] == ["tall", "front"]
        without_front = replace(sc, objects=sc.objects[:1] + sc.objects[2:])
        hidden = [int((object_pixels(without_front, v, 0) & object_pixels(sc, v, 1)).sum()) for v in (0, 1)]
        assert hidden[0] > 20 and hidden[1] == 0
        assert all(object_pixels(sc, v, 0).sum() > 300 for v in (0, 1))  # still partly seen


def test_make_scene_names_every_kind_when_the_kind_is_unknown():
    assert not set(syn.CURVED_KINDS) & set(syn.SCENE_KINDS)
    with pytest.raises(ValueError, match="two_boxes, cylinder, sphere, clutter"):
        syn.make_scene("textured")


# --- the 2D data and the geometry on the curved scenes ----------------------------------------


def test_ray_cast_finds_the_nearest_triangle_of_every_object():
    sc = scene("clutter", 0, (120, 90))
    cam = sc.cameras[1]
    labels, pts = syn.ray_cast(sc, 1)
    dirs = cam.rays().reshape(-1, 3)
    tris, _ = syn._triangles(sc)
    t = syn._ray_triangles(np.broadcast_to(cam.centre, dirs.shape), dirs, tris).min(axis=1)
    on_object = labels.reshape(-1) == -2
    np.testing.assert_array_equal(pts.reshape(-1, 3)[on_object], cam.centre + t[on_object, None] * dirs[on_object])
    plane_t = syn._plane_hits(sc.planes[0], np.broadcast_to(cam.centre, dirs.shape), dirs)
    np.testing.assert_array_equal(on_object, t < plane_t - 1e-9)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("view", [0, 1])
def test_correspondences_solve_the_curved_scenes(kind, view):
    sc = scene(kind)
    geom, corr, lifted = syn.view_inputs(sc, view, np.random.default_rng(0))
    assert geom.warnings == ()
    assert max(r.max() for r in geom.plane_residuals_px) < 1e-6
    assert [o.id for o in lifted] == [o.id for o in sc.objects]
    for obj, lift in zip(sc.objects, lifted):
        assert lift.convex and np.isfinite(lift.points).all()
        assert len(lift.triangles) == sum(len(f) - 2 for f in obj.faces)
    e_true = sc.cameras[1 - view].project(sc.cameras[view].centre[None])[0]
    e = geom.frame.e_other
    np.testing.assert_allclose(e[:2] / e[2], e_true, atol=1e-6 * np.abs(e_true).max())


@pytest.mark.parametrize("kind", KINDS)
def test_surface_gamma_is_zero_on_the_base_plane_and_positive_on_objects(kind):
    sc = scene(kind)
    for view in (0, 1):
        geom, _, _ = syn.view_inputs(sc, view)
        labels, gamma = syn.surface_gamma(sc, view, geom)
        scale = np.nanmax(np.abs(gamma))
        assert (labels == -2).sum() > 500
        assert np.abs(gamma[labels == 0]).max() < 1e-9 * scale
        assert gamma[labels == -2].min() > 0


@pytest.mark.parametrize("kind", KINDS)
def test_exact_shadow_of_the_curved_objects_matches_the_3d_truth(kind):
    size = (120, 90)
    sc = scene(kind, 1, size)
    geom, corr, lifted = syn.view_inputs(sc, 0, np.random.default_rng(1))
    vis = view_visibility(geom, corr, lifted, (size[1], size[0]), (0.0, 1.0), "exact").visibility
    ref = syn.truth_visibility(sc, 0)
    valid = np.isfinite(ref)
    assert (ref[valid] < 0.98).sum() > 30
    assert np.abs(vis - np.where(valid, ref, 1.0))[valid].max() <= 1e-3


@pytest.mark.parametrize("kind", KINDS)
def test_analytic_visibility_of_curved_objects_matches_shadow_rays(kind):
    sc = scene(kind, 1, (120, 90))
    labels, pts = syn.ray_cast(sc, 1)
    plane_pts = pts[labels == 0]
    exact = syn.analytic_visibility(sc, 0, plane_pts, (0.0, 1.0))
    rng = np.random.default_rng(0)
    shaded, lit = np.flatnonzero(exact < 1), np.flatnonzero(exact == 1)
    pick = np.r_[rng.choice(shaded, min(60, len(shaded)), replace=False), rng.choice(lit, 20, replace=False)]
    rays = syn.sampled_visibility(sc, 0, plane_pts[pick], (0.0, 1.0), 64)
    # Midpoint sampling errs by at most 1/N per blocked interval (one per convex object).
    assert np.abs(rays - exact[pick]).max() <= len(sc.objects) / 64


# --- the textured render -----------------------------------------------------------------------


@pytest.mark.parametrize("kind", [*KINDS, "box"])
def test_texture_agrees_across_views_on_the_base_plane(kind):
    sc = scene(kind)
    img_a, img_b = render(kind, 0), render(kind, 1)
    labels_a, pts_a = syn.ray_cast(sc, 0)
    labels_b, _ = syn.ray_cast(sc, 1)
    ys, xs = np.nonzero(labels_a == 0)
    x_b = sc.cameras[1].project(pts_a[ys, xs])  # the true transfer of plane 0: its homography
    w, h = SIZE
    inside = (x_b[:, 0] >= 0) & (x_b[:, 0] < w - 1) & (x_b[:, 1] >= 0) & (x_b[:, 1] < h - 1)
    ys, xs, x_b = ys[inside], xs[inside], x_b[inside]
    c0, r0 = np.floor(x_b).astype(int).T
    on_plane = (labels_b[r0, c0] == 0) & (labels_b[r0, c0 + 1] == 0) & (labels_b[r0 + 1, c0] == 0) & (
        labels_b[r0 + 1, c0 + 1] == 0)
    diff = np.abs(img_a[ys, xs].astype(np.float64) - bilinear(img_b, x_b)).max(axis=1)[on_plane]
    near = np.linalg.norm(pts_a[ys, xs, :2], axis=1)[on_plane] < 1.5  # where the finest waves are well resolved
    assert near.sum() > 5000
    assert np.median(diff[near]) < 1.0 and np.percentile(diff[near], 99) < 5.0
    assert np.median(diff) < 1.5  # resampling only, also on the far floor


@pytest.mark.parametrize("kind", [*KINDS, "wall", "slab"])
@pytest.mark.parametrize("view", [0, 1])
def test_texture_is_not_flat_on_any_surface(kind, view):
    sc = scene(kind)
    gray = cv2.cvtColor(render(kind, view), cv2.COLOR_BGR2GRAY).astype(np.float64)
    mean, mean_sq = (cv2.blur(g, (7, 7)) for g in (gray, gray**2))
    local_std = np.sqrt(np.clip(mean_sq - mean**2, 0, None))
    labels, _ = syn.ray_cast(sc, view)
    masks = [labels == k for k in range(len(sc.planes))] + [object_pixels(sc, view, n) for n in range(len(sc.objects))]
    for mask in masks:
        interior = cv2.erode(mask.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
        assert interior.sum() >= 20
        assert np.median(local_std[interior]) > 4.0


def test_surfaces_have_distinct_colours_and_the_background_is_dark_grey():
    sc = replace(scene("sphere"), planes=(syn.Plane3D("patch", np.array([0.0, 0.0, 1.0]), 0.0,
                                                       np.array([[-1.0, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]])),))
    img = syn.render_textured(sc, 0)
    labels, _ = syn.ray_cast(sc, 0)
    assert (labels == -1).sum() > 1000
    assert np.all(img[labels == -1] == BACKGROUND)
    means = [img[labels == 0].mean(axis=0)] + [img[object_pixels(sc, 0, n)].mean(axis=0) for n in range(2)]
    for i in range(3):
        for j in range(i + 1, 3):
            assert np.abs(means[i] / means[i].sum() - means[j] / means[j].sum()).max() > 0.05  # hue, not brightness


def test_render_textured_is_deterministic_per_seed_with_seeded_noise():
    sc = scene("cylinder")
    clean = render("cylinder", 0)
    assert clean.shape == (SIZE[1], SIZE[0], 3) and clean.dtype == np.uint8
    np.testing.assert_array_equal(syn.render_textured(sc, 0), clean)
    assert np.abs(render("cylinder", 0, texture_seed=1).astype(int) - clean).mean() > 10
    noisy = syn.render_textured(sc, 0, noise=3.0)
    np.testing.assert_array_equal(syn.render_textured(sc, 0, noise=3.0), noisy)
    unclipped = (clean > 15) & (clean < 240)
    residual = (noisy.astype(np.float64) - clean)[unclipped]
    assert abs(residual.mean()) < 0.1 and 2.8 < residual.std() < 3.2
    noise_b = syn.render_textured(sc, 1, noise=3.0).astype(np.float64) - render("cylinder", 1)
    assert abs(np.corrcoef(residual, noise_b[unclipped])[0, 1]) < 0.05  # each view its own noise
