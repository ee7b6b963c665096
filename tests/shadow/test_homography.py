import numpy as np
import pytest

from shadow.failure import Failed
from shadow.homography import fit_homography, height_ratio_from_intrinsics, transfer_error
from tests.conftest import scene


def metric_homography(sc, k=0):
    """H_ab = K_b (R + t n^T / d) K_a^-1 of plane k, from the cameras (independent truth)."""
    ca, cb = sc.cameras
    plane = sc.planes[k]
    # Plane in camera-A coordinates: n_a . X = d_a.
    n_a = ca.R @ plane.normal
    d_a = plane.d + n_a @ ca.t
    R = cb.R @ ca.R.T
    t = cb.t - R @ ca.t
    return cb.K @ (R + np.outer(t, n_a) / d_a) @ np.linalg.inv(ca.K)


@pytest.mark.parametrize("kind", ["box", "rectified", "unequal", "wall"])
def test_dlt_recovers_the_physical_homography(kind):
    sc = scene(kind)
    rng = np.random.default_rng(0)
    world = np.c_[rng.uniform(-1, 1, (10, 2)), np.zeros(10)]
    xa, xb = sc.cameras[0].project(world), sc.cameras[1].project(world)
    H = fit_homography(xa, xb)
    truth = metric_homography(sc)
    probe = rng.uniform(0, 200, (50, 2))
    assert np.max(transfer_error(H, probe, transfer_pts(truth, probe))) < 1e-7


def transfer_pts(H, x):
    m = np.c_[x, np.ones(len(x))] @ H.T
    return m[:, :2] / m[:, 2:3]


def test_orientation_maps_plane_points_to_positive_w():
    sc = scene("box")
    world = np.c_[np.random.default_rng(1).uniform(-1, 1, (8, 2)), np.zeros(8)]
    xa, xb = sc.cameras[0].project(world), sc.cameras[1].project(world)
    H = fit_homography(xa, xb)
    assert np.all((np.c_[xa, np.ones(8)] @ H.T)[:, 2] > 0)
    assert np.all((np.c_[xa, np.ones(8)] @ (-H).T)[:, 2] < 0)


def test_collinear_points_are_a_failure_with_its_reason():
    pts = np.array([[0, 0], [1, 1], [2, 2], [3, 3.0000001], [4, 4]], float) * 50
    result = fit_homography(pts, pts)
    assert isinstance(result, Failed) and "collinear" in result.reason
    assert isinstance(fit_homography(pts[:3], pts[:3]), Failed)


@pytest.mark.parametrize("kind", ["box", "unequal"])
def test_height_ratio_from_intrinsics_matches_the_cameras(kind):
    sc = scene(kind)
    world = np.c_[np.random.default_rng(2).uniform(-1, 1, (10, 2)), np.zeros(10)]
    xa, xb = sc.cameras[0].project(world), sc.cameras[1].project(world)
    H = fit_homography(xa, xb)
    rho = height_ratio_from_intrinsics(H, sc.cameras[0].K, sc.cameras[1].K)
    assert rho == pytest.approx(sc.height_ratio(), rel=1e-7)


def test_transfer_leverage_is_the_variance_of_the_transferred_point():
    from shadow.homography import transfer_leverage

    rng = np.random.default_rng(0)
    src = rng.uniform(0, 300, (8, 2))
    H = np.array([[1.1, 0.1, 5.0], [0.05, 0.9, -3.0], [1e-4, 2e-4, 1.0]])

    def transfer(H, x):
        y = np.c_[x, np.ones(len(x))] @ H.T
        return y[:, :2] / y[:, 2:]

    dst = transfer(H, src)
    query = np.array([[150.0, 150.0], [600.0, 600.0]])  # inside the points, far outside them
    lev = transfer_leverage(H, src, query)
    draws = np.array([transfer(fit_homography(src, dst + rng.normal(0, 1, dst.shape)), query) for _ in range(800)])
    assert lev[0] < 1 < 50 < lev[1]
    np.testing.assert_allclose(draws.var(axis=0).mean(axis=1), lev, rtol=0.15)


def test_focal_from_a_square_seen_in_perspective():
    """Each camera of a physical rig: a 20 cm square on the ground gives its focal length,
    in either corner order; a square seen head-on carries no perspective and gives none."""
    from shadow.homography import focal_from_square, focal_from_squares
    from tests.detectors.det_synth import rig

    r = rig((640, 480))
    for K, R, t in (r.cam_a, r.cam_b):
        squares = []
        for x0, y0 in ((0.0, 0.0), (0.3, -0.2), (-0.4, 0.25)):
            X = np.array([[x0, y0, 0], [x0 + 0.2, y0, 0], [x0 + 0.2, y0 + 0.2, 0], [x0, y0 + 0.2, 0]])
            x = (K @ (R @ X.T + t[:, None])).T
            squares.append(x[:, :2] / x[:, 2:])
            assert focal_from_square(squares[-1], K[:2, 2]) == pytest.approx(K[0, 0], rel=1e-9)
            assert focal_from_square(squares[-1][::-1], K[:2, 2]) == pytest.approx(K[0, 0], rel=1e-9)
        f, spread = focal_from_squares(np.array(squares), K[:2, 2])
        assert f == pytest.approx(K[0, 0], rel=1e-9) and spread < 1e-9
    head_on = np.array([[300.0, 200], [340, 200], [340, 240], [300, 240]])
    assert not focal_from_square(head_on, np.array([319.5, 239.5])) < 1e6  # nan, or no finite f
    assert np.isnan(focal_from_squares(np.zeros((0, 4, 2)), np.zeros(2))[0])
