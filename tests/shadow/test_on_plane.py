"""Vertices that lie in a receiving plane other than their object's own (``SceneObject.on_plane``).

A raised slab's top corners lie in its top plane. Measured with noise and lifted by their
parallax, they leave that plane by the noise, and the slab's top face then hides (or sinks
under) the plane it is part of. Given as points of that plane, they stay in it through the
refinement and the lift.
"""

from dataclasses import replace

import numpy as np

from pipeline import synthetic as syn
from shadow.refine import refine_correspondences
from shadow.render import COPLANAR_TOLERANCE, OBJECT, _gamma_scale, surface_labels
from shadow.scene import lift_objects, solve_view, vertex_planes
from tests.conftest import SIZE, scene

SHAPE = (SIZE[1], SIZE[0])


def noisy_slab(seed: int = 4, noise_px: float = 1.0):
    """The synthetic slab scene's 2D data with noise; object 0 is the slab (its top corners 4-7
    lie in plane 1, its top), plane 1 the top."""
    sc = scene("slab")
    corr = syn.correspondences(sc, np.random.default_rng(seed), noise_px)
    slab = corr.objects[0]
    assert slab.id == "slab" and slab.base[:4].all() and not slab.base[4:].any()
    top_z = sc.planes[1].d
    assert np.allclose(sc.objects[0].vertices[4:, 2], top_z)  # physically in the top plane
    on = replace(slab, on_plane=np.where(slab.base, -1, 1))
    return sc, corr, replace(corr, objects=(on, *corr.objects[1:]))


def transfer(H, x):
    m = np.c_[x, np.ones(len(x))] @ H.T
    return m[:, :2] / m[:, 2:3]


def test_vertex_planes_are_the_base_plane_for_base_vertices_and_on_plane_for_the_others():
    _, corr, marked = noisy_slab()
    np.testing.assert_array_equal(vertex_planes(corr.objects[0]), [0, 0, 0, 0, -1, -1, -1, -1])
    np.testing.assert_array_equal(vertex_planes(marked.objects[0]), [0, 0, 0, 0, 1, 1, 1, 1])
    # a base vertex lies in the object's plane whatever on_plane says
    odd = replace(marked.objects[0], on_plane=np.full(8, 1))
    np.testing.assert_array_equal(vertex_planes(odd), [0, 0, 0, 0, 1, 1, 1, 1])


def test_a_vertex_in_a_plane_stays_in_it_through_refinement_and_lift():
    sc, corr, marked = noisy_slab()
    offsets = {}
    for name, c in (("free", corr), ("on plane", marked)):
        result = refine_correspondences(c, 1.0)
        slab = result.correspondences.objects[0]
        # refined as a point of plane 1: its B point is the refined plane's transfer of its A point
        gap = np.linalg.norm(transfer(result.homographies_ab[1], slab.x_a[4:]) - slab.x_b[4:], axis=1)
        geom = solve_view(result.correspondences, sc.height_ratio())
        lifted, warnings = lift_objects(geom, result.correspondences)
        assert not warnings
        scale = _gamma_scale(lifted)
        offsets[name] = (gap, np.abs(lifted[0].points[4:] @ geom.frame.plane_vector(1)) / scale)
    gap, off = offsets["on plane"]
    assert gap.max() < 1e-6 and off.max() < 1e-9
    # measured freely, the same corners leave the plane by more than the render's coplanar tolerance
    gap, off = offsets["free"]
    assert gap.max() > 0.05 and off.max() > COPLANAR_TOLERANCE


def test_the_top_face_of_vertices_in_the_plane_never_hides_it():
    """Every pixel that shows the slab's top (the ray caster's truth), away from its edges, is
    labelled plane 1 by the z-buffer: the slab's top face lies in the plane."""
    import cv2

    sc, corr, marked = noisy_slab()
    truth_labels, _ = syn.ray_cast(sc, 0)
    inner = cv2.erode((truth_labels == 1).astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    assert inner.sum() > 200

    def labels_of(c):
        result = refine_correspondences(c, 1.0)
        geom = solve_view(result.correspondences, sc.height_ratio())
        lifted, _ = lift_objects(geom, result.correspondences)
        return surface_labels(geom.frame, result.correspondences, lifted, SHAPE).labels[inner]

    assert (labels_of(marked) == 1).all()
    # with these draws the freely measured top rises above the plane over much of it, and
    # hides it there: the shadows cast on it would be lost
    assert (labels_of(corr) == OBJECT).mean() > 0.2


def test_a_one_view_vertex_in_a_plane_is_completed_through_that_plane():
    """A top corner given in view B only is placed where plane 1's homography puts it in A."""
    sc, _, marked = noisy_slab(noise_px=0.0)
    slab = marked.objects[0]
    x_a = slab.x_a.copy()
    x_a[5] = np.nan
    one_view = replace(marked, objects=(replace(slab, x_a=x_a), *marked.objects[1:]))
    geom = solve_view(one_view, sc.height_ratio())
    lifted, warnings = lift_objects(geom, one_view)
    assert not warnings
    p = lifted[0].points[5]
    np.testing.assert_allclose(p[:2] / p[2], sc.cameras[0].project(sc.objects[0].vertices[5:6])[0], atol=1e-6)
    assert abs(p @ geom.frame.plane_vector(1)) < 1e-12
