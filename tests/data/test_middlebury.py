"""The real rectified pair (Middlebury 2014 motorcycle) and its floor homography."""
import numpy as np
import pytest

from pipeline.evaluate import score_homography
from pipeline.scenes import load_middlebury


@pytest.fixture(scope="module")
def mb():
    return load_middlebury()


def test_middlebury_pair(mb):
    a, b = mb.load_images()
    assert a.shape == b.shape == (mb.height, mb.width, 3) and a.dtype == np.uint8
    assert mb.truth.vis_a is None and mb.truth.vis_b is None
    assert [p.id for p in mb.planes] == ["floor"]


def test_floor_mask_plausible(mb):
    m = mb.truth.plane_id_a == 0
    assert 0.15 < m.mean() < 0.45
    H = mb.height
    # the floor is in the lower part of the image
    assert m[int(0.8 * H):].mean() > 0.6 and m[: int(0.3 * H)].mean() < 0.02


def test_floor_homography_matches_gt_disparity(mb):
    disp = mb.meta["disparity"]
    m = mb.truth.plane_id_a == 0
    ys, xs = np.nonzero(m)
    q = mb.planes[0].homography_ab @ np.stack([xs, ys, np.ones_like(xs)]).astype(float)
    q = q[:2] / q[2]
    err = np.hypot(q[0] - (xs - disp[ys, xs]), q[1] - ys)   # x_right = x_left - d
    assert np.median(err) <= 1.0 and np.percentile(err, 95) <= 1.0
    # rectified: rows are preserved
    assert np.allclose(q[1], ys)


def test_disparity_convention_photometric(mb):
    """x_right = x_left - d fits the images far better than x_left + d."""
    import cv2
    a, b = (x.astype(np.float32).mean(-1) for x in mb.load_images())
    d = mb.meta["disparity"]
    H, W = d.shape
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float32)
    ok = np.isfinite(d)
    err = {}
    for s in (-1, 1):
        mx = (xs + s * np.where(ok, d, 0)).astype(np.float32)
        w = cv2.remap(b, mx, ys, cv2.INTER_LINEAR)
        v = ok & (mx >= 0) & (mx < W - 1)
        err[s] = np.abs(w - a)[v].mean()
    assert err[-1] < 0.5 * err[1]


def test_identity_is_a_bad_floor_homography(mb):
    m = mb.truth.plane_id_a == 0
    assert score_homography(np.eye(3), mb.planes[0].homography_ab, m)["median"] > 20
