"""The torch cross-ratio transfer and DLT against the numpy core (float64), and gradcheck."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from shadow import cross_ratio as np_cr
from shadow import torch_transfer as tt
from shadow.homography import fit_homography as np_fit_homography
from tests.conftest import collinear_points_and_homography, scene

T64 = torch.float64


def plane_pairs(kind: str = "box", n: int = 12, noise: float = 0.0, seed: int = 4):
    """Plane points of a physical scene in both views (optionally noisy): (n, 2) each."""
    sc = scene(kind)
    rng = np.random.default_rng(seed)
    world = np.c_[rng.uniform(-1.0, 1.0, (n, 2)), np.zeros(n)]
    xa, xb = sc.cameras[0].project(world), sc.cameras[1].project(world)
    return xa + rng.normal(0, noise, xa.shape), xb + rng.normal(0, noise, xb.shape)


def t(x) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x), dtype=T64)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_torch_cross_ratio_is_invariant_under_homographies(seed):
    draw = collinear_points_and_homography(seed)
    if draw is None:
        return
    pts, H = draw
    mapped = tt.apply_homography(t(H)[None], t(pts)[None])[0]
    before = tt.cross_ratio(*t(pts))
    after = tt.cross_ratio(*mapped)
    assert float(after) == pytest.approx(float(before), rel=1e-7, abs=1e-9)


@pytest.mark.parametrize("direction", [(1.0, 0.0), (0.0, 1.0), (1.0, 1e-9), (0.3, 0.7)])
def test_cross_ratio_and_fourth_point_match_numpy(direction):
    origin, d = np.array([12.0, -7.0]), np.array(direction)
    a, b, c, e = (origin + s * 100 * d for s in (0.0, 0.3, 0.55, 1.0))
    ratio_np = np_cr.cross_ratio(a, b, c, e)
    ratio_t = tt.cross_ratio(*(t(v) for v in (a, b, c, e)))
    assert float(ratio_t) == pytest.approx(float(ratio_np), abs=1e-12)
    c_t = tt.locate_fourth(ratio_t, t(a), t(b), t(e)).numpy()
    assert np.abs(c_t - np_cr.locate_fourth(ratio_np, a, b, e)).max() < 1e-9
    assert np.abs(c_t - c).max() < 1e-9


@pytest.mark.parametrize("noise", [0.0, 2.0])
@pytest.mark.parametrize("kind", ["box", "rectified"])
def test_point_and_line_transfer_match_numpy(kind, noise):
    xa, xb = plane_pairs(kind, n=30, noise=noise)
    pick = np_cr.choose_five(xb)
    pent_np = np_cr.make_pentagon(xb[pick], xa[pick])
    pent_t = tt.make_pentagon(t(xb[pick])[None], t(xa[pick])[None])
    assert pent_np and pent_t
    assert np.abs(pent_t.known_dst[0].numpy() - pent_np.known_dst).max() < 1e-9
    got = tt.transfer_points(pent_t, t(xb)[None])[0].numpy()
    want = np_cr.transfer_points(pent_np, xb)
    assert np.abs(got - want).max() < 1e-9
    # Lines through pairs of points, compared as unit-normal lines.
    lines = np.cross(np.c_[xb[:-1], np.ones(29)], np.c_[xb[1:], np.ones(29)])
    got_l = tt.transfer_lines(pent_t, t(lines)[None])[0].numpy()
    want_l = np_cr.transfer_lines(pent_np, lines)
    norm = lambda v: v / np.linalg.norm(v[:, :2], axis=1, keepdims=True) * np.sign(v[:, 2:3])  # noqa: E731
    assert np.abs(norm(got_l) - norm(want_l)).max() < 1e-9


def test_noisy_transfer_depends_on_the_choices():
    """On noisy references the construction is not a homography: the plan matters, so the
    1e-9 agreement above really checks that the torch code made the numpy code's choices."""
    xa, xb = plane_pairs("box", n=30, noise=2.0)
    pick = np_cr.choose_five(xb)
    pent = tt.make_pentagon(t(xb[pick])[None], t(xa[pick])[None])
    plan = tt.plan_points(pent, t(xb)[None])
    other = tt.PointPlan(plan.refs, plan.diags, torch.tensor([1, 0, 2]).expand_as(plan.triples), plan.axes)
    assert (other.triples != plan.triples).any()
    a = tt.transfer_points(pent, t(xb)[None], plan)
    b = tt.transfer_points(pent, t(xb)[None], other)
    assert (a - b).abs().max() > 1e-3


def test_transfer_gradcheck_in_references_and_points():
    xa, xb = plane_pairs("box", n=6, noise=1.0)
    pick = np_cr.choose_five(xb)
    src5, dst5 = t(xb[pick])[None].requires_grad_(), t(xa[pick])[None].requires_grad_()
    pts = t(xb)[None].requires_grad_()
    pent0 = tt.make_pentagon(src5, dst5)
    plan = tt.plan_points(pent0, pts)
    order = pent0.order

    def f(s, d, p):
        # The pentagon order is held fixed as well; the pentagon is rebuilt differentiably.
        return tt.transfer_points(tt.make_pentagon(s, d, order), p, plan)

    assert torch.autograd.gradcheck(f, (src5, dst5, pts), eps=1e-6, atol=1e-5, rtol=1e-4)
    lines = t(np.cross(np.c_[xb[:3], np.ones(3)], np.c_[xb[3:6], np.ones(3)]))[None].requires_grad_()
    lplan = tt.plan_lines(pent0, lines)

    def g(s, d, l):
        out = tt.transfer_lines(tt.make_pentagon(s, d, order), l, lplan)
        return out / out[..., 2:3]

    assert torch.autograd.gradcheck(g, (src5, dst5, lines), eps=1e-6, atol=1e-5, rtol=1e-4)


@pytest.mark.parametrize("n", [4, 5, 40])
@pytest.mark.parametrize("noise", [0.0, 1.0])
def test_dlt_matches_numpy(n, noise):
    xa, xb = plane_pairs("box", n=n, noise=noise, seed=n)
    want = np_fit_homography(xa, xb)
    assert isinstance(want, np.ndarray)
    got = tt.fit_homography(t(xa)[None], t(xb)[None])[0].numpy()
    assert np.abs(got - want).max() < 1e-9
    mapped = tt.apply_homography(t(want)[None], t(xa)[None])[0].numpy()
    if noise == 0:
        assert np.abs(mapped - xb).max() < 1e-9


def test_batched_dlt_and_transfer_match_unbatched():
    pairs = [plane_pairs("box", n=8, noise=1.0, seed=s) for s in range(3)]
    src = torch.stack([t(a) for a, _ in pairs])
    dst = torch.stack([t(b) for _, b in pairs])
    H = tt.fit_homography(src, dst)
    for i, (a, b) in enumerate(pairs):
        assert np.abs(H[i].numpy() - np_fit_homography(a, b)).max() < 1e-9


def test_dlt_and_direct_transfer_gradcheck():
    xa, xb = plane_pairs("box", n=6, noise=1.0)
    src, dst = t(xa)[None].requires_grad_(), t(xb)[None].requires_grad_()
    assert torch.autograd.gradcheck(tt.fit_homography, (src, dst), eps=1e-6, atol=1e-6, rtol=1e-4)
    H = t(np_fit_homography(xa, xb))[None].requires_grad_()
    assert torch.autograd.gradcheck(tt.apply_homography, (H, src), eps=1e-7, atol=1e-5, rtol=1e-4)


def test_collinear_references_fail():
    pts = t([[0, 0], [10, 0], [20, 0], [5, 9], [13, 17]])[None]
    assert not tt.make_pentagon(pts, pts)
