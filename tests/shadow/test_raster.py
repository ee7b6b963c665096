import cv2
import numpy as np
import pytest
from skimage.draw import polygon2mask

from shadow.raster import bbox_pixels, polygon_mask


@pytest.mark.parametrize("seed", range(40))
def test_scanline_fill_matches_scikit_image_pixel_centres(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 12))
    if seed % 3:
        angles = np.sort(rng.uniform(0, 2 * np.pi, n))
        radii = rng.uniform(5, 60, n)
        poly = np.c_[80 + radii * np.cos(angles), 60 + radii * np.sin(angles)] + rng.uniform(-0.5, 0.5, (n, 2))
    else:
        poly = rng.uniform(-20, 180, (n, 2))  # self-intersecting: even-odd, as scikit-image
    assert np.array_equal(polygon_mask(poly, (120, 160)), polygon2mask((120, 160), poly[:, ::-1]))


def test_a_pixel_is_inside_when_its_centre_is():
    # Rectangle x in [2.4, 7.6], y in [1.5, 4.2]: centres x = 3..7, y = 2..4.
    rect = np.array([[2.4, 1.5], [7.6, 1.5], [7.6, 4.2], [2.4, 4.2]])
    mask = polygon_mask(rect, (10, 10))
    expect = np.zeros((10, 10), bool)
    expect[2:5, 3:8] = True
    assert np.array_equal(mask, expect)
    # cv2.fillPoly also fills the pixels whose square the outline touches.
    filled = np.zeros((10, 10), np.uint8)
    cv2.fillPoly(filled, [np.round(rect * 16).astype(np.int32)], 1, shift=4)
    assert filled.sum() > mask.sum()


def test_none_is_the_whole_image_and_windows_clip():
    assert polygon_mask(None, (3, 4)).all()
    assert bbox_pixels(np.array([-5.0, 2.2]), np.array([3.5, 40.0]), (10, 8)) == (slice(3, 10), slice(0, 4))
    assert bbox_pixels(np.array([20.0, 2.0]), np.array([30.0, 4.0]), (10, 8)) is None
