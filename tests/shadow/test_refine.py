"""Refinement onto one shared-epipole model, checked against the noise-free 3D truth."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from pipeline import synthetic as syn
from shadow import refine as rf
from shadow.scene import Correspondences
from shadow.uncertainty import perturbed as noisy

SIZE = (640, 480)


def all_points(corr: Correspondences) -> np.ndarray:
    """(M, 2): every plane point and object vertex of both views, in a fixed order."""
    parts = [np.r_[p.points_a, p.points_b] for p in corr.planes] + [np.r_[o.x_a, o.x_b] for o in corr.objects]
    return np.concatenate(parts)


def clean(kind: str, seed: int, n_points: int) -> Correspondences:
    return syn.correspondences(syn.make_scene(kind, seed, SIZE), np.random.default_rng(seed), 0.0, n_points)


def dof(corr: Correspondences) -> tuple[int, int]:
    """(free parameters, measured coordinates) of the refinement of ``corr``."""
    n_plane = sum(len(p.point_ids) for p in corr.planes)
    n_base = sum(int(o.base.sum()) for o in corr.objects)
    n_free = sum(int((~o.base).sum()) for o in corr.objects)
    n = n_plane + n_base + n_free
    return 8 + 2 + 3 * (len(corr.planes) - 1) + 2 * n + n_free, 4 * n


def small_problem(seed: int = 0):
    """A wall scene (two planes, free and base vertices) as normalised torch tensors."""
    corr = noisy(clean("wall", seed, 6), np.random.default_rng(seed), 1.0)
    lay = rf._layout(corr)
    Ta, Tb = rf._similarity(lay.xa), rf._similarity(lay.xb)
    H, es, Vs, gammas = rf._closed_form(lay, corr, Ta, Tb)
    e, V, gamma = es[0], Vs[0], gammas[0]
    obs = rf.Observations(
        torch.tensor(rf._apply(Ta, lay.xa)[None]),
        torch.tensor(rf._apply(Tb, lay.xb)[None]),
        torch.tensor(lay.plane),
        torch.tensor([[1.0 / Ta[0, 0], 1.0 / Tb[0, 0]]]),
    )
    m = rf.Model(*(torch.tensor(v[None]) for v in (H, e, V, rf._apply(Ta, lay.xa), gamma)))
    return obs, m


def test_residual_function_gradcheck():
    obs, m = small_problem()
    args = tuple(getattr(m, f).clone().requires_grad_() for f in ("H", "e", "V", "xa", "gamma"))
    assert torch.autograd.gradcheck(lambda *a: rf.model_residuals(*a, obs), args, eps=1e-7, atol=1e-5, rtol=1e-5)


def test_analytic_jacobians_equal_autograd():
    obs, m = small_problem(1)
    J_g, J_l = rf._jacobians(m, obs)
    B, N = m.xa.shape[:2]
    # Autograd Jacobian of the view-B residuals in the same (tangent) coordinates.
    T_H = rf._tangent(m.H.reshape(1, 9))[0]
    T_e = rf._tangent(m.e)[0]

    def view_b(dh, de, dv):
        H = (m.H.reshape(9) + T_H @ dh).reshape(1, 3, 3)
        e = (m.e[0] + T_e @ de)[None]
        return rf.model_residuals(H, e, m.V + dv.reshape(m.V.shape), m.xa, m.gamma, obs)[0, :, 1]

    zeros = (torch.zeros(8, dtype=torch.float64), torch.zeros(2, dtype=torch.float64),
             torch.zeros(m.V.numel(), dtype=torch.float64))
    jac = torch.autograd.functional.jacobian(view_b, zeros)
    auto_g = torch.cat([j.reshape(N, 2, -1) for j in jac], dim=-1)
    assert torch.allclose(J_g[0], auto_g, atol=1e-9, rtol=1e-9)
    jx = torch.autograd.functional.jacobian(lambda xa: rf.model_residuals(m.H, m.e, m.V, xa, m.gamma, obs)[0, :, 1], m.xa)
    jg = torch.autograd.functional.jacobian(lambda g: rf.model_residuals(m.H, m.e, m.V, m.xa, g, obs)[0, :, 1], m.gamma)
    idx = torch.arange(N)
    assert torch.allclose(J_l[0, :, :, :2], jx[idx, :, 0, idx, :], atol=1e-9)
    assert torch.allclose(J_l[0, :, :, 2], jg[idx, :, 0, idx], atol=1e-9)


@pytest.mark.parametrize("kind", ["box", "rectified", "unequal", "wall", "slab", "two_boxes"])
def test_exact_data_stays_exact(kind):
    corr = clean(kind, 2, 12)
    res = rf.refine_correspondences(corr, sigma_px=1.0)
    assert np.abs(all_points(res.correspondences) - all_points(corr)).max() < 1e-6
    assert res.cost_after < 1e-12
    assert not res.warnings


def test_recovery_shrinks_the_error_by_the_maximum_likelihood_factor():
    """H&Z result 5.2: refined points are off the truth by sigma sqrt(d / M) per coordinate;
    the model's transfer of a true point is far better than sigma."""
    sigma, sq_raw, sq_ref, sq_expected, transfer = 1.5, [], [], [], []
    for seed in range(4):
        truth = clean("box", seed, 100)
        corr = noisy(truth, np.random.default_rng(100 + seed), sigma)
        res = rf.refine_correspondences(corr, sigma_px=sigma, loss="l2")
        sq_raw.append(((all_points(corr) - all_points(truth)) ** 2).mean())
        sq_ref.append(((all_points(res.correspondences) - all_points(truth)) ** 2).mean())
        d, M = dof(truth)
        sq_expected.append(sigma**2 * d / M)
        H = res.homographies_ab[0]
        p = np.c_[truth.planes[0].points_a, np.ones(100)] @ H.T
        transfer.append(((p[:, :2] / p[:, 2:3] - truth.planes[0].points_b) ** 2).mean())
    raw, ref, expected = (np.sqrt(np.mean(v)) for v in (sq_raw, sq_ref, sq_expected))
    assert raw == pytest.approx(sigma, rel=0.05)
    assert ref == pytest.approx(expected, rel=0.1)  # about 0.71 sigma here
    assert ref < 0.8 * sigma
    # The fitted homography transfers true points with an error well under sigma (about
    # sigma sqrt(2 * 8 / 2N) = 0.28 sigma per coordinate for N = 100, noise in both views).
    assert np.sqrt(np.mean(transfer)) < 0.5 * sigma


def test_recovery_with_two_planes_and_a_shared_epipole():
    """The wall plane gets H_1 = H_0 + e v^T; its transfer of true points beats its own DLT."""
    from shadow.homography import fit_homography

    sigma, own, shared = 1.0, [], []
    for seed in range(3):
        truth = clean("wall", seed, 20)
        corr = noisy(truth, np.random.default_rng(seed), sigma)
        res = rf.refine_correspondences(corr, sigma_px=sigma)
        wall_t = truth.planes[1]
        for H, out in ((fit_homography(corr.planes[1].points_a, corr.planes[1].points_b), own), (res.homographies_ab[1], shared)):
            p = np.c_[wall_t.points_a, np.ones(len(wall_t.points_a))] @ H.T
            out.append(np.sqrt(((p[:, :2] / p[:, 2:3] - wall_t.points_b) ** 2).mean()))
    assert np.mean(shared) < np.mean(own)
    assert np.mean(shared) < 0.6 * sigma


def test_gross_outlier_is_down_weighted():
    sigma, bad = 1.0, 7
    truth = clean("box", 5, 40)
    corr = noisy(truth, np.random.default_rng(5), sigma)
    p0 = corr.planes[0]
    shifted = p0.points_b.copy()
    shifted[bad] += [35.0, -20.0]
    corr = Correspondences((replace(p0, points_b=shifted),), corr.objects)
    errors = {}
    for loss in ("huber", "cauchy", "l2"):
        res = rf.refine_correspondences(corr, sigma_px=sigma, loss=loss)
        keep = np.arange(len(p0.point_ids)) != bad
        got = res.correspondences.planes[0]
        errors[loss] = np.sqrt(((got.points_b[keep] - truth.planes[0].points_b[keep]) ** 2).mean())
        if loss != "l2":
            w = res.plane_weights[0]
            assert w[bad].min() < 0.1
            assert np.median(w[keep]) > 0.8  # huber: 1 for inliers; cauchy: 1 / (1 + (s / 2)^2)
            assert any("down-weighted" in msg for msg in res.warnings)
            assert res.plane_corrections_px[0][bad].max() > 15.0
    assert errors["huber"] < 0.9 * sigma and errors["cauchy"] < 0.9 * sigma
    assert errors["l2"] > 1.2 * errors["huber"]


def test_unseen_rows_stay_nan_and_one_view_vertices_are_untouched():
    corr = noisy(clean("box", 3, 12), np.random.default_rng(3), 1.0)
    obj = corr.objects[0]
    x_b = obj.x_b.copy()
    x_b[5] = np.nan
    x_a = obj.x_a.copy()
    x_a[0] = np.nan  # a base vertex seen in B only
    corr = Correspondences(corr.planes, (replace(obj, x_a=x_a, x_b=x_b),))
    res = rf.refine_correspondences(corr)
    got = res.correspondences.objects[0]
    assert np.isnan(got.x_b[5]).all() and np.array_equal(got.x_a[5], x_a[5])
    assert np.isnan(got.x_a[0]).all() and np.array_equal(got.x_b[0], x_b[0])
    assert got.vertex_ids == obj.vertex_ids and got.x_a.shape == obj.x_a.shape
    assert np.isnan(res.object_weights[0][5]).all()
    moved = np.linalg.norm(got.x_a[1:5] - x_a[1:5], axis=1)
    assert (moved > 0).all()


def test_inconsistent_data_is_reported():
    corr = noisy(clean("box", 4, 30), np.random.default_rng(4), 3.0)
    res = rf.refine_correspondences(corr, sigma_px=0.1)
    assert any("cannot be made consistent" in w for w in res.warnings)


def test_residuals_before_and_after_are_reported_per_plane_and_parallax():
    truth = clean("wall", 1, 20)
    corr = noisy(truth, np.random.default_rng(1), 2.0)
    res = rf.refine_correspondences(corr, sigma_px=2.0)
    on_plane = [len(p.point_ids) + sum(int((o.base & (o.plane == k)).sum()) for o in corr.objects)
                for k, p in enumerate(corr.planes)]
    assert [len(r) for r in res.plane_residuals_px_before] == on_plane == [24, 20]
    assert [len(r) for r in res.plane_residuals_px_after] == on_plane
    assert len(res.parallax_residuals_px_after) == int((~corr.objects[0].base).sum())
    assert res.cost_after < res.cost_before
    assert res.iterations >= 1 and res.seconds > 0 and res.converged


@pytest.mark.parametrize("kwargs", [{"sigma_px": 0.0}, {"sigma_px": float("nan")}, {"loss": "tukey"}, {"max_iter": 0}])
def test_bad_arguments_raise(kwargs):
    with pytest.raises(ValueError):
        rf.refine_correspondences(clean("box", 0, 8), **kwargs)


def test_plane_only_pair_is_well_posed_and_consistent_after():
    corr = noisy(clean("box", 6, 20), np.random.default_rng(6), 1.0)
    res = rf.refine_correspondences(Correspondences(corr.planes, ()))
    assert not res.warnings
    p = res.correspondences.planes[0]
    mapped = np.c_[p.points_a, np.ones(20)] @ res.homographies_ab[0].T
    assert np.abs(mapped[:, :2] / mapped[:, 2:3] - p.points_b).max() < 1e-9


def test_a_single_parallax_point_leaves_the_epipole_free_and_says_so():
    corr = noisy(clean("box", 6, 20), np.random.default_rng(6), 1.0)
    obj = corr.objects[0]
    x_b = obj.x_b.copy()
    x_b[5:] = np.nan  # only one top vertex (index 4) is seen in both views
    res = rf.refine_correspondences(Correspondences(corr.planes, (replace(obj, x_b=x_b),)))
    assert res.condition > rf.CONDITION_WARNING
    assert any("ill-conditioned" in w for w in res.warnings)


def test_a_start_in_the_wrong_basin_is_not_kept():
    """Noisy, nearly parallel parallax lines can put the algebraic epipole near the object
    (this draw of the benchmark does); the refinement also starts from the point at infinity
    along the parallax and keeps the start with the lower final cost."""
    sc = syn.make_scene("box", 0, SIZE)
    truth = syn.correspondences(sc, np.random.default_rng(8), 0.0, 8)
    corr = noisy(truth, np.random.default_rng([0, 8, 45]), 4.0)  # a draw whose closed-form start is trapped
    lay = rf._layout(corr)
    Ta, Tb = rf._similarity(lay.xa), rf._similarity(lay.xb)
    H, es, Vs, gammas = rf._closed_form(lay, corr, Ta, Tb)
    obs = rf.Observations(
        torch.tensor(rf._apply(Ta, lay.xa)[None]), torch.tensor(rf._apply(Tb, lay.xb)[None]),
        torch.tensor(lay.plane), torch.tensor([[1.0 / Ta[0, 0], 1.0 / Tb[0, 0]]]) / 4.0,
    )
    first = rf.Model(*(torch.tensor(v[None]) for v in (H, es[0], Vs[0], rf._apply(Ta, lay.xa), gammas[0])))
    _, _, _, _, norms = rf._levenberg_marquardt(first, obs, "huber", 200)
    trapped = float(rf.robust_cost(norms, "huber")[0])
    res = rf.refine_correspondences(corr, sigma_px=4.0)
    assert res.cost_after < 0.5 * trapped
    true_e = sc.cameras[1].project(sc.cameras[0].centre[None])[0]
    e = res.epipole_b
    assert true_e[0] < 0 and e[0] / e[2] < 0  # left of the image, like the true epipole


@pytest.mark.parametrize("kind, seed, n_points, sigma", [("slab", 1, 5, 1.0), ("two_boxes", 0, 5, 4.0)])
def test_start_uses_every_plane_0_match(kind, seed, n_points, sigma):
    """Five badly spread reference points alone gave a homography start so poor that LM
    stalled (refined points 33x worse than the raw ones); with the base vertices in the
    start's DLT, the refined points are closer to the truth than the measured ones."""
    truth = clean(kind, seed, n_points)
    corr = noisy(truth, np.random.default_rng(seed + 7), sigma)
    res = rf.refine_correspondences(corr, sigma_px=sigma)
    raw = np.sqrt(((all_points(corr) - all_points(truth)) ** 2).mean())
    ref = np.sqrt(((all_points(res.correspondences) - all_points(truth)) ** 2).mean())
    assert ref < raw
    assert res.converged and not res.warnings


def test_refine_batch_matches_one_refinement_per_copy_and_skips_degenerate_ones():
    scene = syn.make_scene("box", 3, (320, 240))
    clean = syn.correspondences(scene, np.random.default_rng(3), 0.0, 12)
    copies = [noisy(clean, np.random.default_rng(i), 1.0) for i in range(3)]
    ground = copies[2].planes[0]
    line = np.stack([np.linspace(10, 300, 12), np.full(12, 120.0)], 1)  # all on one line: no homography
    box = copies[2].objects[0]
    xa, xb = box.x_a.copy(), box.x_b.copy()
    xa[box.base], xb[box.base] = line[: box.base.sum()] + 0.5, line[: box.base.sum()] + 1.5  # base vertices too
    copies[2] = Correspondences((replace(ground, points_a=line, points_b=line + 1),), (replace(box, x_a=xa, x_b=xb),))
    out = rf.refine_batch(copies)
    assert out[2] is None
    for got, corr in zip(out[:2], copies[:2]):
        want = rf.refine_correspondences(corr).correspondences
        assert np.abs(got.planes[0].points_b - want.planes[0].points_b).max() < 1e-3
        assert np.nanmax(np.abs(got.objects[0].x_b - want.objects[0].x_b)) < 1e-3


def test_batch_members_that_stop_early_leave_the_others_as_they_would_be_alone():
    # The LM solves only the members still running; those must not see each other. The
    # batch normalises by its first copy, so each pair below shares copies[0].
    scene = syn.make_scene("box", 4, (320, 240))
    clean = syn.correspondences(scene, np.random.default_rng(4), 0.0, 12)
    copies = [noisy(clean, np.random.default_rng(10 + i), s) for i, s in enumerate((0.2, 1.0, 3.0))]
    together = rf.refine_batch(copies)
    for k in (1, 2):
        pair = rf.refine_batch([copies[0], copies[k]])
        for got, alone in ((together[0], pair[0]), (together[k], pair[1])):
            assert np.array_equal(got.planes[0].points_b, alone.planes[0].points_b)
            assert np.array_equal(got.objects[0].x_b, alone.objects[0].x_b, equal_nan=True)
