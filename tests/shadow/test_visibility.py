import numpy as np
import pytest

from pipeline import synthetic as syn
from shadow.render import surface_labels, view_visibility
from shadow.visibility import sparse_visibility
from tests.conftest import SIZE, scene, truth, view_inputs

SHAPE = (SIZE[1], SIZE[0])
KINDS = ["box", "rectified", "unequal", "two_boxes", "wall", "slab"]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("view", [0, 1])
def test_exact_visibility_matches_3d_truth(kind, view):
    geom, corr, lifted = view_inputs(kind, view)
    result = view_visibility(geom, corr, lifted, SHAPE, (0.0, 1.0), "exact")
    ref = truth(kind, view)
    valid = np.isfinite(ref)
    # The z-buffer finds exactly the receiving-plane pixels the ray caster finds.
    labels = surface_labels(geom.frame, corr, lifted, SHAPE).labels
    assert np.array_equal(labels >= 0, valid)
    # ... and the window the run labels agrees with the full map.
    lm = result.labels
    assert np.array_equal(lm.labels, labels[lm.rows, lm.cols])
    assert np.all(result.visibility[~valid] == 1.0)
    err = np.abs(result.visibility - np.where(valid, ref, 1.0))
    edges = syn.shadow_edge_band(ref)
    assert (ref[valid] < 0.98).sum() > 50  # the scene really has a penumbra
    assert err[valid & ~edges].max() <= 1e-3
    assert err[valid & edges].max() <= 1e-3  # reported separately; exact here too


@pytest.mark.parametrize("kind", KINDS)
def test_the_culled_triangle_path_gives_the_convex_result(kind):
    """Objects flagged non-convex take the per-triangle path (each triangle on the pixels of its
    shadow's box, intervals united per pixel by a sort); on the same solids it must give what the
    convex merge gives, and the 3D truth."""
    from dataclasses import replace

    geom, corr, lifted = view_inputs(kind, 0)
    convex = view_visibility(geom, corr, lifted, SHAPE, (0.0, 1.0), "exact").visibility
    culled = view_visibility(geom, corr, [replace(o, convex=False) for o in lifted], SHAPE, (0.0, 1.0), "exact").visibility
    assert np.abs(culled.astype(np.float64) - convex).max() <= 1e-6
    ref = truth(kind, 0)
    valid = np.isfinite(ref)
    assert np.abs(culled - np.where(valid, ref, 1.0))[valid].max() <= 1e-3


def test_sparse_visibility_unites_intervals_per_pixel():
    pixel = np.array([0, 0, 0, 2, 2, 1])
    lo = np.array([0.0, 0.2, 0.7, 0.1, 0.5, 0.3])
    hi = np.array([0.3, 0.4, 0.8, 0.2, 0.5, 0.3])     # pixel 2's second and pixel 1's are empty
    vis = sparse_visibility(pixel, lo, hi, 4, 0.0, 1.0)
    np.testing.assert_allclose(vis, [1 - 0.5, 1.0, 1 - 0.1, 1.0])
    # a light range wider than 2 (shadow.light_range may extend the segment): the offset that
    # keeps pixels apart must not let one pixel's reach hide the next's intervals
    vis = sparse_visibility(np.array([0, 1, 1]), np.array([-5.0, -5.0, -4.4]), np.array([5.0, -4.5, -4.3]),
                            2, -5.0, 5.0)
    np.testing.assert_allclose(vis, [0.0, 0.94])
    rng = np.random.default_rng(0)
    pix = rng.integers(0, 30, 400)
    a, b = np.sort(rng.uniform(-3.0, 4.0, (2, 400)), axis=0)
    brute = []
    for k in range(30):
        ends = sorted(zip(a[pix == k], b[pix == k]))
        covered, reach = 0.0, -np.inf
        for x, y in ends:
            covered += max(0.0, y - max(x, reach))
            reach = max(reach, y)
        brute.append(1 - covered / 7.0)
    np.testing.assert_allclose(sparse_visibility(pix, a, b, 30, -3.0, 4.0), np.clip(brute, 0, 1), atol=1e-12)


@pytest.mark.parametrize("kind", ["box", "wall", "slab"])
def test_analytic_truth_agrees_with_dense_shadow_rays(kind):
    """The 3D truth itself against 2048 shadow rays per pixel (error bound 1/2048 per interval)."""
    sc = scene(kind)
    labels, pts = syn.ray_cast(sc, 0)
    ref = truth(kind, 0)
    rows, cols = np.nonzero((ref < 0.999) & (ref > 0.001))
    pick = np.random.default_rng(0).choice(len(rows), min(150, len(rows)), replace=False)
    for k in range(len(sc.planes)):
        sel = pick[labels[rows[pick], cols[pick]] == k]
        if not len(sel):
            continue
        p = pts[rows[sel], cols[sel]]
        dense = syn.sampled_visibility(sc, k, p, (0.0, 1.0), 2048)
        assert np.abs(dense - ref[rows[sel], cols[sel]]).max() <= 2.0 / 2048 + 1e-12


def test_sampled_accumulation_converges_to_exact_at_rate_one_over_n():
    geom, corr, lifted = view_inputs("box", 0)
    exact = view_visibility(geom, corr, lifted, SHAPE, (0.0, 1.0), "exact").visibility
    errors = []
    for n in (4, 16, 64):
        sampled = view_visibility(geom, corr, lifted, SHAPE, (0.0, 1.0), "sampled", lights=n).visibility
        errors.append(np.abs(sampled - exact).max())
        # Midpoint sampling of one occluded interval errs by at most 1/n per pixel.
        assert errors[-1] <= 1.0 / n + 1e-6
    assert errors[2] < errors[0] / 4


@pytest.mark.parametrize("kind", ["box", "wall", "slab", "two_boxes"])
def test_paper_method_agrees_with_the_closed_form_within_sampling_error(kind):
    geom, corr, lifted = view_inputs(kind, 0)
    n = 20
    sampled = view_visibility(geom, corr, lifted, SHAPE, (0.0, 1.0), "sampled", lights=n).visibility
    paper = view_visibility(geom, corr, lifted, SHAPE, (0.0, 1.0), "paper", lights=n)
    exact = view_visibility(geom, corr, lifted, SHAPE, (0.0, 1.0), "exact").visibility
    assert np.abs(paper.visibility - sampled).max() <= 1e-6
    assert np.abs(paper.visibility - exact).max() <= 1.0 / n + 1e-6


def test_point_light_gives_the_hard_shadow_of_the_other_camera():
    """Light range [1, 1] is a point light at C_B: its shadow seen from A is B's silhouette on the plane."""
    sc = scene("box")
    geom, corr, lifted = view_inputs("box", 0)
    hard = view_visibility(geom, corr, lifted, SHAPE, (1.0, 1.0), "exact").visibility
    labels, pts = syn.ray_cast(sc, 0)
    cb = sc.cameras[1]
    on = labels == 0
    # Independent truth: is the plane point hidden from camera B by the object?
    dirs = pts[on] - cb.centre
    t, lab = syn._first_hit(sc, np.broadcast_to(cb.centre, dirs.shape), dirs)
    hidden = lab == -2
    expect = np.ones(SHAPE)
    expect[on] = np.where(hidden, 0.0, 1.0)
    assert np.mean(hard != expect) < 2e-3  # only grazing pixels may differ
    assert set(np.unique(hard)) <= {0.0, 1.0}


@pytest.mark.parametrize("kind", ["wall", "slab"])
def test_one_light_is_consistent_across_planes(kind):
    """Each plane's height ratio in the shared frame is the true h_B / h_A of that plane."""
    sc = scene(kind)
    geom, _, _ = view_inputs(kind, 0)
    for k in range(len(sc.planes)):
        assert geom.frame.plane_height_ratio(k) == pytest.approx(sc.height_ratio(k), rel=1e-6)


def test_union_length_of_overlapping_and_disjoint_intervals():
    lo = np.array([[0.1, 0.3, 0.8], [0.0, 0.0, 0.0], [0.5, 0.2, 0.2]])
    hi = np.array([[0.4, 0.5, 0.9], [0.0, 0.0, 0.0], [0.6, 0.3, 0.25]])
    pixel = np.repeat(np.arange(3), 3)
    covered = 1.0 - sparse_visibility(pixel, lo.ravel(), hi.ravel(), 3, 0.0, 1.0)
    assert np.allclose(covered, [0.5, 0.0, 0.2])


def test_a_lone_face_casts_its_shadow():
    """One face given alone (a box's top as the only face) is open: it must block light like
    the same face inside a closed box, not cast nothing through the convex test."""
    from dataclasses import replace

    from pipeline.synthetic import correspondences, make_scene
    from shadow.render import view_visibility
    from shadow.scene import Correspondences, lift_objects, solve_view

    scene = make_scene("box", 0)
    corr = correspondences(scene)
    box = corr.objects[0]
    top = replace(box, faces=((4, 5, 6, 7),))
    lone = Correspondences(corr.planes, (top,))
    geom = solve_view(lone, scene.height_ratio())
    lifted, _ = lift_objects(geom, lone)
    assert not lifted[0].convex
    vis = view_visibility(geom, lone, lifted, (180, 240), (0.0, 1.0)).visibility
    assert (vis < 0.98).sum() > 50
