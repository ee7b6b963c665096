import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shadow import cross_ratio as cr
from shadow.homography import fit_homography
from shadow.projective import apply_homography
from tests.conftest import collinear_points_and_homography, scene


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_cross_ratio_is_invariant_under_homographies(seed):
    draw = collinear_points_and_homography(seed)
    if draw is None:
        return
    pts, H = draw
    mapped = apply_homography(H, pts)
    before = cr.cross_ratio(*pts)
    after = cr.cross_ratio(*mapped)
    assert after == pytest.approx(before, rel=1e-7, abs=1e-9)


@pytest.mark.parametrize("direction", [(1.0, 0.0), (0.0, 1.0), (1.0, 1e-9), (0.3, 0.7)])
def test_locate_fourth_inverts_the_cross_ratio_on_any_axis(direction):
    origin = np.array([12.0, -7.0])
    d = np.array(direction)
    a, b, c, e = (origin + t * 100 * d for t in (0.0, 0.3, 0.55, 1.0))
    ratio = cr.cross_ratio(a, b, c, e)
    assert np.allclose(cr.locate_fourth(ratio, a, b, e), c, atol=1e-9)


def plane_points(kind="box", n=12):
    sc = scene(kind)
    rng = np.random.default_rng(4)
    xy = rng.uniform(-1.0, 1.0, (n, 2))
    world = np.c_[xy, np.zeros(n)]
    return sc.cameras[0].project(world), sc.cameras[1].project(world)


def test_five_point_transfer_equals_the_homography_on_exact_data():
    xa, xb = plane_points()
    pick = cr.choose_five(xb)
    pent = cr.make_pentagon(xb[pick], xa[pick])
    assert pent
    H_ba = fit_homography(xb, xa)
    queries = xb + np.random.default_rng(0).normal(0, 30, xb.shape)
    assert np.allclose(cr.transfer_points(pent, queries), apply_homography(H_ba, queries), atol=1e-6)


def test_line_transfer_maps_points_on_the_line_onto_the_transferred_line():
    xa, xb = plane_points()
    pick = cr.choose_five(xb)
    pent = cr.make_pentagon(xb[pick], xa[pick])
    H_ba = fit_homography(xb, xa)
    p, q = np.array([30.0, 40.0]), np.array([150.0, 90.0])
    line = np.cross(np.r_[p, 1], np.r_[q, 1])
    out = cr.transfer_lines(pent, line[None])[0]
    for x in (p, q, 0.3 * p + 0.7 * q):
        m = apply_homography(H_ba, x[None])[0]
        assert abs(out @ np.r_[m, 1]) / np.linalg.norm(out[:2]) < 1e-6


def test_pentagon_with_three_collinear_points_is_a_clear_failure():
    pts = np.array([[0, 0], [10, 0], [20, 0], [5, 10], [15, 12]], float)
    result = cr.make_pentagon(pts, pts + 1)
    assert not result
    assert "collinear" in result.reason
